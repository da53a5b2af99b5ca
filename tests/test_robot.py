"""SCARA kinematics against independent truth: the DH product, autodiff, closed forms."""

import contextlib
import importlib.util
import math
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dvae_jax import robot as R

ROBOT = R.Scara()
LIM = np.asarray(ROBOT.limits)


def _x64():
    """64-bit JAX for the duration of a with-block (jax.enable_x64 or the older name)."""
    if hasattr(jax, "enable_x64"):
        return jax.enable_x64(True)
    from jax.experimental import enable_x64  # noqa: PLC0415

    return enable_x64()


def _random_q(seed, n, dtype, theta2=None):
    """[n, J] joints uniform inside the limits (theta2 optionally in a given range)."""
    lo, hi = LIM[:, 0].copy(), LIM[:, 1].copy()
    if theta2 is not None:
        lo[1], hi[1] = theta2
    u = jax.random.uniform(jax.random.key(seed), (n, 4), dtype=dtype)
    return jnp.asarray(lo, dtype) + u * jnp.asarray(hi - lo, dtype)


# IK of FK with a given yaw, jitted once: (q [n, J], yaw [n]) -> (q_ik [n, J], ok [n]).
_IK_OF_FK = jax.jit(lambda q, yaw: R.ik(R.fk(q, ROBOT), yaw, ROBOT))


def _load_default_config():
    path = pathlib.Path(__file__).resolve().parents[1] / "configs" / "default.py"
    spec = importlib.util.spec_from_file_location("default_config", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.get_config()


@pytest.mark.parametrize("use_x64", [False, True])
def test_fk_equals_dh_product(use_x64):
    ctx = _x64() if use_x64 else contextlib.nullcontext()
    with ctx:
        dtype = jnp.float64 if use_x64 else jnp.float32
        q = _random_q(0, 256, dtype)
        pose, xyz, yaw = jax.jit(lambda v: (R.dh_chain(v, ROBOT), R.fk(v, ROBOT), R.tool_yaw(v)))(q)
        assert pose.dtype == dtype
        tol = 1e-12 if use_x64 else 2e-6
        np.testing.assert_allclose(xyz, pose[:, :3, 3], atol=tol)
        # The alpha2 = pi twist: tool z axis points straight down for every q.
        np.testing.assert_allclose(pose[:, 2, 2], -1.0, atol=tol)
        # Tool yaw is the angle of the tool x axis in the base xy plane: theta1+theta2-theta4.
        delta = np.arctan2(pose[:, 1, 0], pose[:, 0, 0]) - np.asarray(yaw)
        diff = np.arctan2(np.sin(delta), np.cos(delta))
        np.testing.assert_allclose(diff, 0.0, atol=10 * tol)


def test_yaw_sign_against_dh_rotation():
    # With theta4 = theta1 + theta2 the tool x axis is the world x axis (yaw 0); the
    # "+theta4" mistake would give yaw 2 (theta1 + theta2) instead.
    q = jnp.array([[0.3, 0.9, 0.1, 1.2], [-1.1, 2.0, 0.05, 0.9]])
    rot = jax.jit(R.dh_chain, static_argnums=1)(q, ROBOT)[:, :3, :3]
    np.testing.assert_allclose(rot[:, :, 0], [[1.0, 0.0, 0.0]] * 2, atol=1e-6)
    q_ik, ok = _IK_OF_FK(q, jnp.zeros(2))
    assert bool(ok.all())
    np.testing.assert_allclose(q_ik[:, 3], q_ik[:, 0] + q_ik[:, 1], atol=1e-6)
    np.testing.assert_allclose(q_ik, q, atol=2e-5)


def test_ik_of_fk_returns_q_on_elbow_branch():
    # theta2 away from 0 and pi (where IK is ill-conditioned), theta1 inside (-pi, pi].
    q = _random_q(1, 512, jnp.float32, theta2=(0.1, math.radians(150.0)))
    q_ik, ok = _IK_OF_FK(q, R.tool_yaw(q))
    assert bool(ok.all())
    np.testing.assert_allclose(q_ik, q, atol=5e-5)


def test_fk_of_ik_hits_target():
    key_r, key_a, key_z, key_y = jax.random.split(jax.random.key(2), 4)
    r = jax.random.uniform(key_r, (512,), minval=0.05, maxval=0.89)
    phi = jax.random.uniform(key_a, (512,), minval=-math.pi, maxval=math.pi)
    z = jax.random.uniform(key_z, (512,), minval=-0.2, maxval=0.0)
    yaw = jax.random.uniform(key_y, (512,), minval=-1.0, maxval=1.0)
    xyz = jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), z], axis=-1)

    @jax.jit
    def solve(p, w):
        q, ok = R.ik(p, w, ROBOT)
        return q, ok, R.fk(q, ROBOT), R.tool_yaw(q)

    q, ok, xyz_fk, yaw_fk = solve(xyz, yaw)
    assert bool(ok.all())
    assert bool((q[:, 1] >= 0).all())  # the elbow branch
    np.testing.assert_allclose(xyz_fk, xyz, atol=2e-6)
    np.testing.assert_allclose(yaw_fk, yaw, atol=2e-6)


def test_unreachable_targets_are_reported_nan_free():
    reach = ROBOT.a1 + ROBOT.a2
    r = jnp.array([0.5 * reach, 0.999 * reach, 1.001 * reach, 2.0 * reach])
    xyz = jnp.stack([r, jnp.zeros_like(r), jnp.full_like(r, -0.1)], axis=-1)
    q, ok = jax.jit(R.ik, static_argnums=2)(xyz, 0.0, ROBOT)
    np.testing.assert_array_equal(ok, [True, True, False, False])
    assert bool(jnp.isfinite(q).all())


def test_ik_path_unwraps_across_pi():
    # An arc about the base, r = 0.6 m, polar angle 200 -> 260 deg: the elbow offset
    # atan2(a2 s2, a1 + a2 c2) is 48.2 deg there, so theta1 runs 151.8 -> 211.8 deg.
    phi = jnp.linspace(math.radians(200.0), math.radians(260.0), 61)
    r = 0.6
    xyz = jnp.stack([r * jnp.cos(phi), r * jnp.sin(phi), jnp.full_like(phi, -0.1)], axis=-1)
    q_raw, _ = jax.jit(R.ik, static_argnums=2)(xyz, 0.0, ROBOT)
    q, ok = jax.jit(R.ik_path, static_argnums=2)(xyz, 0.0, ROBOT)
    assert bool(ok.all())
    assert float(jnp.abs(jnp.diff(q_raw[:, 0])).max()) > math.pi  # the raw IK does jump
    # Closed form: constant theta2 = arccos(c2), theta1 = phi - atan2(a2 s2, a1 + a2 c2).
    c2 = (r * r - ROBOT.a1**2 - ROBOT.a2**2) / (2 * ROBOT.a1 * ROBOT.a2)
    t2 = math.acos(c2)
    t1 = np.asarray(phi) - math.atan2(ROBOT.a2 * math.sin(t2), ROBOT.a1 + ROBOT.a2 * c2)
    np.testing.assert_allclose(q[:, 0], t1, atol=1e-5)
    np.testing.assert_allclose(q[:, 3], t1 + t2, atol=1e-5)
    np.testing.assert_allclose(jax.jit(R.fk, static_argnums=1)(q, ROBOT), xyz, atol=2e-6)


def test_normalize_round_trip_and_endpoints():
    lo, hi = LIM[:, 0], LIM[:, 1]
    np.testing.assert_allclose(R.normalize(jnp.asarray(lo, jnp.float32), ROBOT), -1.0, atol=1e-6)
    np.testing.assert_allclose(R.normalize(jnp.asarray(hi, jnp.float32), ROBOT), 1.0, atol=1e-6)
    mid = jnp.asarray((lo + hi) / 2, jnp.float32)
    np.testing.assert_allclose(R.normalize(mid, ROBOT), 0.0, atol=1e-6)
    q = _random_q(3, 128, jnp.float32)
    round_trip = jax.jit(lambda v: R.denormalize(R.normalize(v, ROBOT), ROBOT))
    np.testing.assert_allclose(round_trip(q), q, atol=1e-6)
    # d3 = 0.10 m is the middle of [0, 0.20] m.
    assert float(R.normalize(jnp.array([0.0, 0.0, 0.1, 0.0]), ROBOT)[2]) == pytest.approx(0.0)


def test_singularity_margin_and_jacobian():
    deg = math.radians
    t2 = jnp.array([0.0, deg(30), deg(90), deg(135), -deg(60), deg(180), -deg(170)])
    q = jnp.stack([jnp.zeros_like(t2), t2, jnp.zeros_like(t2), jnp.zeros_like(t2)], axis=-1)
    expect = [0.0, deg(30), deg(90), deg(45), deg(60), 0.0, deg(10)]
    np.testing.assert_allclose(R.singularity_margin(q), expect, atol=1e-6)
    # det of the planar Jacobian from autodiff of FK, against a1 a2 sin(theta2).
    qs = _random_q(4, 16, jnp.float32)
    jac = jax.jit(jax.vmap(jax.jacfwd(lambda v: R.fk(v, ROBOT)[:2])))(qs)[:, :, :2]
    np.testing.assert_allclose(jnp.linalg.det(jac), R.jacobian_det(qs, ROBOT), atol=1e-6)


def test_from_config_matches_table_1():
    robot = R.Scara.from_config(_load_default_config().robot)
    assert robot == R.Scara()
    np.testing.assert_allclose(np.degrees(np.asarray(robot.limits)[[0, 1, 3], 1]), [132, 150, 360])
    assert robot.limits[2] == (0.0, 0.20)
