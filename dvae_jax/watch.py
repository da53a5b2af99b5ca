"""What the training loop checks between chunks: the divergence stop and the MIG probe.

Divergence (:func:`check_finite`): a chunk's host losses [steps, M] stop the run at the
first loss that is non-finite or above ``config.divergence_factor`` times its model's
running level (:func:`loss_levels`, from the last logged rows of metrics.jsonl). That
chunk's state is not saved; the last good checkpoint stays.

MIG probe (:func:`mig_probe`, ``config.mig_every_epochs``): MIG of every model on the
encoder means of one fixed random subset of the full grid, the same subset for every
model and every epoch, drawn from fold_in(key(config.seed), MIG_TAG).
"""

from __future__ import annotations

import functools

import jax
import numpy as np

from dvae_jax import metrics as metrics_lib
from dvae_jax import model_grid, models
from dvae_jax.errors import TrainingDiverged

MIG_TAG = 0xFFFF_FFFD  # folded into the base key: the fixed MIG subset of the grid


@functools.partial(jax.jit, static_argnums=0)
def _encode_mean(model: models.VAE, params, x):
    return model.apply({"params": params}, x, method=models.VAE.encode)[0]


def mig_probe(config, dataset, model):
    """``params [M, ...] -> MIG [M]``: the encoder mean on a fixed random subset of the
    full grid (the same subset for every model and every epoch)."""
    n = dataset.joints.shape[0]
    key = jax.random.fold_in(jax.random.key(int(config.seed)), MIG_TAG)
    pick = jax.random.choice(key, n, (min(int(config.mig_num_samples), n),), replace=False)
    x, factors = dataset.joints[pick], np.asarray(dataset.factors[pick])

    def probe(params):
        num_models = jax.tree.leaves(params)[0].shape[0]
        one = [jax.tree.map(lambda a, m=m: a[m], params) for m in range(num_models)]
        codes = [_encode_mean(model, p, x) for p in one]  # all dispatched, then read once
        return np.asarray([metrics_lib.mig(c, factors) for c in jax.device_get(codes)])

    return probe


RECENT_ROWS = 10  # logged losses per model that set its running level (check_finite)


def check_finite(
    loss, start: int, table: list[dict], spe: int, level=None, factor: float = np.inf
) -> None:
    """Stops the run at the first step where a model's loss is non-finite or diverged.

    Diverged: |loss| > factor * level, level = the model's running loss level (the median
    |loss| of its last RECENT_ROWS logged rows, at least 1 nat, :func:`loss_levels`): a
    jump by orders of magnitude that no healthy step makes (a diverging optimiser, or a
    state restored as garbage), while the losses are still finite.

    Args:
      loss: [steps, M] host losses of a chunk, the first at step ``start``.
      table: the models table. spe: steps per epoch.
      level: [M] running levels (NaN where a model has none yet), or None.
      factor: ``config.divergence_factor``.

    Raises:
      TrainingDiverged (a FloatingPointError) naming the step, the models and the values.
    """
    loss = np.asarray(loss)
    bad = ~np.isfinite(loss)  # [steps, M]
    limit = None
    if level is not None:
        limit = factor * np.asarray(level, np.float64)  # NaN level: no limit yet
        with np.errstate(invalid="ignore"):
            bad |= np.abs(loss) > np.where(np.isnan(limit), np.inf, limit)
    if not bad.any():
        return
    k = int(np.flatnonzero(bad.any(axis=1))[0])
    step = start + k
    parts = []
    for m in np.flatnonzero(bad[k]):
        what = f"model {m} ({model_grid.describe_model(table[m])}): loss {loss[k, m]:.4g}"
        if np.isfinite(loss[k, m]):
            what += f" > {factor:g} x its running level {level[m]:.4g}"
        parts.append(what)
    kind = "Non-finite" if not np.isfinite(loss[k][bad[k]]).all() else "Diverged"
    raise TrainingDiverged(
        f"{kind} loss at step {step} (epoch {step // spe}) for {'; '.join(parts)}. Training "
        "stopped; that state was not saved, the last good checkpoint is kept. Lower "
        "learning_rate, or raise divergence_factor if such a jump is expected."
    )


def loss_levels(rows: list[dict], num_models: int) -> np.ndarray:
    """[M] running loss level: per model, the median |loss| of its last RECENT_ROWS rows
    (metrics.jsonl rows: {"model", "loss"}), at least 1 nat; NaN without rows."""
    out = np.full(num_models, np.nan)
    for m in range(num_models):
        recent = [abs(r["loss"]) for r in rows if r["model"] == m and np.isfinite(r["loss"])]
        if recent:
            out[m] = max(float(np.median(recent[-RECENT_ROWS:])), 1.0)
    return out
