"""The evaluation's metrics of all M models: the disentanglement suite on the chosen
backend, the task-space traversal metric and the cyclic orientation score.

Backends (``config.eval.metrics_backend``, :func:`resolve_backend`):

* ``host``: per model, the host suite ``metrics.compute_all`` (NumPy, scikit-learn, the
  NumPy tree learner) on the encoder means of the sampled grid rows; the reference.
* ``device``: the encoder means of the whole grid for all M models once
  (``metrics.device.codes.grid_codes``), then every metric for all models at once
  (``metrics.device.suite.compute_all_device``, vmapped over M, jitted): the same keys,
  the same sampled points, the same values to float rounding (learner-based scores
  within 1e-3; tests/test_device_*.py).
* ``auto``: ``device`` on an accelerator. On a CPU the grid codes are computed once as
  for ``device``, then each metric runs where it is faster (:data:`CPU_HOST_BUDGET`):
  on the host algorithm over those grid codes while M x N (models x the metric's
  ``num_train`` points) is within its budget, else on the device. DCI always runs on the
  host trees on a CPU (the device trees measured ~3x slower there at full factor sizes).
  On a CPU the device suite's time is mostly its compile (1-20 s per metric, paid once
  per evaluation) and the host's grows with M x N, so a few models (configs/tiny.py,
  quick.py, one default model) run every metric on the host, a sweep the device suite.

Task space (``task_space.task_traversal_all_models``, issue 20): the code traversals of
``eval.task_space_tasks`` seeded test tasks, decoded, FK'd and read back as task factors
in mm, %, degrees; the active codes are those of the ISO pass's mean KL (as Fig. 8).
Cyclic score (``metrics.cyclic``): whether a pair of codes carries orientation as a
ring, on the codes of MIG's sample.

Keys: the suite samples with ``key`` (``fold_in(key, i)`` for metric i, as the host);
the task-space tasks are ``select_tasks(test_idx, N, task_key)``. Shapes: M models,
N tasks or samples, L codes, K factors, S traversal values.
"""

from __future__ import annotations

import concurrent.futures
import functools
import math
import time
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np
from absl import logging

from dvae_jax import factor_grid, task_space
from dvae_jax import metrics as metrics_lib
from dvae_jax.errors import ConfigError
from dvae_jax.metrics import cyclic
from dvae_jax.metrics import utils as metric_utils
from dvae_jax.metrics.device import codes as codes_lib
from dvae_jax.metrics.device import sampling
from dvae_jax.metrics.device import suite as device_suite

BACKENDS = ("auto", "device", "host")
# Device metrics in host order; "explicitness" is scored on modularity's sample.
DEVICE_ORDER = ("mig", "dci", "sap", "modularity", "explicitness", "beta_vae", "factor_vae")
_HOST_OF = {"explicitness": "modularity"}  # the host metric that also gives it

# ``auto`` on a CPU: a metric runs on the host while M x N (models x num_train points)
# is at most its budget: the host's time grows with M x N, the device suite's is mostly
# its compile. Measured on the shared 2-core CPU (experiments/results/evaluate_cpu.md:
# 1,000 points at M = 1, 15, 60; 10,000 points at M = 8; the tiny models at M = 3): the
# device suite's first call MIG 2-3 s, SAP 12-20 s, modularity + explicitness 9-17 s,
# beta-VAE 2.5-7.6 s, FactorVAE 1.3-3 s; the host per model and 1,000 points MIG
# 0.13-0.4 s, SAP 0.02-0.25 s, modularity 0.13-1.6 s, beta-VAE 0.06-0.3 s, FactorVAE
# <= 0.1 s. Each budget sits near the crossover of the two (at its boundary the slower
# side loses at most a few seconds at either size).
CPU_HOST_BUDGET = {
    "mig": 10_000,
    "dci": math.inf,  # the host trees always on a CPU
    "sap": 80_000,
    "modularity": 10_000,
    "beta_vae": 20_000,
    "factor_vae": 20_000,
}


def resolve_backend(
    backend: str, num_models: int, num_points: int, platform: str | None = None
) -> dict[str, str]:
    """Which backend runs each host metric (``metrics.METRIC_NAMES``): {name: device|host}.

    Args:
      backend: ``metrics_backend``; num_models: M; num_points: each metric's
        ``num_train`` (points per model); platform: JAX's default backend ("cpu",
        "gpu", "tpu"), None asks JAX. ``auto``: every metric on the device on an
        accelerator; on a CPU on the host where M x num_points <= CPU_HOST_BUDGET.
    """
    if backend not in BACKENDS:
        raise ValueError(f"metrics_backend {backend!r}; choose from {BACKENDS}")
    platform = jax.default_backend() if platform is None else platform
    out = {}
    for name in metrics_lib.METRIC_NAMES:
        if backend == "auto" and platform == "cpu":
            work = int(num_models) * int(num_points)
            out[name] = "host" if work <= CPU_HOST_BUDGET[name] else "device"
        elif backend == "auto":
            out[name] = "device"
        else:
            out[name] = backend
    return out


def _scalars(scores) -> dict[str, float]:
    return {str(k): float(v) for k, v in scores.items() if np.ndim(v) == 0}


def host_suite(encode_fn, params, joints, sizes, key, overrides, names=None) -> list[dict]:
    """The host suite, per model and per metric, on the encoder mean of grid rows.

    Every model is scored with the same key (the same factor samples, as
    disentanglement_lib does). Logs one line per metric per model with its time.

    Returns:
      one dict of floats per model (``compute_all``'s keys for ``names``).
    """
    num_models = jax.tree.leaves(params)[0].shape[0]
    names = tuple(metrics_lib.METRIC_NAMES if names is None else names)

    @jax.jit
    def encode_rows(params, m, joints, classes):
        p = jax.tree.map(lambda a: a[m], params)
        return encode_fn(p, joints[factor_grid.factors_to_index(classes, sizes)])[0]

    out = []
    for m in range(num_models):

        def represent(classes, m=m):
            return np.asarray(encode_rows(params, m, joints, jnp.asarray(classes, jnp.int32)))

        out.append(_host_metrics(represent, sizes, key, overrides, names, m, num_models))
        logging.info(
            "disentanglement, model %d: %s", m, {k: round(v, 3) for k, v in out[-1].items()}
        )
    return out


def _host_metrics(represent, sizes, key, overrides, names, m, num_models) -> dict:
    row = {}
    for name in names:
        t0 = time.time()
        scores = metrics_lib.compute_all(represent, sizes, key, metrics=(name,), **overrides)
        row.update(_scalars(scores))
        logging.info(
            "metric %s, model %d/%d (host): %.2f s", name, m + 1, num_models, time.time() - t0
        )
    return row


def device_suite_rows(codes, sizes, key, overrides, names, padded=False, workers=1) -> list[dict]:
    """The device suite of grid codes [M, N_grid, L] for the named device metrics, one
    metric per call (one log line each, for all M models); -> one dict per model.

    ``padded``: ``compute_all_device``'s. ``workers``: metrics called at once, on threads
    (:func:`suite_workers`); their traces and compiles overlap, and each metric's keys and
    points are its own, so the scores do not depend on it. With ``workers`` > 1 a
    metric's line is its wall time beside the others, and one line gives the suite's.
    """

    def one(name):
        t0 = time.time()
        scores = device_suite.compute_all_device(
            codes, sizes, key, metrics=(name,), padded=padded, **overrides
        )
        return scores, time.time() - t0

    t0 = time.time()
    workers = max(1, min(int(workers), len(names)))
    if workers == 1:
        done = [one(name) for name in names]
    else:
        with concurrent.futures.ThreadPoolExecutor(workers, thread_name_prefix="suite") as pool:
            done = list(pool.map(one, names))
    rows = [{} for _ in range(codes.shape[0])]
    for name, (scores, seconds) in zip(names, done, strict=True):
        for row, s in zip(rows, scores, strict=True):
            row.update(s)
        logging.info("metric %s, %d models (device): %.2f s", name, codes.shape[0], seconds)
    if workers > 1:
        logging.info(
            "device suite, %d metrics on %d threads: %.2f s", len(names), workers, time.time() - t0
        )
    return rows


def suite_workers(setting: int) -> int:
    """``eval.device_suite_workers``: n >= 1 as given; 0 = one thread per metric on an
    accelerator, where the compiles are most of a first call and the host has cores to
    spare, and 1 on a CPU, where the compiles and the runs share its cores."""
    if int(setting) < 0:
        raise ValueError(f"device_suite_workers = {setting}; use 0 (auto) or n >= 1")
    if int(setting) > 0:
        return int(setting)
    return 1 if jax.default_backend() == "cpu" else len(DEVICE_ORDER)


def padded_classifiers(setting) -> bool:
    """``eval.device_padded_classifiers``: None (the default) = padded on an accelerator,
    where SAP's and explicitness's first calls are mostly compile, and one solver per
    factor on a CPU, where the padded run costs more than the compile it saves (README,
    "Disentanglement metrics"); True or False as given."""
    if setting is None:
        return jax.default_backend() != "cpu"
    return bool(setting)


def disentanglement(
    encode_fn,
    params,
    joints,
    sizes,
    key,
    overrides,
    backend: str = "auto",
    batch: int = 8192,
    names: Sequence[str] | None = None,
    padded: bool = False,
    workers: int = 1,
):
    """The metric suite of every model on the chosen backend.

    Args:
      encode_fn: ``(params, x) -> (μ, log σ²)`` of one model; params: stacked [M, ...].
      joints: [N_grid, T, J] normalised joints of the full grid, in row order.
      sizes: K factor sizes; key: the suite's key; overrides: sample sizes (DEFAULTS).
      backend: ``metrics_backend`` (see the module docstring); batch: grid rows per
        model per encoder chunk; names: host metrics to run (default all METRIC_NAMES);
        padded: ``eval.device_padded_classifiers`` (``compute_all_device``'s);
        workers: device metrics run at once (:func:`device_suite_rows`).

    Returns:
      (one dict of floats per model, the grid codes [M, N_grid, L] or None on the host).
    """
    sizes = tuple(int(n) for n in sizes)
    names = tuple(metrics_lib.METRIC_NAMES if names is None else names)
    if backend == "host":  # the reference: the encoder on each metric's sampled rows
        return host_suite(encode_fn, params, joints, sizes, key, overrides, names), None
    num_models = jax.tree.leaves(params)[0].shape[0]
    num_points = {**metrics_lib.DEFAULTS, **overrides}["num_train"]
    plan = resolve_backend(backend, num_models, num_points)
    plan = {n: b for n, b in plan.items() if n in names}
    t0 = time.time()
    codes = jax.block_until_ready(codes_lib.grid_codes(encode_fn, params, joints, batch))
    logging.info(
        "grid codes, %d models x %d rows (device): %.2f s",
        codes.shape[0],
        codes.shape[1],
        time.time() - t0,
    )
    dev = tuple(n for n in DEVICE_ORDER if plan.get(_HOST_OF.get(n, n)) == "device")
    rows = device_suite_rows(codes, sizes, key, overrides, dev, padded, workers)
    host_names = tuple(n for n in names if plan[n] == "host")
    if host_names:  # the host algorithms on the same grid codes
        host_codes = np.asarray(codes)
        for m, row in enumerate(rows):
            rep = metric_utils.grid_representation(host_codes[m], sizes)
            row.update(_host_metrics(rep, sizes, key, overrides, host_names, m, len(rows)))
    for m, row in enumerate(rows):
        logging.info("disentanglement, model %d: %s", m, {k: round(v, 3) for k, v in row.items()})
    return rows, codes


def cyclic_scores(encode_fn, params, joints, sizes, key, num_points, codes=None, batch=8192):
    """The cyclic orientation score of every model on MIG's sample (``summarize``d).

    Args:
      key: the suite's key (MIG's points, as ``sampling.mig_points`` of its metric key
        draws them; drawn here on the host, the same bits, without a compile per shape);
      num_points: MIG's sample size (the suite's ``num_train``); codes: the grid codes
        [M, N_grid, L] if the device suite computed them, else the sample is encoded.

    Returns:
      one dict per model (``cyclic.summarize``), or M empty dicts with fewer than 2 codes.
    """
    sizes = tuple(int(n) for n in sizes)
    f = metric_utils.sample_factors(sampling.metric_key(key, "mig"), int(num_points), sizes)
    rows = np.ravel_multi_index(tuple(f.T), sizes)  # C order, as factor_grid's rows
    k = task_space.K_ORIENT
    if codes is None:
        codes = codes_lib.grid_codes(encode_fn, params, joints, batch, rows=rows)
        rows = np.arange(len(rows))  # the codes are the sample's own
    if codes.shape[-1] < 2:
        return [{} for _ in range(codes.shape[0])]
    out = _cyclic_at_rows(codes, np.asarray(rows, np.int32), f[:, k], sizes[k])
    return cyclic.summarize(out, factor_grid.FACTOR_NAMES[k])


@functools.partial(jax.jit, static_argnums=3)
def _cyclic_at_rows(codes, rows, factor, num_values: int):
    """``cyclic_score_all_models`` of codes [M, N_grid, L] at rows [N], the gather in the
    same compile (an eager gather compiles its own small programs, and on a CPU a compile
    waits while the executed ISO's replay compiles beside it)."""
    return cyclic.cyclic_score_all_models(codes[:, rows], factor, num_values)


def task_space_metric(
    config, encode_fn, decode_fn, params, joints, rows, kl, robot, ring_pair=None
):
    """Task-space traversal metric of every model on the tasks ``rows``.

    Args:
      config: the run config (``eval.traversal_range``, ``traversal_steps``,
        ``ring_traversal_steps``, ``inactive_kl``, ``data``); rows: [N] dataset rows;
        kl: [M, L] mean KL per code (nats; the ISO pass's, so active codes agree with
        Fig. 8); robot: a Scara; ring_pair: optional [M, 2] int, each model's
        orientation ring (``orientation_ring_pair`` of ``cyclic_scores``): the ring is
        also traversed as one unit (``task_space``'s ``ring_*`` outputs).

    Returns:
      (``task_space.task_traversal_all_models`` output on the host, values [S]).
    """
    ev = config.eval
    values = np.linspace(*(float(v) for v in ev.traversal_range), int(ev.traversal_steps))
    result = task_space.task_traversal_all_models(
        encode_fn,
        decode_fn,
        params,
        joints[jnp.asarray(rows)],
        values,
        config.data,
        robot,
        float(ev.inactive_kl),
        kl=jnp.asarray(kl, jnp.float32),
        ring_pair=ring_pair,
        ring_steps=int(ev.ring_traversal_steps),
    )
    return jax.device_get(result), values


# task_space.summarize's fields that hold a factor's name (None: no factor), not a number.
NAME_KEYS = ("task_ring_controls",)


def task_space_rows(result) -> list[dict]:
    """``task_space.summarize`` with undefined scalars as NaN (report.json writes null),
    so that aggregating over seeds never meets a None. The names stay names:
    ``task_ring_controls`` is None where the ring unit controls no factor."""
    out = []
    for row in task_space.summarize(result):
        out.append({k: (np.nan if v is None and k not in NAME_KEYS else v) for k, v in row.items()})
    return out


def figure_task_curves(result, models: Sequence[int], num_tasks: int = 16) -> dict:
    """The task-space figure's arrays of the figure models: the first ``num_tasks`` of
    the traversed tasks drawn (the medians of fewer lines), leaves [len(models), ...]."""
    pick = np.asarray(list(models), np.int64)
    keep = ("curves", "active", "kl", "controls", "purity")
    keep += tuple(
        k
        for k in ("ring_curves", "ring_pair", "ring_controls", "ring_purity", "ring_valid")
        if k in result
    )
    out = {k: np.asarray(result[k])[pick] for k in keep}
    out["curves"] = out["curves"][:, :, :, :num_tasks]
    if "ring_curves" in out:
        out["ring_curves"] = out["ring_curves"][:, :, :num_tasks]
    return out


def check_figure_models(chosen, num_models: int) -> None:
    """Raises ConfigError for an ``eval.figure_models`` index outside 0..M-1."""
    bad = [int(m) for m in chosen if not 0 <= int(m) < num_models]
    if bad:
        raise ConfigError(f"eval.figure_models {bad} not in 0..{num_models - 1}")
