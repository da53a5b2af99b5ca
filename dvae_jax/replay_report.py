"""Physical validation report: which dataset tasks to replay, summaries, ``--mode=replay``.

The physics is in :mod:`dvae_jax.replay`; this module chooses tasks, aggregates the
per-task results per shape and writes ``replay.json`` and the paths figure. The summary
of one shape (or of all tasks) holds:

* ``mean_error_m``: mean over tasks of each task's mean tracking error (m), i.e. the
  distance between the executed pen tip and the FK of the commanded waypoint, at the
  waypoint times; ``max_error_m``: the worst waypoint of any task; ``mean_max_error_m``:
  the mean over tasks of each task's worst waypoint (corner rounding shows here).
  Errors are over the tasks that are not NaN-flagged; None where there are none.
* ``peak_joint_speed`` (rad/s, rad/s, m/s, rad/s), ``peak_force`` (N m, N m, N, N m):
  maxima over tasks and physics steps, per joint.
* ``num_nan``, ``num_out_of_limits``, ``num_discontinuous`` (a task may be counted in
  more than one), ``num_force_saturated`` (informative), ``num_ok`` (none of the three
  failures); ``status``: the same tasks counted once each (NaN, else out of limits, else
  discontinuous, else ok), summing to ``num_tasks``.

Given a trained workdir, ``--mode=replay`` adds a ``models`` section: every model's
decoded test tasks and latent traversals (:mod:`dvae_jax.replay_models`).
"""

from __future__ import annotations

import json
import pathlib
import time

import jax
import numpy as np
from absl import logging

from dvae_jax import factor_grid
from dvae_jax import report as report_lib
from dvae_jax import robot as robot_lib
from dvae_jax.replay import Replayer, build_replayer, replay_tasks


def spread_indices(factor_sizes, num_tasks: int) -> np.ndarray:
    """Deterministic tasks spread evenly over a row-major factor grid: -> [num_tasks] int.

    The first factor (the shape) cycles exactly, so every shape gets the same count (up to
    one), and each run of S consecutive tasks shares the other factors across the S shapes
    (paired comparisons). Each other factor k follows the Kronecker sequence
    ``frac(0.5 + n sqrt(p_k))`` (p_k = 2, 3, 5, 7, ...: badly approximable, independent
    irrationals), so any prefix covers every scale, orientation and position near-evenly.
    ``num_tasks`` of 0, or at least the grid size, gives every task.
    """
    sizes = np.asarray(factor_sizes, np.int64)
    total = int(np.prod(sizes))
    if num_tasks <= 0 or num_tasks >= total:
        return np.arange(total)
    primes = [2, 3, 5, 7, 11, 13, 17, 19, 23, 29, 31, 37][: len(sizes) - 1]
    alpha = np.mod(np.sqrt(np.asarray(primes, np.float64)), 1.0)
    i = np.arange(num_tasks)
    frac = np.mod(0.5 + np.outer(i // sizes[0], alpha), 1.0)  # [num_tasks, K-1]
    factors = np.concatenate([(i % sizes[0])[:, None], (frac * sizes[1:]).astype(np.int64)], 1)
    return np.ravel_multi_index(tuple(factors.T), tuple(sizes))


def group_stats(res: dict[str, np.ndarray], mask: np.ndarray) -> dict:
    """Aggregates of the tasks in ``mask``: errors over the finite ones, flag counts.

    ``status`` counts each task once, by the first check it fails in the order NaN, out
    of limits, discontinuous (else ok), so its four counts sum to ``num_tasks``.
    """
    finite = mask & ~res["nan"]
    oob = mask & ~res["nan"] & res["out_of_limits"]
    disc = mask & ~res["nan"] & ~res["out_of_limits"] & res["discontinuous"]

    def agg(fn, x):
        return float(fn(x[finite])) if finite.any() else None

    return {
        "num_tasks": int(mask.sum()),
        "mean_error_m": agg(np.mean, res["mean_error"]),  # mean over tasks of the task mean
        "max_error_m": agg(np.max, res["max_error"]),  # worst waypoint of any task
        "mean_max_error_m": agg(np.mean, res["max_error"]),  # typical worst waypoint
        "peak_joint_speed": (
            np.max(res["peak_speed"][finite], 0).tolist() if finite.any() else None
        ),  # rad/s, rad/s, m/s, rad/s
        "peak_force": np.max(res["peak_force"][finite], 0).tolist() if finite.any() else None,
        "num_nan": int((mask & res["nan"]).sum()),
        "num_out_of_limits": int((mask & res["out_of_limits"]).sum()),
        "num_discontinuous": int((mask & res["discontinuous"]).sum()),
        "num_force_saturated": int((mask & res["force_saturated"]).sum()),
        "num_ok": int((mask & res["ok"]).sum()),
        "status": {
            "nan": int((mask & res["nan"]).sum()),
            "out_of_limits": int(oob.sum()),
            "discontinuous": int(disc.sum()),
            "ok": int((mask & res["ok"]).sum()),
        },
    }


def summarize(res: dict[str, np.ndarray], shape_ids=None, shape_names=()) -> dict:
    """JSON-ready summary of :func:`replay_tasks` output, overall and per shape."""
    n = res["ok"].shape[0]
    out = {"num_tasks": int(n), "all": group_stats(res, np.ones(n, bool))}
    if shape_ids is not None:
        shape_ids = np.asarray(shape_ids)
        out["by_shape"] = {
            name: group_stats(res, shape_ids == s) for s, name in enumerate(shape_names)
        }
    return out


def replay_summary(joints, factors, rp: Replayer, *, shape_names, chunk_size: int = 8192) -> dict:
    """Replays tasks and summarises them: the call for dataset, decoded or traversal tasks.

    Args:
      joints: [N, T, J] denormalised trajectories (rad, m): pass decoder outputs through
        ``robot.denormalize`` first.
      factors: [N, K] int factor classes with the shape first, or None (no ``by_shape``).
      rp: from :func:`build_replayer`.
      shape_names: names of the shape classes, in factor order.
    """
    res = replay_tasks(rp, joints, chunk_size)
    return summarize(res, None if factors is None else np.asarray(factors)[:, 0], shape_names)


def is_trained_workdir(workdir: str) -> bool:
    """Whether ``workdir`` holds checkpoints (then the replay covers the models too)."""
    return (pathlib.Path(workdir) / "checkpoints").is_dir()


def _first_per_shape(shape_ids, num_shapes: int, per_shape: int) -> np.ndarray:
    """Positions of the first ``per_shape`` tasks of each shape, shape by shape."""
    shape_ids = np.asarray(shape_ids)
    return np.concatenate(
        [np.flatnonzero(shape_ids == s)[:per_shape] for s in range(num_shapes)]
    ).astype(np.int64)


def run_replay_mode(config, workdir: str) -> dict:
    """``--mode=replay``: replays dataset tasks (and trained models), writes replay.json.

    Dataset tasks: all, or ``config.replay.num_tasks`` spread over the factors
    (:func:`spread_indices`), in chunks of ``config.replay.chunk_size``: the top-level
    ``num_tasks``, ``all`` and ``by_shape`` of ``workdir/replay.json`` (:func:`summarize`),
    plus ``settings``. Given a trained workdir (``workdir/checkpoints`` exists), also every
    model's decoded test tasks and latent traversals, under ``models``
    (:func:`replay_models.replay_trained_models`).

    Figures: ``figures/replay_paths.png`` (commanded vs executed pen paths of dataset
    tasks), per figure model ``figures/replay_decoded_<model>.png`` (the same for decoded
    tasks; commanded = FK of the decoded joints), and with ``config.replay.render_gifs``
    one rendered ``figures/replay_<shape>.gif`` per shape.
    """
    from dvae_jax import data as data_lib
    from dvae_jax import render

    cfg = config.replay
    trained = None
    if is_trained_workdir(workdir):  # first, so a config that does not match fails early
        from dvae_jax import train

        trained = train.load_trained(config, workdir)
    robot = robot_lib.Scara.from_config(config.robot)
    rp = build_replayer(cfg, robot)
    sizes = factor_grid.factor_sizes(config.data)
    idx = spread_indices(sizes, cfg.num_tasks)
    logging.info("replay: building the dataset, replaying %d of %d tasks", idx.size, np.prod(sizes))
    ds = data_lib.build_dataset(config.data, robot)
    factors = np.asarray(ds.factors)[idx]
    joints = np.asarray(robot_lib.denormalize(ds.joints[idx], robot))
    start = time.perf_counter()
    res = replay_tasks(rp, joints, cfg.chunk_size)
    seconds = time.perf_counter() - start
    summary = summarize(res, factors[:, 0], tuple(config.data.shapes))
    segment_s = rp.substeps * float(rp.mj_model.opt.timestep)
    summary["settings"] = {
        "substeps": rp.substeps,
        "timestep_s": float(rp.mj_model.opt.timestep),
        "task_duration_s": segment_s * (joints.shape[1] - 1),
        "velocity_lead": bool(cfg.velocity_lead),
        "seconds_with_compile": seconds,
        "device": str(jax.devices()[0]),
    }
    # Paths figures: (file, joints [P, T, J], labels); replayed together below, one compile.
    pick = _first_per_shape(factors[:, 0], sizes[0], cfg.figure_tasks_per_shape)
    jobs = [("replay_paths.png", joints[pick], [config.data.shapes[s] for s in factors[pick, 0]])]
    if trained is not None:
        from dvae_jax import replay_models

        _, test_idx = data_lib.split_indices(
            int(ds.joints.shape[0]), config.data.test_fraction, config.data.split_seed
        )
        start = time.perf_counter()
        models, settings, model_jobs = replay_models.replay_trained_models(
            config, trained, rp, ds, test_idx
        )
        summary["models"] = models
        summary["settings"]["models"] = {
            **settings,
            "seconds_with_compile": time.perf_counter() - start,
        }
        jobs += model_jobs
    else:
        logging.info("replay: no %s/checkpoints: dataset tasks only", workdir)
    del ds
    work = pathlib.Path(workdir)
    (work / "figures").mkdir(parents=True, exist_ok=True)
    summary = report_lib.to_jsonable(summary)  # strict JSON: NaN -> null
    (work / "replay.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")

    # The figures' tasks again with their paths kept: one more compile, of the chunk size
    # the executed ISO 9283 pass of the evaluation uses too.
    stacked = np.concatenate([q for _, q, _ in jobs])
    paths = replay_tasks(rp, stacked, cfg.chunk_size, return_paths=True)
    offset = 0
    for name, q, labels in jobs:
        sl = slice(offset, offset + len(q))
        offset += len(q)
        render.plot_paths(
            paths["ref_tip"][sl],
            paths["tip"][sl],
            labels,
            paths["max_error"][sl],
            work / "figures" / name,
        )
    if cfg.render_gifs:  # one GIF per shape; needs a GL backend (MUJOCO_GL=egl or osmesa)
        for s, name in enumerate(config.data.shapes):
            task = np.flatnonzero(factors[:, 0] == s)[:1]
            try:
                gif = work / "figures" / f"replay_{name}.gif"
                render.render_replay(rp, joints[task[0]], gif, cfg.render_fps, cfg.render_size)
            except Exception as e:  # a missing GL context must not lose the run
                logging.warning("replay: no GIF for %s (%s: %s)", name, type(e).__name__, e)
    a = summary["all"]
    logging.info(
        "replay: %d tasks in %.1f s; mean error %.3g mm, max %.3g mm; %d ok, %d NaN, "
        "%d out of limits, %d discontinuous -> %s",
        idx.size,
        seconds,
        1e3 * (a["mean_error_m"] or np.nan),
        1e3 * (a["max_error_m"] or np.nan),
        a["num_ok"],
        a["num_nan"],
        a["num_out_of_limits"],
        a["num_discontinuous"],
        work / "replay.json",
    )
    for m in summary.get("models", []):
        d, tr = m["decoded"]["all"], m["traversals"]
        logging.info(
            "replay: model %d (beta=%g, seed %d): decoded %d/%d ok, mean error %.3g mm%s",
            m["index"],
            m["beta"],
            m["seed"],
            d["num_ok"],
            d["num_tasks"],
            1e3 * (d["mean_error_m"] or np.nan),
            "" if tr is None else f"; traversals {tr['all']['num_ok']}/{tr['all']['num_tasks']} ok",
        )
    return summary
