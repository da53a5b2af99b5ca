"""Exact best-split search for many regression trees at once (used by ``learner.py``).

On the sorted layout of ``layout.py``: for tree row r, node j and feature d, a
*candidate* is a node member at position q with at least one member before it: left
child = members before q, right child = the rest. It is valid, as in scikit-learn's
``_partitioner.next_p``, iff its float32 value exceeds ``fl32(x_prev + 1e-7)`` for the
previous member's value x_prev.

Per block of b positions the member count c, gradient sum S, sum of squares Q and
positive-part sum P bound every candidate's proxy (see ``_bounds``); blocks are bounded
in groups of _GROUP first, and only blocks of surviving groups are bounded alone. A lower
bound per node comes from exact proxies at group and block edges and from the exact best
of the block with the highest bound; every block whose bound reaches it is then
evaluated exactly, so the result is that of a full scan (``prune=False``).

Shapes: R tree rows, M nodes in the level, D features, N points, NB blocks of b positions.
"""

import dataclasses

import numpy as np

from dvae_jax.metrics.gbt.layout import GROUP as _GROUP

_SLACK = 1e-12  # relative safety margin between bounds and exact proxies
_TIE_REL = 1e-12  # proxies this close are the same split up to summation order


@dataclasses.dataclass(frozen=True)
class Best:
    """Best split per (row, node) [R, M]; proxy is -inf where no valid split exists."""

    proxy: np.ndarray
    feature: np.ndarray
    position: np.ndarray
    threshold: np.ndarray


def _flat(feats, rows, feat, blk):
    """[E, b] indices into a flattened [R, D, NP] array for each listed block."""
    npad = feats.perm.shape[1]
    base = (rows * feats.perm.shape[0] + feat) * npad + blk * feats.block
    return base[:, None] + np.arange(feats.block)


def _members(feats, node_sorted, rows, nodes, feat, blk, flat=None):
    """[E, b] membership of each listed block's positions in the listed node; ``flat``:
    the blocks' :func:`_flat` indices where the caller has them."""
    if node_sorted is None:
        pos = blk[:, None] * feats.block + np.arange(feats.block)
        return pos < feats.num_points
    flat = _flat(feats, rows, feat, blk) if flat is None else flat
    return node_sorted.reshape(-1)[flat] == nodes[:, None]


_EVALUATE_CHUNK = 512  # blocks per pass: [chunk, b] temporaries that stay in cache


def _evaluate(feats, sorted_grad, node_sorted, sb, nbefore, total, count, e):
    """Exact best candidate in each listed block; e = (row, node, feature, block) [E].

    Runs in chunks of _EVALUATE_CHUNK blocks (each block's result is its own: the same
    bits in any chunking): fresh [E, b] temporaries of several MB cost page faults on this
    VM (quick.py's DCI fits 1.2-1.6x faster for it; experiments/results/evaluate_cpu.md,
    metrics_cpu.md run 7).

    Returns (proxy [E], position [E]); proxy is -inf for a block without valid candidates.
    """
    args = (feats, sorted_grad, node_sorted, sb, nbefore, total, count)
    num = len(e[0])
    if num <= _EVALUATE_CHUNK:
        return _evaluate_chunk(*args, e)
    parts = [
        _evaluate_chunk(*args, tuple(a[i : i + _EVALUATE_CHUNK] for a in e))
        for i in range(0, num, _EVALUATE_CHUNK)
    ]
    return tuple(np.concatenate(a) for a in zip(*parts, strict=True))


def _evaluate_chunk(feats, sorted_grad, node_sorted, sb, nbefore, total, count, e):
    """:func:`_evaluate` of one chunk of blocks."""
    rows, nodes, feat, blk = e
    b = feats.block
    npad = feats.perm.shape[1]
    pos = blk[:, None] * b + np.arange(b)
    flat = _flat(feats, rows, feat, blk)
    g = sorted_grad.reshape(-1)[flat]
    member = _members(feats, node_sorted, rows, nodes, feat, blk, flat)
    gm = np.where(member, g, 0.0)
    # s: the exclusive prefix sum of the members' gradients, after the block's start sb.
    s = np.empty_like(gm)
    s[:, 0] = 0.0
    np.cumsum(gm[:, :-1], axis=1, out=s[:, 1:])
    s += sb[rows, nodes, feat, blk][:, None]
    # Counts as float64 (exact below 2**53): the values NumPy's int -> float promotion
    # gave every mixed operation below, converted once.
    n_excl = np.empty(gm.shape)
    n_excl[:, 0] = 0.0
    np.cumsum(member[:, :-1], axis=1, dtype=np.float64, out=n_excl[:, 1:])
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
    n_node = count[rows, nodes][:, None].astype(np.float64)
    # proxy = s²/n_left + (t − s)²/n_right, in place (the same operations and bits).
    proxy = s * s
    proxy /= np.maximum(n_excl, 1.0)
    right = t - s
    np.square(right, out=right)
    right /= np.maximum(n_node - n_excl, 1.0)
    proxy += right
    proxy[~ok] = -np.inf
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
    # Counts as float64 (exact below 2**53): the same values as NumPy's own int -> float
    # promotion in each mixed operation below, without converting in every one of them.
    c, nbefore, n_node = (np.asarray(a, dtype=np.float64) for a in (c, nbefore, n_node))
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
    ng = nb // _GROUP  # SortedFeatures pads to whole groups

    def group_sum(a):
        # ((0 + a_0) + a_1) + ... over each group's blocks: the order (and so the bits) of
        # a.reshape(r, m, d, ng, _GROUP).sum(-1), without its slow reduce over a short axis.
        out = a[..., 0::_GROUP] + 0
        for i in range(1, _GROUP):
            out += a[..., i::_GROUP]
        return out

    t4, n4, open4 = total[:, :, None, None], count[:, :, None, None], is_open[:, :, None, None]
    edge_ok = feats.block_tie_free.reshape(d, ng, _GROUP).all(-1)
    ub_g, edge_g = _bounds(
        *(group_sum(a) for a in agg),
        sb[..., ::_GROUP],
        nbefore[..., ::_GROUP],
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
        starts = np.ones(len(node), dtype=bool)
        starts[1:] = node[order][1:] != node[order][:-1]
        first = np.zeros(len(node), dtype=bool)
        first[order[starts]] = True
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
