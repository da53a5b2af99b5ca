"""Config checks, all in one place: each names every bad field of its part of a config at
once, before anything is built or compiled.

- :func:`validate_config`: the run (objective via objectives.REGISTRY, model, data,
  sharding); train.train calls it first.
- :func:`check_eval_config`: ``config.eval`` (evaluate.evaluate_models calls it).
- :func:`check_replay_config`: ``config.replay`` fields that need no MJCF file
  (replay/report.py and the evaluation's replays call it;
  replay.physics.load_mj_model adds the checks against the file it loads).
- :func:`check_workdir`: ``--workdir`` for a mode, before anything is created (main.py).
"""

from __future__ import annotations

import math
import os

import numpy as np

from dvae_jax import data, factor_grid, models, objectives, sharding
from dvae_jax import robot as robot_lib
from dvae_jax.errors import ConfigError

_AT_LEAST_ONE = (
    "num_seeds batch_size num_epochs steps_per_chunk keep log_every_chunks "
    "checkpoint_every_chunks mig_num_samples"
).split()


def validate_config(config) -> tuple[np.ndarray, np.ndarray]:
    """Raises ConfigError listing every bad field; nothing is built or compiled.

    Returns:
      (train_idx, test_idx) of data.split_indices, as checked against the batch size.
    """
    problems = []

    def need(ok, msg):
        if not ok:
            problems.append(msg)

    # The objective, its swept values (betas, gammas, ...) and its fixed hyperparameters.
    problems.extend(objectives.config_problems(config))
    for name in _AT_LEAST_ONE:
        need(int(config[name]) >= 1, f"{name} = {config[name]} must be >= 1")
    need(int(config.mig_every_epochs) >= 0, "mig_every_epochs must be >= 0 (0 = never)")
    need(int(config.scan_unroll) >= 0, "scan_unroll must be >= 0 (0 = by the batch gather)")
    need(
        config.sharding in sharding.MODES,
        f"sharding = {config.sharding!r} not in {sharding.MODES}",
    )
    need(
        config.batch_gather in ("auto", "step", "chunk"),
        f"batch_gather = {config.batch_gather!r}: choose auto, step or chunk",
    )
    entry = objectives.REGISTRY.get(config.objective)
    need(
        not (config.batch_gather == "chunk" and entry and entry.input_kind == "pairs"),
        f'batch_gather = "chunk": objective {config.objective!r} draws its pairs per step; '
        'use batch_gather = "step"',
    )
    factor = float(config.divergence_factor)
    need(factor > 1.0, f"divergence_factor = {factor} must be > 1 (inf: never stop)")
    for name in ("rec_sigma", "learning_rate"):
        v = float(config[name])
        need(math.isfinite(v) and v > 0.0, f"{name} = {v} must be finite, > 0")
    for name in ("latent_dim", "hidden_dim"):
        need(int(config.model[name]) >= 1, f"model.{name} = {config.model[name]} must be >= 1")
    try:
        models.from_config(config)
    except ConfigError as e:
        problems.append(str(e))
    try:
        grid = factor_grid.TaskGrid.from_config(config.data)
        train_idx, test_idx = data.split_indices(
            grid.num_tasks, config.data.test_fraction, config.data.split_seed
        )
        need(
            len(train_idx) >= int(config.batch_size),
            f"batch_size = {config.batch_size} "
            f"exceeds the {len(train_idx)} tasks of the train split",
        )
        # The evaluation after training (Table 3, ISO 9283) runs on the test split.
        need(
            len(test_idx) >= 1,
            f"data.test_fraction = {config.data.test_fraction} leaves no test task of "
            f"{grid.num_tasks} (the evaluation needs >= 1)",
        )
        problems.extend(canvas_problems(grid))
    except ValueError as e:
        problems.append(str(e))
        train_idx = test_idx = None
    if problems:
        raise ConfigError("Bad config: " + "; ".join(problems) + ".")
    return train_idx, test_idx


def check_eval_config(ev, num_test: int) -> None:
    """Raises ConfigError naming every ``config.eval`` field that cannot work.

    Args:
      ev: ``config.eval``. num_test: the number of tasks in the test split.
    """
    problems = []
    if num_test < 1:
        problems.append("the test split is empty (config.data.test_fraction = 0?)")
    if ev.num_decodings < 2:
        problems.append(f"num_decodings = {ev.num_decodings}: ISO 9283 repeatability needs >= 2")
    if ev.decode_batch < 1 or ev.traversal_steps < 1:
        problems.append("decode_batch and traversal_steps must be >= 1")
    if ev.iso_executed and ev.iso_executed_tasks < 1:
        problems.append("iso_executed_tasks must be >= 1 (or iso_executed = False)")
    if ev.metrics_backend not in ("auto", "device", "host"):
        problems.append(f"metrics_backend {ev.metrics_backend!r}: choose auto, device or host")
    if ev.device_suite_workers < 0:
        problems.append(f"device_suite_workers = {ev.device_suite_workers}: 0 (auto) or n >= 1")
    if ev.task_space_tasks < 0:
        problems.append(f"task_space_tasks = {ev.task_space_tasks} must be >= 0 (0 = off)")
    if ev.ring_traversal_steps < 3:
        problems.append(f"ring_traversal_steps = {ev.ring_traversal_steps} must be >= 3")
    if any(int(m) < 0 for m in ev.figure_models):
        problems.append(f"figure_models {tuple(ev.figure_models)}: model indices are >= 0")
    num_factors = len(factor_grid.FACTOR_NAMES)
    if len(ev.traversal_range) != 2 or len(ev.traversal_factors) != num_factors:
        problems.append(
            f"traversal_range needs (lo, hi); traversal_factors {num_factors} factor classes"
        )
    if problems:
        raise ConfigError("Bad config.eval: " + "; ".join(problems) + ".")


def check_replay_config(cfg) -> None:
    """Raises ConfigError naming every bad ``config.replay`` field that can be seen
    without its MJCF file (replay.physics.load_mj_model checks the rest against it)."""
    problems = []
    for name in ("kp", "kv", "max_joint_speed"):
        if len(cfg[name]) != robot_lib.NUM_JOINTS:
            problems.append(f"{name} needs {robot_lib.NUM_JOINTS} values, got {cfg[name]}")
    if cfg.substeps < 1 or cfg.timestep <= 0.0:
        problems.append(f"substeps {cfg.substeps} >= 1, timestep > 0 needed")
    if problems:
        raise ConfigError("Bad config.replay: " + "; ".join(problems) + ".")


def canvas_problems(grid: factor_grid.TaskGrid) -> list[str]:
    """Tasks whose path leaves the drawable square |x|, |y| <= canvas_half_width.

    An error rather than a warning: such tasks are drawn off the canvas (and the shape
    classes no longer mean the same drawing), which no later step can repair. Exact over
    the grid: the extent of each (shape, scale, orientation) outline [S, C, O] plus each
    position.

    Returns:
      [] or one message with the number of such tasks and how far the worst one is off
      (canvas units).
    """
    _, scales, angles, pos, _ = grid.value_tables()
    theta = np.deg2rad(angles)
    c, s = np.cos(theta), np.sin(theta)
    pts = grid.outlines()  # [S, T, 2] at scale 1
    x = c[None, :, None] * pts[:, None, :, 0] - s[None, :, None] * pts[:, None, :, 1]
    y = s[None, :, None] * pts[:, None, :, 0] + c[None, :, None] * pts[:, None, :, 1]
    half = grid.canvas_half_width
    over_x, over_y = _over(x, scales, pos, half), _over(y, scales, pos, half)  # [S, C, O, P]
    tol = 1e-9 * max(half, 1.0)  # outline vertices on the edge are on the canvas
    # A task (s, c, o, i, j) is off if x at position i or y at position j reaches past.
    nx, ny, n = (over_x > tol).sum(axis=-1), (over_y > tol).sum(axis=-1), len(pos)
    num_off = int((n * n - (n - nx) * (n - ny)).sum())
    worst = float(max(over_x.max(), over_y.max()))
    if num_off == 0:
        return []
    return [
        f"{num_off} of {grid.num_tasks} tasks leave the drawable canvas "
        f"(|x|, |y| <= canvas_half_width = {half:g}) by up to {worst:.4g} canvas units: "
        f"lower data.position_range ({grid.position_range:g}), data.scales or "
        f"data.shape_radius, or raise data.canvas_half_width"
    ]


def _over(xy, scales, pos, half):
    """[S, C, O, P] how far the outlines [S, O, T] (one axis), scaled [C] and moved to
    each position [P], reach past +-half (negative: inside)."""
    hi = scales[None, :, None, None] * xy.max(axis=-1)[:, None, :, None] + pos
    lo = scales[None, :, None, None] * xy.min(axis=-1)[:, None, :, None] + pos
    return np.maximum(hi - half, -half - lo)


def check_workdir(mode: str, workdir: str) -> None:
    """Raises ConfigError if ``--workdir`` cannot serve ``mode``; creates nothing.

    evaluate needs a trained workdir (its checkpoints folder), replay an existing one
    (a folder in the way, a typo, would otherwise be created); train and dataset need a
    folder that is, or can be created as, a writable directory.
    """
    path = os.path.abspath(workdir)
    if mode == "evaluate" and not os.path.isdir(os.path.join(path, "checkpoints")):
        raise ConfigError(
            f"--workdir={workdir} has no checkpoints folder (is it the workdir of a trained "
            "run?): train first with --mode=train, or fix the path."
        )
    if mode == "replay" and not os.path.isdir(path):
        raise ConfigError(
            f"--workdir={workdir} does not exist: create it (mkdir) to replay dataset tasks "
            "only, or give the workdir of a trained run to replay its models too."
        )
    probe = path
    while not os.path.exists(probe):  # the nearest part of the path that exists
        probe = os.path.dirname(probe)
    if not os.path.isdir(probe):
        raise ConfigError(
            f"--workdir={workdir} cannot be a folder: {probe} is a file. Remove that file "
            "or choose another --workdir."
        )
    if not os.access(probe, os.W_OK | os.X_OK):
        what = "write in" if probe == path else "create folders in"
        raise ConfigError(
            f"--workdir={workdir}: no permission to {what} {probe}. Choose a --workdir "
            "where you can write."
        )
