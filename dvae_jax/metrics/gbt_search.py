"""Exact best-split search for many regression trees at once (used by ``gbt.py``).

Layout: every feature d is sorted once; ``perm[d, q]`` is the point at sorted position q,
padded to NP = NB·b positions (pad points carry gradient 0 and belong to no node). For
tree row r, node j and feature d, a *candidate* is a node member at position q with at
least one member before it: left child = members before q, right child = the rest. It is
valid, as in scikit-learn's ``_partitioner.next_p``, iff its float32 value exceeds
``fl32(x_prev + 1e-7)`` for the previous member's value x_prev.

Per block of b positions the member count c, gradient sum S, sum of squares Q and
positive-part sum P bound every candidate's proxy (see ``_bounds``); blocks are bounded
in groups of _GROUP first, and only blocks of surviving groups are bounded alone. A lower
bound per node comes from exact proxies at group and block edges and from the exact best
of the block with the highest bound; every block whose bound reaches it is then
evaluated exactly, so the result is that of a full scan (``prune=False``).

Shapes: R tree rows, M nodes in the level, D features, N points, NB blocks of b positions.
"""

import concurrent.futures
import dataclasses
import os

import numpy as np

_TIE = np.float32(1e-7)  # scikit-learn FEATURE_THRESHOLD, a float32 constant
_SLACK = 1e-12  # relative safety margin between bounds and exact proxies
_TIE_REL = 1e-12  # proxies this close are the same split up to summation order
_GROUP = 4  # blocks per group, bounded first so most blocks are never bounded alone
_CHUNK_ELEMENTS = 200_000  # per pass, so the [rows, D, NP] temporaries stay in cache


@dataclasses.dataclass(frozen=True)
class SortedFeatures:
    """Per-feature sort of the training points, shared by every stage and tree.

    Attributes:
      perm: [D, NP] point at each sorted position; pad positions point at N.
      rank: [D, N] sorted position of each point.
      values: [D, NP] float32 sorted values (pad: +inf).
      gap_ok: [D, NP] the value exceeds fl32(previous position's value + 1e-7).
      rare: [D, NP] a real position q >= 1 without such a gap (a tie window).
      window: [D, NP] for rare positions, the first position of their tie window.
      real: [NB] real (not pad) positions per block.
      block_tie_free: [D, NB] blocks without rare positions: any member passes the tie test.
    """

    num_points: int
    block: int
    perm: np.ndarray
    rank: np.ndarray
    values: np.ndarray
    gap_ok: np.ndarray
    rare: np.ndarray
    window: np.ndarray
    real: np.ndarray
    block_tie_free: np.ndarray

    @property
    def num_blocks(self) -> int:
        return self.perm.shape[1] // self.block

    @classmethod
    def build(cls, x: np.ndarray, block: int) -> "SortedFeatures":
        n, d = x.shape
        nb = -(-n // block)
        pad = nb * block - n
        perm = np.argsort(x, axis=0, kind="stable").T  # [D, N]
        rank = np.empty_like(perm)
        np.put_along_axis(rank, perm, np.arange(n)[None, :], axis=1)
        values = np.take_along_axis(x.T, perm, axis=1)  # float32
        plus = values + _TIE  # float32 arithmetic, as the Cython test
        gap_ok = np.zeros((d, n), dtype=bool)
        gap_ok[:, 1:] = values[:, 1:] > plus[:, :-1]
        rare = np.zeros((d, n), dtype=bool)
        rare[:, 1:] = ~gap_ok[:, 1:]
        window = np.tile(np.arange(n), (d, 1))
        for f in range(d):
            q = np.nonzero(rare[f])[0]
            window[f, q] = np.searchsorted(plus[f], values[f, q], side="left")
        real = np.full(nb, block)
        real[-1] -= pad
        return cls(
            num_points=n,
            block=block,
            perm=np.pad(perm, ((0, 0), (0, pad)), constant_values=n),
            rank=rank,
            values=np.pad(values, ((0, 0), (0, pad)), constant_values=np.inf),
            gap_ok=np.pad(gap_ok, ((0, 0), (0, pad))),
            rare=np.pad(rare, ((0, 0), (0, pad))),
            window=np.pad(window, ((0, 0), (0, pad))),
            real=real,
            block_tie_free=~np.pad(rare, ((0, 0), (0, pad))).reshape(d, nb, block).any(-1),
        )

    def gather(self, per_point: np.ndarray, pad_value=0) -> np.ndarray:
        """[R, N] per-point values -> [R, D, NP] in each feature's sorted order."""
        r = per_point.shape[0]
        ext = np.concatenate([per_point, np.full((r, 1), pad_value, per_point.dtype)], axis=1)
        out = np.empty((r,) + self.perm.shape, per_point.dtype)

        def work(sl):
            np.take(ext[sl], self.perm, axis=1, out=out[sl])

        _in_chunks(work, r, self.perm.size)
        return out


@dataclasses.dataclass(frozen=True)
class Best:
    """Best split per (row, node) [R, M]; proxy is -inf where no valid split exists."""

    proxy: np.ndarray
    feature: np.ndarray
    position: np.ndarray
    threshold: np.ndarray


_POOL = None


def _in_chunks(work, num_rows: int, row_size: int) -> None:
    """Runs work(row_slice) over cache-sized row chunks, on worker threads when there is
    more than one chunk (NumPy releases the GIL inside its loops)."""
    global _POOL
    step = max(1, _CHUNK_ELEMENTS // row_size)
    slices = [slice(r0, min(r0 + step, num_rows)) for r0 in range(0, num_rows, step)]
    if len(slices) == 1 or (os.cpu_count() or 1) == 1:
        for sl in slices:
            work(sl)
        return
    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1))
    list(_POOL.map(work, slices))


def _aggregates(feats, sorted_grad, node_sorted, parent):
    """Block count, sum, sum of squares and positive-part sum [R, M, D, NB] for a level."""
    r, d, npad = sorted_grad.shape
    nb, b = feats.num_blocks, feats.block
    m_prev = 1 if parent is None else parent[0].shape[1]
    width = 1 if parent is None else 2 * m_prev
    s, q, p = (np.empty((r, width, d, nb)) for _ in range(3))
    c = np.empty(s.shape, dtype=np.int64)

    ones = np.ones(b)  # block sums as matrix-vector products: faster than short reduces

    def work(sl):
        g = sorted_grad[sl]
        cc = g.shape[0]
        gb = g.reshape(cc, d, nb, b)
        if node_sorted is None:
            s[sl, 0] = gb @ ones
            q[sl, 0] = np.einsum("...i,...i->...", gb, gb)
            p[sl, 0] = np.maximum(gb, 0) @ ones
            return
        nodes = node_sorted[sl]
        gm = np.empty_like(gb)
        for j in range(m_prev):
            member = (nodes == 2 * j).reshape(cc, d, nb, b)
            np.multiply(gb, member, out=gm)
            s[sl, 2 * j] = gm @ ones
            q[sl, 2 * j] = np.einsum("...i,...i->...", gm, gb)
            np.maximum(gm, 0, out=gm)
            p[sl, 2 * j] = gm @ ones
            c[sl, 2 * j] = member.view(np.uint8).sum(-1, dtype=np.int64)

    _in_chunks(work, r, d * npad)
    if parent is None:
        c[:] = feats.real
        return s, q, p, c
    # The right child holds the rest of its parent.
    for child, prev in zip((s, q, p, c), parent, strict=True):
        child[:, 1::2] = prev - child[:, 0::2]
    return s, q, p, c


def level_aggregates(feats, sorted_grad, node, parent):
    """Block aggregates of one level and per-node totals.

    Args:
      feats: the SortedFeatures of the training inputs.
      sorted_grad: [R, D, NP] negative gradients in sorted order.
      node: [R, N] node index of each point within this level (-1: in a finished leaf).
      parent: the previous level's aggregates (None at the root).

    Returns:
      (aggregates, node ids in sorted order [R, D, NP] or None at the root,
       count, total, sum of squares [R, M] per node).
    """
    node_sorted = None
    if parent is not None:
        node_sorted = feats.gather(node.astype(np.int8), pad_value=-1)
    agg = _aggregates(feats, sorted_grad, node_sorted, parent)
    s, q, _, c = agg
    return agg, node_sorted, c[:, :, 0].sum(-1), s[:, :, 0].sum(-1), q[:, :, 0].sum(-1)


def _flat(feats, rows, feat, blk):
    """[E, b] indices into a flattened [R, D, NP] array for each listed block."""
    npad = feats.perm.shape[1]
    base = (rows * feats.perm.shape[0] + feat) * npad + blk * feats.block
    return base[:, None] + np.arange(feats.block)


def _members(feats, node_sorted, rows, nodes, feat, blk):
    """[E, b] membership of each listed block's positions in the listed node."""
    if node_sorted is None:
        pos = blk[:, None] * feats.block + np.arange(feats.block)
        return pos < feats.num_points
    return node_sorted.reshape(-1)[_flat(feats, rows, feat, blk)] == nodes[:, None]


def _evaluate(feats, sorted_grad, node_sorted, sb, nbefore, total, count, e):
    """Exact best candidate in each listed block; e = (row, node, feature, block) [E].

    Returns (proxy [E], position [E]); proxy is -inf for a block without valid candidates.
    """
    rows, nodes, feat, blk = e
    b = feats.block
    npad = feats.perm.shape[1]
    pos = blk[:, None] * b + np.arange(b)
    g = sorted_grad.reshape(-1)[_flat(feats, rows, feat, blk)]
    member = _members(feats, node_sorted, rows, nodes, feat, blk)
    gm = np.where(member, g, 0.0)
    excl = np.zeros_like(gm)
    np.cumsum(gm[:, :-1], axis=1, out=excl[:, 1:])
    s = sb[rows, nodes, feat, blk][:, None] + excl
    n_excl = np.zeros(gm.shape, dtype=np.int64)
    np.cumsum(member[:, :-1], axis=1, out=n_excl[:, 1:])
    n_excl += nbefore[rows, nodes, feat, blk][:, None]
    ok = member & (n_excl >= 1)
    fpos = feat[:, None] * npad + pos
    tie_ok = feats.gap_ok.reshape(-1)[fpos]
    rare = ok & feats.rare.reshape(-1)[fpos]
    if rare.any():
        # Valid iff no member of the node lies in the tie window [w, q) before q.
        ei, ci = np.nonzero(rare)
        w = feats.window[feat[ei], pos[ei, ci]]
        wb = w // b
        head = _members(feats, node_sorted, rows[ei], nodes[ei], feat[ei], wb)
        head &= np.arange(b)[None, :] < (w - wb * b)[:, None]
        n_at_w = nbefore[rows[ei], nodes[ei], feat[ei], wb] + head.sum(axis=1)
        tie_ok[ei, ci] = n_excl[ei, ci] == n_at_w
    ok &= tie_ok
    t = total[rows, nodes][:, None]
    n_node = count[rows, nodes][:, None]
    n_left = np.maximum(n_excl, 1)
    n_right = np.maximum(n_node - n_excl, 1)
    proxy = np.where(ok, s * s / n_left + (t - s) ** 2 / n_right, -np.inf)
    col = np.argmax(proxy, axis=1)
    idx = np.arange(len(col))
    return proxy[idx, col], blk * b + col


def _bounds(s, q, p, c, sb, nbefore, t, n_node, is_open, edge_ok):
    """Bounds on the candidate proxies of contiguous position ranges (broadcasting).

    Args: per range the member sums s, q (squares), p (positive parts), count c, and the
    exclusive prefix sum sb and count nbefore at its start; per node the total t, count
    n_node and whether it is open; edge_ok: the range's first member passes the tie test.

    With mean = t/n_node, the proxy is t²/n_node + n_node·u²/(n(n_node−n)), u = s − n·mean,
    and n(n_node−n) is smallest at an end of the range of n. Inside the range u moves by a
    partial sum of (g − mean) over its members, bounded two ways: by the positive and
    negative parts of g, and by sqrt(c·Σ(g − mean)²) (Cauchy-Schwarz). Both use uncentred
    sums, so right children come from parent − left.

    Returns (upper bound, exact proxy of splitting just before the range's first member,
    -inf where there is no candidate / that is not a known-valid candidate).
    """
    mean = t / np.maximum(n_node, 1)
    n_lo = np.maximum(nbefore, 1)
    n_hi = np.minimum(nbefore + c - 1, n_node - 1)
    has = (c > 0) & (n_lo <= n_hi) & is_open
    u0 = sb - nbefore * mean
    drift = np.maximum(c - 1, 0) * mean
    lo = u0 + (s - p) - np.maximum(drift, 0)
    hi = u0 + p - np.minimum(drift, 0)
    scale = np.abs(q) + mean * mean * c + 2 * np.abs(mean * s)
    var = np.maximum(q - 2 * mean * s + mean * mean * c, 0) + 1e-10 * scale
    reach = np.minimum(np.maximum(np.abs(lo), np.abs(hi)), np.abs(u0) + np.sqrt(c * var))
    reach += 1e-12 * (np.abs(sb) + nbefore * np.abs(mean) + np.abs(s) + p)
    spread = np.minimum(n_lo * (n_node - n_lo), n_hi * (n_node - n_hi))
    base = t * t / np.maximum(n_node, 1)
    ub = np.where(has, base + n_node * reach * reach / np.maximum(spread, 1), -np.inf)
    at = has & (nbefore >= 1) & edge_ok
    n_right = np.maximum(n_node - nbefore, 1)
    edge = np.where(at, sb * sb / n_lo + (t - sb) ** 2 / n_right, -np.inf)
    return ub, edge


def _survivors(ub, lb, node):
    return np.isfinite(ub) & (ub * (1 + _SLACK) >= lb[node] * (1 - _TIE_REL))


def _candidate_blocks(feats, agg, sb, nbefore, total, count, is_open):
    """Blocks (node, row, node-in-level, feature, block, bound) that may hold the best
    split, and a lower bound per node [R·M], pruning groups of _GROUP blocks first."""
    s, q, p, c = agg
    r, m, d, nb = s.shape
    ng = -(-nb // _GROUP)
    pad = ((0, 0), (0, 0), (0, 0), (0, ng * _GROUP - nb))

    def group_sum(a):
        return np.pad(a, pad).reshape(r, m, d, ng, _GROUP).sum(-1)

    t4, n4, open4 = total[:, :, None, None], count[:, :, None, None], is_open[:, :, None, None]
    edge_ok = np.pad(feats.block_tie_free, ((0, 0), (0, ng * _GROUP - nb)), constant_values=True)
    edge_ok = edge_ok.reshape(d, ng, _GROUP).all(-1)
    ub_g, edge_g = _bounds(
        *(group_sum(a) for a in agg),
        np.pad(sb, pad)[..., ::_GROUP],
        np.pad(nbefore, pad)[..., ::_GROUP],
        t4,
        n4,
        open4,
        edge_ok[None, None],
    )
    lb = edge_g.reshape(r * m, -1).max(axis=1)
    ri, ji, di, gi = np.nonzero(_survivors(ub_g, lb.reshape(r, m, 1, 1), np.s_[...]))
    blk = (gi[:, None] * _GROUP + np.arange(_GROUP)).reshape(-1)
    ri, ji, di = (np.repeat(a, _GROUP) for a in (ri, ji, di))
    inside = blk < nb
    ri, ji, di, blk = ri[inside], ji[inside], di[inside], blk[inside]
    at = (ri, ji, di, blk)
    ub, edge = _bounds(
        s[at],
        q[at],
        p[at],
        c[at],
        sb[at],
        nbefore[at],
        total[ri, ji],
        count[ri, ji],
        True,
        feats.block_tie_free[di, blk],
    )
    node = ri * m + ji
    np.maximum.at(lb, node, edge)
    keep = np.isfinite(ub)
    return (node[keep], ri[keep], ji[keep], di[keep], blk[keep], ub[keep]), lb


def feature_order(salt: int, node_ids: np.ndarray, num_features: int) -> np.ndarray:
    """[len(node_ids), D] pseudo-random rank of each feature per node (splitmix64 hash)."""
    x = node_ids.astype(np.uint64)[:, None] * np.uint64(num_features)
    x = x + np.arange(num_features, dtype=np.uint64)[None, :]
    x += np.full(1, salt % 2**63, dtype=np.uint64) * np.uint64(0x9E3779B97F4A7C15)
    x = (x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
    x = (x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
    x = x ^ (x >> np.uint64(31))
    order = np.argsort(x, axis=1)
    rank = np.empty_like(order)
    np.put_along_axis(rank, order, np.arange(num_features)[None, :], axis=1)
    return rank


def best_splits(
    feats,
    sorted_grad,
    node_sorted,
    agg,
    total,
    count,
    is_open,
    *,
    prune=True,
    salt=0,
    row_ids=None,
):
    """Best valid split of every open node of one level, for all tree rows at once.

    Args:
      feats: the SortedFeatures of the training inputs.
      sorted_grad: [R, D, NP] negative gradients in sorted order.
      node_sorted, agg: from level_aggregates.
      total, count: [R, M] gradient sum and point count per node.
      is_open: [R, M] nodes that may split (scikit-learn's leaf tests passed).
      prune: skip blocks whose bound cannot reach the best exact proxy.
      salt, row_ids: seed the order in which exact ties between features are broken
        (row_ids [R], default arange(R), keep a tree's order independent of its row).

    Returns:
      Best [R, M].
    """
    r, m = total.shape
    nb = feats.num_blocks
    s, q, p, c = agg
    sb = np.cumsum(s, axis=-1) - s
    nbefore = np.cumsum(c, axis=-1) - c
    args = (feats, sorted_grad, node_sorted, sb, nbefore, total, count)

    def run(sel):
        node, ri, ji, di, blk = sel
        proxy, pos = _evaluate(*args, (ri, ji, di, blk))
        return node, di * nb + blk, proxy, pos

    if prune:
        (node, ri, ji, di, blk, ub), lb = _candidate_blocks(
            feats, agg, sb, nbefore, total, count, is_open
        )
        # Round 1: the block with the highest bound per node gives a first exact value.
        order = np.lexsort((-ub, node))
        first = np.zeros(len(node), dtype=bool)
        first[order[np.r_[True, node[order][1:] != node[order][:-1]]]] = True
        found = [run(tuple(a[first] for a in (node, ri, ji, di, blk)))]
        np.maximum.at(lb, found[0][0], found[0][2])
        later = ~first & _survivors(ub, lb, node)
        found.append(run(tuple(a[later] for a in (node, ri, ji, di, blk))))
    else:
        t4, n4 = total[:, :, None, None], count[:, :, None, None]
        ub, _ = _bounds(s, q, p, c, sb, nbefore, t4, n4, is_open[:, :, None, None], False)
        ri, ji, di, blk = np.nonzero(np.isfinite(ub))
        found = [run((ri * m + ji, ri, ji, di, blk))]
    flat_node, flat_block, proxy, pos = (np.concatenate(a) for a in zip(*found, strict=True))

    # Highest proxy per node. Proxies within _TIE_REL of it count as ties (equal
    # partitions summed in another order differ in the last bits). As in scikit-learn,
    # whose splitter visits features in a random order and keeps the first best, a tie
    # goes to the feature first in a pseudo-random order per node (a hash of salt, node
    # and feature), then to the lowest position; it does not depend on the block size.
    best = np.full(r * m, -np.inf)
    np.maximum.at(best, flat_node, proxy)
    win = np.isfinite(proxy) & (proxy >= best[flat_node] * (1 - _TIE_REL))
    npad = nb * feats.block
    row_ids = np.arange(r) if row_ids is None else np.asarray(row_ids)
    node_ids = (row_ids[:, None] * m + np.arange(m)[None, :]).reshape(-1)
    rank = feature_order(salt, node_ids, feats.rank.shape[0])  # [R·M, D]
    key = np.full(r * m, np.iinfo(np.int64).max)
    tie_rank = rank[flat_node[win], flat_block[win] // nb]
    np.minimum.at(key, flat_node[win], tie_rank * npad + pos[win])
    first = np.argsort(rank, axis=1)[np.arange(r * m), np.minimum(key // npad, rank.shape[1] - 1)]
    feature = np.where(np.isfinite(best), first, 0)
    position = np.where(np.isfinite(best), key % npad, 0)
    feature, position, best = (a.reshape(r, m) for a in (feature, position, best))
    threshold = _thresholds(feats, node_sorted, c, feature, position, np.isfinite(best))
    return Best(best, feature, position, threshold)


def _thresholds(feats, node_sorted, c, feature, position, found):
    """scikit-learn's threshold x_prev/2 + x_q/2 (float64) for each found split [R, M]."""
    out = np.full(feature.shape, np.inf)
    rows, nodes = np.nonzero(found)
    if len(rows) == 0:
        return out
    f, q = feature[rows, nodes], position[rows, nodes]
    b = feats.block
    if node_sorted is None:
        prev = q - 1
    else:
        # The previous member: in q's block if any member precedes q there, else the
        # last member of the last earlier block that has one.
        blk = q // b
        head = _members(feats, node_sorted, rows, nodes, f, blk)
        head &= np.arange(b)[None, :] < (q - blk * b)[:, None]
        last_in = b - 1 - np.argmax(head[:, ::-1], axis=1)
        counts = c[rows, nodes, f]  # [E, NB]
        earlier = (counts > 0) & (np.arange(counts.shape[1])[None, :] < blk[:, None])
        pblk = counts.shape[1] - 1 - np.argmax(earlier[:, ::-1], axis=1)
        tail = _members(feats, node_sorted, rows, nodes, f, pblk)
        last_prev = b - 1 - np.argmax(tail[:, ::-1], axis=1)
        prev = np.where(head.any(axis=1), blk * b + last_in, pblk * b + last_prev)
    x_prev = feats.values[f, prev].astype(np.float64)
    x_q = feats.values[f, q].astype(np.float64)
    out[rows, nodes] = x_prev / 2.0 + x_q / 2.0
    return out
