"""Evaluation throughput: the vmapped, chunked reconstruction and ISO 9283 passes.

    python -m experiments.bench_evaluate                                  # full size (GPU)
    python -m experiments.bench_evaluate --models=2 --num_positions=4 --num_orientations=8 \
        --iso_tasks=64 --baseline_tasks=8                                 # small, CPU
    python experiments/bench_evaluate.py --models=4 --metrics_only --num_train=10000  # suite
    python experiments/bench_evaluate.py --study=1,15,60                  # whole evaluation

Study (``--study=M,...``): per M, every stage of the evaluation (grid codes, each metric,
ISO 9283, executed ISO, task-space traversals, cyclic score, figures) on the per-model
host path (one model at a time, ``--host_models`` of them, scaled to M; the jitted
passes' compile already paid) and on the vmapped device path (all M at once: the first
call, i.e. compile and run, and a timed repeat). With ``--padded`` (default), SAP and
explicitness are timed a second time with ``padded=True`` (all factors one solver at the
largest class count: a shorter compile, more work), in rows of their own.

Ours: ``decoding.reconstruction`` (decoded mean of every test task, all M models vmapped
in one jitted chunk of ``--decode_batch`` rows per model) and ``decoding.iso_scores`` (n =
``--num_decodings`` decodings per task, FK, AT/RT). Baseline: the plain loop a first
version would write: for each model and each task, one jitted call that samples and
decodes the n decodings, then FK and ISO 9283 in NumPy on the host. Random-init models
(the speed does not depend on the weights). Each measurement runs once to compile, then
is timed. Prints one line per measurement, then a table with the speed-up.

Metric suite (``--metrics``): the grid codes of all M models in one pass
(``metrics.device.codes.grid_codes``), then each available device metric for all M
models at once (``metrics.device.suite.compute_all_device``; first call = compilation
and run, then a timed repeat) against the host's ``run_metric`` of the same metric on
the same points, one model at a time, for ``--host_models`` models (per-model seconds;
the host's ``modularity`` also fits explicitness, ``mig`` includes JEMMIG and the pairs).
"""

from __future__ import annotations

import math
import os
import time

import jax
import numpy as np
from absl import app, flags

from configs import default
from dvae_jax import data, decoding, models
from dvae_jax import robot as robot_lib

_MODELS = flags.DEFINE_integer("models", 15, "M, models evaluated together.")
_POSITIONS = flags.DEFINE_integer("num_positions", 32, "Grid positions per axis.")
_ORIENT = flags.DEFINE_integer("num_orientations", 40, "Grid orientations.")
_ISO_TASKS = flags.DEFINE_integer("iso_tasks", 1000, "ISO 9283 test tasks.")
_NUM_DEC = flags.DEFINE_integer("num_decodings", 100, "n decodings per task.")
_BATCH = flags.DEFINE_integer("decode_batch", 8192, "Decoder rows per model per chunk.")
_BASELINE_TASKS = flags.DEFINE_integer("baseline_tasks", 50, "Tasks per model the loop times.")
_METRICS = flags.DEFINE_bool("metrics", True, "Also time the metric suite, device vs host.")
_METRICS_ONLY = flags.DEFINE_bool("metrics_only", False, "Only the metric suite.")
_NUM_TRAIN = flags.DEFINE_integer("num_train", 10000, "Metric train points (host default).")
_NUM_TEST = flags.DEFINE_integer("num_test", 5000, "Metric test points / eval votes.")
_HOST_MODELS = flags.DEFINE_integer("host_models", 1, "Models the host suite is timed on.")
_STUDY = flags.DEFINE_list(
    "study", [], "M values (e.g. 1,15,60): the whole evaluation, host path vs device path."
)
_PADDED = flags.DEFINE_bool(
    "padded", True, "Study: SAP and explicitness also with padded=True (one solver)."
)
_EXEC_TASKS = flags.DEFINE_integer("exec_tasks", 10, "Executed-ISO tasks (x n decodings).")
_TASK_TASKS = flags.DEFINE_integer("task_tasks", 64, "Task-space traversal tasks.")
_DCI_MAX = flags.DEFINE_integer(
    "device_dci_max_models", 1000, "Time the device DCI only up to this M (CPU: slow)."
)


def _numpy_iso(attained, commanded):
    """AT, RT of one task in NumPy: attained [n, T, 3], commanded [T, 3] -> floats (m)."""
    bary = attained.mean(0)
    dist = np.linalg.norm(attained - bary, axis=-1)
    rt = dist.mean(0) + 3.0 * dist.std(0, ddof=1)
    return np.linalg.norm(bary - commanded, axis=-1).max(), rt.max()


def _timed(fn):
    fn()  # compile
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main(argv):
    del argv
    config = default.get_config()
    config.data.num_positions = _POSITIONS.value
    config.data.num_orientations = _ORIENT.value
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(dataset.joints.shape[0], 0.1, 0)
    num_models, n = _MODELS.value, _NUM_DEC.value
    if _STUDY.value:
        rows = []
        for m in _STUDY.value:
            rows += _study(config, robot, dataset, test_idx, int(m), _study_flags())
        _study_table(rows)
        return
    model = models.from_config(config)
    x0 = dataset.joints[:2]
    keys = jax.random.split(jax.random.key(0), num_models)
    params = jax.vmap(lambda k: model.init(k, x0, k)["params"])(keys)
    enc, dec = decoding.model_fns(model)
    key = jax.random.key(1)
    iso_idx = decoding.select_tasks(test_idx, _ISO_TASKS.value, key)
    print(
        f"device {jax.devices()[0].device_kind}; M = {num_models}; {len(test_idx)} test "
        f"tasks; ISO on {len(iso_idx)} x {n} decodings"
    )
    rows = []
    if _METRICS.value or _METRICS_ONLY.value:
        rows += _metric_suite(config, enc, params, dataset.joints, key)
    if _METRICS_ONLY.value:
        _table(rows)
        return

    def rec():
        out = decoding.reconstruction(
            enc, dec, params, dataset.joints, test_idx, robot, _BATCH.value
        )
        return out["mse"]

    t = _timed(rec)
    rate = num_models * len(test_idx) / t
    rows.append(("reconstruction (ours)", t, rate))
    print(f"reconstruction: {t:.2f} s, {rate:.3g} decoded tasks/s")

    def iso():
        return decoding.iso_scores(
            enc, dec, params, dataset.joints, iso_idx, robot, n, key, _BATCH.value
        )["accuracy"]

    t = _timed(iso)
    ours = num_models * len(iso_idx) * n / t
    rows.append(("ISO 9283 (ours)", t, ours))
    print(f"ISO 9283: {t:.2f} s, {ours:.3g} decodings/s")

    @jax.jit
    def one_task(p, x, k):
        xs, _, _ = decoding.sample_decodings(enc, dec, p, x[None], k[None], n)
        return xs[0]

    base_idx = iso_idx[: _BASELINE_TASKS.value]

    def baseline():
        for m in range(num_models):
            p = jax.tree.map(lambda a, m=m: a[m], params)
            for r in base_idx:
                xs = np.asarray(one_task(p, dataset.joints[r], jax.random.fold_in(key, r)))
                att = np.asarray(robot_lib.fk(robot_lib.denormalize(xs, robot), robot))
                cmd = np.asarray(robot_lib.fk(robot_lib.denormalize(dataset.joints[r], robot)))
                _numpy_iso(att, cmd)

    t = _timed(baseline)
    base = num_models * len(base_idx) * n / t
    rows.append(("ISO 9283 (baseline loop)", t, base))
    print(f"ISO baseline: {t:.2f} s for {len(base_idx)} tasks/model, {base:.3g} decodings/s")

    _table(rows)
    print(f"\nISO speed-up, ours / baseline: {ours / base:.1f}x")


def _study_flags() -> dict:
    return {
        "iso_tasks": _ISO_TASKS.value,
        "num_decodings": _NUM_DEC.value,
        "decode_batch": _BATCH.value,
        "num_train": _NUM_TRAIN.value,
        "num_test": _NUM_TEST.value,
        "host_models": _HOST_MODELS.value,
        "exec_tasks": _EXEC_TASKS.value,
        "task_tasks": _TASK_TASKS.value,
        "device_dci_max_models": _DCI_MAX.value,
        "padded": _PADDED.value,
    }


def _table(rows):
    print("\n| measurement | seconds | rate |\n|---|---:|---:|")
    for name, t, r in rows:
        print(f"| {name} | {t:.2f} | {r:.3g}/s |")


def _metric_suite(config, enc, params, joints, key):
    """Rows (name, seconds, models/s): grid codes, then per metric device vs host."""
    from dvae_jax import factor_grid
    from dvae_jax import metrics as host
    from dvae_jax.metrics import utils
    from dvae_jax.metrics.device import codes as codes_lib
    from dvae_jax.metrics.device import suite

    sizes = factor_grid.factor_sizes(config.data)
    num_models = jax.tree.leaves(params)[0].shape[0]
    overrides = {"num_train": _NUM_TRAIN.value, "num_test": _NUM_TEST.value}
    out = []
    t = _timed(lambda: jax.block_until_ready(codes_lib.grid_codes(enc, params, joints)))
    codes = codes_lib.grid_codes(enc, params, joints)
    out.append((f"grid codes, {joints.shape[0]} rows x M (device)", t, num_models / t))
    print(f"grid codes: {t:.2f} s for {num_models} models x {joints.shape[0]} rows")
    host_codes = np.asarray(codes)
    for name in suite.available_metrics():
        t0 = time.perf_counter()
        suite.compute_all_device(codes, sizes, key, metrics=(name,), **overrides)
        first = time.perf_counter() - t0
        t = _timed(
            lambda n=name: suite.compute_all_device(codes, sizes, key, metrics=(n,), **overrides)
        )
        out.append((f"{name}, M models (device; first call {first:.1f} s)", t, num_models / t))
        print(f"{name} device: first call {first:.2f} s, then {t:.2f} s for {num_models} models")
        host_name = "modularity" if name == "explicitness" else name
        index = host.METRIC_NAMES.index(host_name)
        per_model = []
        for m in range(min(_HOST_MODELS.value, num_models)):
            rep = utils.grid_representation(host_codes[m], sizes)
            t0 = time.perf_counter()
            host.run_metric(host_name, rep, sizes, jax.random.fold_in(key, index), **overrides)
            per_model.append(time.perf_counter() - t0)
        if per_model:
            t = float(np.mean(per_model))
            out.append((f"run_metric({host_name!r}), per model (host)", t, 1.0 / t))
            print(f"{host_name} host: {', '.join(f'{v:.2f}' for v in per_model)} s per model")
    return out


def _clock(fn):
    """(seconds of the first call, seconds of a repeat, result): compile+run, then run."""
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return first, time.perf_counter() - t0, out


def _study(config, robot, dataset, test_idx, num_models, f) -> list[tuple]:
    """One study size M: each evaluation stage on the per-model host path (one model at a
    time; the host suite on ``host_models`` models, scaled to M) and on the vmapped device
    path (all M at once). Rows: (M, stage, host s for M models, device first, device s)."""
    import dataclasses

    from dvae_jax import eval_metrics, evaluate, factor_grid, figures, model_grid
    from dvae_jax.metrics.device import codes as codes_lib
    from dvae_jax.replay import models as replay_models

    model = models.from_config(config)
    keys = jax.random.split(jax.random.key(0), num_models)
    params = jax.jit(jax.vmap(lambda k: model.init(k, dataset.joints[:2], k)["params"]))(keys)
    enc, dec = decoding.model_fns(model)
    sizes = factor_grid.factor_sizes(config.data)
    key, n = jax.random.key(1), int(f["num_decodings"])
    iso_idx = decoding.select_tasks(test_idx, f["iso_tasks"], key)
    over = {"num_train": f["num_train"], "num_test": f["num_test"]}
    over["num_variance_estimate"] = f["num_train"]
    nh = min(num_models, f["host_models"])
    scale = num_models / nh

    def one(m):
        return jax.tree.map(lambda a: a[m : m + 1], params)

    def per_model(fn, results=None):
        """Seconds for ``fn(m)`` over the host models, scaled to M (their outputs
        appended to ``results``). The jitted passes run once on model 0 first, untimed:
        their one-model programs' compile is paid once per evaluation, not per model
        (without it, a study of one M alone charges that compile to every model)."""
        jax.block_until_ready(fn(0))
        t0 = time.perf_counter()
        for m in range(nh):
            out = jax.block_until_ready(fn(m))
            if results is not None:
                results.append(out)
        return scale * (time.perf_counter() - t0)

    rows = []
    first, t, codes = _clock(lambda: codes_lib.grid_codes(enc, params, dataset.joints))
    host_codes = []  # the host path: encoder means per model
    host_t = per_model(lambda m: codes_lib.grid_codes(enc, one(m), dataset.joints), host_codes)
    host_codes = [np.asarray(c) for c in host_codes]
    rows.append((num_models, "grid codes", host_t, first, t))
    from dvae_jax import metrics as host
    from dvae_jax.metrics import utils
    from dvae_jax.metrics.device import suite

    for name in eval_metrics.DEVICE_ORDER:
        first = t = math.nan
        if name != "dci" or num_models <= f["device_dci_max_models"]:
            first, t, _ = _clock(
                lambda nm=name: suite.compute_all_device(codes, sizes, key, metrics=(nm,), **over)
            )
        host_t = math.nan
        if name != "explicitness":  # the host's modularity fits explicitness too
            t0 = time.perf_counter()
            for m in range(nh):
                rep = utils.grid_representation(host_codes[m][0], sizes)
                host.compute_all(rep, sizes, key, metrics=(name,), **over)
            host_t = scale * (time.perf_counter() - t0)
        rows.append((num_models, f"metric {name}", host_t, first, t))
        if f["padded"] and name in ("sap", "explicitness"):  # the other layout, same run
            first, t, _ = _clock(
                lambda nm=name: suite.compute_all_device(
                    codes, sizes, key, metrics=(nm,), padded=True, **over
                )
            )
            rows.append((num_models, f"metric {name}, padded=True", math.nan, first, t))

    def iso(p):
        return decoding.iso_scores(
            enc, dec, p, dataset.joints, iso_idx, robot, n, key, f["decode_batch"]
        )

    first, t, iso_all = _clock(lambda: iso(params))
    rows.append((num_models, "ISO 9283 (FK)", per_model(lambda m: iso(one(m))), first, t))

    cfg = default.get_config()
    cfg.data, cfg.eval.num_decodings = config.data, n
    cfg.eval.iso_executed_tasks = f["exec_tasks"]
    cfg.eval.task_space_tasks = f["task_tasks"]
    table = [{"index": m, "beta": 1.0, "seed": m} for m in range(num_models)]
    ctx = evaluate.EvalContext(
        robot, dataset, enc, dec, params, table, iso_idx, iso_all, jax.random.key(cfg.eval.seed)
    )
    first, t, _ = _clock(lambda: replay_models.iso_executed(cfg, ctx)["accuracy"])
    host_t = per_model(  # the replayer and its compile reused, as one evaluation does
        lambda m: replay_models.iso_executed(cfg, dataclasses.replace(ctx, params=one(m)))
    )
    rows.append((num_models, "ISO 9283 executed (MJX)", host_t, first, t))

    kl = np.mean(iso_all["kl"], axis=1)
    task_rows = decoding.select_tasks(test_idx, f["task_tasks"], jax.random.fold_in(key, 5))

    def task(p, k):
        return eval_metrics.task_space_metric(cfg, enc, dec, p, dataset.joints, task_rows, k, robot)

    first, t, (result, values) = _clock(lambda: task(params, kl))
    host_t = per_model(lambda m: task(one(m), kl[m : m + 1]))
    rows.append((num_models, "task-space traversals", host_t, first, t))
    first, t, _ = _clock(
        lambda: eval_metrics.cyclic_scores(enc, params, dataset.joints, sizes, key, 10000, codes)
    )
    rows.append((num_models, "cyclic orientation score", math.nan, first, t))

    import tempfile

    workdir = tempfile.mkdtemp(prefix="bench_figs_")
    ctx = dataclasses.replace(ctx, task_space=result, task_values=values)
    rep = {"models": [{**model_grid.model_fields(e), "rec_loss": 1.0, "mig": 0.1} for e in table]}
    t0 = time.perf_counter()
    paths = figures.write_figures(cfg, workdir, rep, ctx)
    paths += evaluate.write_task_space_figures(cfg, workdir, rep, ctx)
    rows.append(
        (num_models, f"figures ({len(paths)} files)", math.nan, time.perf_counter() - t0, 0)
    )
    for r in rows:
        print(
            f"M = {r[0]}: {r[1]}: host {r[2]:.2f} s, device first {r[3]:.2f} s, then {r[4]:.2f} s"
        )
    print(f"load average: {os.getloadavg()}")
    return rows


def _study_table(rows):
    print(
        "\n| M | stage | host path, per model x M (s) | device, first call (s) | device (s) |"
        "\n|---:|---|---:|---:|---:|"
    )

    def cell(v):
        return "—" if not math.isfinite(v) else f"{v:.2f}"

    for m, stage, h, first, t in rows:
        print(f"| {m} | {stage} | {cell(h)} | {cell(first)} | {cell(t)} |")


if __name__ == "__main__":
    app.run(main)
