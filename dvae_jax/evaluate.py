"""The paper's evaluation (Table 3): reconstruction, ISO 9283, disentanglement, report.

For every trained model (the leading axis M of the stacked params):

* reconstruction on the deterministic test split: z = μ(x), decoded mean x̂;
  ``rec_loss`` = MSE of x̂ in normalised joint space (the paper's Rec_loss), joint error
  in physical units (rad for θ1, θ2, θ4, m for d3; max-abs and RMS over tasks and
  time) and pen-tip error by FK in m;
* ISO 9283 (``metrics.iso9283``) on n decodings per test task, z ~ q(z|x), attained =
  FK of the denormalised decoded joints, commanded = FK of the task's own joints;
* the disentanglement suite on the encoder mean of dataset rows found by index
  arithmetic on the full factor grid, on ``eval.metrics_backend`` (``eval_metrics``:
  the host's per-model ``metrics.compute_all``, or the device suite for all M models at
  once from the codes of the whole grid), and the cyclic orientation score
  (``metrics.cyclic``) on MIG's sample;
* the task-space traversal metric (``task_space``, issue 20) on
  ``eval.task_space_tasks`` seeded test tasks, all models vmapped;
* ISO 9283 again with attained = the MJX-executed pen tip of each of the n decodings
  (``eval.iso_executed``: a few test tasks, the same decodings;
  ``replay.models.iso_executed``);
* optionally, the MJX replay of the decoded means (``replay.summary.replay_summary``).

The batched, jitted passes are in ``decoding.py``; the report layout and the paper's
numbers in ``report.py``; Figures 5-9 in ``figures.py``. ``evaluate_workdir`` is
``--mode=evaluate`` and the end of training (modes.py). Keys: fold_in(key(eval.seed), i)
with i = 0 reconstruction tasks, 1 ISO tasks, 2 decoding noise, 3 metric suite, 4
executed-ISO tasks, 5 task-space tasks.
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

from dvae_jax import (
    checkpoint,
    config_checks,
    data,
    eval_metrics,
    factor_grid,
    figures,
    model_grid,
    task_space_plots,
)
from dvae_jax import decoding as dec_lib
from dvae_jax import metrics as metrics_lib
from dvae_jax import report as report_lib
from dvae_jax import robot as robot_lib
from dvae_jax.replay import models as replay_models
from dvae_jax.replay import summary as replay_summary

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


def metric_overrides(eval_cfg) -> dict:
    """Sample-size overrides for ``metrics.compute_all`` (a field of 0 keeps its default)."""
    out = {}
    if eval_cfg.metric_num_train > 0:
        out["num_train"] = int(eval_cfg.metric_num_train)
    if eval_cfg.metric_num_test > 0:
        out["num_test"] = int(eval_cfg.metric_num_test)
    return out


def disentanglement(encode_fn, params, joints, sizes, key, overrides) -> list[dict]:
    """The host metric suite for every model, on the encoder mean of grid rows (the
    reference: ``metrics_backend = "host"``; ``eval_metrics.disentanglement`` chooses).

    Every model is scored with the same key, hence on the same factor samples (as
    disentanglement_lib does). The dataset is the full grid, so factor classes -> rows is
    ``factor_grid.factors_to_index``.

    Returns:
      one dict per model with the scalar entries of compute_all's output (among them
      DISENTANGLEMENT_KEYS).
    """
    sizes = tuple(int(n) for n in sizes)
    return eval_metrics.host_suite(encode_fn, params, joints, sizes, key, overrides)


@dataclasses.dataclass
class EvalContext:
    """What the figures need beyond the report: the codec, the data and the ISO arrays.

    Attributes:
      params: stacked params [M, ...]; models: the models table (index, beta, seed).
      iso_idx: [N] dataset rows of the ISO tasks; iso: ``iso_scores`` arrays [M, N(, L)].
      key: the evaluation key (decoding noise is ``fold_in(fold_in(key, 2), row)``).
      task_space: ``task_space.task_traversal_all_models`` output [M, ...] (host arrays)
        and task_values [S], or None; replayer: the MJX replayer of this evaluation,
        built once on first use (``replay.models.evaluation_replayer``).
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
    task_space: dict | None = None
    task_values: np.ndarray | None = None
    replayer: Any = None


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
    config_checks.check_eval_config(ev, len(test_idx))
    eval_metrics.check_figure_models(ev.figure_models, len(models_table))
    if ev.iso_executed or ev.replay:
        config_checks.check_replay_config(config.replay)
    robot = robot_lib.Scara.from_config(config.robot)
    key = jax.random.key(ev.seed)
    joints = dataset.joints
    rec_idx = dec_lib.select_tasks(test_idx, ev.num_rec_tasks, jax.random.fold_in(key, 0))
    iso_idx = dec_lib.select_tasks(test_idx, ev.num_test_tasks, jax.random.fold_in(key, 1))
    iso_key = jax.random.fold_in(key, 2)

    rec = dec_lib.reconstruction(
        encode_fn, decode_fn, params, joints, rec_idx, robot, ev.decode_batch
    )
    iso = dec_lib.iso_scores(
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
            dec_lib.summarize_reconstruction(rec),
            dec_lib.summarize_iso(iso, ev.inactive_kl),
            strict=True,
        )
    ]
    num_models = len(rows)
    dis = [{} for _ in rows]
    if ev.disentanglement:
        sizes = factor_grid.factor_sizes(config.data)
        dis_key, overrides = jax.random.fold_in(key, 3), metric_overrides(ev)
        dis, codes = eval_metrics.disentanglement(
            encode_fn,
            params,
            joints,
            sizes,
            dis_key,
            overrides,
            backend=str(ev.metrics_backend),
            batch=int(ev.decode_batch),
            padded=eval_metrics.padded_classifiers(ev.device_padded_classifiers),
            workers=eval_metrics.suite_workers(ev.device_suite_workers),
        )
        t0 = time.time()
        num_points = overrides.get("num_train", metrics_lib.DEFAULTS["num_train"])
        ring = eval_metrics.cyclic_scores(
            encode_fn, params, joints, sizes, dis_key, num_points, codes, int(ev.decode_batch)
        )
        logging.info("cyclic orientation score, %d models: %.2f s", num_models, time.time() - t0)
        dis = [{**d, **r} for d, r in zip(dis, ring, strict=True)]
    task, task_result, task_values = [{} for _ in rows], None, None
    if ev.task_space_tasks > 0:
        t0 = time.time()
        task_idx = dec_lib.select_tasks(test_idx, ev.task_space_tasks, jax.random.fold_in(key, 5))
        pairs = [d.get("orientation_ring_pair") for d in dis]  # the cyclic score's
        task_result, task_values = eval_metrics.task_space_metric(
            config,
            encode_fn,
            decode_fn,
            params,
            joints,
            task_idx,
            np.mean(iso["kl"], 1),
            robot,
            ring_pair=np.asarray(pairs, np.int32) if all(p is not None for p in pairs) else None,
        )
        task = eval_metrics.task_space_rows(task_result)
        logging.info("task-space traversals, %d models: %.2f s", num_models, time.time() - t0)
    models = []
    for m, (row, d, t) in enumerate(zip(rows, dis, task, strict=True)):
        entry = model_grid.model_fields(models_table[m])
        entry.update({k: math.nan for k in DISENTANGLEMENT_KEYS})
        entry.update(row)
        entry.update(d)
        entry.update(t)
        models.append(entry)
    report = {
        "models": models,
        "by_beta": report_lib.aggregate_by_beta(models),
        "paper": report_lib.paper_table(),
        "settings": {
            "objective": str(config.objective),
            "num_rec_tasks": len(rec_idx),
            "num_test_tasks": len(iso_idx),
            "num_decodings": int(ev.num_decodings),
            "eval_seed": int(ev.seed),
            "inactive_kl_nats": float(ev.inactive_kl),
            "metric_overrides": metric_overrides(ev),
            **report_lib.run_settings(config),  # grid, seeds, metric sample sizes
            "metrics_backend": str(ev.metrics_backend),
            "task_space_tasks": 0 if task_result is None else len(task_idx),
        },
    }
    note = report_lib.readback_note(models)
    if note:
        logging.warning("%s", note)
        report["notes"] = [note]
    ctx = EvalContext(
        robot,
        dataset,
        encode_fn,
        decode_fn,
        params,
        list(models_table),
        iso_idx,
        iso,
        key,
        task_result,
        task_values,
    )
    return report, ctx


def replay_decoded(config, ctx: EvalContext) -> list[dict]:
    """MJX replay of every model's decoded-mean paths on the ISO tasks.

    Returns:
      one ``replay.summary.replay_summary`` dict per model (tracking error in m, flags,
      overall and by shape), with index, beta and seed added.
    """
    rp = replay_models.evaluation_replayer(config, ctx)
    rows = jnp.asarray(ctx.iso_idx)
    factors = np.asarray(ctx.dataset.factors)[ctx.iso_idx]

    @jax.jit
    def decoded_joints(params, m, joints, rows):
        p = jax.tree.map(lambda a: a[m], params)
        xn = dec_lib.decode_mean(ctx.encode_fn, ctx.decode_fn, p, joints[rows])
        return robot_lib.denormalize(xn, ctx.robot)

    out = []
    for m, meta in enumerate(ctx.models):
        q = np.asarray(decoded_joints(ctx.params, m, ctx.dataset.joints, rows))
        summary = replay_summary.replay_summary(
            q,
            factors,
            rp,
            shape_names=tuple(config.data.shapes),
            chunk_size=int(config.replay.chunk_size),
        )
        out.append({**model_grid.model_fields(meta), **summary})
        logging.info("replay of model %d/%d done", m + 1, len(ctx.models))
    return out


def write_task_space_figures(config, workdir: str, report: dict, ctx: EvalContext) -> list[str]:
    """The task-space traversal figure (``fig_task_traversal_<model>.png``) of each
    figure model (``model_grid.figure_models``), from the evaluation's traversals."""
    if ctx.task_space is None:
        return []
    models = report["models"]
    chosen = model_grid.figure_models(models, tuple(config.eval.figure_models))
    arrays = eval_metrics.figure_task_curves(ctx.task_space, chosen)
    entries = [models[m] for m in chosen]
    return task_space_plots.write_task_traversal_figures(
        arrays,
        ctx.task_values,
        os.path.join(workdir, "figures"),
        [model_grid.model_tag(e) for e in entries],
        [f"({model_grid.sweep_text(*model_grid.sweep_of(e))}, seed {e['seed']})" for e in entries],
        shape_names=tuple(config.data.shapes),
    )


def evaluate_workdir(config, workdir: str, trained=None) -> dict:
    """``--mode=evaluate``: loads the trained models, writes report.{json,md} and figures.

    Args:
      trained: (model, params with M in front, models table) to evaluate instead of the
        workdir's latest checkpoint (e.g. parameters exported from another machine).
    """
    t0 = time.time()
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(
        int(dataset.joints.shape[0]), config.data.test_fraction, config.data.split_seed
    )
    model, params, models_table = trained or checkpoint.load_trained(config, workdir)
    encode_fn, decode_fn = dec_lib.model_fns(model)
    logging.info("evaluating %d models in %s", len(models_table), workdir)
    warm = None
    if config.eval.iso_executed:  # its compile overlaps the stages before it
        batch = replay_models.executed_batch_size(config, len(models_table), len(test_idx))
        warm = replay_models.start_replayer(config, robot, batch, dataset.joints.shape[1])
    report, ctx = evaluate_models(
        config, encode_fn, decode_fn, params, models_table, dataset, test_idx
    )
    ctx.replayer = warm
    if config.eval.iso_executed:
        replay_models.add_iso_executed(report, config, ctx)
    if config.eval.replay:
        report["replay"] = replay_decoded(config, ctx)
    json_path, md_path = report_lib.write_report(report, workdir)
    logging.info("wrote %s and %s", json_path, md_path)
    if config.eval.figures:
        t1 = time.time()
        paths = figures.write_figures(config, workdir, report, ctx)
        paths += write_task_space_figures(config, workdir, report, ctx)
        logging.info("figures: %.1f s", time.time() - t1)
        logging.info("wrote %d figures to %s", len(paths), os.path.join(workdir, "figures"))
    logging.info("evaluation done in %.1f s", time.time() - t0)
    return report
