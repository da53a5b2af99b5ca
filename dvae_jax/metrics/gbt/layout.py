"""Sorted layout of the training features and per-block aggregates (for ``learner.py``).

Every feature d is sorted once; ``perm[d, q]`` is the point at sorted position q, padded
to NP = NB·b positions, NB a multiple of _GROUP (pad points carry gradient 0 and belong to
no node). For every tree row, node and feature, ``level_aggregates`` sums the members'
gradients, their squares and positive parts, and counts them, per block of b positions.

Shapes: R tree rows, M nodes in the level, D features, N points, NB blocks of b positions.
"""

import concurrent.futures
import dataclasses
import os
import threading

import numpy as np

TIE = np.float32(1e-7)  # scikit-learn FEATURE_THRESHOLD, a float32 constant
GROUP = 4  # blocks per group: the search bounds whole groups first
_CHUNK_ELEMENTS = 200_000  # per pass, so the [rows, D, NP] temporaries stay in cache
# The aggregates hold three float64 chunks at once (gradients, masked gradients, mask);
# at this size they fit one core's L2 even when two threads share the machine.
_AGGREGATE_CHUNK = 55_000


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
        nb = -(-n // (block * GROUP)) * GROUP  # whole groups of blocks
        pad = nb * block - n
        # C order throughout: a transposed (Fortran-order) perm makes every gather's index
        # reads strided, about 3x slower.
        perm = np.ascontiguousarray(np.argsort(x, axis=0, kind="stable").T)  # [D, N]
        rank = np.empty_like(perm)
        np.put_along_axis(rank, perm, np.arange(n)[None, :], axis=1)
        values = np.take_along_axis(np.ascontiguousarray(x.T), perm, axis=1)  # float32
        plus = values + TIE  # float32 arithmetic, as the Cython test
        gap_ok = np.zeros((d, n), dtype=bool)
        gap_ok[:, 1:] = values[:, 1:] > plus[:, :-1]
        rare = np.zeros((d, n), dtype=bool)
        rare[:, 1:] = ~gap_ok[:, 1:]
        window = np.tile(np.arange(n), (d, 1))
        for f in range(d):
            q = np.nonzero(rare[f])[0]
            window[f, q] = np.searchsorted(plus[f], values[f, q], side="left")
        real = np.clip(n - block * np.arange(nb), 0, block)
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

    def scratch(self, num_rows: int, dtype) -> np.ndarray:
        """An uninitialised [R, D, NP] array for ``gather(..., out=)``."""
        return np.empty((num_rows,) + self.perm.shape, dtype)

    def gather(self, per_point: np.ndarray, pad_value=0, out=None) -> np.ndarray:
        """[R, N] per-point values -> [R, D, NP] in each feature's sorted order.

        ``out`` (from ``scratch``) is overwritten and returned: reusing it across stages
        saves the kernel's zeroing of a fresh array's pages (tens of MB per stage).
        """
        r = per_point.shape[0]
        ext = np.concatenate([per_point, np.full((r, 1), pad_value, per_point.dtype)], axis=1)
        if out is None:
            out = self.scratch(r, per_point.dtype)

        def work(index):
            sl = index[0]
            # perm holds valid indices only, so "clip" never clips; it skips the bounds
            # check and the buffered copy of mode="raise".
            np.take(ext[sl], self.perm, axis=1, out=out[sl], mode="clip")

        _in_chunks(work, r, self.perm.size)
        return out


_POOL = None


def _in_chunks(
    work, num_rows: int, row_size: int, split_rows: int = 1, chunk: int = _CHUNK_ELEMENTS
) -> None:
    """Runs work(index) over cache-sized chunks of [R, split_rows, ...] arrays, on worker
    threads when there is more than one chunk (NumPy releases the GIL inside its loops)
    and the caller is not itself a worker.

    index is (row slice, slice of the second axis): several whole rows when a row holds
    at most ``chunk`` (of row_size) elements, else one row cut along its second axis (of
    split_rows entries) into near-equal pieces; split_rows=1 never cuts a row.
    """
    global _POOL
    if row_size <= chunk or split_rows == 1:
        step = max(1, chunk // row_size)
        chunks = [
            (slice(r0, min(r0 + step, num_rows)), slice(None)) for r0 in range(0, num_rows, step)
        ]
    else:
        pieces = -(-row_size // chunk)
        step = -(-split_rows // pieces)
        chunks = [
            (slice(r, r + 1), slice(f0, min(f0 + step, split_rows)))
            for r in range(num_rows)
            for f0 in range(0, split_rows, step)
        ]
    nested = threading.current_thread() is not threading.main_thread()
    if len(chunks) == 1 or (os.cpu_count() or 1) == 1 or nested:
        for index in chunks:
            work(index)
        return
    if _POOL is None:
        _POOL = concurrent.futures.ThreadPoolExecutor(max_workers=min(4, os.cpu_count() or 1))
    list(_POOL.map(work, chunks))


def _aggregates(feats, sorted_grad, node_sorted, parent):
    """Block count, sum, sum of squares and positive-part sum [R, M, D, NB] for a level."""
    r, d, npad = sorted_grad.shape
    nb, b = feats.num_blocks, feats.block
    m_prev = 1 if parent is None else parent[0].shape[1]
    width = 1 if parent is None else 2 * m_prev
    s, q, p = (np.empty((r, width, d, nb)) for _ in range(3))
    c = np.empty(s.shape, dtype=np.int64)

    ones = np.ones(b)  # block sums as matrix-vector products: faster than short reduces

    def work(index):
        rows, fs = index
        g = sorted_grad[rows, fs]
        cc, dd = g.shape[:2]
        gb = g.reshape(cc, dd, nb, b)
        if node_sorted is None:
            np.matmul(gb, ones, out=s[rows, 0, fs])
            np.einsum("...i,...i->...", gb, gb, out=q[rows, 0, fs])
            np.matmul(np.maximum(gb, 0), ones, out=p[rows, 0, fs])
            return
        nodes = node_sorted[rows, fs].reshape(cc, dd, nb, b)
        member = np.empty_like(gb)  # 1.0 / 0.0: its block sums count members exactly
        gm = np.empty_like(gb)
        for j in range(m_prev):
            at = (rows, 2 * j, fs)
            np.equal(nodes, 2 * j, out=member)
            np.multiply(gb, member, out=gm)
            np.matmul(gm, ones, out=s[at])
            np.einsum("...i,...i->...", gm, gb, out=q[at])
            np.maximum(gm, 0, out=gm)
            np.matmul(gm, ones, out=p[at])
            c[at] = member @ ones

    _in_chunks(work, r, d * npad, d, _AGGREGATE_CHUNK)
    if parent is None:
        c[:] = feats.real
        return s, q, p, c
    # The right child holds the rest of its parent.
    for child, prev in zip((s, q, p, c), parent, strict=True):
        child[:, 1::2] = prev - child[:, 0::2]
    return s, q, p, c


def level_aggregates(feats, sorted_grad, node, parent, node_out=None):
    """Block aggregates of one level and per-node totals.

    Args:
      feats: the SortedFeatures of the training inputs.
      sorted_grad: [R, D, NP] negative gradients in sorted order.
      node: [R, N] node index of each point within this level (-1: in a finished leaf).
      parent: the previous level's aggregates (None at the root).
      node_out: optional int8 [R, D, NP] scratch that receives the node ids in sorted order.

    Returns:
      (aggregates, node ids in sorted order [R, D, NP] or None at the root,
       count, total, sum of squares [R, M] per node).
    """
    node_sorted = None
    if parent is not None:
        node_sorted = feats.gather(node.astype(np.int8), pad_value=-1, out=node_out)
    agg = _aggregates(feats, sorted_grad, node_sorted, parent)
    s, q, _, c = agg
    return agg, node_sorted, c[:, :, 0].sum(-1), s[:, :, 0].sum(-1), q[:, :, 0].sum(-1)
