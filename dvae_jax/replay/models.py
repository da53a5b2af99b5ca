"""Physical validation of trained models: decoded tasks, latent traversals, executed ISO.

Given a trained workdir, ``--mode=replay`` (:func:`replay.report.run_replay_mode`) also
replays, per model (M models, one replay pass for all of them):

* the decoded means x̂ = decode(μ(x)) of ``config.replay.num_decoded_tasks`` test tasks,
  picked as the evaluation picks its ISO tasks (``decoding.select_tasks`` with
  ``fold_in(key(eval.seed), 1)``), so with the same count they are the same tasks;
* Fig. 8's latent traversals: from a reference task, each code l swept over
  ``eval.traversal_range`` (``eval.traversal_steps`` values S) with the other codes at the
  reference's μ. The reference is Fig. 8's (``eval.traversal_factors``) drawn as every
  shape, so R = number of shapes references, R L S trajectories per model.

``--mode=evaluate`` with ``eval.iso_executed`` scores ISO 9283 with attained = the
MJX-executed pen tip (:func:`iso_executed`, :func:`add_iso_executed`).

Shapes: M models, N tasks, R references, L codes, S sweep values, K tasks, n decodings,
T waypoints, J joints; metres, radians.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np
from absl import logging

from dvae_jax import data, factor_grid, model_grid
from dvae_jax import decoding as dec_lib
from dvae_jax import report as report_lib
from dvae_jax import robot as robot_lib
from dvae_jax.replay.physics import (
    Replayer,
    batch_length,
    build_replayer,
    replay_batch,
    replay_tasks,
)
from dvae_jax.replay.summary import group_stats, summarize


def decoded_task_rows(config, test_idx) -> np.ndarray:
    """Dataset rows of the decoded tasks: the evaluation's choice of ISO tasks -> [N]."""
    key = jax.random.fold_in(jax.random.key(int(config.eval.seed)), 1)
    return dec_lib.select_tasks(test_idx, int(config.replay.num_decoded_tasks), key)


def traversal_references(config) -> tuple[np.ndarray, np.ndarray]:
    """Fig. 8's reference task (``factor_grid.reference_classes``) drawn as every shape.

    Returns:
      (dataset rows [R], their shape ids [R]), R = number of shapes.
    """
    sizes = factor_grid.factor_sizes(config.data)
    ref = factor_grid.reference_classes(config.eval.traversal_factors, sizes)
    classes = np.tile(np.asarray(ref, np.int64), (sizes[0], 1))
    classes[:, 0] = np.arange(sizes[0])
    return np.asarray(factor_grid.factors_to_index(classes, sizes)), classes[:, 0]


def traversal_values(ev) -> np.ndarray:
    """The S values each code takes, as Fig. 8 draws them: -> [S] float32."""
    lo, hi = (float(v) for v in ev.traversal_range)
    return np.asarray(jnp.linspace(lo, hi, int(ev.traversal_steps)))


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _traversal_joints(encode_fn, decode_fn, robot, params, x_ref, values):
    def one(p):
        mu = encode_fn(p, x_ref)[0]  # [R, L]
        z = jax.vmap(dec_lib.traversal_codes, in_axes=(0, None))(mu, values.astype(mu.dtype))
        x = decode_fn(p, z.reshape(-1, z.shape[-1]))  # [R L S, T, J]
        return robot_lib.denormalize(x.reshape(*z.shape[:3], *x_ref.shape[1:]), robot)

    return jax.vmap(one)(params)


def traversal_joints(encode_fn, decode_fn, params, joints, ref_rows, values, robot):
    """Decoded traversals of every model: -> [M, R, L, S, T, J] denormalised (rad, m).

    Entry [m, r, l, s] decodes μ_m(reference r) with code l set to values[s]
    (``dec_lib.traversal_codes``, as Fig. 8).
    """
    x_ref = joints[jnp.asarray(ref_rows)]
    out = _traversal_joints(encode_fn, decode_fn, robot, params, x_ref, jnp.asarray(values))
    return np.asarray(out)


def summarize_traversals(res, ref_shapes, num_codes: int, shape_names, kl, inactive_kl) -> dict:
    """One model's traversal replays (leading axis R L S, reference-major) -> JSON dict.

    ``all`` and ``by_shape`` (the reference's shape) as :func:`replay.summary.summarize`;
    ``by_code``: one entry per code with its mean KL over the decoded tasks (nats), whether
    it is active, and :func:`replay.summary.group_stats` of its R S trajectories (``status``
    counts each trajectory once: they sum to ``num_tasks``).
    """
    ref_shapes = np.asarray(ref_shapes)
    n = res["ok"].shape[0]
    per_ref = n // len(ref_shapes)
    code = (np.arange(n) % per_ref) // (per_ref // num_codes)
    out = summarize(res, np.repeat(ref_shapes, per_ref), shape_names)
    out["by_code"] = [
        {
            "code": int(l),
            "kl_nats": float(kl[l]),
            "active": bool(kl[l] >= inactive_kl),
            **group_stats(res, code == l),
        }
        for l in range(num_codes)
    ]
    return out


def replay_trained_models(config, trained, rp: Replayer, dataset, test_idx):
    """Replays every trained model's decoded test tasks and traversals (one replay pass).

    Args:
      config: the run's config; trained: ``checkpoint.load_trained(config, workdir)``, i.e.
        (model, params with M in front, models table).
      rp: from ``replay.build_replayer``; dataset: the full grid; test_idx: test rows.

    Returns:
      (models: one dict per model with index, beta, seed, ``decoded`` (summarize: all,
      by_shape) and ``traversals`` (:func:`summarize_traversals`, or None when
      ``replay.traversals`` is off); settings dict; figure jobs: (file name, decoded
      joints [P, T, J], panel labels) for the commanded-vs-executed figure of each figure
      model, ``eval.figure_models`` choosing as in Figures 7-9).
    """
    cfg, ev = config.replay, config.eval
    names = tuple(config.data.shapes)
    model, params, table = trained
    encode_fn, decode_fn = dec_lib.model_fns(model)
    rows = decoded_task_rows(config, test_idx)
    dec = dec_lib.decoded_means(
        encode_fn, decode_fn, params, dataset.joints, rows, rp.robot, int(ev.decode_batch)
    )
    q_dec = dec["joints"]  # [M, N, T, J]
    num_models, n, t, j = q_dec.shape
    parts = [q_dec.reshape(-1, t, j)]
    ref_rows, ref_shapes, values = traversal_references(config) + (traversal_values(ev),)
    if cfg.traversals:
        q_trav = traversal_joints(
            encode_fn, decode_fn, params, dataset.joints, ref_rows, values, rp.robot
        )
        num_codes = q_trav.shape[2]
        parts.append(q_trav.reshape(-1, t, j))
    logging.info(
        "replay: %d models x (%d decoded + %d traversal) trajectories",
        num_models,
        n,
        (sum(p.shape[0] for p in parts) - num_models * n) // num_models,
    )
    res = replay_tasks(rp, np.concatenate(parts), int(cfg.chunk_size))
    split = num_models * n
    shape_ids = np.asarray(dataset.factors)[rows, 0]
    models = []
    for m, meta in enumerate(table):
        entry = model_grid.model_fields(meta)
        own = {k: v[m * n : (m + 1) * n] for k, v in res.items()}
        entry["decoded"] = summarize(own, shape_ids, names)
        entry["traversals"] = None
        if cfg.traversals:
            per = (res["ok"].shape[0] - split) // num_models
            own = {k: v[split + m * per : split + (m + 1) * per] for k, v in res.items()}
            kl = np.mean(dec["kl"][m], axis=0)
            entry["traversals"] = summarize_traversals(
                own, ref_shapes, num_codes, names, kl, float(ev.inactive_kl)
            )
        models.append(entry)
    settings = {
        "num_decoded_tasks": int(n),
        "decoded_tasks": "test tasks chosen as the evaluation's ISO tasks (eval.seed)",
        "traversal_values": [float(v) for v in values],
        "traversal_reference_rows": [int(r) for r in ref_rows],
        "traversal_reference_shapes": [names[int(s)] for s in ref_shapes],
    }
    pick = np.concatenate(
        [np.flatnonzero(shape_ids == s)[: cfg.figure_tasks_per_shape] for s in range(len(names))]
    )
    jobs = []
    for m in model_grid.figure_models(models, tuple(ev.figure_models)):
        e = models[m]
        symbol = model_grid.sweep_text(*model_grid.sweep_of(e))
        labels = [f"{symbol} s{e['seed']} {names[int(s)]}" for s in shape_ids[pick]]
        jobs.append((f"replay_decoded_{model_grid.model_tag(e)}.png", q_dec[m, pick], labels))
    return models, settings, jobs


def evaluation_replayer(config, ctx) -> Replayer:
    """The MJX replayer of an evaluation, built (and its replay compiled) once: kept in
    ``ctx.replayer`` for every later replay of the same evaluation (a
    :func:`start_replayer` future there is waited for)."""
    if getattr(ctx, "replayer", None) is None:
        ctx.replayer = build_replayer(config.replay, ctx.robot)
    elif isinstance(ctx.replayer, concurrent.futures.Future):
        ctx.replayer = ctx.replayer.result()
    return ctx.replayer


def executed_batch_size(config, num_models: int, num_test: int) -> int:
    """Trajectories per jitted replay call of :func:`iso_executed`: M K n, at most
    ``replay.chunk_size`` (K tasks of the ISO tasks, themselves picked from the test set)."""
    ev = config.eval
    iso = dec_lib.num_selected(num_test, ev.num_test_tasks)
    k = dec_lib.num_selected(iso, ev.iso_executed_tasks)
    return batch_length(num_models * k * int(ev.num_decodings), config.replay.chunk_size)


def start_replayer(config, robot, batch: int, num_waypoints: int) -> concurrent.futures.Future:
    """Builds the evaluation's replayer and compiles its replay in a background thread.

    The compile (MJX's step traced and compiled by XLA: ~10 s on this CPU and on the H100)
    then overlaps the evaluation's other stages instead of following them. It replays
    ``batch`` copies of the resting pose ([batch, T, J], return_paths=True: the shapes
    of :func:`iso_executed`'s calls), which fills jax.jit's cache for those calls.

    Returns:
      a Future of the Replayer; :func:`evaluation_replayer` waits for it.
    """

    def build():
        rp = build_replayer(config.replay, robot)
        rest = jnp.broadcast_to(rp.params.q_rest, (batch, num_waypoints, robot_lib.NUM_JOINTS))
        jax.block_until_ready(replay_batch(rp, rest, return_paths=True))
        return rp

    pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="replayer")
    future = pool.submit(build)
    pool.shutdown(wait=False)
    return future


@functools.partial(jax.jit, static_argnames="robot")
def _executed_path_scores(tip, ref_tip, task_joints, robot):
    """ISO 9283 of the executed and of the FK'd replayed joints against commanded = FK of
    the tasks' joints: tip, ref_tip [M, K, n, T, 3] m, task_joints [K, T, J] normalised
    -> two ``iso9283.PathScores`` of [M, K] (one compile, not one per array op)."""
    from dvae_jax.metrics import iso9283

    commanded = data.joints_to_paths(task_joints, robot)[None]
    return iso9283.path_scores(tip, commanded), iso9283.path_scores(ref_tip, commanded)


def iso_executed(config, ctx) -> dict:
    """ISO 9283 with attained = the MJX-executed pen tip of each of the n decodings.

    All M models in one pass: their decodings [M, K, n, T, J] are flattened into one
    replay batch (M K n trajectories, ``replay.chunk_size`` per jitted call, one compile),
    on the evaluation's one replayer (:func:`evaluation_replayer`).

    Args:
      config: the run's config (``eval``, ``replay``); ctx: an ``evaluate.EvalContext``.

    ``eval.iso_executed_tasks`` tasks, a seeded subset of the ISO tasks; their n decodings
    are those of the FK-based pass (same noise), replayed (``replay.replay_tasks``), and
    the executed pen tip at waypoint i is matched to commanded point i: the replay plays
    one waypoint per segment and reads the tip at the segment ends, so the executed path
    has the same T points as the decoded one. Commanded = FK of the task's own joints.

    Since ‖x_exec − x_fk‖ ≤ E (E the task's worst tracking error) at every point of every
    decoding, the barycentres move by ≤ E and |AT_exec − AT_fk| ≤ E; RT moves by at most
    2E (1 + 3 sqrt(n / (n − 1))).

    Returns:
      dict of [M, K] arrays: ``accuracy``, ``repeatability`` (executed, m; NaN where a
      replay was NaN), ``accuracy_fk``, ``repeatability_fk`` (FK of the same replayed
      joints, m), ``max_error``, ``mean_error`` (tracking, worst / mean over the n
      decodings, m), ``num_ok`` (decodings the replay found feasible); and ``positions``
      [K] of the tasks in ``ctx.iso_idx``.
    """
    ev = config.eval
    n = int(ev.num_decodings)
    rows = dec_lib.select_tasks(ctx.iso_idx, ev.iso_executed_tasks, jax.random.fold_in(ctx.key, 4))
    q = dec_lib.decodings(
        ctx.encode_fn,
        ctx.decode_fn,
        ctx.params,
        ctx.dataset.joints,
        rows,
        ctx.robot,
        n,
        jax.random.fold_in(ctx.key, 2),  # the noise of evaluate_models' ISO pass
        ev.decode_batch,
    )  # [M, K, n, T, J]
    num_models, k, _, t, j = q.shape
    rp = evaluation_replayer(config, ctx)
    logging.info("ISO 9283 executed: replaying %d x %d x %d decodings", num_models, k, n)
    res = replay_tasks(rp, q.reshape(-1, t, j), int(config.replay.chunk_size), return_paths=True)
    exe, fk = _executed_path_scores(
        res["tip"].reshape(num_models, k, n, t, 3),
        res["ref_tip"].reshape(num_models, k, n, t, 3),
        ctx.dataset.joints[jnp.asarray(rows)],
        ctx.robot,
    )
    per = {f: res[f].reshape(num_models, k, n) for f in ("max_error", "mean_error", "ok")}
    return {
        "accuracy": np.asarray(exe.accuracy),
        "repeatability": np.asarray(exe.repeatability),
        "accuracy_fk": np.asarray(fk.accuracy),
        "repeatability_fk": np.asarray(fk.repeatability),
        "max_error": np.max(per["max_error"], axis=-1),
        "mean_error": np.mean(per["mean_error"], axis=-1),
        "num_ok": np.sum(per["ok"], axis=-1),
        "positions": np.searchsorted(ctx.iso_idx, rows),
    }


def summarize_iso_executed(ex: dict, num_decodings: int) -> list[dict]:
    """``iso_executed`` arrays [M, K] -> one dict of report fields per model.

    Means and stds are over the tasks whose replay is finite; ``*_fk_subset_m`` are the
    FK-based scores of the same tasks, for a like-for-like comparison.
    """

    def stat(fn, v):
        v = v[np.isfinite(v)]
        return float(fn(v)) if v.size else math.nan

    out = []
    for m in range(ex["accuracy"].shape[0]):
        at, rt = ex["accuracy"][m], ex["repeatability"][m]
        out.append(
            {
                "accuracy_executed_m": stat(np.mean, at),
                "accuracy_executed_m_std": stat(np.std, at),
                "repeatability_executed_m": stat(np.mean, rt),
                "repeatability_executed_m_std": stat(np.std, rt),
                "accuracy_fk_subset_m": float(np.mean(ex["accuracy_fk"][m])),
                "repeatability_fk_subset_m": float(np.mean(ex["repeatability_fk"][m])),
                "executed_tracking_error_max_m": stat(np.max, ex["max_error"][m]),
                "executed_tracking_error_mean_m": stat(np.mean, ex["mean_error"][m]),
                "executed_ok_fraction": float(np.sum(ex["num_ok"][m]))
                / (ex["num_ok"].shape[1] * num_decodings),
                "executed_num_finite_tasks": int(np.isfinite(at).sum()),
            }
        )
    return out


def iso_executed_note(by_beta: dict, k: int, n: int) -> str:
    """One report.md line: per swept value, executed AT and RT beside the FK-based ones (mm)."""

    def mm(v):
        return "—" if v is None or not math.isfinite(v) else f"{1e3 * v:.3g}"

    parts = []
    for agg in by_beta.values():
        a = agg["mean"]
        parts.append(
            f"{model_grid.group_label(agg)}: AT {mm(a.get('accuracy_executed_m'))} mm "
            f"(FK {mm(a.get('accuracy_fk_subset_m'))}), RT "
            f"{mm(a.get('repeatability_executed_m'))} mm "
            f"(FK {mm(a.get('repeatability_fk_subset_m'))}), worst tracking error "
            f"{mm(a.get('executed_tracking_error_max_m'))} mm"
        )
    return (
        f"ISO 9283 on the MJX-executed pen tip ({k} test tasks × n = {n} decodings replayed, "
        "attained = executed pen tip at the waypoints; FK = the same tasks by FK), mean over "
        "seeds: " + "; ".join(parts) + "."
    )


def add_iso_executed(report: dict, config, ctx) -> dict:
    """Adds the executed ISO 9283 fields to every model of an evaluation report, in place.

    Per model: ``accuracy_executed_m``, ``repeatability_executed_m`` (and ``_std``), the
    FK-based scores of the same tasks, the tracking errors and the feasible fraction
    (:func:`summarize_iso_executed`); ``by_beta`` is recomputed, ``settings`` gets
    ``iso_executed_tasks`` and ``notes`` a line for report.md.
    """
    ex = iso_executed(config, ctx)
    n, k = int(config.eval.num_decodings), len(ex["positions"])
    for entry, row in zip(report["models"], summarize_iso_executed(ex, n), strict=True):
        entry.update(row)
    report["by_beta"] = report_lib.aggregate_by_beta(report["models"])
    report["settings"]["iso_executed_tasks"] = k
    report.setdefault("notes", []).append(iso_executed_note(report["by_beta"], k, n))
    return ex
