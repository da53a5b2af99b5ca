"""Exact, fast re-implementation of scikit-learn's ``GradientBoostingClassifier()``.

disentanglement_lib's DCI fits one ``GradientBoostingClassifier()`` (100 stages, learning
rate 0.1, depth-3 trees, squared-error splits on log-loss gradients, float32 features) per
factor. scikit-learn grows one tree per class per stage in Python: 11,400 small trees for
factors of 4, 6, 40, 32 and 32 classes. The trees of one stage depend only on that stage's
gradients, so here every class tree of every target grows at once, level by level.

Split search is exact, not binned. Each feature is sorted once; per node, class and
feature the best threshold maximises scikit-learn's proxy ``S_L²/n_L + S_R²/n_R`` over
all positions whose float32 value exceeds the previous node member's by more than
``FEATURE_THRESHOLD`` (1e-7, compared in float32 as in ``_partitioner.pyx``), threshold at
the float64 midpoint. To avoid computing prefix sums at every one of N·D·classes
positions, positions are grouped into blocks of ``block`` sorted positions: from each
block's member count, sum, sum of squares and positive-part sum (``layout.py``) we
bound the proxy of every candidate in the block, evaluate exactly only the blocks whose
bound reaches the best exact value found so far (``search.py``), and so return the
same maximiser as a full scan (``prune=False`` does the full scan). Exact ties in the
proxy go to the feature first in a pseudo-random order per node (``seed``), then to the
lowest position, as scikit-learn's splitter, which visits the features in a random order
(``random_state=None`` in the library) and keeps the first best; only there can the two
differ. A pure node (impurity at rounding level) is a leaf; scikit-learn's own EPSILON
test splits it or not by rounding luck, with zero gain either way.

Leaf values are scikit-learn's Newton step, ``mean(g)·(K−1)/K / mean(p(1−p))`` (binary:
without the factor), 0 when the denominator is below 1e-150; raw scores start at the
link of the class priors. ``feature_importances_`` are scikit-learn's: per tree the
unnormalised impurity decrease per feature over the root count, averaged over trees with a
split, normalised to sum 1 (zeros if no tree split).

Shapes: N samples, D features (the code dimensions L, in DCI), C classes, R tree rows
(C per multiclass target, 1 per binary target).
"""

import concurrent.futures
import dataclasses
import os

import numpy as np
import scipy.special
import scipy.stats

from dvae_jax.metrics.gbt.layout import SortedFeatures, level_aggregates
from dvae_jax.metrics.gbt.search import best_splits

_IMPURITY_EPS = np.finfo(np.float64).eps  # scikit-learn's leaf test: impurity <= EPSILON
_PURE_ROUNDING = 64 * np.finfo(np.float64).eps  # relative rounding error of an impurity
_WORKERS = min(4, os.cpu_count() or 1)  # threads growing disjoint groups of trees
# Fewest tree rows per thread's group: each group pays the per-level Python overhead of
# _grow_stage under the GIL, so for few rows a second group costs more than it overlaps
# (tiny.py's 5 rows: 1.7x slower on two; from 9 rows on par or faster;
# experiments/bench_gbt_groups.py, experiments/results/metrics_cpu.md run 7).
_MIN_GROUP_ROWS = 4
_EXECUTOR = None


@dataclasses.dataclass(frozen=True)
class GradientBoostedTrees:
    """A fitted ensemble for one target; trees are complete, depth ``depth``.

    Attributes:
      classes_: [C] the sorted class labels.
      init_raw: [R] raw score before any tree (link of the class priors).
      feature: [S, R, 2**depth - 1] int, split feature per internal node (heap order).
      threshold: [S, R, 2**depth - 1] float64; +inf where the node is a leaf (go left).
      leaf_value: [S, R, 2**depth] float64 Newton-step values (not yet times the rate).
      learning_rate: shrinkage applied to every leaf value.
      feature_importances_: [D] normalised impurity-based importances.
      train_raw: [N, R] raw scores of the training points after the last stage.
    """

    classes_: np.ndarray
    init_raw: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    leaf_value: np.ndarray
    learning_rate: float
    feature_importances_: np.ndarray
    train_raw: np.ndarray

    def decision_function(self, x) -> np.ndarray:
        """Raw scores [N, R] of float inputs x [N, D] (cast to float32 as scikit-learn)."""
        x = np.asarray(x, dtype=np.float32)
        num_stages, rows, num_internal = self.feature.shape
        depth = int(np.log2(num_internal + 1))
        raw = np.tile(self.init_raw, (x.shape[0], 1))
        cols = np.arange(rows)
        for s in range(num_stages):
            # [N, R, internal]: every node's test for every point, then route in depth steps.
            goes_right = x[:, self.feature[s]] > self.threshold[s]
            node = np.zeros((x.shape[0], rows), dtype=np.int64)
            for _ in range(depth):
                right = np.take_along_axis(goes_right, node[:, :, None], axis=2)[:, :, 0]
                node = 2 * node + 1 + right
            leaf = node - num_internal
            raw += self.learning_rate * self.leaf_value[s][cols[None, :], leaf]
        return raw

    def predict_proba(self, x) -> np.ndarray:
        """Class probabilities [N, C]."""
        raw = self.decision_function(x)
        if len(self.classes_) == 2:
            p1 = scipy.special.expit(raw[:, 0])
            return np.stack([1.0 - p1, p1], axis=1)
        return scipy.special.softmax(raw, axis=1)

    def predict(self, x) -> np.ndarray:
        """Predicted labels [N] (binary: class 1 where the raw score is >= 0)."""
        raw = self.decision_function(x)
        return self._labels(raw)

    def predict_train(self) -> np.ndarray:
        """Predicted labels of the training points, from the stored raw scores."""
        return self._labels(self.train_raw)

    def _labels(self, raw):
        if len(self.classes_) == 2:
            return self.classes_[(raw[:, 0] >= 0).astype(np.int64)]
        return self.classes_[np.argmax(raw, axis=1)]


def _encode(targets, num_points):
    """Label-encodes each target; returns classes, codes and the tree-row layout."""
    classes, codes, row_target, row_class = [], [], [], []
    for t, y in enumerate(targets):
        y = np.asarray(y).reshape(-1)
        if y.shape[0] != num_points:
            raise ValueError(f"target {t} has {y.shape[0]} labels for {num_points} points")
        cls, code = np.unique(y, return_inverse=True)
        if len(cls) < 2:
            raise ValueError(
                f"target {t} has a single class ({cls}); gradient boosting (like "
                "scikit-learn) needs at least 2"
            )
        classes.append(cls)
        codes.append(code.astype(np.int64))
        rows = [1] if len(cls) == 2 else list(range(len(cls)))
        row_target += [t] * len(rows)
        row_class += rows
    return classes, codes, np.asarray(row_target), np.asarray(row_class)


def _init_raw(codes, num_classes):
    """Raw scores of scikit-learn's DummyClassifier(prior) init through the loss link."""
    prior = np.bincount(codes, minlength=num_classes) / codes.shape[0]
    eps = np.finfo(np.float64).eps
    prior = np.clip(prior, eps, 1 - eps)
    if num_classes == 2:
        return scipy.special.logit(prior[1:])
    return np.log(prior / scipy.stats.gmean(prior))


def _negative_gradient(raw, onehot, row_target, num_classes):
    """y − p per tree row [R, N]: softmax within each multiclass target, expit if binary
    (targets in worker threads: each writes only its own rows)."""
    grad = np.empty_like(raw)

    def one(t):
        rows = np.nonzero(row_target == t)[0]
        if num_classes[t] == 2:
            prob = scipy.special.expit(raw[rows])
        else:
            prob = scipy.special.softmax(raw[rows], axis=0)
        grad[rows] = onehot[rows] - prob

    if len(num_classes) == 1:
        one(0)
    else:
        list(_executor().map(one, range(len(num_classes))))
    return grad


@dataclasses.dataclass(frozen=True)
class _StageTrees:
    """One stage's trees: [R, 2**depth - 1] nodes, leaf heap index per point [R, N]."""

    feature: np.ndarray
    threshold: np.ndarray
    leaf: np.ndarray
    gain: np.ndarray  # [R, D] unnormalised impurity decrease per feature
    value: np.ndarray | None = None  # [R, 2**(depth+1) - 1] Newton value per heap node


def _grow_stage(feats, grad, max_depth, prune, salt, row_ids, scratch=None):
    """Grows the depth-``max_depth`` regression tree of every row on its gradients [R, N].

    scratch: optional (float64, int8) [R, D, NP] arrays, overwritten, for the sorted
    gradients and node ids (see ``SortedFeatures.gather``).
    """
    num_rows, n = grad.shape
    d = feats.rank.shape[0]
    rows = np.arange(num_rows)[:, None]
    points = np.arange(n)[None, :]
    rank_flat = feats.rank.reshape(-1)
    grad_out, node_out = (None, None) if scratch is None else scratch
    sorted_grad = feats.gather(grad, out=grad_out)  # [R, D, NP]
    num_internal = 2**max_depth - 1
    feature = np.zeros((num_rows, num_internal), dtype=np.int64)
    threshold = np.full((num_rows, num_internal), np.inf)
    gain = np.zeros((num_rows, d))
    heap = np.zeros((num_rows, n), dtype=np.int32)  # heap index of each point's node
    table = rows * (2 * num_internal + 1)  # row offsets into [R, heap] tables
    agg = None
    for level in range(max_depth):
        width = 2**level
        # Index within this level; points that stopped above get negative ids (no node).
        node = heap - (width - 1)
        agg, node_sorted, count, total, sq = level_aggregates(
            feats, sorted_grad, node, agg, node_out
        )
        with np.errstate(invalid="ignore", divide="ignore"):
            impurity = sq / count - (total / count) ** 2
        # scikit-learn's leaf test is impurity <= EPSILON; a pure node's impurity is a
        # rounding error of sq/n − mean², which may land on either side of EPSILON in
        # either implementation, so rounding-sized impurities count as pure here.
        noise = _PURE_ROUNDING * sq / np.maximum(count, 1)
        is_open = (count >= 2) & (impurity > np.maximum(_IMPURITY_EPS, noise))
        best = best_splits(
            feats,
            sorted_grad,
            node_sorted,
            agg,
            total,
            count,
            is_open,
            prune=prune,
            salt=salt * max_depth + level,
            row_ids=row_ids,
        )
        split = is_open & np.isfinite(best.proxy)
        # Impurity decrease n·imp − n_L·imp_L − n_R·imp_R over the root count, in the
        # proxy form (the same quantity without the Σg² cancellation).
        decrease = np.where(split, best.proxy - total**2 / np.maximum(count, 1), 0.0) / n
        np.add.at(gain, (np.broadcast_to(rows, split.shape), best.feature), decrease)
        level_heap = width - 1 + np.arange(width)
        feature[:, level_heap] = np.where(split, best.feature, 0)
        threshold[:, level_heap] = np.where(split, best.threshold, np.inf)
        if not split.any():
            break
        # Route points through [R, heap node] tables: a split node sends a point to its
        # left child 2h+1, plus 1 (right) iff its rank on the split feature is >= the
        # position; any other node keeps its points (its leaf: the cut n is never reached).
        size = 2 * num_internal + 1
        child = np.tile(np.arange(size, dtype=np.int32), (num_rows, 1))
        child[:, level_heap] = np.where(split, 2 * level_heap + 1, level_heap)
        f_base = np.zeros((num_rows, size), dtype=np.int64)
        f_base[:, level_heap] = np.where(split, best.feature * n, 0)
        cut = np.full((num_rows, size), n, dtype=np.int64)
        cut[:, level_heap] = np.where(split, best.position, n)
        flat = heap + table
        right = rank_flat[f_base.reshape(-1)[flat] + points] >= cut.reshape(-1)[flat]
        heap = child.reshape(-1)[flat] + right  # int32
    return _StageTrees(feature, threshold, heap.astype(np.int64), gain)


def _row_groups(num_rows):
    """The disjoint groups of tree rows that grow in separate threads: up to _WORKERS, of
    at least _MIN_GROUP_ROWS rows each (one group for fewer rows)."""
    count = max(1, min(_WORKERS, num_rows // _MIN_GROUP_ROWS))
    return np.array_split(np.arange(num_rows), count)


def _grow_stages_parallel(
    feats, grad, onehot, newton_scale, max_depth, prune, salt, row_ids, scratch
):
    """_grow_stage and the leaves' Newton step on disjoint groups of tree rows in worker
    threads (trees of one stage are independent; NumPy releases the GIL), merged back in
    row order.

    grad, onehot: [R, N]; newton_scale, row_ids: [R].
    scratch: per group of ``_row_groups`` its (float64, int8) [rows, D, NP] scratch.
    """
    groups = _row_groups(grad.shape[0])
    num_nodes = 2 ** (max_depth + 1) - 1

    def grow(rows, work):
        g = grad[rows]
        tree = _grow_stage(feats, g, max_depth, prune, salt, row_ids[rows], work)
        # Row by row the same sums as over all rows: bincount adds in point order.
        value = _newton_step(g, onehot[rows], tree.leaf, newton_scale[rows], num_nodes)
        return dataclasses.replace(tree, value=value)

    if len(groups) == 1:
        return grow(groups[0], scratch[0])
    parts = _executor().map(grow, groups, scratch)
    return _StageTrees(
        *(np.concatenate(a) for a in zip(*(dataclasses.astuple(p) for p in parts), strict=True))
    )


def _executor():
    global _EXECUTOR
    if _EXECUTOR is None:
        _EXECUTOR = concurrent.futures.ThreadPoolExecutor(max_workers=_WORKERS)
    return _EXECUTOR


def _newton_step(grad, onehot, leaf, newton_scale, num_nodes):
    """Leaf values [R, num_nodes] as scikit-learn's _update_terminal_regions."""
    num_rows = grad.shape[0]
    key = (np.arange(num_rows)[:, None] * num_nodes + leaf).reshape(-1)
    size = num_rows * num_nodes
    prob = onehot - grad
    num = np.bincount(key, grad.reshape(-1), size).reshape(num_rows, -1)
    den = np.bincount(key, (prob * (1 - prob)).reshape(-1), size).reshape(num_rows, -1)
    cnt = np.maximum(np.bincount(key, minlength=size).reshape(num_rows, -1), 1)
    numerator = num / cnt * newton_scale[:, None]
    denominator = den / cnt
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(np.abs(denominator) < 1e-150, 0.0, numerator / denominator)


def fit_gbt(
    x,
    targets,
    *,
    n_estimators: int = 100,
    learning_rate: float = 0.1,
    max_depth: int = 3,
    block: int = 64,
    prune: bool = True,
    seed: int = 0,
) -> list[GradientBoostedTrees]:
    """Fits one ``GradientBoostingClassifier()``-equivalent ensemble per target.

    Args:
      x: [N, D] features (cast to float32, as scikit-learn does).
      targets: sequence of T label arrays [N], each with at least 2 classes.
      n_estimators, learning_rate, max_depth: scikit-learn's parameters (its defaults).
      block: sorted positions per bounding block (speed only; the result does not change).
      prune: skip blocks whose proxy bound cannot beat the best split (speed only).
      seed: picks the pseudo-random feature order that breaks exact ties between
        features, as scikit-learn's random_state does.

    Returns:
      T fitted ensembles, in target order.
    """
    x = np.asarray(x, dtype=np.float32)
    if x.ndim != 2 or not np.isfinite(x).all():
        raise ValueError("x must be a finite [N, D] array")
    n, d = x.shape
    if not 1 <= max_depth <= 6:
        raise ValueError("max_depth must be in 1..6")
    classes, codes, row_target, row_class = _encode(targets, n)
    num_classes = [len(c) for c in classes]
    num_rows = len(row_target)
    onehot = np.stack([codes[t] == k for t, k in zip(row_target, row_class, strict=True)]).astype(
        np.float64
    )
    # The factor (K−1)/K of scikit-learn's multiclass Newton step (1 for binary targets).
    k_rows = np.asarray([num_classes[t] for t in row_target], dtype=np.float64)
    newton_scale = np.where(k_rows == 2, 1.0, (k_rows - 1) / k_rows)
    raw0 = np.concatenate([_init_raw(codes[t], num_classes[t]) for t in range(len(targets))])
    raw = np.tile(raw0[:, None], (1, n))  # [R, N]

    feats = SortedFeatures.build(x, block)
    # Reused by every stage: a fresh array per stage costs page faults and zeroing.
    scratch = [
        (feats.scratch(len(g), np.float64), feats.scratch(len(g), np.int8))
        for g in _row_groups(num_rows)
    ]
    num_internal = 2**max_depth - 1
    feature = np.zeros((n_estimators, num_rows, num_internal), dtype=np.int64)
    threshold = np.full((n_estimators, num_rows, num_internal), np.inf)
    leaf_value = np.zeros((n_estimators, num_rows, num_internal + 1))
    importance = np.zeros((num_rows, d))  # summed unnormalised tree importances
    relevant = np.zeros(num_rows, dtype=bool)  # rows with at least one split tree
    for s in range(n_estimators):
        grad = _negative_gradient(raw, onehot, row_target, num_classes)
        salt = (seed * 1_000_003 + s) % 2**62  # stage s of any fit with this seed
        # A tree's tie order depends on its class, not on its row in this joint fit.
        tree = _grow_stages_parallel(
            feats, grad, onehot, newton_scale, max_depth, prune, salt, row_class, scratch
        )
        feature[s], threshold[s] = tree.feature, tree.threshold
        importance += tree.gain
        relevant |= tree.gain.any(axis=1)
        value = tree.value
        raw += learning_rate * np.take_along_axis(value, tree.leaf, axis=1)
        # A leaf at depth l < max_depth is reached through its always-left descendant.
        heap = np.arange(2 * num_internal + 1)
        depth_of = np.floor(np.log2(heap + 1)).astype(np.int64)
        final = (heap + 1) * 2 ** (max_depth - depth_of) - 1 - num_internal
        used = np.zeros(value.shape, dtype=bool)
        np.put_along_axis(used, tree.leaf, True, axis=1)
        rr, hh = np.nonzero(used)
        leaf_value[s, rr, final[hh]] = value[rr, hh]

    models = []
    for t in range(len(targets)):
        sel = row_target == t
        imp = importance[sel].sum(axis=0)
        if relevant[sel].any() and imp.sum() > 0:
            imp = imp / imp.sum()
        else:
            imp = np.zeros(d)
        models.append(
            GradientBoostedTrees(
                classes_=classes[t],
                init_raw=raw0[sel],
                feature=feature[:, sel],
                threshold=threshold[:, sel],
                leaf_value=leaf_value[:, sel],
                learning_rate=float(learning_rate),
                feature_importances_=imp,
                train_raw=raw[sel].T.copy(),
            )
        )
    return models
