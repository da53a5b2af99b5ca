"""gbt.fit_gbt against scikit-learn's GradientBoostingClassifier (the independent truth).

Exact ties are the one freedom: two splits with the same proxy (a two-point node is
split alike by every feature; in stage 0 the gradients take two values, so different
partitions can tie) go to scikit-learn's random feature order, to our lowest feature.
So the ensembles are walked node by node: every split must induce the same partition
(credited to our feature when features tie) until the first tie between different
partitions, which must be exact; fitted up to that stage the two must agree exactly.
"""

import numpy as np
import pytest
import sklearn.ensemble

from dvae_jax.metrics import dci
from dvae_jax.metrics.gbt import fit_gbt


def _problem(seed, n, d, k):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, d)).astype(np.float32)
    y = np.floor((x[:, 0] + 0.5 * x[:, -1] ** 2 + 0.3 * rng.standard_normal(n)) * k / 3) % k
    return x, y.astype(np.int64)


def _residuals(ref, x, y, stage):
    """scikit-learn's negative gradients [N, R] at the start of a stage."""
    raw = ref._raw_predict_init(x) if stage == 0 else None
    if raw is None:
        raw = list(ref.staged_decision_function(x))[stage - 1]
        raw = raw.reshape(len(x), -1)
    if raw.shape[1] == 1:
        return (y == ref.classes_[1])[:, None] - 1 / (1 + np.exp(-raw))
    prob = np.exp(raw - raw.max(1, keepdims=True))
    prob /= prob.sum(1, keepdims=True)
    return (y[:, None] == ref.classes_[None, :]) - prob


def _proxy(g, left):
    return g[left].sum() ** 2 / left.sum() + g[~left].sum() ** 2 / (~left).sum()


def _compare(ours, ref, x, y):
    """Walks both ensembles node by node.

    Returns (stage of the first exact tie between different partitions or None,
    scikit-learn's importances with each gain credited to our feature where the two
    trees split a node identically).
    """
    stages, rows = ref.estimators_.shape
    gain = np.zeros(x.shape[1])
    for s in range(stages):
        g_all = _residuals(ref, x, y, s)
        for r in range(rows):
            t, g = ref.estimators_[s, r].tree_, g_all[:, r]
            tree_gain = np.zeros(x.shape[1])
            stack = [(0, 0, np.ones(len(x), bool))]  # (heap index, sklearn node, members)
            while stack:
                h, nd, members = stack.pop()
                if np.ptp(g[members]) < 1e-12:
                    # A pure node splits or not by the last bit of its impurity (an
                    # EPSILON test on a rounding error); either way its points keep
                    # one value and the gain is 0.
                    continue
                if t.children_left[nd] == -1:
                    assert h >= 7 or not np.isfinite(ours.threshold[s, r][h]), (s, r, h)
                    continue
                assert h < 7, (s, r, h)
                theirs = members & (x[:, t.feature[nd]] <= t.threshold[nd])
                mine = members & (x[:, ours.feature[s, r][h]] <= ours.threshold[s, r][h])
                if not np.array_equal(theirs, mine):
                    a, b = _proxy(g[members], theirs[members]), _proxy(g[members], mine[members])
                    assert a == pytest.approx(b, rel=1e-12), (s, r, h, a, b)
                    return s, None  # an exact tie: the ensembles diverge from here
                left, right = t.children_left[nd], t.children_right[nd]
                w = t.weighted_n_node_samples
                tree_gain[ours.feature[s, r][h]] += (
                    w[nd] * t.impurity[nd]
                    - w[left] * t.impurity[left]
                    - w[right] * t.impurity[right]
                ) / w[0]
                stack += [(2 * h + 1, left, mine), (2 * h + 2, right, members & ~mine)]
            gain += tree_gain
    return None, gain / gain.sum()


def _check_exact(x, y, stages=100):
    """Identical up to the first exact tie, and identical when fitted up to it.

    Returns (stages fitted identically, our model, scikit-learn's model).
    """
    ours = fit_gbt(x, [y], n_estimators=stages)[0]
    ref = sklearn.ensemble.GradientBoostingClassifier(n_estimators=stages, random_state=0)
    ref.fit(x, y)
    tie, expected = _compare(ours, ref, x, y)
    if tie is not None:
        return (0, ours, ref) if tie == 0 else _check_exact(x, y, tie)
    np.testing.assert_array_equal(ours.predict_train(), ref.predict(x))
    raw = ref.decision_function(x).reshape(len(x), -1)
    np.testing.assert_allclose(ours.train_raw, raw, atol=1e-10)
    np.testing.assert_allclose(ours.feature_importances_, expected, atol=1e-9)
    np.testing.assert_allclose(ours.feature_importances_, ref.feature_importances_, atol=0.02)
    return stages, ours, ref


@pytest.mark.parametrize(
    "k,seed,n,exact_stages",
    [(2, 0, 500, 20), (3, 0, 500, 10), (4, 0, 600, 14), (6, 4, 1000, 9), (3, 4, 500, 0)],
)
def test_matches_sklearn(k, seed, n, exact_stages):
    x, y = _problem(seed, n, 4, k)
    assert _check_exact(x, y)[0] >= exact_stages


def test_single_feature_predictions_identical():
    # One feature: no ties between features, so thresholds and test predictions match.
    x, y = _problem(3, 400, 1, 3)
    stages, ours, ref = _check_exact(x, y)
    assert stages >= 5
    xt = np.linspace(-3, 3, 2001, dtype=np.float32)[:, None]
    np.testing.assert_allclose(ours.predict_proba(xt), ref.predict_proba(xt), atol=1e-10)
    np.testing.assert_array_equal(ours.predict(xt), ref.predict(xt))


def test_ties_and_sub_threshold_gaps_follow_sklearn():
    # Duplicated values, and pairs closer than scikit-learn's 1e-7 FEATURE_THRESHOLD
    # (never split between), must give the same training partitions.
    rng = np.random.default_rng(4)
    base = np.round(rng.standard_normal((300, 2)), 1).astype(np.float32)
    near = base[:, :1] + np.float32(5e-8) * rng.integers(0, 2, (300, 1)).astype(np.float32)
    x = np.concatenate([base, near, np.zeros((300, 1), np.float32)], axis=1)
    y = (base[:, 0] + base[:, 1] > 0).astype(int) + (base[:, 1] > 0.5)
    ours = fit_gbt(x, [y], n_estimators=30)[0]
    ref = sklearn.ensemble.GradientBoostingClassifier(n_estimators=30, random_state=0).fit(x, y)
    np.testing.assert_array_equal(ours.predict_train(), ref.predict(x))
    np.testing.assert_allclose(
        ours.train_raw, ref.decision_function(x).reshape(len(x), -1), atol=1e-10
    )
    assert ours.feature_importances_[3] == 0.0  # the constant feature never splits


def test_pruning_and_block_size_do_not_change_the_model():
    x, y = _problem(5, 700, 6, 5)
    full = fit_gbt(x, [y], n_estimators=20, prune=False, block=32)[0]
    for block in (16, 64, 128):
        fast = fit_gbt(x, [y], n_estimators=20, block=block)[0]
        np.testing.assert_allclose(fast.feature_importances_, full.feature_importances_, atol=1e-12)
        np.testing.assert_array_equal(fast.feature, full.feature)


def test_several_targets_equal_separate_fits():
    x, y0 = _problem(6, 400, 3, 3)
    _, y1 = _problem(7, 400, 3, 2)
    joint = fit_gbt(x, [y0, y1], n_estimators=10)
    for model, y in zip(joint, (y0, y1), strict=True):
        alone = fit_gbt(x, [y], n_estimators=10)[0]
        np.testing.assert_array_equal(model.feature_importances_, alone.feature_importances_)
        np.testing.assert_array_equal(model.train_raw, alone.train_raw)


def test_chunking_and_threads_do_not_change_the_model(monkeypatch):
    """Bit for bit: aggregates cut within a row (one feature per chunk), the exact block
    evaluation in chunks of 3 blocks, one worker thread or two, and the scratch buffers
    reused across stages."""
    from dvae_jax.metrics.gbt import layout, learner, search

    x, y0 = _problem(8, 600, 4, 4)
    _, y1 = _problem(9, 600, 4, 2)
    ref = fit_gbt(x, [y0, y1], n_estimators=8)
    monkeypatch.setattr(layout, "_AGGREGATE_CHUNK", 100)
    monkeypatch.setattr(search, "_EVALUATE_CHUNK", 3)
    monkeypatch.setattr(learner, "_MIN_GROUP_ROWS", 1)  # 5 rows: two groups on two threads
    for workers in (1, 2):
        monkeypatch.setattr(learner, "_WORKERS", workers)
        got = fit_gbt(x, [y0, y1], n_estimators=8)
        for a, b in zip(ref, got, strict=True):
            for field in ("feature", "threshold", "leaf_value", "train_raw"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
            np.testing.assert_array_equal(a.feature_importances_, b.feature_importances_)


def test_row_groups_split_only_large_fits(monkeypatch):
    # Disjoint, in order, covering every row; a second group only from 2 x 4 rows.
    from dvae_jax.metrics.gbt import learner

    monkeypatch.setattr(learner, "_WORKERS", 2)
    for rows, count in ((1, 1), (5, 1), (7, 1), (8, 2), (114, 2)):
        groups = learner._row_groups(rows)
        assert len(groups) == count, rows
        np.testing.assert_array_equal(np.concatenate(groups), np.arange(rows))


def test_single_class_raises():
    with pytest.raises(ValueError, match="single class"):
        fit_gbt(np.zeros((10, 2)), [np.ones(10)])


def test_dci_from_gbt_equals_dci_from_sklearn():
    rng = np.random.default_rng(8)
    f = np.stack([rng.integers(0, 3, 900), rng.integers(0, 4, 900)], axis=1)
    z = np.concatenate([f + 0.3 * rng.standard_normal(f.shape), rng.standard_normal((900, 2))], 1)
    z = (z @ np.linalg.qr(rng.standard_normal((4, 4)))[0] * [1, 1, 1, 0.5]).astype(np.float32)
    train, test = slice(0, 600), slice(600, None)
    ours = dci(z[train], f[train], z[test], f[test])
    ref = dci(z[train], f[train], z[test], f[test], classifier="sklearn")
    for name in ours:
        # Test accuracy moves with the exact ties scikit-learn breaks at random.
        tolerance = 0.03 if name.startswith("dci_informativeness") else 0.01
        assert ours[name] == pytest.approx(ref[name], abs=tolerance), name
