"""MJX replay: tracking of dataset-like shapes, feasibility flags, agreement with C MuJoCo.

One batch of 8 tasks (T = 64, the dataset's speeds) is compiled and replayed once per
module; the other checks reuse that compile (same shapes, params are arrays).
"""

import dataclasses
import importlib.util
import math
import pathlib

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from dvae_jax import robot as robot_lib
from dvae_jax.replay import physics as replay
from dvae_jax.replay import report as replay_report
from dvae_jax.replay import summary as replay_summary

ROBOT = robot_lib.Scara()
T = 64
CANVAS = (0.6, 0.0, -0.10)  # canvas centre, m
NAMES = ("circle", "square", "star", "triangle", "nan", "cmd_oob", "exe_oob", "jump")


def default_config():
    """configs/default.py loaded by path (configs/ is not a package on pytest's path)."""
    path = pathlib.Path(__file__).resolve().parents[1] / "configs" / "default.py"
    spec = importlib.util.spec_from_file_location("default_config", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config()


def outline(vertices, radius, centre, angle=0.0):
    """Closed path through the polygon (unit-circumradius vertices [V, 2]) resampled
    uniformly by arc length to T points; None vertices = a circle. -> [T, 3] m."""
    if vertices is None:
        a = np.linspace(0.0, 2 * np.pi, T)
        xy = np.stack([np.cos(a), np.sin(a)], -1)
    else:
        v = np.concatenate([vertices, vertices[:1]])
        s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(v, axis=0), axis=1))])
        u = np.linspace(0.0, s[-1], T)
        xy = np.stack([np.interp(u, s, v[:, 0]), np.interp(u, s, v[:, 1])], -1)
    c, s_ = math.cos(angle), math.sin(angle)
    xy = radius * xy @ np.array([[c, s_], [-s_, c]])
    return np.concatenate([xy + centre[:2], np.full((T, 1), centre[2])], -1)


def regular(n, inner=None):
    k = np.arange(n)
    r = np.ones(n) if inner is None else np.where(k % 2 == 0, 1.0, inner)
    return np.stack([r * np.cos(2 * np.pi * k / n), r * np.sin(2 * np.pi * k / n)], -1)


def ik(xyz):
    q, ok = robot_lib.ik_path(jnp.asarray(xyz, jnp.float32), 0.0, ROBOT)
    assert bool(ok.all())
    return np.asarray(q)


def make_batch():
    circle = ik(outline(None, 0.05, CANVAS))  # scale 1: 0.25 m/s at the pen
    tasks = [
        circle,
        ik(outline(regular(4), 0.05, CANVAS)),
        ik(outline(regular(10, 0.382), 0.05, CANVAS)),
        ik(outline(regular(3), 0.025, (0.66, 0.1, -0.1), angle=0.7)),
    ]
    nan = circle.copy()
    nan[10, 1] = np.nan
    cmd_oob = circle.copy()
    cmd_oob[:, 1] = np.linspace(2.4, 2.70, T)  # theta2 through its 150 deg (2.618) limit
    # theta2 ramps up to 149.9 deg at 0.87 rad/s and stops: the servo overshoots the limit
    # by ~v/(e w) = 4 mrad though every commanded waypoint is inside it.
    exe_oob = circle.copy()
    exe_oob[:, 1] = np.minimum(np.radians(149.9), np.radians(139.9) + np.arange(T) * 0.0175)
    jump = circle.copy()
    jump[30, 0] += 0.1  # 5 rad/s over one 20 ms segment
    return np.stack(tasks + [nan, cmd_oob, exe_oob, jump]).astype(np.float32)


@pytest.fixture(scope="module")
def rp():
    return replay.build_replayer(default_config().replay, ROBOT)


@pytest.fixture(scope="module")
def batch():
    return make_batch()


@pytest.fixture(scope="module")
def result(rp, batch):
    return replay.replay_batch(rp, batch, return_paths=True)


def test_dataset_like_shapes_track_within_millimetres(result):
    mean, worst = np.asarray(result.mean_error), np.asarray(result.max_error)
    assert np.all(np.asarray(result.ok)[:4])
    assert 1e-6 < mean[0] < 0.5e-3 and worst[0] < 1e-3  # circle: sub-mm
    assert np.all(worst[1:4] < 5e-3)  # polygons: corners round off by a few mm
    assert np.all(worst[1:3] > 2 * worst[0])  # ... and more than the circle does
    assert np.all(mean[:4] < 1e-3)


def test_pen_tip_after_kinematics_is_fk_of_executed_joints(result):
    tip, qpos = np.asarray(result.tip)[:4], np.asarray(result.qpos)[:4]
    np.testing.assert_allclose(tip, np.asarray(robot_lib.fk(qpos, ROBOT)), atol=1e-6, rtol=0)
    ref = np.asarray(result.ref_tip)[:4]
    err = np.linalg.norm(tip - ref, axis=-1)
    np.testing.assert_allclose(err.mean(1), np.asarray(result.mean_error)[:4], rtol=1e-5)
    assert np.all(err[:, 1:].max(1) > 0)  # the arm really moved under its own dynamics


def test_peaks_are_physical(rp, batch, result):
    speed, force = np.asarray(result.peak_speed), np.asarray(result.peak_force)
    ref_speed = np.abs(np.diff(batch[0], axis=0)).max(0) / (rp.substeps * 0.002)
    np.testing.assert_allclose(speed[0], ref_speed, rtol=0.1, atol=1e-3)
    limit = rp.mj_model.actuator_forcerange[:, 1]
    assert np.all(force[~np.asarray(result.nan)] <= limit * (1 + 1e-6))
    assert np.all(force[0] < limit)  # the circle needs far less than the servo has


def test_velocity_lead_removes_lag(rp, batch, result):
    no_lead = dataclasses.replace(rp, params=rp.params.replace(lead=jnp.zeros_like(rp.params.lead)))
    lagging = replay.replay_batch(no_lead, batch, return_paths=True)
    # Without lead the servo lags by ~kv v / kp: ~27 ms x 0.25 m/s for theta1.
    assert float(lagging.mean_error[0]) > 1e-3
    assert float(lagging.mean_error[0]) > 10 * float(result.mean_error[0])


def test_nan_task_is_flagged_and_does_not_poison_others(rp, batch, result):
    assert bool(result.nan[4]) and not bool(result.ok[4])
    assert np.isnan(float(result.mean_error[4])) and np.all(np.isnan(result.tip[4]))
    others = np.delete(np.arange(len(NAMES)), 4)
    assert not np.any(np.asarray(result.nan)[others])
    assert np.all(np.isfinite(np.asarray(result.tip)[others]))
    clean = batch.copy()
    clean[4] = batch[0]
    ref = replay.replay_batch(rp, clean, return_paths=True)
    np.testing.assert_array_equal(np.asarray(ref.tip)[others], np.asarray(result.tip)[others])


def test_limit_and_discontinuity_flags(result):
    cmd, exe = np.asarray(result.commanded_out_of_limits), np.asarray(result.executed_out_of_limits)
    disc, ok = np.asarray(result.discontinuous), np.asarray(result.ok)
    oob = np.asarray(result.out_of_limits)
    assert cmd.tolist() == [n == "cmd_oob" for n in NAMES]
    assert exe[6] and not cmd[6]  # overshoot past a limit the commands respect
    assert not np.any(exe[:4]) and not np.any(disc[:4])
    assert disc.tolist() == [n == "jump" for n in NAMES]
    assert ok.tolist() == [n in ("circle", "square", "star", "triangle") for n in NAMES]
    np.testing.assert_array_equal(oob, cmd | exe)


def test_mjx_agrees_with_c_mujoco(rp, batch, result):
    qpos_c, _ = replay.replay_reference_c(rp, batch[:4], nthread=1)
    m, d = rp.mj_model, mujoco.MjData(rp.mj_model)
    tips_c = np.empty(qpos_c.shape[:2] + (3,))
    for b in range(qpos_c.shape[0]):
        for t in range(T):
            d.qpos[:] = qpos_c[b, t]
            mujoco.mj_kinematics(m, d)
            tips_c[b, t] = d.site_xpos[rp.site_id]
    np.testing.assert_allclose(np.asarray(result.tip)[:4], tips_c, atol=1e-5, rtol=0)
    np.testing.assert_allclose(np.asarray(result.qpos)[:4], qpos_c, atol=1e-5, rtol=0)


def test_replay_tasks_chunks_and_pads_like_one_batch(rp, batch, result):
    joints = np.concatenate([batch, batch[:3]])  # 11 tasks: a full chunk and a padded one
    out = replay.replay_tasks(rp, joints, chunk_size=len(batch), return_paths=True)
    assert out["tip"].shape == (11, T, 3) and out["ok"].shape == (11,)
    np.testing.assert_array_equal(out["ok"], np.concatenate([result.ok, result.ok[:3]]))
    np.testing.assert_array_equal(out["tip"][8:], np.asarray(result.tip)[:3])
    np.testing.assert_array_equal(out["max_error"][:8], np.asarray(result.max_error))


def test_spread_indices_balanced_and_covering():
    sizes = (4, 6, 40, 32, 32)
    idx = replay_summary.spread_indices(sizes, 960)
    np.testing.assert_array_equal(idx, replay_summary.spread_indices(sizes, 960))
    f = np.stack(np.unravel_index(idx, sizes), -1)
    assert len(np.unique(idx)) == 960
    np.testing.assert_array_equal(np.bincount(f[:, 0], minlength=4), [240] * 4)
    for k in range(1, 5):  # every value of every other factor appears, near-evenly
        counts = np.bincount(f[:, k], minlength=sizes[k])
        assert counts.min() >= 0.5 * 960 / sizes[k] and counts.max() <= 1.5 * 960 / sizes[k] + 1
    np.testing.assert_array_equal(replay_summary.spread_indices(sizes[:2], 0), np.arange(24))


def test_summarize_known_answer():
    res = {
        "mean_error": np.array([1.0, 3.0, np.nan, 2.0]),
        "max_error": np.array([2.0, 5.0, np.nan, 4.0]),
        "peak_speed": np.array([[1.0] * 4, [2.0] * 4, [np.nan] * 4, [0.5] * 4]),
        "peak_force": np.array([[1.0] * 4, [3.0] * 4, [np.nan] * 4, [2.0] * 4]),
        "nan": np.array([False, False, True, False]),
        "out_of_limits": np.array([False, True, False, False]),
        "discontinuous": np.array([False, True, False, True]),
        "force_saturated": np.array([False, False, False, True]),
        "ok": np.array([True, False, False, False]),
    }
    s = replay_summary.summarize(res, np.array([0, 0, 1, 1]), ("a", "b"))
    assert s["num_tasks"] == 4 and s["all"]["mean_error_m"] == 2.0
    assert s["all"]["max_error_m"] == 5.0 and s["all"]["mean_max_error_m"] == pytest.approx(11 / 3)
    a, b = s["by_shape"]["a"], s["by_shape"]["b"]
    assert (a["num_ok"], a["num_out_of_limits"], a["num_discontinuous"]) == (1, 1, 1)
    assert (b["num_nan"], b["num_discontinuous"], b["num_force_saturated"]) == (1, 1, 1)
    assert b["mean_error_m"] == 2.0 and b["peak_joint_speed"] == [0.5] * 4


@pytest.mark.slow
def test_render_replay_writes_a_gif(rp, batch, tmp_path):
    pytest.importorskip("PIL")
    try:
        mujoco.Renderer(rp.mj_model, 48, 64).close()
    except Exception as e:  # no GL backend (set MUJOCO_GL=egl or osmesa)
        pytest.skip(f"no OpenGL context: {e}")
    from PIL import Image

    from dvae_jax.replay import render

    path = tmp_path / "circle.gif"
    render.render_replay(rp, batch[0], path, fps=10.0, size=(160, 120))
    with Image.open(path) as im:
        assert im.size == (160, 120) and im.n_frames == 1 + (T - 1) // 5 + 1


@pytest.mark.slow
def test_replay_mode_on_a_tiny_grid(tmp_path):
    import json

    config = default_config()
    config.data.update(
        {"scales": (1.0,), "num_orientations": 2, "num_positions": 2, "num_points": 64}
    )
    config.replay.num_tasks = 8
    config.replay.figure_tasks_per_shape = 1
    summary = replay_report.run_replay_mode(config, str(tmp_path))
    on_disk = json.loads((tmp_path / "replay.json").read_text())
    assert on_disk["num_tasks"] == 8 == summary["num_tasks"]
    assert set(on_disk["by_shape"]) == set(config.data.shapes)
    assert all(v["num_ok"] == 2 for v in on_disk["by_shape"].values())
    assert (tmp_path / "figures" / "replay_paths.png").stat().st_size > 0


def test_the_stop_after_the_last_waypoint_is_not_part_of_the_task(rp, batch):
    """The replay steps one held segment past the last waypoint to read its pen tip; the
    arm braking there must count in no peak and no limit. A θ1 ramp that ends moving,
    0.002 rad short of the limit: replayed as is, it stays inside the limit with small
    forces; the same ramp held for 8 waypoints inside the path overshoots by ~4e-3 rad
    (past the limit) and brakes with ~300 N m."""
    hi = float(rp.params.limits[0, 1])
    q_end, hold = hi - 0.002, 8

    def ramp(held):
        q = np.repeat(batch[0, :1], T, 0)
        n = T - held
        q[:n, 0] = np.linspace(q_end - 1.0, q_end, n)
        q[n:, 0] = q_end
        return q

    joints = batch.copy()  # the module's batch shape: no new compile
    joints[0], joints[1] = ramp(0), ramp(hold)
    res = replay.replay_batch(rp, joints, return_paths=True)
    moving, held = 0, 1
    assert not bool(res.executed_out_of_limits[moving]) and bool(res.ok[moving])
    assert bool(res.executed_out_of_limits[held])
    assert float(res.peak_force[moving, 0]) < 10.0 < 100.0 < float(res.peak_force[held, 0])
    speed = 1.0 / ((T - 1) * rp.substeps * float(rp.params.dt))  # rad/s along the ramp
    np.testing.assert_allclose(float(res.peak_speed[moving, 0]), speed, rtol=0.05)
    np.testing.assert_allclose(float(res.qpos[moving, -1, 0]), q_end, atol=1e-5)
