"""ISO 9283 path accuracy / repeatability against closed forms and a NumPy loop."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dvae_jax.metrics import iso9283


def _path(num_tasks=3, num_points=5, seed=0):
    return np.random.default_rng(seed).uniform(-0.3, 0.9, size=(num_tasks, num_points, 3))


def _reference(attained, commanded):
    """The definitions as plain loops over tasks, points and executions (float64)."""
    b, n, t, _ = attained.shape
    at, rt = np.zeros(b), np.zeros(b)
    for k in range(b):
        acc, rep = [], []
        for i in range(t):
            bary = attained[k, :, i].mean(axis=0)
            acc.append(math.dist(bary, commanded[k, i]))
            l = [math.dist(attained[k, j, i], bary) for j in range(n)]
            lbar = sum(l) / n
            s = math.sqrt(sum((v - lbar) ** 2 for v in l) / (n - 1))
            rep.append(lbar + 3 * s)
        at[k], rt[k] = max(acc), max(rep)
    return at, rt


def test_exact_decoder_scores_zero():
    c = _path()
    attained = np.repeat(c[:, None], 7, axis=1)
    s = iso9283.path_scores(attained, c)
    assert s.accuracy.shape == (3,)
    # float32 rounding of the barycentre of equal points: well below a micrometre.
    np.testing.assert_allclose(np.asarray(s.accuracy), 0.0, atol=2e-7)
    np.testing.assert_allclose(np.asarray(s.repeatability), 0.0, atol=2e-7)


def test_constant_offset_is_accuracy_only():
    c = _path()
    offset = np.array([0.003, -0.004, 0.012])  # norm 0.013
    attained = np.repeat((c + offset)[:, None], 5, axis=1)
    s = iso9283.path_scores(attained.astype(np.float32), c.astype(np.float32))
    np.testing.assert_allclose(np.asarray(s.accuracy), 0.013, rtol=1e-4)
    np.testing.assert_allclose(np.asarray(s.repeatability), 0.0, atol=1e-6)


def test_symmetric_spread_has_exact_barycentre():
    # Two executions at +-delta along x: barycentre = c, l = delta for both, S = 0.
    c = _path(num_tasks=2)
    delta = 0.002
    e = np.array([delta, 0.0, 0.0])
    attained = np.stack([c + e, c - e], axis=1)
    s = iso9283.path_scores(attained, c)
    np.testing.assert_allclose(np.asarray(s.accuracy), 0.0, atol=2e-7)
    np.testing.assert_allclose(np.asarray(s.repeatability), delta, atol=3e-7)


def test_hand_computed_std_uses_n_minus_one():
    # One point, commanded at the origin; 4 executions on the x axis at 0, 0, 0, 4 mm:
    # barycentre 1 mm -> AT = 1 mm; l = 1, 1, 1, 3 -> l̄ = 1.5,
    # S = sqrt((3 * 0.25 + 2.25) / 3) = 1 -> RT = 1.5 + 3 = 4.5 mm (n would give 3.5981).
    xs = np.array([0.0, 0.0, 0.0, 4.0]) * 1e-3
    attained = np.zeros((4, 1, 3))
    attained[:, 0, 0] = xs
    p = iso9283.point_scores(attained, np.zeros((1, 3)))
    np.testing.assert_allclose(np.asarray(p.barycentre)[0], [1e-3, 0, 0], atol=1e-9)
    np.testing.assert_allclose(np.asarray(p.mean_distance), [1.5e-3], rtol=1e-5)
    np.testing.assert_allclose(np.asarray(p.std_distance), [1.0e-3], rtol=1e-5)
    s = iso9283.path_scores(attained, np.zeros((1, 3)))
    np.testing.assert_allclose(float(s.accuracy), 1e-3, rtol=1e-5)
    np.testing.assert_allclose(float(s.repeatability), 4.5e-3, rtol=1e-5)


def test_max_picks_the_worst_point():
    # Point 2 is off by 5 mm (accuracy); point 3 alone has spread (repeatability).
    c = np.zeros((6, 3))
    attained = np.zeros((3, 6, 3))
    attained[:, 2, 1] = 5e-3
    attained[:, 3, 2] = [-1e-3, 0.0, 1e-3]  # l = 1, 0, 1 mm; l̄ = 2/3, S = sqrt(1/3)
    p = iso9283.point_scores(attained, c)
    assert int(jnp.argmax(p.accuracy)) == 2
    assert int(jnp.argmax(p.repeatability)) == 3
    s = iso9283.path_scores(attained, c)
    np.testing.assert_allclose(float(s.accuracy), 5e-3, rtol=1e-5)
    np.testing.assert_allclose(
        float(s.repeatability), (2 / 3 + 3 * math.sqrt(1 / 3)) * 1e-3, rtol=1e-5
    )


def test_matches_loop_reference_and_batches():
    rng = np.random.default_rng(1)
    c = _path(num_tasks=4, num_points=6, seed=2)
    attained = c[:, None] + rng.normal(0.0, 0.01, size=(4, 9, 6, 3)) + 0.003
    at, rt = _reference(attained, c)
    s = jax.jit(iso9283.path_scores)(attained.astype(np.float32), c.astype(np.float32))
    np.testing.assert_allclose(np.asarray(s.accuracy), at, rtol=2e-4)
    np.testing.assert_allclose(np.asarray(s.repeatability), rt, rtol=2e-4)
    # Extra leading axis (models) and vmap give the same numbers.
    both = iso9283.path_scores(np.stack([attained, attained]), np.stack([c, c]))
    assert both.accuracy.shape == (2, 4)
    vm = jax.vmap(iso9283.path_scores)(attained, c)
    np.testing.assert_allclose(np.asarray(vm.repeatability), rt, rtol=2e-4)


def test_needs_two_executions_and_mean_std():
    with pytest.raises(ValueError, match="n >= 2"):
        iso9283.path_scores(np.zeros((1, 4, 3)), np.zeros((4, 3)))
    m, s = iso9283.mean_std(jnp.array([[1.0, 2.0, 3.0, 6.0]]))
    np.testing.assert_allclose(np.asarray(m), [3.0])
    np.testing.assert_allclose(np.asarray(s), [math.sqrt(3.5)])
