"""Config checks: :func:`validate_config` names every bad field of a config at once,
before anything is built or compiled (train.train calls it first)."""

from __future__ import annotations

import math

import numpy as np

from dvae_jax import data, factor_grid, models, objectives, sharding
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
    need(
        config.sharding in sharding.MODES,
        f"sharding = {config.sharding!r} not in {sharding.MODES}",
    )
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
    except ValueError as e:
        problems.append(str(e))
        train_idx = test_idx = None
    if problems:
        raise ConfigError("Bad config: " + "; ".join(problems) + ".")
    return train_idx, test_idx
