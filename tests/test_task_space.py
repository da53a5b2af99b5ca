"""Task estimator and task-space traversal metric on paths and decoders whose answer is
known: the dataset's own paths, and exact affine decoders built from the canvas transform
and IK the dataset builder uses."""

import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import default
from dvae_jax import (
    data,
    eval_metrics,
    factor_grid,
    report,
    task_estimator,
    task_space,
    task_space_plots,
)
from dvae_jax import robot as robot_lib

DATA = default.get_config().data  # the full default grid (never built here)
GRID = factor_grid.TaskGrid.from_config(DATA)
ROBOT = robot_lib.Scara()
VALUES = jnp.linspace(-2.5, 2.5, 9)  # config.eval.traversal_range, traversal_steps


@jax.jit
def _estimate(p):
    """Canvas paths [B, T, 2] -> (estimate, classes [B, K]), one compile per shape."""
    est = task_estimator.estimate_task(p, GRID.outlines())
    return est, task_estimator.nearest_classes(est, GRID)


def _circ(a, b):
    return np.abs(np.mod(np.asarray(a) - np.asarray(b) + 180.0, 360.0) - 180.0)


def _slice_factors():
    """All shapes x all scales x every 4th orientation x 3 x 3 positions (2160 tasks)."""
    return np.array(
        [
            (s, c, r, x, y)
            for s in range(4)
            for c in range(6)
            for r in range(0, 40, 4)
            for x in (0, 13, 31)
            for y in (0, 20, 31)
        ]
    )


# --- estimator --------------------------------------------------------------------------


def test_estimator_recovers_every_task_of_a_grid_slice():
    f = _slice_factors()
    est, classes = _estimate(data.canvas_paths(f, DATA))
    np.testing.assert_array_equal(np.asarray(classes), f)
    v = np.asarray(factor_grid.factor_values(f, DATA), np.float64)  # the grid's own values
    np.testing.assert_array_equal(np.asarray(est.shape), f[:, 0])
    np.testing.assert_allclose(np.asarray(est.scale), v[:, 1], atol=2e-6)
    assert _circ(est.orientation_deg, v[:, 2]).max() < 1e-4
    assert _circ(est.start_angle_deg, v[:, 2]).max() < 1e-3  # the literal definition
    np.testing.assert_allclose(np.asarray(est.position), v[:, 3:], atol=1e-4)
    assert float(np.max(est.residual)) < 1e-4  # canvas units (float32 rounding)
    phys = np.asarray(task_estimator.physical_factors(est, DATA))
    np.testing.assert_allclose(phys[:, 3:], v[:, 3:] * 2.0, atol=2e-4)  # 500 units/m: 2 mm


def test_plain_centroid_is_off_for_the_square_and_star():
    # Why the estimator corrects the centroid: 63 arc-length samples are not symmetric
    # under the square's 4-fold or the star's 5-fold rotation (63 = 3^2 x 7).
    off = np.linalg.norm(GRID.outlines()[:, :-1].mean(axis=1), axis=-1)
    assert off[0] < 1e-12 and off[2] < 1e-12  # circle, triangle: centred
    assert off[1] > 1e-3 and off[3] > 1e-3


def test_estimator_from_metres_and_joints_and_batch_shapes():
    f = np.array([[3, 2, 7, 5, 29], [1, 5, 33, 30, 2]])

    @jax.jit
    def both(xyz):
        joints = robot_lib.normalize(robot_lib.ik_path(xyz, 0.0, ROBOT)[0])
        from_q = task_estimator.estimate_from_joints(joints[None], GRID, ROBOT)  # [1, 2]
        from_m = task_estimator.estimate_from_metres(xyz, GRID)
        classes = [task_estimator.nearest_classes(e, GRID) for e in (from_q, from_m)]
        return from_q, classes

    from_q, (classes_q, classes_m) = both(data.task_paths(f, DATA))
    assert from_q.scale.shape == (1, 2) and from_q.residuals.shape == (1, 2, 4)
    np.testing.assert_array_equal(np.asarray(classes_q)[0], f)
    np.testing.assert_array_equal(np.asarray(classes_m), f)
    assert float(jnp.max(from_q.residual)) < 1e-3  # float32 IK/FK round trip


def test_small_noise_keeps_the_shape():
    f = _slice_factors()[::3]
    p = data.canvas_paths(f, DATA)
    noise = 0.3 * jax.random.normal(jax.random.key(0), p.shape)  # 0.6 mm per coordinate
    est, _ = _estimate(p + noise)
    np.testing.assert_array_equal(np.asarray(est.shape), f[:, 0])
    assert _circ(est.orientation_deg, f[:, 2] * 9.0).max() < 4.5  # within half a class
    # Residual of the true shape: the noise's RMS over the 2 coordinates, 0.3 sqrt(2).
    assert float(jnp.median(est.residual)) == pytest.approx(0.3 * math.sqrt(2), rel=0.15)


def test_blurred_shape_reads_as_a_smaller_circle():
    """The mean of the four outlines (what a decoder that carries no shape code draws, as
    the quick-scale models do: experiments/task_readback.py) is read as the circle, at the
    least-squares scale of that fit, computed here in NumPy from the module's formula."""
    o = np.asarray(GRID.outlines(), np.float64)[:, :-1]  # [S, T-1, 2], no closing point
    for scale in (0.5, 1.0):
        path = scale * np.asarray(GRID.outlines()).mean(axis=0) + np.array([12.0, -7.0])
        est, _ = _estimate(jnp.asarray(path)[None])
        assert int(est.shape[0]) == 0  # the circle
        q = path[:-1] - path[:-1].mean(axis=0)
        r = o[0] - o[0].mean(axis=0)
        w = np.sum((r[:, 0] - 1j * r[:, 1]) * (q[:, 0] + 1j * q[:, 1])) / np.sum(r * r)
        np.testing.assert_allclose(float(est.scale[0]), abs(w), rtol=1e-5)
        assert abs(w) < 0.85 * scale  # the blur reads about a fifth smaller


# --- exact decoders ---------------------------------------------------------------------
# Codes map affinely to factor values, z = (shape, scale, orientation, pos_x, pos_y) code:
# shape = round(1.5 + 0.6 z0), scale = 0.75 + 0.1 z1, orientation = 72 z2 deg,
# pos = 28 z3, 28 z4 canvas units. Each slope times the traversal width 5 is the factor's
# grid span (shape: 3 changes over the sweep), so a sweep of code k has C[k, k] = 1.

_SLOPE = np.array([0.6, 0.1, 72.0, 28.0, 28.0])
_OFFSET = np.array([1.5, 0.75, 0.0, 0.0, 0.0])


def _exact_joints(u):
    """Factor coordinates u [B, 5] (before the affine map) -> normalised joints [B, T, J]."""
    v = jnp.asarray(_OFFSET, u.dtype) + jnp.asarray(_SLOPE, u.dtype) * u
    shape = jnp.clip(jnp.round(v[:, 0]), 0, len(GRID.shapes) - 1).astype(jnp.int32)
    outline = jnp.asarray(GRID.outlines(), u.dtype)[shape]
    p = data.canvas_transform(outline, v[:, 1], jnp.deg2rad(v[:, 2]), v[:, 3:5])
    q, _ = robot_lib.ik_path(data.canvas_to_robot(p, DATA), 0.0, ROBOT)
    return robot_lib.normalize(q, ROBOT)


def _decode(params, z):
    """params: {"mix": [L, 5]}; the factor coordinates are z @ mix."""
    return _exact_joints(z @ params["mix"])


def _encode(params, x):
    """The inverse of _decode on dataset tasks, through the estimator: (μ, log σ² = 0)."""
    v = task_estimator.physical_factors(task_estimator.estimate_from_joints(x, DATA, ROBOT), DATA)
    v = v.at[:, 3:].divide(2.0)  # mm -> canvas units
    v = v.at[:, 2].set(jnp.mod(v[:, 2] + 180.0, 360.0) - 180.0)
    u = (v - jnp.asarray(_OFFSET, v.dtype)) / jnp.asarray(_SLOPE, v.dtype)
    mu = u @ jnp.linalg.pinv(params["mix"])
    return mu, jnp.zeros_like(mu)


def _rotation(deg):
    """Rotates (scale, orientation) and (pos_x, pos_y) codes by deg; shape kept."""
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    r = np.eye(5)
    r[1:3, 1:3] = r[3:5, 3:5] = [[c, s], [-s, c]]
    return jnp.asarray(r, jnp.float32)


@functools.cache
def _test_tasks():
    """16 tasks with the middle positions and scales (rotated codes stay reachable)."""
    key = jax.random.key(3)
    f = np.stack(
        [
            np.asarray(jax.random.randint(jax.random.fold_in(key, k), (16,), lo, hi))
            for k, (lo, hi) in enumerate([(0, 4), (1, 5), (0, 40), (8, 24), (8, 24)])
        ],
        axis=1,
    )
    q, _ = robot_lib.ik_path(data.task_paths(f, DATA), 0.0, ROBOT)
    return f, robot_lib.normalize(q, ROBOT)


def test_exact_decoder_reproduces_the_dataset_paths():
    f, x = _test_tasks()

    @jax.jit
    def round_trip(x):
        mu, _ = _encode({"mix": jnp.eye(5)}, x)
        return task_estimator.canvas_from_joints(_decode({"mix": jnp.eye(5)}, mu), GRID, ROBOT)

    back = round_trip(x)
    np.testing.assert_allclose(np.asarray(back), np.asarray(data.canvas_paths(f, DATA)), atol=1e-3)


def _expected_score(c):
    """The score of a normalised-change matrix c [L, K] (all codes active and moving),
    computed from the definition in docs/task_space.md."""
    share = c / c.sum(axis=1, keepdims=True)
    purity = (share.max(axis=1) - 0.2) / 0.8
    coverage = len(set(np.argmax(c, axis=1))) / c.shape[1]
    return coverage * purity.mean()


@functools.cache
def _two_models():
    """The metric of an exact disentangled decoder and a 40 deg rotated one (M = 2)."""
    _, x = _test_tasks()
    params = {"mix": jnp.stack([jnp.eye(5), _rotation(40.0)])}
    kl = jnp.ones((2, 5))  # as the evaluation's KL over the test split would be passed
    r = task_space.task_traversal_all_models(
        _encode, _decode, params, x, VALUES, DATA, ROBOT, kl=kl
    )
    return jax.device_get(r)


def test_disentangled_and_rotated_decoders_all_models_at_once():
    r = _two_models()
    assert r["curves"].shape == (2, 5, 9, 16, 5)
    # Model 0: every code sweeps its own factor over the whole grid span, nothing else.
    np.testing.assert_allclose(np.asarray(r["change_normalised"][0]), np.eye(5), atol=1e-5)
    np.testing.assert_array_equal(np.asarray(r["controls"][0]), np.arange(5))
    assert float(r["score"][0]) == pytest.approx(1.0, abs=1e-5)
    assert float(np.nanmax(r["leakage_mm"][0])) < 2e-3
    assert float(np.nanmax(r["leakage_deg"][0])) < 2e-3
    assert float(r["median_leakage_mm"][0]) < 2e-3
    # Physical units of the diagonal: 280 mm, 50 %, 360 deg, 3 shape changes in 8 steps.
    np.testing.assert_allclose(
        np.diag(np.asarray(r["change"][0])), [3 / 8, 50.0, 360.0, 280.0, 280.0], rtol=1e-4
    )
    # Model 1: C = |R| (each slope x width is its span), score from the definition.
    expected = np.abs(np.asarray(_rotation(40.0)))
    np.testing.assert_allclose(np.asarray(r["change_normalised"][1]), expected, atol=1e-4)
    cos, sin = math.cos(math.radians(40)), math.sin(math.radians(40))
    assert _expected_score(expected) == pytest.approx(cos / (cos + sin))  # = 0.544
    assert float(r["score"][1]) == pytest.approx(_expected_score(expected), abs=1e-4)
    # Position leaks only from the two position codes into each other: 280 sin 40 mm.
    np.testing.assert_allclose(np.asarray(r["leakage_mm"][1])[3:], 280.0 * sin, rtol=1e-3)
    assert float(np.max(np.asarray(r["leakage_mm"][1])[:3])) < 2e-3
    assert float(r["max_leakage_mm"][1]) == pytest.approx(280.0 * sin, rel=1e-3)
    # The pos_x code leaks no orientation; the scale code leaks 360 sin 40 deg of it.
    assert float(r["leakage_deg"][1][3]) < 2e-3
    assert float(r["leakage_deg"][1][1]) == pytest.approx(360.0 * sin, rel=1e-3)


def test_a_code_the_decoder_ignores_is_inactive():
    _, x = _test_tasks()
    mix = jnp.concatenate([jnp.eye(5), jnp.zeros((1, 5))])  # L = 6, code 5 unused
    params = {"mix": mix[None]}  # M = 1
    r = task_space.task_traversal_all_models(_encode, _decode, params, x, VALUES, DATA, ROBOT)
    # The encoder gives the ignored code μ = 0, σ = 1: KL 0 from the tasks' own KL.
    np.testing.assert_allclose(np.asarray(r["kl"][0, 5]), 0.0, atol=1e-6)
    r = jax.tree.map(lambda a: a[0], r)
    np.testing.assert_array_equal(np.asarray(r["active"]), [True] * 5 + [False])
    assert int(r["controls"][5]) == -1 and np.isnan(float(r["leakage_mm"][5]))
    assert float(r["score"]) == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(np.asarray(r["change"][5]), 0.0, atol=1e-6)
    # With the KL threshold off, the still code counts as active with purity 0: 5/6.
    r0 = task_space.task_traversal_all_models(
        _encode, _decode, params, x, VALUES, DATA, ROBOT, inactive_kl=0.0
    )  # the threshold is traced: no second compile
    r0 = jax.tree.map(lambda a: a[0], r0)
    assert bool(r0["active"][5]) and not bool(r0["moving"][5])
    assert float(r0["score"]) == pytest.approx(5 / 6, abs=1e-5)


# The orientation ring as one unit. A decoder that carries orientation as the angle of
# codes (2, 5), as the trained models do, and draws the figure smaller inside the ring's
# hole (radius < 1): codes 0, 1, 3, 4 as _decode's, orientation = atan2(z5, z2).


def _decode_ring(params, z):
    del params
    radius = jnp.hypot(z[:, 2], z[:, 5])
    u = z[:, :5].at[:, 2].set(jnp.degrees(jnp.arctan2(z[:, 5], z[:, 2])) / _SLOPE[2])
    v = jnp.asarray(_OFFSET, u.dtype) + jnp.asarray(_SLOPE, u.dtype) * u
    shape = jnp.clip(jnp.round(v[:, 0]), 0, len(GRID.shapes) - 1).astype(jnp.int32)
    outline = jnp.asarray(GRID.outlines(), u.dtype)[shape]
    scale = v[:, 1] * jnp.clip(radius, 0.5, 1.0)
    p = data.canvas_transform(outline, scale, jnp.deg2rad(v[:, 2]), v[:, 3:5])
    q, _ = robot_lib.ik_path(data.canvas_to_robot(p, DATA), 0.0, ROBOT)
    return robot_lib.normalize(q, ROBOT)


def _encode_ring(params, x):
    mu, logvar = _encode({"mix": jnp.eye(5)}, x)
    angle = jnp.deg2rad(mu[:, 2] * _SLOPE[2])
    mu = jnp.concatenate([mu.at[:, 2].set(jnp.cos(angle)), jnp.sin(angle)[:, None]], axis=1)
    return mu, jnp.zeros_like(mu)


@functools.cache
def _ring_tasks():
    """8 tasks at orientations 0, 45, ..., 315 deg: their ring codes (cos, sin) have mean 0
    and equal stds, so the standardised circle through each is the unit circle."""
    f = np.array([(k % 4, 1 + k % 4, 5 * k, 10 + k, 20 - k) for k in range(8)])
    q, _ = robot_lib.ik_path(data.task_paths(f, DATA), 0.0, ROBOT)
    return f, robot_lib.normalize(q, ROBOT)


def test_ring_codes_go_round_the_standardised_circle():
    mu = jax.random.normal(jax.random.key(0), (7, 4)) * jnp.array([1.0, 3.0, 1.0, 0.5])
    z = np.asarray(task_space.ring_codes(mu, jnp.array([1, 3]), 8))
    assert z.shape == (8, 7, 4)
    np.testing.assert_allclose(z[0], np.asarray(mu), atol=1e-5)  # step 0: the task itself
    np.testing.assert_array_equal(
        z[:, :, [0, 2]], np.broadcast_to(np.asarray(mu)[:, [0, 2]], (8, 7, 2))
    )
    # Half-way round: reflected through the pair's mean (a point of the same circle).
    centre = np.asarray(mu)[:, [1, 3]].mean(axis=0)
    np.testing.assert_allclose(z[4][:, [1, 3]], 2 * centre - np.asarray(mu)[:, [1, 3]], atol=1e-5)
    # Every step keeps the standardised radius of its task.
    std = np.asarray(mu)[:, [1, 3]].std(axis=0)
    radius = np.linalg.norm((z[:, :, [1, 3]] - centre) / std, axis=-1)
    np.testing.assert_allclose(radius, np.broadcast_to(radius[0], radius.shape), rtol=1e-5)


def test_the_ring_as_one_unit_turns_orientation_only():
    _, x = _ring_tasks()
    r = task_space.task_traversal_all_models(
        _encode_ring,
        _decode_ring,
        {"unused": jnp.zeros((1,))},  # M = 1
        x,
        VALUES,
        DATA,
        ROBOT,
        kl=jnp.ones((1, 6)),
        ring_pair=jnp.array([[2, 5]]),
    )
    r = jax.device_get(r)
    assert r["ring_curves"].shape == (1, 16, 8, 5)
    # Once round the ring: orientation turns 360 deg in 22.5 deg steps, nothing else moves.
    np.testing.assert_allclose(r["ring_change"][0], [0, 0, 360.0, 0, 0], atol=2e-3)
    assert bool(r["ring_valid"][0]) and int(r["ring_controls"][0, -1]) == task_space.K_ORIENT
    assert float(r["ring_purity"][0, -1]) == pytest.approx(1.0, abs=1e-4)
    # Units: codes 0, 1, 3, 4 (each its own factor) and the ring (orientation): score 1.
    assert not r["ring_active"][0, 2] and not r["ring_active"][0, 5]
    assert float(r["ring_score"][0]) == pytest.approx(1.0, abs=1e-4)
    # One code of the ring at a time crosses the hole: the figure shrinks and grows back
    # (38-43 % of scale against a 50 % span) while the angle turns less than 180 deg, so
    # each "controls" scale and no code controls orientation, as in the trained models.
    for code in (2, 5):
        assert int(r["controls"][0, code]) == task_space.K_SCALE
        assert float(r["change"][0, code, task_space.K_SCALE]) > 30.0
        assert 0 < float(r["change"][0, code, task_space.K_ORIENT]) < 180.0
    assert float(r["coverage"][0]) == pytest.approx(0.8) and float(r["score"][0]) < 0.8
    (row,) = task_space.summarize(r)
    assert row["task_ring_controls"] == "orientation" and row["task_ring_pair"] == [2, 5]
    assert row["task_ring_orientation_deg"] == pytest.approx(360.0, abs=2e-3)
    assert row["task_ring_score"] == pytest.approx(1.0, abs=1e-4) and row["task_ring_valid"]
    # The report's rows: an undefined number is NaN, a ring that controls nothing is None
    # (a name, never NaN: report.aggregate_by_beta then leaves it out of the means).
    (kept,) = eval_metrics.task_space_rows(r)
    assert kept["task_ring_controls"] == "orientation"
    none = {**r, "ring_controls": np.full_like(r["ring_controls"], -1)}
    none["ring_leakage_mm"] = np.full_like(r["ring_leakage_mm"], np.nan)
    (row,) = eval_metrics.task_space_rows(none)
    assert row["task_ring_controls"] is None and math.isnan(row["task_ring_leakage_mm"])
    assert row["task_ring_orientation_deg"] == pytest.approx(360.0, abs=2e-3)  # still valid
    # A pair with an inactive code is no ring: its turn is not reported (360 deg above).
    (row,) = eval_metrics.task_space_rows({**r, "ring_valid": np.zeros_like(r["ring_valid"])})
    assert math.isnan(row["task_ring_orientation_deg"]) and math.isnan(row["task_ring_change"])


def test_a_ring_with_an_inactive_code_is_left_out():
    _, x = _test_tasks()
    mix = jnp.concatenate([jnp.eye(5), jnp.zeros((1, 5))])  # code 5 unused: KL 0
    r = task_space.task_traversal_all_models(
        _encode, _decode, {"mix": mix[None]}, x, VALUES, DATA, ROBOT, ring_pair=jnp.array([[2, 5]])
    )
    r = jax.tree.map(lambda a: a[0], jax.device_get(r))
    assert not bool(r["ring_valid"]) and int(r["ring_controls"][-1]) == -1
    np.testing.assert_array_equal(r["ring_active"][:6], r["active"])  # the pair stays in
    assert float(r["ring_score"]) == pytest.approx(float(r["score"]), abs=1e-6)


def _decode_circle_shifted(params, z):
    """_decode, but every task drawn as the circle and 5 canvas units (10 mm) to the right."""
    u = (z @ params["mix"]).at[:, 0].set(-1.5 / 0.6)  # shape coordinate of the circle
    return _exact_joints(u.at[:, 3].add(5.0 / 28.0))


def test_readback_check_reports_what_the_decoder_misdraws():
    f, x = _test_tasks()
    params = {"mix": jnp.stack([jnp.eye(5), jnp.eye(5)])}
    exact = task_space.task_traversal_all_models(_encode, _decode, params, x, VALUES, DATA, ROBOT)
    np.testing.assert_allclose(np.asarray(exact["readback"]), 0.0, atol=2e-3)
    r = task_space.task_traversal_all_models(
        _encode, _decode_circle_shifted, params, x, VALUES, DATA, ROBOT
    )
    rb = np.asarray(r["readback"][0])
    misread = float(np.mean(f[:, 0] != 0))  # the tasks that are not circles
    assert 0 < misread < 1
    np.testing.assert_allclose(rb, [misread, 0.0, 0.0, 10.0, 0.0], atol=2e-3)
    np.testing.assert_allclose(np.asarray(r["readback_span"][0]), rb / [1, 50, 360, 280, 280])
    rows = task_space.summarize(r)
    assert rows[0]["task_readback_mm"] == pytest.approx(10.0, abs=2e-3)
    note = report.readback_note(rows)
    assert note.startswith("Task-space scores of 2 of 2 models are unreliable")
    assert f"{misread:.0%} read as another shape" in note
    assert report.readback_note(task_space.summarize(exact)) is None


def test_summary_is_json_ready():
    change = jnp.eye(5).at[:, 0].set(0.0) * jnp.asarray(task_space.factor_spans(DATA))
    out = jax.jit(task_space.score_changes, static_argnums=4)(
        change,
        jnp.asarray([3.0, 0, 0, 0, 0]),
        jnp.ones(5, bool),
        task_space.factor_spans(DATA),
        0.05,
    )
    assert float(out["score"]) == pytest.approx(1.0)
    r = jax.tree.map(lambda a: a[None], {**out, "change": change})
    (row,) = task_space.summarize(r)
    assert row["task_controls"] == list(factor_grid.FACTOR_NAMES)
    assert row["task_median_leakage_deg"] == 0.0 and row["task_active_codes"] == 5
    assert row["task_change"][3]["pos_x_mm"] == pytest.approx(280.0)
    assert row["task_leakage_deg"] == [0.0, 0.0, None, 0.0, 0.0]  # None: it controls it
    assert row["task_purity"] == pytest.approx([1.0] * 5)


def test_figure_rows_are_active_codes_and_columns_factors(tmp_path):
    r = _two_models()
    r1 = {k: v[1:] for k, v in r.items()}
    r1["active"] = r1["active"].copy()
    r1["active"][0, 0] = False  # drop the shape code's row
    (path,) = task_space_plots.write_task_traversal_figures(r1, VALUES, str(tmp_path), ["rot"])
    with open(path, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    fig = task_space_plots.task_traversal_figure(
        r["curves"][0], VALUES, r["active"][0], r["kl"][0], r["controls"][0], r["purity"][0]
    )
    axes = np.asarray(fig.axes).reshape(5, 5)
    tinted = [[ax.get_facecolor() != axes[0, 1].get_facecolor() for ax in row] for row in axes]
    np.testing.assert_array_equal(tinted, np.eye(5, dtype=bool))  # the controlled factor
    # The orientation panel of the orientation code: unwrapped, a straight line of 360 deg.
    median = axes[2, 2].get_lines()[-1].get_ydata()
    np.testing.assert_allclose(np.diff(median), 45.0, atol=1e-3)
    # A valid ring adds a last row against the angle round it, the loop closed.
    ring = {"curves": r["curves"][0, 2], "pair": [2, 4], "controls": 2, "purity": 1.0}
    draw = functools.partial(
        task_space_plots.task_traversal_figure,
        r["curves"][0],
        VALUES,
        *(r[k][0] for k in ("active", "kl", "controls", "purity")),
    )
    axes = np.asarray(draw(ring={**ring, "valid": True}).axes).reshape(6, 5)
    x = axes[5, 2].get_lines()[-1].get_xdata()
    np.testing.assert_allclose(x, 360.0 * np.arange(10) / 9)
    assert axes[5, 2].get_facecolor() != axes[5, 1].get_facecolor()
    assert axes[5, 0].get_ylabel().startswith("ring z2, z4")
    assert len(draw(ring={**ring, "valid": False}).axes) == 25  # an invalid ring: not drawn
