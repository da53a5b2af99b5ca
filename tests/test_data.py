"""Dataset: factor grid, outlines, canvas transform, validation, export, split.

Truth comes from closed forms (perimeters, vertex positions, hand-computed indices and
transforms), NumPy's ``unravel_index``, a NumPy law-of-cosines recount of infeasible
tasks, and hashlib.
"""

import hashlib
import importlib.util
import json
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dvae_jax import data, dataset_io, factor_grid, shapes
from dvae_jax import robot as R

R0, RHO = 25.0, 0.382


def _config(**data_overrides):
    path = pathlib.Path(__file__).resolve().parents[1] / "configs" / "default.py"
    spec = importlib.util.spec_from_file_location("default_config", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    config = module.get_config()
    config.data.update(data_overrides)
    return config


# Small grid used by most tests: every shape and scale, extreme and centre positions.
SMALL = {"num_orientations": 4, "num_positions": 3, "num_points": 16}


def _perimeter_closed_form(name):
    edge_star = R0 * math.sqrt(1 + RHO**2 - 2 * RHO * math.cos(math.radians(36)))
    return {
        "circle": 2 * math.pi * R0,
        "square": 4 * math.sqrt(2) * R0,
        "triangle": 3 * math.sqrt(3) * R0,
        "star": 10 * edge_star,
    }[name]


# --- factor grid ------------------------------------------------------------------------
def test_factor_sizes_and_hand_computed_indices():
    sizes = factor_grid.factor_sizes(_config().data)
    assert sizes == (4, 6, 40, 32, 32) and math.prod(sizes) == 983_040
    cases = {
        0: (0, 0, 0, 0, 0),
        1: (0, 0, 0, 0, 1),
        32: (0, 0, 0, 1, 0),
        1024: (0, 0, 1, 0, 0),
        40_960: (0, 1, 0, 0, 0),
        245_760: (1, 0, 0, 0, 0),
        2 * 245_760 + 3 * 40_960 + 17 * 1024 + 5 * 32 + 29: (2, 3, 17, 5, 29),
        983_039: (3, 5, 39, 31, 31),
    }
    idx = np.array(list(cases))
    f = factor_grid.index_to_factors(idx, sizes)
    assert f.dtype == jnp.int32
    np.testing.assert_array_equal(f, np.array(list(cases.values())))
    np.testing.assert_array_equal(factor_grid.factors_to_index(f, sizes), idx)


def test_index_round_trip_is_row_major_on_full_grid():
    sizes = factor_grid.factor_sizes(_config().data)
    idx = np.arange(math.prod(sizes))
    f = np.asarray(factor_grid.index_to_factors(idx, sizes))
    np.testing.assert_array_equal(f, np.stack(np.unravel_index(idx, sizes, order="C"), -1))
    np.testing.assert_array_equal(factor_grid.factors_to_index(f, sizes), idx)


def test_factor_values():
    cfg = _config().data
    v = np.asarray(factor_grid.factor_values(np.array([[1, 2, 10, 0, 31], [3, 5, 39, 16, 1]]), cfg))
    step = 140.0 / 31
    np.testing.assert_allclose(v[0], [1.0, 0.7, 90.0, -70.0, 70.0], atol=1e-5)
    np.testing.assert_allclose(v[1], [3.0, 1.0, 351.0, -70 + 16 * step, -70 + step], atol=1e-5)


# --- outlines --------------------------------------------------------------------------
def _segment_distance(p, a, b):
    """Distance of points p [T, 2] to segment a-b."""
    t = np.clip(((p - a) @ (b - a)) / ((b - a) @ (b - a)), 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * (b - a)), axis=-1)


@pytest.mark.parametrize("name", shapes.SHAPE_NAMES)
@pytest.mark.parametrize("num_points", [64, 61])
def test_outline_closed_ccw_on_shape(name, num_points):
    pts = shapes.outline(name, num_points, R0, RHO)
    assert pts.shape == (num_points, 2)
    np.testing.assert_allclose(pts[-1], pts[0], atol=1e-12)
    np.testing.assert_allclose(pts[0], [R0, 0.0], atol=1e-12)  # vertex 0 at angle 0
    x, y = pts[:, 0], pts[:, 1]
    assert 0.5 * np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0  # counter-clockwise
    if name == "circle":
        np.testing.assert_allclose(np.linalg.norm(pts, axis=-1), R0, atol=1e-12)
    else:
        n = {"square": 4, "triangle": 3, "star": 10}[name]
        k = np.arange(n)
        r = np.where(k % 2 == 0, R0, RHO * R0) if name == "star" else np.full(n, R0)
        verts = np.stack([r * np.cos(2 * np.pi * k / n), r * np.sin(2 * np.pi * k / n)], -1)
        dist = np.min([_segment_distance(pts, verts[i], verts[(i + 1) % n]) for i in k], axis=0)
        np.testing.assert_allclose(dist, 0.0, atol=1e-9)
    assert shapes.perimeter(name, R0, RHO) == pytest.approx(_perimeter_closed_form(name))


@pytest.mark.parametrize("name", shapes.SHAPE_NAMES)
def test_outline_arc_lengths(name):
    # T - 1 = 60 is a multiple of 3, 4 and 10: every corner is a sample, so each chord
    # equals its arc, P / (T - 1), and corner i sits at k = 60 i / V.
    num_points = 61
    pts = shapes.outline(name, num_points, R0, RHO)
    chords = np.linalg.norm(np.diff(pts, axis=0), axis=-1)
    step = _perimeter_closed_form(name) / (num_points - 1)
    if name == "circle":  # chord of an arc of angle 2 pi / (T - 1)
        np.testing.assert_allclose(chords, 2 * R0 * math.sin(math.pi / (num_points - 1)))
        angle = np.unwrap(np.arctan2(pts[:, 1], pts[:, 0]))
        np.testing.assert_allclose(angle, 2 * np.pi * np.arange(num_points) / (num_points - 1))
        return
    np.testing.assert_allclose(np.cumsum(chords), step * np.arange(1, num_points), rtol=1e-12)
    n = {"square": 4, "triangle": 3, "star": 10}[name]
    for i in range(n):
        r = RHO * R0 if (name == "star" and i % 2) else R0
        corner = r * np.array([math.cos(2 * math.pi * i / n), math.sin(2 * math.pi * i / n)])
        np.testing.assert_allclose(pts[60 * i // n], corner, atol=1e-9)
    # Default T = 64 (63 not a multiple of V): chords are P / 63 except where a corner is cut.
    chords = np.linalg.norm(np.diff(shapes.outline(name, 64, R0, RHO), axis=0), axis=-1)
    step = _perimeter_closed_form(name) / 63
    assert np.all(chords <= step + 1e-9)
    assert np.sum(chords < step - 1e-9) <= n


# --- canvas transform ------------------------------------------------------------------
def test_canvas_transform_hand_computed():
    cfg = _config().data
    # (25, 0) rotated 90 deg ccw -> (0, 25), halved -> (0, 12.5), moved by (10, -20).
    grid = factor_grid.TaskGrid.from_config(cfg)

    @jax.jit
    def transform(points, scale, angle, pos):
        p = data.canvas_transform(points, scale, angle, pos)
        xyz = data.canvas_to_robot(p, grid)
        return p, xyz, data.robot_to_canvas(xyz, grid)

    p, xyz, back = transform(jnp.array([[25.0, 0.0]]), 0.5, math.pi / 2, jnp.array([10.0, -20.0]))
    np.testing.assert_allclose(p, [[10.0, -7.5]], atol=1e-5)
    np.testing.assert_allclose(xyz, [[0.62, -0.015, -0.10]], atol=1e-7)
    np.testing.assert_allclose(back, p, atol=1e-4)
    # Task (square, scale 0.7, orientation 90 deg, pos_x 70, pos_y -70): its start point
    # is pos + 0.7 (0, 25) = (70, -52.5) canvas units, (0.74, -0.105, -0.1) m.
    xyz = data.task_paths(np.array([[1, 2, 10, 31, 0]]), cfg)
    assert xyz.shape == (1, 64, 3)
    np.testing.assert_allclose(xyz[0, 0], [0.74, -0.105, -0.10], atol=1e-6)


# --- build and validation --------------------------------------------------------------
def test_build_small_grid_matches_commanded_paths():
    cfg = _config(**SMALL)
    robot = R.Scara.from_config(cfg.robot)
    ds = data.build_dataset(cfg.data, robot)
    n = math.prod(factor_grid.factor_sizes(cfg.data))
    assert ds.joints.shape == (n, 16, 4) and ds.joints.dtype == jnp.float32
    assert ds.factors.shape == (n, 5) and ds.factors.dtype == jnp.int32
    np.testing.assert_array_equal(
        ds.factors, factor_grid.index_to_factors(np.arange(n), factor_grid.factor_sizes(cfg.data))
    )
    assert float(jnp.abs(ds.joints).max()) <= 1.0
    np.testing.assert_allclose(ds.joints[..., 2], 0.0, atol=1e-6)  # d3 = 0.10 m, mid-range
    q = R.denormalize(ds.joints, robot)
    np.testing.assert_allclose(q[..., 3], q[..., 0] + q[..., 1], atol=1e-5)  # yaw 0
    commanded = data.task_paths(ds.factors, cfg.data)
    np.testing.assert_allclose(data.joints_to_paths(ds.joints, robot), commanded, atol=2e-6)


def _check_design_claims(summary):
    """DESIGN 3: theta1 in [-82, -15] deg, theta2 in [54, 126] deg (rounded: 53.7 measured),
    >= 53 deg from the stretch singularity, d3 = 0.10 m, every task feasible, on canvas."""
    assert summary["num_infeasible"] == 0 and summary["off_canvas_tasks"] == 0
    lo, hi = np.degrees(summary["joint_min"]), np.degrees(summary["joint_max"])
    assert -82.0 <= lo[0] and hi[0] <= -15.0
    assert 53.0 <= lo[1] and hi[1] <= 126.0
    assert summary["min_singularity_margin_deg"] >= 53.0
    np.testing.assert_allclose([summary["joint_min"][2], summary["joint_max"][2]], 0.1, atol=1e-6)


def test_reduced_grid_validation_matches_design():
    # Every shape and scale, the extreme and central positions, 8 orientations; the
    # full grid runs in the slow test below.
    cfg = _config(num_orientations=8, num_positions=3)
    summary = data.validate(cfg.data, R.Scara.from_config(cfg.robot))
    assert summary["num_tasks"] == 4 * 6 * 8 * 3 * 3
    _check_design_claims(summary)
    assert summary["min_singularity_margin_deg"] < 54.0  # the bound is nearly tight


@pytest.mark.slow
def test_full_grid_validation_matches_design():
    # All 983,040 tasks: ~5 s on an idle 2-core CPU, ~15 s when it is shared.
    cfg = _config()
    summary = data.validate(cfg.data, R.Scara.from_config(cfg.robot))
    assert summary["num_tasks"] == 983_040
    _check_design_claims(summary)


def _numpy_pen_paths(cfg):
    """Second implementation of the commanded paths in float64 NumPy: [N, T, 2] m."""
    grid = factor_grid.TaskGrid.from_config(cfg.data)
    tabs = grid.value_tables()
    f = np.stack(np.unravel_index(np.arange(grid.num_tasks), grid.sizes), -1)
    out = grid.outlines()[f[:, 0]]
    th = np.radians(tabs[2][f[:, 2]])[:, None]
    s = tabs[1][f[:, 1]][:, None]
    x = tabs[3][f[:, 3]][:, None] + s * (np.cos(th) * out[..., 0] - np.sin(th) * out[..., 1])
    y = tabs[4][f[:, 4]][:, None] + s * (np.sin(th) * out[..., 0] + np.cos(th) * out[..., 1])
    off = grid.canvas_offset_m
    return np.stack(
        [x / grid.canvas_units_per_m + off[0], y / grid.canvas_units_per_m + off[1]], -1
    )


def test_unreachable_config_raises_with_count_and_values():
    cfg = _config(**SMALL, canvas_offset_m=(0.8, 0.0, -0.1))
    r = np.linalg.norm(_numpy_pen_paths(cfg), axis=-1).max(axis=-1)
    expected = int(np.sum(r > 0.9))
    assert 0 < expected < r.size
    with pytest.raises(ValueError) as err:
        data.build_dataset(cfg.data, R.Scara.from_config(cfg.robot))
    msg = str(err.value)
    assert f"{expected} of {r.size} tasks are infeasible" in msg
    assert "leave the workspace" in msg
    assert "pos_x ∈ {70}" in msg  # only the far column (pos 0 reaches 0.8 + 0.05 < 0.9)


def test_limit_violation_names_joint_and_values():
    cfg = _config(**SMALL)
    cfg.robot.theta2_limit_deg = 110.0
    xy = _numpy_pen_paths(cfg)
    c2 = (np.sum(xy**2, -1) - 2 * 0.45**2) / (2 * 0.45**2)
    theta2 = np.degrees(np.arccos(c2)).max(axis=-1)
    expected = int(np.sum(theta2 > 110.0))
    with pytest.raises(ValueError) as err:
        data.validate(cfg.data, R.Scara.from_config(cfg.robot))
    msg = str(err.value)
    assert f"{expected} of {theta2.size} tasks are infeasible" in msg
    assert f"theta2 reaches {theta2.max():.1f}° > 110.0°" in msg
    assert "pos_x ∈ {-70}" in msg


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ({"num_points": 1}, "num_points = 1 < 2"),
        ({"shapes": ("circle", "hexagon")}, "Unknown shape name(s) ['hexagon']"),
        ({"num_orientations": 0}, "orientation has 0 values"),
        ({"scales": ()}, "scale has 0 values"),
    ],
)
def test_config_sanity_errors(override, needle):
    with pytest.raises(ValueError) as err:
        factor_grid.TaskGrid.from_config(_config(**override).data)
    assert needle in str(err.value)


def test_pen_sensitivity_of_normalised_theta1():
    # DESIGN: 0.01 of normalised theta1 ~ 14 mm at the pen. At the canvas centre
    # (r = 0.6 m) the arc is r * 0.01 * (264 deg / 2) = 13.8 mm.
    robot = R.Scara()
    q, _ = R.ik(jnp.array([0.6, 0.0, -0.1]), 0.0, robot)
    qn = R.normalize(q, robot)
    moved = R.fk(R.denormalize(qn + jnp.array([0.01, 0, 0, 0]), robot), robot)
    shift = float(jnp.linalg.norm(moved - R.fk(q, robot)))
    chord = 2 * 0.6 * math.sin(0.5 * 0.01 * math.radians(132.0))
    assert shift == pytest.approx(chord, rel=1e-3) and 0.0135 < shift < 0.0141


# --- export and split ------------------------------------------------------------------
def test_export_round_trip(tmp_path):
    cfg = _config(num_orientations=2, num_positions=2, num_points=8, scales=(0.5, 1.0))
    path = dataset_io.export_dataset(cfg, str(tmp_path))
    assert path == str(tmp_path / "dataset.npz")
    assert (tmp_path / "dataset_samples.png").stat().st_size > 10_000
    n = 4 * 2 * 2 * 2 * 2
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == sorted(dataset_io.NPZ_KEYS)
        arrays = {k: z[k] for k in z.files}
    assert arrays["joints"].dtype == np.float32 and arrays["joints"].shape == (n, 8, 4)
    assert arrays["latents_classes"].dtype == np.int32 and arrays["latents_classes"].shape == (n, 5)
    assert arrays["latents_values"].dtype == np.float64 and arrays["latents_values"].shape == (n, 5)
    assert arrays["joint_limits"].shape == (4, 2)
    np.testing.assert_allclose(arrays["joint_limits"][1], np.radians([-150.0, 150.0]))
    meta = json.loads(str(arrays["metadata"]))
    assert meta["factor_names"] == list(factor_grid.FACTOR_NAMES) and meta["num_points"] == 8
    assert meta["factor_values"]["scale"] == [0.5, 1.0]
    assert meta["joints_sha256"] == hashlib.sha256(arrays["joints"].tobytes()).hexdigest()
    ds = data.build_dataset(cfg.data, R.Scara.from_config(cfg.robot))
    np.testing.assert_array_equal(arrays["joints"], ds.joints)
    np.testing.assert_array_equal(arrays["latents_classes"], ds.factors)
    np.testing.assert_allclose(
        arrays["latents_values"], factor_grid.factor_values(ds.factors, cfg.data)
    )
    loaded, info = dataset_io.load_dataset(path)
    np.testing.assert_array_equal(loaded.joints, arrays["joints"])
    assert info["metadata"] == meta
    # A file whose joints no longer match their hash is refused.
    arrays["joints"][0, 0, 0] += 0.5
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="sha256"):
        dataset_io.load_dataset(str(tmp_path / "bad.npz"))


def test_split_deterministic_disjoint_covering():
    train, test = data.split_indices(1000, 0.1, 0)
    train2, test2 = data.split_indices(1000, 0.1, 0)
    np.testing.assert_array_equal(train, train2)
    np.testing.assert_array_equal(test, test2)
    assert len(test) == 100 and len(train) == 900
    assert train.dtype == np.int32 and np.all(np.diff(test) > 0)
    np.testing.assert_array_equal(np.sort(np.concatenate([train, test])), np.arange(1000))
    _, other = data.split_indices(1000, 0.1, 1)
    assert not np.array_equal(other, test)
    assert len(data.split_indices(10, 0.0, 0)[1]) == 0
    with pytest.raises(ValueError):
        data.split_indices(10, 1.0, 0)
