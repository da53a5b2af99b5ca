"""The evaluation's metric backends, task-space and cyclic columns, and the batched
executed ISO 9283.

Truth: the host suite (``metrics.compute_all`` per model, NumPy / scikit-learn / the
NumPy tree learner) for the device backend; ``task_space`` and ``metrics.cyclic`` called
directly for the report columns; one-model replays for the batched executed ISO.
"""

import dataclasses
import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import default, tiny
from dvae_jax import data, eval_metrics, evaluate, factor_grid, report, task_space
from dvae_jax import robot as robot_lib
from dvae_jax.errors import ConfigError
from dvae_jax.metrics import cyclic
from dvae_jax.metrics.device import sampling

T, J, L = 8, 4, 3
SMALL = {"num_train": 300, "num_test": 150}
ROUNDING = 1e-9  # the same float32 codes, float64 sums in another order
LEARNER = 1e-3  # issue 16's tolerance for learner-based scores


def _config():
    c = default.get_config()
    c.data.scales = (0.5, 1.0)
    c.data.num_orientations = 4
    c.data.num_positions = 2
    c.data.num_points = T
    c.data.test_fraction = 0.25
    c.eval.num_test_tasks = 12
    c.eval.num_decodings = 4
    c.eval.traversal_steps = 3
    c.eval.metric_num_train, c.eval.metric_num_test = SMALL["num_train"], SMALL["num_test"]
    c.eval.task_space_tasks = 8
    c.eval.iso_executed = False
    return c


MODELS = [
    {"index": 0, "beta": 1.0, "seed": 0},
    {"index": 1, "beta": 1.0, "seed": 1},
    {"index": 2, "beta": 5.0, "seed": 0},
]


# A linear-tanh codec with L codes, one matrix per model: codes that carry the factors
# unevenly (neither perfect nor random), decodings that depend on every code.
def _enc(p, x):
    mu = jnp.tanh(x.reshape(x.shape[0], -1) @ p["A"])
    return mu, jnp.full_like(mu, -3.0) + p["lv"]


def _dec(p, z):
    return jnp.tanh(z @ p["A"].T).reshape(z.shape[0], T, J)


@pytest.fixture(scope="module")
def setup():
    config = _config()
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(dataset.joints.shape[0], 0.25, 0)
    a = np.random.default_rng(0).normal(0.0, 0.4, (3, T * J, L)).astype(np.float32)
    params = {"A": jnp.asarray(a), "lv": jnp.asarray([0.0, -1.0, 0.5], jnp.float32)}
    return config, robot, dataset, test_idx, params


def test_resolve_backend():
    def plan(backend, m, n, platform):
        return eval_metrics.resolve_backend(backend, m, n, platform)

    # A CPU, many models: the device suite, DCI on the host trees.
    many = plan("auto", 60, 10000, "cpu")
    assert many["dci"] == "host"
    assert {v for k, v in many.items() if k != "dci"} == {"device"}
    # A CPU, a few models (configs/tiny.py: 3 x 1,000 points; quick.py: 2 x 2,000): all
    # on the host; one model at full size: beta-VAE, FactorVAE and SAP stay there too.
    assert set(plan("auto", 3, 1000, "cpu").values()) == {"host"}
    assert set(plan("auto", 2, 2000, "cpu").values()) == {"host"}
    assert set(plan("auto", 1, 10000, "cpu").values()) == {"host"}
    mid = plan("auto", 8, 10000, "cpu")  # 80,000 model-points: SAP's budget, no other's
    assert mid["sap"] == "host" and mid["dci"] == "host" and mid["mig"] == "device"
    # The boundary is M x N <= budget, in either factor.
    for name, budget in eval_metrics.CPU_HOST_BUDGET.items():
        if math.isfinite(budget):
            assert plan("auto", 1, budget, "cpu")[name] == "host"
            assert plan("auto", 1, budget + 1, "cpu")[name] == "device"
            assert plan("auto", budget // 1000 + 1, 1000, "cpu")[name] == "device"
    # An accelerator: always the device, for any M; explicit choices are kept.
    assert set(plan("auto", 1, 1000, "gpu").values()) == {"device"}
    assert set(plan("host", 60, 10000, "gpu").values()) == {"host"}
    assert set(plan("device", 1, 1000, "cpu").values()) == {"device"}
    with pytest.raises(ValueError, match="metrics_backend"):
        eval_metrics.resolve_backend("tpu-ish", 1, 1000)


def test_bad_backend_and_figure_models_are_config_errors(setup):
    config, _, dataset, test_idx, params = setup
    for field, value, match in (
        ("metrics_backend", "gpu", "metrics_backend"),
        ("figure_models", (5,), "figure_models"),
        ("task_space_tasks", -1, "task_space_tasks"),
        ("ring_traversal_steps", 2, "ring_traversal_steps"),
        ("device_suite_workers", -1, "device_suite_workers"),
    ):
        c = _config()
        c.eval[field] = value
        with pytest.raises(ConfigError, match=match):
            evaluate.evaluate_models(c, _enc, _dec, params, MODELS, dataset, test_idx)


def test_device_suite_on_threads_gives_the_one_thread_scores(setup):
    # Truth: the same metrics called one after another. Threads only overlap the traces
    # and compiles; a metric whose keys or points depended on its neighbours (or an x64
    # scope leaking between threads) would change a score.
    config, _, dataset, _, params = setup
    sizes = factor_grid.factor_sizes(config.data)
    codes = jax.vmap(lambda p: _enc(p, dataset.joints)[0])(params)  # [3, N_grid, L]
    names = ("mig", "modularity", "beta_vae", "factor_vae")
    over = {**SMALL, "num_variance_estimate": 300, "batch_size": 16}
    key = jax.random.key(5)
    one = eval_metrics.device_suite_rows(codes, sizes, key, over, names, workers=1)
    many = eval_metrics.device_suite_rows(codes, sizes, key, over, names, workers=4)
    assert one == many
    assert set(one[0]) >= {"mig", "modularity", "beta_vae", "factor_vae"}
    assert len({r["mig"] for r in one}) == 3  # three different models, not one row copied


def test_suite_workers(monkeypatch):
    assert eval_metrics.suite_workers(3) == 3
    monkeypatch.setattr(jax, "default_backend", lambda: "cpu")
    assert eval_metrics.suite_workers(0) == 1
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert eval_metrics.suite_workers(0) == len(eval_metrics.DEVICE_ORDER)
    with pytest.raises(ValueError, match="device_suite_workers"):
        eval_metrics.suite_workers(-1)


def test_padded_classifiers_default_follows_the_backend(monkeypatch):
    # The default (None) pads where the H200 measured it faster and not on a CPU; a set
    # value wins on either.
    assert _config().eval.device_padded_classifiers is None
    assert _config().eval.device_suite_workers == 0
    for backend, auto in (("cpu", False), ("gpu", True), ("tpu", True)):
        monkeypatch.setattr(jax, "default_backend", lambda b=backend: b)
        assert eval_metrics.padded_classifiers(None) is auto
        assert eval_metrics.padded_classifiers(True) is True
        assert eval_metrics.padded_classifiers(False) is False


@pytest.mark.parametrize("budget", [0, None])
def test_device_and_host_backends_agree(setup, monkeypatch, budget):
    # "auto" on a CPU against the per-model host suite, on the same points. Budget 0 (as
    # for many models): MIG, modularity, FactorVAE on the device, DCI on the host trees
    # over the grid codes. The real budgets (3 models x 300 points): every metric on the
    # host algorithms over the grid codes.
    config, _, dataset, _, params = setup
    if budget is not None:
        zero = {k: (v if k == "dci" else budget) for k, v in eval_metrics.CPU_HOST_BUDGET.items()}
        monkeypatch.setattr(eval_metrics, "CPU_HOST_BUDGET", zero)
    want = "device" if budget == 0 else "host"
    assert eval_metrics.resolve_backend("auto", 3, SMALL["num_train"])["mig"] == want
    sizes = factor_grid.factor_sizes(config.data)
    key = jax.random.key(3)
    over = {**SMALL, "num_variance_estimate": 300}
    names = ("mig", "dci", "modularity", "factor_vae")
    host, none = eval_metrics.disentanglement(
        _enc, params, dataset.joints, sizes, key, over, "host", names=names
    )
    assert none is None
    auto, codes = eval_metrics.disentanglement(
        _enc, params, dataset.joints, sizes, key, over, "auto", names=names
    )
    assert codes.shape == (3, dataset.joints.shape[0], L)
    for m in range(3):
        assert set(auto[m]) == set(host[m])  # explicitness comes with modularity, as on the host
        for k, v in auto[m].items():
            tol = LEARNER if k.startswith(("dci", "explicitness")) else ROUNDING
            assert v == pytest.approx(host[m][k], abs=tol), (m, k)
    assert 0.0 < host[0]["mig"] < 1.0 and host[0]["mig"] != host[2]["mig"]  # not degenerate


def test_cyclic_scores_read_migs_sample_with_or_without_grid_codes(setup):
    # Truth: the device sampler's MIG points, encoded and scored directly.
    config, _, dataset, _, params = setup
    sizes = factor_grid.factor_sizes(config.data)
    key = jax.random.key(3)
    rows, f = sampling.mig_points(sampling.metric_key(key, "mig"), 300, sizes)
    z = jax.vmap(lambda p: _enc(p, dataset.joints[rows])[0])(params)
    want = cyclic.summarize(cyclic.cyclic_score_all_models(z, f[:, 2], sizes[2]))
    codes = jax.vmap(lambda p: _enc(p, dataset.joints)[0])(params)  # the grid codes
    for given in (None, codes):
        got = eval_metrics.cyclic_scores(_enc, params, dataset.joints, sizes, key, 300, given)
        assert len(got) == 3
        for g, w in zip(got, want, strict=True):
            assert g["orientation_ring_pair"] == w["orientation_ring_pair"]
            for k in ("orientation_ring_score", "orientation_single_code"):
                assert g[k] == pytest.approx(w[k], abs=1e-6), k
    assert len({round(g["orientation_ring_score"], 6) for g in want}) > 1  # not degenerate


def test_report_has_task_space_and_ring_columns(setup, tmp_path):
    config, robot, dataset, test_idx, params = setup
    config = _config()
    config.eval.metrics_backend = "host"  # the backends agree (above); the columns here
    rep, ctx = evaluate.evaluate_models(config, _enc, _dec, params, MODELS, dataset, test_idx)
    report.write_report(rep, str(tmp_path))
    loaded = json.load(open(tmp_path / "report.json"))
    assert loaded["settings"]["task_space_tasks"] == 8

    # Truth: the two metrics called directly, on the same tasks, KL and sample.
    key = jax.random.key(config.eval.seed)
    rows = evaluate.dec_lib.select_tasks(test_idx, 8, jax.random.fold_in(key, 5))
    kl = jnp.asarray(np.mean(ctx.iso["kl"], axis=1))
    values = np.linspace(-2.5, 2.5, 3)
    sizes = factor_grid.factor_sizes(config.data)
    mig_rows, f = sampling.mig_points(
        sampling.metric_key(jax.random.fold_in(key, 3), "mig"), 300, sizes
    )
    z = jax.vmap(lambda p: _enc(p, dataset.joints[mig_rows])[0])(params)
    ring = cyclic.summarize(cyclic.cyclic_score_all_models(z, f[:, 2], sizes[2]))
    want = task_space.summarize(
        task_space.task_traversal_all_models(
            _enc,
            _dec,
            params,
            dataset.joints[rows],
            values,
            config.data,
            robot,
            0.01,
            kl=kl,
            ring_pair=np.array([r["orientation_ring_pair"] for r in ring]),  # the cyclic pair
            ring_steps=int(config.eval.ring_traversal_steps),
        )
    )
    for m, entry in enumerate(loaded["models"]):
        for k in ("task_score", "task_coverage", "task_active_codes", "orientation_ring_score"):
            assert entry[k] is not None and math.isfinite(entry[k]), (m, k)
        assert 0.0 <= entry["task_score"] <= 1.0
        assert entry["task_score"] == pytest.approx(want[m]["task_score"], abs=1e-6)
        assert entry["task_ring_pair"] == ring[m]["orientation_ring_pair"]
        for k in ("task_ring_score", "task_ring_orientation_deg", "task_readback_scale_pct"):
            assert entry[k] == pytest.approx(want[m][k], rel=1e-5, abs=1e-6), (m, k)
        for k in ("task_median_leakage_mm", "task_median_leakage_deg"):
            if want[m][k] is None:
                assert entry[k] is None
            else:
                assert entry[k] == pytest.approx(want[m][k], rel=1e-5), (m, k)
        assert entry["orientation_ring_score"] == pytest.approx(
            ring[m]["orientation_ring_score"], abs=1e-6
        )
        assert entry["orientation_ring_pair"] == ring[m]["orientation_ring_pair"]
        assert len(entry["task_purity"]) == L
    md = (tmp_path / "report.md").read_text()
    assert "Task-space score" in md and "Orientation ring score" in md

    # The task-space figure of the figure models (first seed per beta: models 0 and 2).
    paths = evaluate.write_task_space_figures(config, str(tmp_path), rep, ctx)
    assert [os.path.basename(p).split("_")[3] for p in paths] == ["model0", "model2"]
    for p in paths:
        with open(p, "rb") as fh:
            assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    config.eval.figure_models = (1,)
    paths = evaluate.write_task_space_figures(config, str(tmp_path), rep, ctx)
    assert len(paths) == 1 and "model1_" in paths[0]


# --- the executed ISO 9283 of all models in one replay batch ----------------------------


def _stub_enc(p, x):
    mu = x.reshape(x.shape[0], -1)
    return mu, jnp.broadcast_to(p["logvar"], mu.shape)


def _stub_dec(p, z):
    return z.reshape(z.shape[0], -1, J) + p["bias"]


@pytest.mark.slow  # an MJX compile, ~25 s; test_replay_workdir's default test checks the
# batched pass against NumPy-rebuilt decodings replayed model by model
def test_batched_executed_iso_equals_per_model():
    from dvae_jax.replay import models as replay_models

    config = tiny.get_config()
    config.replay.chunk_size = 8  # 2 models x 2 tasks x 4 decodings = 2 chunks, 1 per model
    config.eval.num_test_tasks = 0
    config.eval.num_decodings = 4
    config.eval.iso_executed_tasks = 2
    config.eval.disentanglement = False
    config.eval.task_space_tasks = 0
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(dataset.joints.shape[0], 0.25, 0)
    bias = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.01, 0.0, 0.0]], np.float32)
    params = {"bias": jnp.asarray(bias), "logvar": jnp.full((2,), -12.0, jnp.float32)}
    table = [{"index": 0, "beta": 1.0, "seed": 0}, {"index": 1, "beta": 5.0, "seed": 0}]
    _, ctx = evaluate.evaluate_models(
        config, _stub_enc, _stub_dec, params, table, dataset, test_idx
    )
    both = replay_models.iso_executed(config, ctx)
    rp = ctx.replayer
    assert rp is not None and replay_models.evaluation_replayer(config, ctx) is rp  # built once
    for m in range(2):
        one = dataclasses.replace(ctx, params=jax.tree.map(lambda a, m=m: a[m : m + 1], params))
        alone = replay_models.iso_executed(config, one)
        for k, v in alone.items():
            if k == "positions":
                np.testing.assert_array_equal(both[k], v)
            else:
                # float32 scores of another batch layout: RT (a std) moves by ~1e-7 m
                np.testing.assert_allclose(both[k][m], v[0], rtol=1e-5, atol=5e-7, err_msg=k)
    assert both["accuracy"][1].min() > both["accuracy"][0].max()  # the offset shows


# --- the whole report on a trained model, every metric, host against device ----------------


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from dvae_jax import checkpoint, train

    config = tiny.get_config()
    workdir = str(tmp_path_factory.mktemp("tiny"))
    train.train(config, workdir)
    return config, checkpoint.load_trained(config, workdir)


@pytest.mark.slow  # training, then every device metric compiled: ~2.5 min on the shared CPU
def test_trained_model_reports_agree_host_and_device(trained, monkeypatch):
    config, (model, params, table) = trained
    encode_fn, decode_fn = evaluate.dec_lib.model_fns(model)
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(dataset.joints.shape[0], config.data.test_fraction, 0)
    reports = {}
    for backend in ("host", "device"):
        c = tiny.get_config()
        c.eval.metric_num_train, c.eval.metric_num_test = 300, 150
        c.eval.num_decodings, c.eval.iso_executed = 8, False
        c.eval.metrics_backend = backend
        reports[backend], _ = evaluate.evaluate_models(
            c, encode_fn, decode_fn, params, table, dataset, test_idx
        )
    # scikit-learn's lbfgs stops at tol 1e-4 (7 iterations on these codes); the device
    # solves the convex problem to its optimum. The reference for the logistic scores is
    # scikit-learn run to that optimum, on the same points.
    import sklearn.linear_model

    class Converged(sklearn.linear_model.LogisticRegression):
        def __init__(self, **kw):
            super().__init__(**{"tol": 1e-10, "max_iter": 100000, **kw})

    monkeypatch.setattr(sklearn.linear_model, "LogisticRegression", Converged)
    sizes = factor_grid.factor_sizes(config.data)
    key = jax.random.fold_in(jax.random.key(int(config.eval.seed)), 3)
    optimum = eval_metrics.host_suite(
        encode_fn, params, dataset.joints, sizes, key, SMALL, ("modularity", "beta_vae")
    )
    pairs = zip(reports["host"]["models"], reports["device"]["models"], strict=True)
    for m, (h, d) in enumerate(pairs):
        assert set(h) == set(d)
        for k, v in h.items():
            if not isinstance(v, float) or not math.isfinite(v):
                continue
            if k.startswith(("beta_vae", "explicitness")):
                assert d[k] == pytest.approx(optimum[m][k], abs=LEARNER), (m, k)
                # one of 150 eval points whose class margin is below sklearn's tol
                assert d[k] == pytest.approx(v, abs=1.0 / 150 + 1e-9), (m, k)
            else:
                tol = LEARNER if k.startswith(("dci", "sap")) else ROUNDING
                assert d[k] == pytest.approx(v, abs=tol), (m, k)
