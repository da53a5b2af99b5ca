"""Physical validation: joint trajectories replayed on the MJCF arm in MuJoCo MJX.

The MuJoCo model is built once (:func:`build_replayer`) and put on the device once; the
replay itself is one pure, jitted function of a batch of trajectories:

* ``jax.vmap`` over tasks, ``lax.scan`` over the T - 1 waypoint segments, and inside each
  segment a ``lax.scan`` of K = ``substeps`` physics steps (K x 2 ms by default);
* the servo setpoint moves linearly from waypoint k to k + 1 within the segment: physics
  step j of K commands the point at fraction j/K, the reference at the start of the step,
  where the servo force is evaluated (a (j + 1)/K schedule leads by one 2 ms step, 0.5 mm
  at 0.25 m/s), plus a velocity lead ``((kv + b)/kp) * qdot_ref`` with qdot_ref the
  segment's constant velocity. A position servo gives ``kp (u - q) - kv qdot - b qdot``
  (b the joint damping), so with the lead that is ``kp (q_ref - q) + kv (qdot_ref -
  qdot)`` plus a viscous-friction feed-forward: tracking without the lag a plain position
  command has. ``kv/kp`` alone (DESIGN 7) would leave a lag of ``b qdot / kp``;
* the arm starts on the first waypoint with the first segment's velocity, so it does not
  lag at t = 0;
* the pen tip at waypoint k is read from ``site_xpos`` after the first physics step of
  segment k: ``mjx.step`` computes the kinematics of the state it starts from before it
  integrates, so right after a step ``site_xpos`` holds the tip of the previous state.
  One extra held segment after the last waypoint supplies the last tip (its steps count
  in no peak or limit). No separate ``mjx.kinematics`` is traced: it was ~1/3 of the
  replay's trace and XLA compile (a CPU runs the replay 7-14 % slower this way).

Per task it reports the tracking error of the executed pen tip against the commanded
path (the FK of the commanded waypoints, compared at the waypoint times), peak joint
speeds and actuator forces, and feasibility flags, all computed in JAX:

* ``nan``: the input (or the simulation) is not finite. Such a task is replaced by a
  resting pose before simulating, so it cannot poison its batch; its metrics are NaN.
* ``out_of_limits``: a commanded waypoint or an executed joint (any physics step) lies
  outside the joint limits. The MJCF has no limit constraints (they cost ~4x in MJX), so
  this check is the only one.
* ``discontinuous``: some segment asks a joint for more than ``max_joint_speed``, i.e. a
  waypoint jump the arm cannot follow in one segment.
* ``force_saturated`` (informative, not part of ``ok``): some actuator hit its limit.

Shapes: B tasks per batch, N tasks in all, T waypoints, J = 4 joints; m, rad, N, N m.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import pathlib
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from absl import logging
from flax import struct
from mujoco import mjx

from dvae_jax import robot as robot_lib
from dvae_jax.errors import ConfigError

REPO_ROOT = pathlib.Path(__file__).resolve().parents[2]  # dvae_jax/replay/physics.py
SITE = "pen_tip"
_PAPER_ROBOT = robot_lib.Scara()
# The IK of the resting pose, jitted once per process (one compile, not one per array op
# of the IK, and not again for every replayer built).
_ik = jax.jit(robot_lib.ik, static_argnums=2)


@struct.dataclass
class ReplayParams:
    """Per-joint numbers the traced replay needs (arrays, so changing them never retraces).

    Attributes:
      lead: [J] velocity-lead gain (kv + damping)/kp, s (0 without lead).
      limits: [J, 2] joint limits (lo, hi).
      max_speed: [J] discontinuity threshold, rad/s or m/s.
      force_limit: [J] actuator force limits, N m or N.
      q_rest: [J] pose that replaces a non-finite task before simulating.
      dt: physics timestep, s.
    """

    lead: jax.Array
    limits: jax.Array
    max_speed: jax.Array
    force_limit: jax.Array
    q_rest: jax.Array
    dt: jax.Array


@dataclasses.dataclass(frozen=True)
class Replayer:
    """The arm built once: the C model (for rendering and the reference), its MJX copy."""

    mj_model: mujoco.MjModel
    mjx_model: mjx.Model
    data0: mjx.Data
    params: ReplayParams
    substeps: int
    site_id: int
    robot: robot_lib.Scara


@struct.dataclass
class ReplayResult:
    """Per-task outputs of a replay: [B] or [B, J]; paths [B, T, ...] only if asked for.

    ``mean_error``/``max_error`` (m) are over the T waypoints of a task; peak speed
    (rad/s, m/s) and force (N m, N) are over every physics step.
    """

    mean_error: jax.Array
    max_error: jax.Array
    peak_speed: jax.Array
    peak_force: jax.Array
    nan: jax.Array
    commanded_out_of_limits: jax.Array
    executed_out_of_limits: jax.Array
    out_of_limits: jax.Array
    discontinuous: jax.Array
    force_saturated: jax.Array
    ok: jax.Array
    tip: jax.Array | None = None  # [B, T, 3] executed pen tip at the waypoint times, m
    ref_tip: jax.Array | None = None  # [B, T, 3] FK of the commanded waypoints, m
    qpos: jax.Array | None = None  # [B, T, J] executed joints at the waypoint times


def load_mj_model(cfg) -> mujoco.MjModel:
    """The MJCF of ``cfg.model_path`` with ``cfg.timestep``, ``cfg.kp`` and ``cfg.kv`` set."""
    path = pathlib.Path(cfg.model_path)
    path = path if path.is_absolute() else REPO_ROOT / path
    if not path.is_file():
        raise ConfigError(f"config.replay.model_path: no MJCF file at {path}.")
    m = mujoco.MjModel.from_xml_path(str(path))
    names = tuple(m.joint(i).name for i in range(m.njnt))
    if names != robot_lib.JOINT_NAMES or m.nu != m.njnt:
        raise ConfigError(
            f"{path}: joints {names} must be {robot_lib.JOINT_NAMES}, one servo each."
        )
    for name, value in (("kp", cfg.kp), ("kv", cfg.kv), ("max_joint_speed", cfg.max_joint_speed)):
        if len(value) != m.nu:
            raise ConfigError(f"config.replay.{name} needs {m.nu} values, got {value}.")
    if cfg.substeps < 1 or cfg.timestep <= 0.0:
        raise ConfigError(f"config.replay: substeps {cfg.substeps} >= 1, timestep > 0 needed.")
    m.opt.timestep = cfg.timestep
    kp, kv = np.asarray(cfg.kp, float), np.asarray(cfg.kv, float)
    # Position servo: force = gain * ctrl + bias1 * q + bias2 * qdot = kp (ctrl - q) - kv qdot.
    m.actuator_gainprm[:, 0] = kp
    m.actuator_biasprm[:, 1] = -kp
    m.actuator_biasprm[:, 2] = -kv
    return m


def build_replayer(cfg, robot: robot_lib.Scara = _PAPER_ROBOT) -> Replayer:
    """Builds the MuJoCo model and its MJX copy, once, from ``config.replay``."""
    m = load_mj_model(cfg)
    mx = mjx.put_model(m, impl="jax")
    dof = m.actuator_trnid[:, 0]  # actuator i drives joint dof[i]; one dof per joint here
    kp, kv = m.actuator_gainprm[:, 0], -m.actuator_biasprm[:, 2]
    lead = (kv + m.dof_damping[dof]) / kp if cfg.velocity_lead else np.zeros(m.nu)
    # Resting pose for sanitised tasks: the canvas centre, mid-way in every joint's range.
    q_rest, _ = _ik(jnp.array([0.6, 0.0, -0.1]), 0.0, robot)
    f32 = jnp.float32
    params = ReplayParams(
        lead=jnp.asarray(lead, f32),
        limits=robot.limits_array(f32),
        max_speed=jnp.asarray(cfg.max_joint_speed, f32),
        force_limit=jnp.asarray(m.actuator_forcerange[:, 1], f32),
        q_rest=jnp.asarray(q_rest, f32),
        dt=jnp.asarray(m.opt.timestep, f32),
    )
    return Replayer(
        mj_model=m,
        mjx_model=mx,
        data0=mjx.make_data(mx, impl="jax"),
        params=params,
        substeps=int(cfg.substeps),
        site_id=mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, SITE),
        robot=robot,
    )


def _replay_one(mx, d0, p: ReplayParams, q_in, *, substeps, site_id, robot, return_paths):
    """One task: q_in [T, J] -> ReplayResult of scalars / [J] (paths [T, ...])."""
    finite = jnp.all(jnp.isfinite(q_in))
    q = jnp.where(finite, q_in, p.q_rest)
    vel = jnp.diff(q, axis=0) / (substeps * p.dt)  # [T-1, J] segment velocities
    d = d0.replace(qpos=q[0], qvel=vel[0], ctrl=q[0] + p.lead * vel[0])
    fracs = jnp.arange(substeps, dtype=q.dtype) / substeps
    stats0 = (jnp.zeros_like(q[0]), jnp.zeros_like(q[0]), q[0], q[0])
    # T segments: the T - 1 of the path, then one holding the last waypoint, whose first
    # step reads the last tip; its steps are left out of the peaks and limits.
    seg_q0 = q
    seg_q1 = jnp.concatenate([q[1:], q[-1:]])
    seg_v = jnp.concatenate([vel, jnp.zeros_like(vel[:1])])
    counts = jnp.arange(q.shape[0]) < q.shape[0] - 1

    def substep(carry, frac, q0, q1, v):
        d, (speed, force, lo, hi) = carry
        d = mjx.step(mx, d.replace(ctrl=q0 + frac * (q1 - q0) + p.lead * v))
        stats = (
            jnp.maximum(speed, jnp.abs(d.qvel)),
            jnp.maximum(force, jnp.abs(d.actuator_force)),
            jnp.minimum(lo, d.qpos),
            jnp.maximum(hi, d.qpos),
        )
        return (d, stats), d.site_xpos[site_id]

    def segment(carry, seg):
        q0, q1, v, count = seg
        d, stats = carry
        qpos_k = d.qpos  # the executed joints at waypoint k
        step = functools.partial(substep, q0=q0, q1=q1, v=v)
        (d, seg_stats), tips = jax.lax.scan(step, (d, stats), fracs)
        stats = jax.tree.map(lambda a, b: jnp.where(count, a, b), seg_stats, stats)
        return (d, stats), (tips[0], qpos_k)  # tips[0]: the tip at qpos_k

    (_, (speed, force, lo, hi)), (tip, qpos) = jax.lax.scan(
        segment, (d, stats0), (seg_q0, seg_q1, seg_v, counts)
    )
    ref_tip = robot_lib.fk(q, robot)
    err = jnp.linalg.norm(tip - ref_tip, axis=-1)  # [T]
    sim_finite = jnp.all(jnp.isfinite(tip)) & jnp.all(jnp.isfinite(force))
    nan = ~(finite & sim_finite)
    lim = p.limits
    cmd_oob = finite & jnp.any(~robot_lib.within_limits(q, robot))
    exe_oob = finite & (jnp.any(lo < lim[:, 0]) | jnp.any(hi > lim[:, 1]))
    disc = finite & jnp.any(jnp.abs(vel) > p.max_speed)
    nan_if = functools.partial(jnp.where, nan, jnp.nan)
    return ReplayResult(
        mean_error=nan_if(jnp.mean(err)),
        max_error=nan_if(jnp.max(err)),
        peak_speed=nan_if(speed),
        peak_force=nan_if(force),
        nan=nan,
        commanded_out_of_limits=cmd_oob,
        executed_out_of_limits=exe_oob,
        out_of_limits=cmd_oob | exe_oob,
        discontinuous=disc,
        force_saturated=~nan & jnp.any(force >= p.force_limit * (1.0 - 1e-6)),
        ok=~nan & ~(cmd_oob | exe_oob) & ~disc,
        tip=nan_if(tip) if return_paths else None,
        ref_tip=jnp.where(finite, ref_tip, jnp.nan) if return_paths else None,
        qpos=nan_if(qpos) if return_paths else None,
    )


@functools.partial(jax.jit, static_argnames=("substeps", "site_id", "robot", "return_paths"))
def _replay_batch(mx, d0, params, joints, *, substeps, site_id, robot, return_paths):
    one = functools.partial(
        _replay_one, substeps=substeps, site_id=site_id, robot=robot, return_paths=return_paths
    )
    return jax.vmap(one, in_axes=(None, None, None, 0))(mx, d0, params, joints)


def replay_batch(rp: Replayer, joints, return_paths: bool = False) -> ReplayResult:
    """Replays a batch in one jitted call: joints [B, T, J] (rad, m) -> ReplayResult [B...].

    Compiles once per (B, T) and ``return_paths``; see :func:`replay_tasks` for large N.
    """
    joints = jnp.asarray(joints, jnp.float32)
    if joints.ndim != 3 or joints.shape[-1] != robot_lib.NUM_JOINTS or joints.shape[1] < 2:
        raise ValueError(f"joints must be [B, T>=2, {robot_lib.NUM_JOINTS}], got {joints.shape}.")
    return _replay_batch(
        rp.mjx_model,
        rp.data0,
        rp.params,
        joints,
        substeps=rp.substeps,
        site_id=rp.site_id,
        robot=rp.robot,
        return_paths=return_paths,
    )


def batch_length(num_tasks: int, chunk_size: int) -> int:
    """Tasks per jitted call of :func:`replay_tasks` (its compiled batch shape)."""
    return max(1, min(int(chunk_size), num_tasks))


def replay_tasks(
    rp: Replayer, joints, chunk_size: int, return_paths: bool = False, log_every_s: float = 10.0
) -> dict[str, np.ndarray]:
    """Replays N tasks in fixed-size chunks with bounded memory and a progress log.

    Args:
      rp: from :func:`build_replayer`.
      joints: [N, T, J] denormalised trajectories (rad, m), NumPy or JAX.
      chunk_size: tasks per jitted call; the last chunk is padded (one compile in all).
      return_paths: also keep ``tip``, ``ref_tip``, ``qpos`` ([N, T, ...]) on the host.

    Returns:
      The fields of :class:`ReplayResult` as NumPy arrays with leading axis N.
    """
    n, t = joints.shape[0], joints.shape[1]
    if n == 0:
        raise ValueError("replay_tasks: no tasks.")
    chunk_size = batch_length(n, chunk_size)
    num_chunks = math.ceil(n / chunk_size)
    steps_per_task = (t - 1) * rp.substeps
    parts, pending = [], None
    start = last_log = time.perf_counter()
    first_done = None

    def collect(item):
        nonlocal last_log, first_done
        res, size = item
        parts.append(jax.tree.map(lambda x: np.asarray(x)[:size], jax.device_get(res)))
        done, now = sum(p.ok.shape[0] for p in parts), time.perf_counter()
        if first_done is None:  # the first chunk includes compilation: time the rest
            first_done = (done, now)
        if now - last_log >= log_every_s or done == n:
            last_log = now
            rate_done, rate_t = (
                (done - first_done[0], now - first_done[1])
                if done > first_done[0]
                else (done, now - start)
            )
            rate = rate_done / max(rate_t, 1e-9)
            logging.info(
                "replay: %d/%d tasks (%.1f%%), %.3g tasks/s, %.3g physics steps/s%s, ETA %.0f s",
                done,
                n,
                100.0 * done / n,
                rate,
                rate * steps_per_task,
                "" if done > first_done[0] else " (with compile)",
                (n - done) / max(rate, 1e-9),
            )

    xp = jnp if isinstance(joints, jax.Array) else np  # device data stays on the device
    for c in range(num_chunks):
        chunk = joints[c * chunk_size : (c + 1) * chunk_size].astype(np.float32)
        size = chunk.shape[0]
        if size < chunk_size:  # pad with copies of the chunk's first task: no recompile
            chunk = xp.concatenate([chunk, xp.repeat(chunk[:1], chunk_size - size, 0)])
        res = replay_batch(rp, chunk, return_paths)  # dispatched asynchronously
        if pending is not None:
            collect(pending)  # copy out the previous chunk while this one runs
        pending = (res, size)
    collect(pending)
    out = {}
    for field in dataclasses.fields(ReplayResult):
        values = [getattr(p, field.name) for p in parts]
        if values[0] is not None:
            out[field.name] = np.concatenate(values)
    return out


def control_schedule(rp: Replayer, joints) -> tuple[np.ndarray, np.ndarray]:
    """The servo commands of the replay as a plain schedule, in float64 NumPy.

    A second statement of the controller (for C MuJoCo and the benchmark baseline):
    joints [B, T, J] -> (ctrl [B, (T - 1) K, J], initial qvel [B, J]).
    """
    q = np.asarray(joints, np.float64)
    k, dt = rp.substeps, float(rp.mj_model.opt.timestep)
    lead = np.asarray(rp.params.lead, np.float64)
    vel = (q[:, 1:] - q[:, :-1]) / (k * dt)  # [B, T-1, J]
    frac = (np.arange(k) / k)[None, None, :, None]
    ctrl = q[:, :-1, None] + frac * (q[:, 1:, None] - q[:, :-1, None]) + (lead * vel)[:, :, None]
    return ctrl.reshape(q.shape[0], -1, q.shape[-1]), vel[:, 0]


def replay_reference_c(rp: Replayer, joints, nthread: int | None = None):
    """The same replay stepped by C MuJoCo (float64) through ``mujoco.rollout``.

    Args:
      joints: [B, T, J] finite trajectories (rad, m).
      nthread: rollout threads (default: all cores).

    Returns:
      (qpos [B, T, J] at the waypoint times, seconds spent in the rollout).
    """
    from mujoco import rollout

    m = rp.mj_model
    q = np.asarray(joints, np.float64)
    ctrl, qvel0 = control_schedule(rp, q)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    data = mujoco.MjData(m)
    state0 = np.empty((q.shape[0], mujoco.mj_stateSize(m, spec)))
    for b in range(q.shape[0]):
        mujoco.mj_resetData(m, data)
        data.qpos[:], data.qvel[:] = q[b, 0], qvel0[b]
        mujoco.mj_getState(m, data, state0[b], spec)
    nthread = nthread or max(1, len(__import__("os").sched_getaffinity(0)))
    datas = [mujoco.MjData(m) for _ in range(nthread)]
    start = time.perf_counter()
    state, _ = rollout.rollout(m, datas, state0, ctrl)
    elapsed = time.perf_counter() - start
    # FULLPHYSICS starts (time, qpos, qvel, ...); state[:, i] is the state after step i + 1.
    qpos = state[:, rp.substeps - 1 :: rp.substeps, 1 : 1 + m.nq]
    return np.concatenate([q[:, :1], qpos], axis=1), elapsed
