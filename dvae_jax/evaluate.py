"""The paper's evaluation (Table 3): reconstruction, ISO 9283, disentanglement, report.

For every trained model (the leading axis M of the stacked params):

* reconstruction on the deterministic test split: z = μ(x), decoded mean x̂;
  ``rec_loss`` = MSE of x̂ in normalised joint space (the paper's Rec_loss), joint error
  in physical units (rad for θ1, θ2, θ4, m for d3; max-abs and RMS over tasks and
  time) and pen-tip error by FK in m;
* ISO 9283 (``metrics.iso9283``) on n decodings per test task, z ~ q(z|x), attained =
  FK of the denormalised decoded joints, commanded = FK of the task's own joints;
* the disentanglement suite (``metrics.compute_all``) on the encoder mean of dataset rows
  found by index arithmetic on the full factor grid.

Decoding noise comes from ``fold_in(key, task_index)``, so every model sees the same ε
for the same task (common random numbers) and a score does not depend on chunking.
Everything runs in jitted chunks, vmapped over models, with ``decode_batch`` decoder rows
per model per chunk bounding memory. ``evaluate_workdir`` writes ``report.json`` and
``report.md`` (layout and the paper's numbers in ``report.py``) and Figures 5-9
(``figures.py``).
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from absl import logging

from dvae_jax import data
from dvae_jax import report as report_lib
from dvae_jax import robot as robot_lib
from dvae_jax.metrics import iso9283

DISENTANGLEMENT_KEYS = (
    "mig",
    "dci_disentanglement",
    "dci_completeness",
    "dci_informativeness",
    "jemmig",
    "beta_vae",
    "factor_vae",
    "sap",
    "modularity",
    "explicitness",
)


def model_fns(model):
    """(encode_fn, decode_fn) of a Linen VAE: (params, x [B,T,J]) -> (μ, log σ²) [B,L];
    (params, z [B,L]) -> x̂ [B,T,J], normalised."""
    enc = type(model).encode
    dec = type(model).decode

    def encode_fn(params, x):
        return model.apply({"params": params}, x, method=enc)

    def decode_fn(params, z):
        return model.apply({"params": params}, z, method=dec)

    return encode_fn, decode_fn


def select_tasks(test_idx, num: int, key) -> np.ndarray:
    """A seeded subset of ``num`` test indices (all when num <= 0), sorted: -> [N] int32."""
    test_idx = np.asarray(test_idx, np.int32)
    if num <= 0 or num >= len(test_idx):
        return test_idx
    pick = np.asarray(jax.random.permutation(key, len(test_idx)))[:num]
    return np.sort(test_idx[pick])


def reconstruction_task_stats(x, x_hat, robot: robot_lib.Scara):
    """Per-task reconstruction errors.

    Args:
      x, x_hat: [..., T, J] input and decoded joints, normalised to [-1, 1].

    Returns:
      dict of [...] arrays: ``mse`` (normalised), ``task_max``, ``task_sq`` (m, m²:
      max and mean square of the pen-tip distance over T), and [..., J] ``joint_max_abs``,
      ``joint_sq`` (rad or m, rad² or m²: over T).
    """
    err = x_hat - x
    lim = robot.limits_array(x.dtype)
    # The error scaled by the half-range, not a difference of two denormalised values,
    # so float32 cancellation does not add noise to a small error.
    q_err = err * (0.5 * (lim[:, 1] - lim[:, 0]))
    p_err = jnp.linalg.norm(
        data.joints_to_paths(x_hat, robot) - data.joints_to_paths(x, robot), axis=-1
    )
    return {
        "mse": jnp.mean(err * err, axis=(-2, -1)),
        "joint_max_abs": jnp.max(jnp.abs(q_err), axis=-2),
        "joint_sq": jnp.mean(q_err * q_err, axis=-2),
        "task_max": jnp.max(p_err, axis=-1),
        "task_sq": jnp.mean(p_err * p_err, axis=-1),
    }


def summarize_reconstruction(stats) -> list[dict]:
    """Per-task stats ([M, N] / [M, N, J] arrays) -> one dict of floats per model."""
    out = []
    for m in range(stats["mse"].shape[0]):
        row = {
            "rec_loss": float(np.mean(stats["mse"][m])),
            "rec_loss_std": float(np.std(stats["mse"][m])),
            "task_error_rms_m": float(np.sqrt(np.mean(stats["task_sq"][m]))),
            "task_error_max_m": float(np.max(stats["task_max"][m])),
        }
        for j, (name, unit) in enumerate(
            zip(robot_lib.JOINT_NAMES, robot_lib.JOINT_UNITS, strict=True)
        ):
            row[f"joint_rms_{name}_{unit}"] = float(np.sqrt(np.mean(stats["joint_sq"][m, :, j])))
            row[f"joint_max_abs_{name}_{unit}"] = float(np.max(stats["joint_max_abs"][m, :, j]))
        out.append(row)
    return out


def sample_decodings(encode_fn, decode_fn, params, x, keys, num_decodings: int):
    """n decodings per task, z = μ + σ ε with ε from the task's own key.

    Args:
      params: one model's params; x: [B, T, J] normalised; keys: [B] typed keys.

    Returns:
      (x_samples [B, n, T, J] normalised, μ [B, L], log σ² [B, L]).
    """
    mu, logvar = encode_fn(params, x)
    eps = jax.vmap(lambda k: jax.random.normal(k, (num_decodings, mu.shape[-1]), mu.dtype))(keys)
    z = mu[:, None] + jnp.exp(0.5 * logvar)[:, None] * eps
    xs = decode_fn(params, z.reshape(-1, mu.shape[-1]))
    return xs.reshape(x.shape[0], num_decodings, *x.shape[1:]), mu, logvar


def decode_mean(encode_fn, decode_fn, params, x):
    """Decoded mean x̂ = decode(μ(x)) of one model: [B, T, J] -> [B, T, J] normalised."""
    return decode_fn(params, encode_fn(params, x)[0])


def task_keys(key, idx):
    """One key per dataset row: [B] int -> [B] typed keys (independent of batching)."""
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.asarray(idx))


def kl_per_code(mu, logvar):
    """KL(q(z|x) ‖ N(0, I)) per code: [..., L] -> [..., L] nats."""
    return 0.5 * (mu * mu + jnp.exp(logvar) - logvar - 1.0)


def _padded_chunks(idx: np.ndarray, size: int) -> np.ndarray:
    """[N] -> [C, size]; the last chunk repeats the final index (its results are dropped)."""
    size = max(1, min(int(size), len(idx)))
    num = -(-len(idx) // size)
    pad = np.full(num * size - len(idx), idx[-1], idx.dtype)
    return np.concatenate([idx, pad]).reshape(num, size)


def _map_chunks(fn, args, idx: np.ndarray, size: int, what: str):
    """Runs jitted ``fn(*args, chunk)`` over chunks; concatenates outputs [M, C, ...]."""
    chunks = _padded_chunks(idx, size)
    outs, t0 = [], time.time()
    for c, chunk in enumerate(chunks):
        outs.append(jax.device_get(fn(*args, jnp.asarray(chunk))))
        if c == 0 or c + 1 == len(chunks) or (c + 1) % max(1, len(chunks) // 10) == 0:
            done = min((c + 1) * chunks.shape[1], len(idx))
            logging.info("%s: %d/%d tasks, %.1f s", what, done, len(idx), time.time() - t0)
    return jax.tree.map(lambda *a: np.concatenate(a, axis=1)[:, : len(idx)], *outs)


def reconstruction(encode_fn, decode_fn, params, joints, idx, robot, batch: int):
    """Decoded-mean errors of every model on tasks ``idx``: -> dict of [M, N(, J)] arrays."""

    def chunk_fn(params, joints, chunk):
        x = joints[chunk]

        def one(p):
            mu, _ = encode_fn(p, x)
            return reconstruction_task_stats(x, decode_fn(p, mu), robot)

        return jax.vmap(one)(params)

    return _map_chunks(jax.jit(chunk_fn), (params, joints), idx, batch, "reconstruction")


def iso_scores(encode_fn, decode_fn, params, joints, idx, robot, num_decodings, key, batch):
    """ISO 9283 AT, RT (m) and KL per code (nats) of every model on tasks ``idx``.

    Returns:
      dict with ``accuracy``, ``repeatability`` [M, N] m and ``kl`` [M, N, L] nats.
    """

    def chunk_fn(params, joints, key, chunk):
        x = joints[chunk]
        keys = task_keys(key, chunk)
        commanded = data.joints_to_paths(x, robot)

        def one(p):
            xs, mu, logvar = sample_decodings(encode_fn, decode_fn, p, x, keys, num_decodings)
            s = iso9283.path_scores(data.joints_to_paths(xs, robot), commanded)
            return {
                "accuracy": s.accuracy,
                "repeatability": s.repeatability,
                "kl": kl_per_code(mu, logvar),
            }

        return jax.vmap(one)(params)

    tasks_per_chunk = max(1, int(batch) // int(num_decodings))
    return _map_chunks(jax.jit(chunk_fn), (params, joints, key), idx, tasks_per_chunk, "ISO 9283")


def summarize_iso(scores, inactive_kl: float) -> list[dict]:
    """ISO and KL arrays [M, N(, L)] -> one dict of floats per model (mean ± std over tasks)."""
    out = []
    for m in range(scores["accuracy"].shape[0]):
        at, rt = scores["accuracy"][m], scores["repeatability"][m]
        kl = np.mean(scores["kl"][m], axis=0)
        out.append(
            {
                "accuracy_m": float(np.mean(at)),
                "accuracy_m_std": float(np.std(at)),
                "accuracy_m_max": float(np.max(at)),
                "repeatability_m": float(np.mean(rt)),
                "repeatability_m_std": float(np.std(rt)),
                "repeatability_m_max": float(np.max(rt)),
                "kl_per_code": [float(v) for v in kl],
                "active_codes": int(np.sum(kl >= inactive_kl)),
            }
        )
    return out


def metric_overrides(eval_cfg) -> dict:
    """Sample-size overrides for ``metrics.compute_all`` (a field of 0 keeps its default)."""
    out = {}
    if eval_cfg.metric_num_train > 0:
        out["num_train"] = int(eval_cfg.metric_num_train)
    if eval_cfg.metric_num_test > 0:
        out["num_test"] = int(eval_cfg.metric_num_test)
    return out


def disentanglement(encode_fn, params, joints, sizes, key, overrides) -> list[dict]:
    """The metrics suite for every model, on the encoder mean of grid rows.

    Every model is scored with the same key, hence on the same factor samples (as
    disentanglement_lib does). The dataset is the full grid, so factor classes -> rows is
    ``data.factors_to_index``.

    Returns:
      one dict per model with the DISENTANGLEMENT_KEYS present in compute_all's output.
    """
    from dvae_jax.metrics import compute_all  # the suite pulls in scikit-learn

    sizes = tuple(int(n) for n in sizes)

    @jax.jit
    def encode_rows(p, joints, classes):
        return encode_fn(p, joints[data.factors_to_index(classes, sizes)])[0]

    num_models = jax.tree.leaves(params)[0].shape[0]
    out = []
    for m in range(num_models):
        p = jax.tree.map(lambda a, m=m: a[m], params)

        def represent(classes, p=p):
            return np.asarray(encode_rows(p, joints, jnp.asarray(classes, jnp.int32)))

        t0 = time.time()
        scores = compute_all(represent, sizes, key, **overrides)
        row = {k: float(scores[k]) for k in DISENTANGLEMENT_KEYS if k in scores}
        logging.info(
            "disentanglement, model %d/%d: %.1f s %s",
            m + 1,
            num_models,
            time.time() - t0,
            {k: round(v, 3) for k, v in row.items()},
        )
        out.append(row)
    return out


@dataclasses.dataclass
class EvalContext:
    """What the figures need beyond the report: the codec, the data and the ISO arrays.

    Attributes:
      params: stacked params [M, ...]; models: the models table (index, beta, seed).
      iso_idx: [N] dataset rows of the ISO tasks; iso: ``iso_scores`` arrays [M, N(, L)].
      key: the evaluation key (decoding noise is ``fold_in(fold_in(key, 2), row)``).
    """

    robot: robot_lib.Scara
    dataset: data.Dataset
    encode_fn: Callable
    decode_fn: Callable
    params: Any
    models: list
    iso_idx: np.ndarray
    iso: dict
    key: Any


def evaluate_models(config, encode_fn, decode_fn, params, models_table, dataset, test_idx):
    """Every Table 3 row for every model.

    Args:
      config: the run config (``config.eval``, ``config.robot``, ``config.data``).
      encode_fn, decode_fn: see ``model_fns``; params: stacked [M, ...].
      models_table: M dicts with index, beta, seed; dataset: the full grid;
      test_idx: the deterministic test split's rows.

    Returns:
      (report dict for ``report.write_report``, EvalContext for the figures).
    """
    ev = config.eval
    robot = robot_lib.Scara.from_config(config.robot)
    key = jax.random.key(ev.seed)
    joints = dataset.joints
    rec_idx = select_tasks(test_idx, ev.num_rec_tasks, jax.random.fold_in(key, 0))
    iso_idx = select_tasks(test_idx, ev.num_test_tasks, jax.random.fold_in(key, 1))
    iso_key = jax.random.fold_in(key, 2)

    rec = reconstruction(encode_fn, decode_fn, params, joints, rec_idx, robot, ev.decode_batch)
    iso = iso_scores(
        encode_fn,
        decode_fn,
        params,
        joints,
        iso_idx,
        robot,
        ev.num_decodings,
        iso_key,
        ev.decode_batch,
    )
    rows = [
        {**a, **b}
        for a, b in zip(
            summarize_reconstruction(rec), summarize_iso(iso, ev.inactive_kl), strict=True
        )
    ]
    if ev.disentanglement:
        sizes = data.factor_sizes(config.data)
        dis = disentanglement(
            encode_fn, params, joints, sizes, jax.random.fold_in(key, 3), metric_overrides(ev)
        )
    else:
        dis = [{} for _ in rows]
    models = []
    for m, (row, d) in enumerate(zip(rows, dis, strict=True)):
        meta = models_table[m]
        entry = {
            "index": int(meta["index"]),
            "beta": float(meta["beta"]),
            "seed": int(meta["seed"]),
        }
        entry.update({k: math.nan for k in DISENTANGLEMENT_KEYS})
        entry.update(row)
        entry.update(d)
        models.append(entry)
    report = {
        "models": models,
        "by_beta": report_lib.aggregate_by_beta(models),
        "paper": report_lib.paper_table(),
        "settings": {
            "num_rec_tasks": len(rec_idx),
            "num_test_tasks": len(iso_idx),
            "num_decodings": int(ev.num_decodings),
            "eval_seed": int(ev.seed),
            "inactive_kl_nats": float(ev.inactive_kl),
            "metric_overrides": metric_overrides(ev),
        },
    }
    ctx = EvalContext(
        robot, dataset, encode_fn, decode_fn, params, list(models_table), iso_idx, iso, key
    )
    return report, ctx


def replay_decoded(config, ctx: EvalContext) -> list[dict]:
    """MJX replay of every model's decoded-mean paths on the ISO tasks (``replay.py``).

    Returns:
      one ``replay.replay_summary`` dict per model (index, beta, seed added).
    """
    from dvae_jax import replay

    joints = jnp.asarray(ctx.dataset.joints)[ctx.iso_idx]
    factors = np.asarray(ctx.dataset.factors)[ctx.iso_idx]
    dec = jax.jit(lambda p, x: decode_mean(ctx.encode_fn, ctx.decode_fn, p, x))
    out = []
    for m, meta in enumerate(ctx.models):
        p = jax.tree.map(lambda a, m=m: a[m], ctx.params)
        q = robot_lib.denormalize(dec(p, joints), ctx.robot)
        summary = replay.replay_summary(np.asarray(q), factors)
        out.append(
            {
                "index": int(meta["index"]),
                "beta": float(meta["beta"]),
                "seed": int(meta["seed"]),
                **summary,
            }
        )
    return out


def evaluate_workdir(config, workdir: str) -> dict:
    """``--mode=evaluate``: loads the trained models, writes report.{json,md} and figures."""
    from dvae_jax import figures, train

    t0 = time.time()
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(
        int(dataset.joints.shape[0]), config.data.test_fraction, config.data.split_seed
    )
    model, params, models_table = train.load_trained(config, workdir)
    encode_fn, decode_fn = model_fns(model)
    logging.info("evaluating %d models in %s", len(models_table), workdir)
    report, ctx = evaluate_models(
        config, encode_fn, decode_fn, params, models_table, dataset, test_idx
    )
    if config.eval.replay:
        report["replay"] = replay_decoded(config, ctx)
    json_path, md_path = report_lib.write_report(report, workdir)
    logging.info("wrote %s and %s", json_path, md_path)
    if config.eval.figures:
        paths = figures.write_figures(config, workdir, report, ctx)
        logging.info("wrote %d figures to %s", len(paths), os.path.join(workdir, "figures"))
    logging.info("evaluation done in %.1f s", time.time() - t0)
    return report
