"""Physical validation of trained models: --mode=replay on a trained workdir, executed ISO.

Every replay here runs in chunks of 8 tasks at T = 64, so the whole file compiles the MJX
replay twice (without and with paths), and once more in chunks of 12 (the warm-up test).
The tests on a trained workdir (configs/tiny.py at T = 64, trained once per module, then
--mode=replay and --mode=evaluate) and --mode=replay on an untrained workdir are marked
slow (about 2.5 min on the shared 2-core CPU); the default run (executed ISO on a stub
codec, the warm-up, the summaries) compiles the replay twice.
"""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import tiny
from dvae_jax import data, evaluate, factor_grid
from dvae_jax import robot as robot_lib
from dvae_jax.replay import models as replay_models
from dvae_jax.replay import physics as replay
from dvae_jax.replay import report as replay_report
from dvae_jax.replay import summary as replay_summary

T, J = 64, 4
HALF_RANGE = np.array([math.radians(132.0), math.radians(150.0), 0.10, math.radians(360.0)])
LOWER = np.array([-math.radians(132.0), -math.radians(150.0), 0.0, -math.radians(360.0)])


def _config():
    c = tiny.get_config()
    c.data.num_points = T  # the dataset's speeds: the arm tracks them within millimetres
    c.num_epochs = 1
    c.mig_every_epochs = 0
    c.replay.chunk_size = 8  # every pass below has >= 8 tasks: one compile per kind
    c.replay.num_decoded_tasks = 0  # all 8 test tasks
    c.replay.figure_tasks_per_shape = 4  # >= 8 figure tasks, for the same reason
    c.eval.num_test_tasks = 0
    c.eval.num_decodings = 4
    c.eval.iso_executed_tasks = 2
    c.eval.traversal_steps = 3
    c.eval.disentanglement = False
    c.eval.figures = False
    c.eval.figure_models = ()  # the default, one per beta: the replay draws every model
    return c


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    from dvae_jax import train

    config = _config()
    workdir = tmp_path_factory.mktemp("trained")
    train.train(config, str(workdir))
    summary = replay_report.run_replay_mode(config, str(workdir))
    report = evaluate.evaluate_workdir(config, str(workdir))
    return config, workdir, summary, report


def _test_rows(config):
    sizes = factor_grid.factor_sizes(config.data)
    return data.split_indices(math.prod(sizes), config.data.test_fraction, 0)[1], sizes


@pytest.mark.slow
def test_replay_mode_writes_every_model(trained):
    config, workdir, summary, _ = trained
    on_disk = json.loads((workdir / "replay.json").read_text())
    assert on_disk == summary
    assert on_disk["num_tasks"] == 32 and "all" in on_disk  # the dataset part is still there
    models = on_disk["models"]
    assert [(m["index"], m["beta"], m["seed"]) for m in models] == [
        (0, 1.0, 0),
        (1, 5.0, 0),
        (2, 10.0, 0),
    ]
    test_idx, sizes = _test_rows(config)
    # Shape of a row by row-major arithmetic: the shape is the slowest factor.
    per_shape = np.bincount(np.asarray(test_idx) // math.prod(sizes[1:]), minlength=2)
    for m in models:
        dec = m["decoded"]
        assert dec["num_tasks"] == len(test_idx) == 8
        got = [dec["by_shape"][name]["num_tasks"] for name in config.data.shapes]
        assert got == per_shape.tolist()
        for group in [dec["all"], *dec["by_shape"].values()]:
            assert sum(group["status"].values()) == group["num_tasks"]
            assert group["status"]["ok"] == group["num_ok"]
    s = on_disk["settings"]["models"]
    assert s["traversal_reference_shapes"] == list(config.data.shapes)
    assert s["traversal_values"] == pytest.approx([-2.5, 0.0, 2.5])
    figs = {p.name for p in (workdir / "figures").iterdir()}
    assert "replay_paths.png" in figs
    for m in models:
        name = f"replay_decoded_model{m['index']}_beta{m['beta']:g}_seed{m['seed']}.png"
        assert name in figs and (workdir / "figures" / name).stat().st_size > 0


@pytest.mark.slow
def test_traversal_counts_sum_to_the_trajectories(trained):
    config, _, summary, _ = trained
    shapes, codes, steps = 2, config.model.latent_dim, config.eval.traversal_steps
    for m in summary["models"]:
        tr = m["traversals"]
        assert tr["num_tasks"] == shapes * codes * steps
        assert sum(tr["all"]["status"].values()) == tr["num_tasks"]
        assert len(tr["by_code"]) == codes
        assert [c["code"] for c in tr["by_code"]] == list(range(codes))
        assert all(c["num_tasks"] == shapes * steps for c in tr["by_code"])
        assert sum(sum(c["status"].values()) for c in tr["by_code"]) == tr["num_tasks"]
        for k in ("nan", "out_of_limits", "discontinuous", "ok"):
            assert sum(c["status"][k] for c in tr["by_code"]) == tr["all"]["status"][k]
        errs = [c["max_error_m"] for c in tr["by_code"] if c["max_error_m"] is not None]
        if errs:
            assert max(errs) == tr["all"]["max_error_m"]
        assert sum(v["num_tasks"] for v in tr["by_shape"].values()) == tr["num_tasks"]


@pytest.mark.slow
def test_evaluate_reports_executed_iso(trained):
    _, workdir, _, report = trained
    loaded = json.loads((workdir / "report.json").read_text())
    assert loaded["settings"]["iso_executed_tasks"] == 2
    for m in loaded["models"]:
        at, at_fk = m["accuracy_executed_m"], m["accuracy_fk_subset_m"]
        assert at is not None and m["repeatability_executed_m"] is not None
        # Per task |AT_exec - AT_fk| <= E_task, so the means differ by at most max E.
        assert abs(at - at_fk) <= m["executed_tracking_error_max_m"] + 1e-6
        assert 0.0 <= m["executed_ok_fraction"] <= 1.0
    assert "accuracy_executed_m" in loaded["by_beta"]["5"]["mean"]
    assert "MJX-executed pen tip" in (workdir / "report.md").read_text()
    assert report["models"][0]["executed_num_finite_tasks"] == 2


@pytest.mark.slow  # two MJX compiles: ~80 s on the shared CPU
def test_dataset_only_workdir_has_no_models(tmp_path):
    summary = replay_report.run_replay_mode(_config(), str(tmp_path))
    assert "models" not in summary and summary["num_tasks"] == 32
    assert sum(summary["all"]["status"].values()) == 32
    figs = sorted(p.name for p in (tmp_path / "figures").iterdir())
    assert figs == ["replay_paths.png"]


# Stub codec (as tests/test_evaluate.py): z is the flattened trajectory, decoded = z + bias
# in normalised units; the decodings are x + bias + σ ε, smooth enough for the arm.
def _encode(p, x):
    mu = x.reshape(x.shape[0], -1)
    return mu, jnp.broadcast_to(p["logvar"], mu.shape)


def _decode(p, z):
    return z.reshape(z.shape[0], T, J) + p["bias"]


def _fk_np(q):
    """Float64 FK of physical joints [..., J] -> [..., 3] m (paper DH, pen at -d3)."""
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack(
        [0.45 * (np.cos(t1) + np.cos(t12)), 0.45 * (np.sin(t1) + np.sin(t12)), -q[..., 2]], -1
    )


def _iso_np(attained, commanded):
    """Second ISO 9283 implementation: attained [K, n, T, 3], commanded [K, T, 3]."""
    bary = attained.mean(axis=1)
    at = np.linalg.norm(bary - commanded, axis=-1).max(-1)
    dist = np.linalg.norm(attained - bary[:, None], axis=-1)  # [K, n, T]
    rt = (dist.mean(1) + 3.0 * dist.std(1, ddof=1)).max(-1)
    return at, rt


def test_executed_iso_matches_fk_within_tracking_error():
    config = _config()
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    test_idx, _ = _test_rows(config)
    sigma = 2e-4  # normalised: about 0.4 mm of spread at the pen
    bias = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, 0.01, 0.0, 0.0]], np.float32)  # ~10 mm
    params = {
        "bias": jnp.asarray(bias),
        "logvar": jnp.full((2,), 2 * math.log(sigma), jnp.float32),
    }
    table = [{"index": 0, "beta": 1.0, "seed": 0}, {"index": 1, "beta": 5.0, "seed": 0}]
    report, ctx = evaluate.evaluate_models(
        config, _encode, _decode, params, table, dataset, test_idx
    )
    ex = replay_models.add_iso_executed(report, config, ctx)
    n, pos = config.eval.num_decodings, ex["positions"]
    assert ex["accuracy"].shape == (2, 2) and len(pos) == 2
    # The replayed decodings are the ones the FK-based pass scored (same noise, same rows).
    np.testing.assert_allclose(ex["accuracy_fk"], ctx.iso["accuracy"][:, pos], atol=1e-5)
    np.testing.assert_allclose(ex["repeatability_fk"], ctx.iso["repeatability"][:, pos], atol=1e-5)
    e = ex["max_error"]
    assert np.all(e < 5e-3)  # the arm tracks these paths: the bound below is tight
    assert np.all(np.abs(ex["accuracy"] - ex["accuracy_fk"]) <= e + 1e-6)
    rt_bound = 2 * e * (1 + 3 * math.sqrt(n / (n - 1)))
    assert np.all(np.abs(ex["repeatability"] - ex["repeatability_fk"]) <= rt_bound + 1e-6)
    assert ex["accuracy_fk"][1].min() > 4 * e[1].max()  # the offset dominates AT

    # Second implementation: the decodings rebuilt in NumPy, replayed, scored in NumPy.
    rows = ctx.iso_idx[pos]
    noise_key = jax.random.fold_in(jax.random.key(config.eval.seed), 2)
    eps = np.stack(
        [np.asarray(jax.random.normal(jax.random.fold_in(noise_key, r), (n, T * J))) for r in rows]
    ).reshape(len(rows), n, T, J)
    x = np.asarray(dataset.joints, np.float64)[rows]  # [K, T, J] normalised
    commanded = _fk_np(LOWER + (x + 1.0) * HALF_RANGE)
    rp = replay.build_replayer(config.replay, robot)
    for m in range(2):
        xs = x[:, None] + bias[m] + sigma * eps
        q = (LOWER + (xs + 1.0) * HALF_RANGE).reshape(-1, T, J)
        res = replay.replay_tasks(rp, q, config.replay.chunk_size, return_paths=True)
        tips = res["tip"].astype(np.float64).reshape(len(rows), n, T, 3)
        at, rt = _iso_np(tips, commanded)
        np.testing.assert_allclose(ex["accuracy"][m], at, atol=2e-5)
        np.testing.assert_allclose(ex["repeatability"][m], rt, atol=2e-5)
        if m == 0:  # the correspondence matters: tips one waypoint late break the bound
            late, _ = _iso_np(np.roll(tips, 1, axis=2), commanded)
            assert np.all(np.abs(late - ex["accuracy_fk"][m]) > e[m])
    row = report["models"][1]
    assert row["accuracy_executed_m"] == pytest.approx(float(np.mean(ex["accuracy"][1])))
    assert row["executed_tracking_error_max_m"] == pytest.approx(float(e[1].max()))


def test_warm_replayer_compiles_the_executed_iso_batch_in_advance():
    """start_replayer compiles exactly the replay iso_executed then runs (no second
    compile), and the warmed replayer scores as a freshly built one."""
    config = _config()
    # A chunk no other test uses: 2 models x 2 tasks x 4 decodings = 16 -> batches of 12.
    config.replay.chunk_size = 12
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    test_idx, _ = _test_rows(config)
    params = {"bias": jnp.zeros((2, J)), "logvar": jnp.full((2,), -12.0)}
    table = [{"index": 0, "beta": 1.0, "seed": 0}, {"index": 1, "beta": 5.0, "seed": 0}]
    batch = replay_models.executed_batch_size(config, len(table), len(test_idx))
    assert batch == 12
    future = replay_models.start_replayer(config, robot, batch, T)
    report, ctx = evaluate.evaluate_models(
        config, _encode, _decode, params, table, dataset, test_idx
    )
    ctx.replayer = future
    future.result()  # the warm-up's compile is done
    compiled = replay._replay_batch._cache_size()
    warm = replay_models.iso_executed(config, ctx)
    assert replay._replay_batch._cache_size() == compiled  # the warm-up's entry was used
    ctx.replayer = None  # a fresh build: the same numbers
    cold = replay_models.iso_executed(config, ctx)
    for k in ("accuracy", "repeatability", "max_error", "num_ok"):
        np.testing.assert_array_equal(warm[k], cold[k])
    # Fewer tasks than the chunk: the batch is M K n itself.
    config.replay.chunk_size = 8192
    assert replay_models.executed_batch_size(config, 3, len(test_idx)) == 3 * 2 * 4
    config.eval.iso_executed_tasks = 0  # every ISO task (all 8 test tasks here)
    assert replay_models.executed_batch_size(config, 1, len(test_idx)) == 8 * 4


def test_group_stats_status_counts_each_task_once():
    res = {
        "mean_error": np.array([1.0, 2.0, np.nan, 3.0, 4.0]),
        "max_error": np.array([1.0, 2.0, np.nan, 3.0, 4.0]),
        "peak_speed": np.ones((5, 4)),
        "peak_force": np.ones((5, 4)),
        "nan": np.array([False, False, True, False, False]),
        "out_of_limits": np.array([False, True, True, False, True]),
        "discontinuous": np.array([False, True, True, True, False]),
        "force_saturated": np.zeros(5, bool),
        "ok": np.array([True, False, False, False, False]),
    }
    s = replay_summary.group_stats(res, np.ones(5, bool))
    assert s["status"] == {"nan": 1, "out_of_limits": 2, "discontinuous": 1, "ok": 1}
    assert (s["num_out_of_limits"], s["num_discontinuous"]) == (3, 3)  # overlapping flags


def test_traversals_decode_each_code_sweep():
    # Linear codec: x = W z with W [T J, L]; μ(x) = pinv(W) x. Traversal [m, r, l, s] must
    # decode μ(ref r) with code l replaced by values[s].
    rng = np.random.default_rng(0)
    L, R = 3, 2
    w = rng.normal(0.0, 0.1, (2, T * J, L)).astype(np.float32)

    def enc(p, x):
        mu = x.reshape(x.shape[0], -1) @ jnp.linalg.pinv(p["w"]).T
        return mu, jnp.zeros_like(mu)

    def dec(p, z):
        return (z @ p["w"].T).reshape(z.shape[0], T, J)

    x_ref = rng.uniform(-0.5, 0.5, (R, T, J)).astype(np.float32)
    values = np.array([-1.0, 0.5], np.float32)
    robot = robot_lib.Scara()
    out = replay_models.traversal_joints(
        enc, dec, {"w": jnp.asarray(w)}, jnp.asarray(x_ref), np.arange(R), values, robot
    )
    assert out.shape == (2, R, L, len(values), T, J)
    for m in range(2):
        mu = x_ref.reshape(R, -1).astype(np.float64) @ np.linalg.pinv(w[m].astype(np.float64)).T
        for r in range(R):
            for l in range(L):
                for s, v in enumerate(values):
                    z = mu[r].copy()
                    z[l] = v
                    want = LOWER + ((w[m] @ z).reshape(T, J) + 1.0) * HALF_RANGE
                    np.testing.assert_allclose(out[m, r, l, s], want, atol=2e-4)
    # Code of each trajectory in the summary: reference-major, then code, then value.
    n = R * L * len(values)
    code = np.arange(n) % (L * len(values)) // len(values)
    res = {
        "mean_error": np.ones(n),
        "max_error": 1.0 + code.astype(float),
        "peak_speed": np.ones((n, 4)),
        "peak_force": np.ones((n, 4)),
        "nan": np.zeros(n, bool),
        "out_of_limits": code == 1,
        "discontinuous": np.zeros(n, bool),
        "force_saturated": np.zeros(n, bool),
        "ok": code != 1,
    }
    kl = np.array([0.5, 0.001, 2.0])
    s = replay_models.summarize_traversals(res, np.array([0, 1]), L, ("a", "b"), kl, 0.01)
    assert [c["num_out_of_limits"] for c in s["by_code"]] == [0, R * len(values), 0]
    assert [c["max_error_m"] for c in s["by_code"]] == [1.0, 2.0, 3.0]
    assert [c["active"] for c in s["by_code"]] == [True, False, True]
    assert s["by_shape"]["a"]["num_tasks"] == L * len(values)
