"""Evaluation pipeline on stub codecs with known errors, the report, and the figures."""

import json
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import default
from dvae_jax import data, decoding, evaluate, factor_grid, figures, model_grid, report
from dvae_jax import robot as robot_lib
from dvae_jax.errors import ConfigError
from dvae_jax.metrics import iso9283

T, J = 8, 4
HALF_RANGE = np.array([math.radians(132.0), math.radians(150.0), 0.10, math.radians(360.0)])


def _config():
    c = default.get_config()
    c.data.scales = (0.5, 1.0)
    c.data.num_orientations = 2
    c.data.num_positions = 2
    c.data.num_points = T
    c.data.test_fraction = 0.25
    c.eval.num_test_tasks = 10
    c.eval.num_decodings = 6
    c.eval.decode_batch = 24  # 4 ISO tasks per chunk: exercises the padded last chunk
    c.eval.traversal_steps = 3
    c.eval.figure_tasks_per_shape = 2
    return c


@pytest.fixture(scope="module")
def setup():
    config = _config()
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(dataset.joints.shape[0], 0.25, 0)
    return config, robot, dataset, test_idx


# Stub codec: z is the flattened trajectory, decoded = z + bias (normalised space), with a
# per-model posterior log-variance. The decoded mean is then exactly x + bias.
def _encode(p, x):
    mu = x.reshape(x.shape[0], -1)
    return mu, jnp.broadcast_to(p["logvar"], mu.shape)


def _decode(p, z):
    return z.reshape(z.shape[0], T, J) + p["bias"]


def _fk_np(qn):
    """Independent float64 FK of normalised joints: [..., T, J] -> [..., T, 3] m."""
    q = -np.array([1, 1, 0, 1]) * HALF_RANGE + (qn + 1.0) * HALF_RANGE
    t1, t12 = q[..., 0], q[..., 0] + q[..., 1]
    return np.stack(
        [
            0.45 * np.cos(t1) + 0.45 * np.cos(t12),
            0.45 * np.sin(t1) + 0.45 * np.sin(t12),
            -q[..., 2],
        ],
        axis=-1,
    )


def test_reconstruction_task_stats_constant_offset():
    robot = robot_lib.Scara()
    x = jnp.asarray(np.random.default_rng(0).uniform(-0.5, 0.5, (5, T, J)), jnp.float32)
    c = 0.01
    s = decoding.reconstruction_task_stats(x, x + c, robot)
    np.testing.assert_allclose(np.asarray(s["mse"]), c * c, rtol=1e-4)
    np.testing.assert_allclose(
        np.asarray(s["joint_max_abs"]), np.tile(c * HALF_RANGE, (5, 1)), rtol=1e-4
    )
    np.testing.assert_allclose(
        np.asarray(s["joint_sq"]), np.tile((c * HALF_RANGE) ** 2, (5, 1)), rtol=1e-4
    )
    xn = np.asarray(x, np.float64)
    err = np.linalg.norm(_fk_np(xn + c) - _fk_np(xn), axis=-1)
    np.testing.assert_allclose(np.asarray(s["task_max"]), err.max(-1), rtol=1e-3)
    np.testing.assert_allclose(np.asarray(s["task_sq"]), (err**2).mean(-1), rtol=2e-3)


def _params(biases, logvars):
    return {"bias": jnp.asarray(biases, jnp.float32), "logvar": jnp.asarray(logvars, jnp.float32)}


def test_pipeline_known_errors(setup):
    config, robot, dataset, test_idx = setup
    c = 0.01
    params = _params([0.0, c], [-30.0, -30.0])  # sigma ~ 3e-7: deterministic decodings
    rec = decoding.reconstruction(_encode, _decode, params, dataset.joints, test_idx, robot, 5)
    rows = decoding.summarize_reconstruction(rec)
    assert rows[0]["rec_loss"] < 1e-12
    np.testing.assert_allclose(rows[1]["rec_loss"], c * c, rtol=1e-4)
    for j, (name, unit) in enumerate(
        zip(robot_lib.JOINT_NAMES, robot_lib.JOINT_UNITS, strict=True)
    ):
        np.testing.assert_allclose(
            rows[1][f"joint_rms_{name}_{unit}"], c * HALF_RANGE[j], rtol=1e-4
        )
        np.testing.assert_allclose(
            rows[1][f"joint_max_abs_{name}_{unit}"], c * HALF_RANGE[j], rtol=1e-4
        )
    xn = np.asarray(dataset.joints, np.float64)[test_idx]
    err = np.linalg.norm(_fk_np(xn + c) - _fk_np(xn), axis=-1)  # [N, T]
    np.testing.assert_allclose(rows[1]["task_error_max_m"], err.max(), rtol=1e-3)
    np.testing.assert_allclose(rows[1]["task_error_rms_m"], np.sqrt((err**2).mean()), rtol=2e-3)

    key = jax.random.key(0)
    iso = decoding.iso_scores(_encode, _decode, params, dataset.joints, test_idx, robot, 4, key, 12)
    assert iso["accuracy"].shape == (2, len(test_idx))
    np.testing.assert_allclose(iso["accuracy"][0], 0.0, atol=2e-6)
    np.testing.assert_allclose(iso["accuracy"][1], err.max(-1), rtol=1e-3)
    np.testing.assert_allclose(iso["repeatability"], 0.0, atol=2e-5)


def test_iso_noise_matches_direct_computation_and_ignores_chunking(setup):
    config, robot, dataset, test_idx = setup
    params = _params([0.0], [math.log(0.003**2)])  # sigma = 0.003 in normalised units
    idx, n, key = test_idx[:5], 7, jax.random.key(3)
    fine = decoding.iso_scores(_encode, _decode, params, dataset.joints, idx, robot, n, key, n)
    coarse = decoding.iso_scores(_encode, _decode, params, dataset.joints, idx, robot, n, key, 1000)
    np.testing.assert_allclose(fine["accuracy"], coarse["accuracy"], rtol=1e-5)
    np.testing.assert_allclose(fine["repeatability"], coarse["repeatability"], rtol=1e-5)
    # Second implementation: the noise of row r is normal(fold_in(key, r), (n, L)).
    x = np.asarray(dataset.joints, np.float64)[idx]
    eps = np.stack(
        [np.asarray(jax.random.normal(jax.random.fold_in(key, r), (n, T * J))) for r in idx]
    )
    xs = x[:, None] + 0.003 * eps.reshape(len(idx), n, T, J)
    want = iso9283.path_scores(_fk_np(xs), _fk_np(x))
    assert float(np.min(want.repeatability)) > 1e-4  # the spread is really there
    np.testing.assert_allclose(fine["accuracy"][0], np.asarray(want.accuracy), rtol=2e-3, atol=1e-6)
    np.testing.assert_allclose(fine["repeatability"][0], np.asarray(want.repeatability), rtol=2e-3)
    kl = 0.5 * (x.reshape(len(idx), -1) ** 2 + 0.003**2 - math.log(0.003**2) - 1.0)
    np.testing.assert_allclose(fine["kl"][0], kl, rtol=1e-4)


MODELS = [
    {"index": 0, "beta": 1.0, "seed": 0},
    {"index": 1, "beta": 1.0, "seed": 1},
    {"index": 2, "beta": 5.0, "seed": 0},
]


def _fake_compute_all(dataset, sizes):
    def compute_all(represent, factor_sizes, key, **overrides):
        assert tuple(factor_sizes) == tuple(sizes)
        classes = np.asarray(dataset.factors)[[3, 17, 40]]
        codes = np.asarray(represent(classes))
        want = np.asarray(dataset.joints)[[3, 17, 40]].reshape(3, -1)  # rows by index arithmetic
        np.testing.assert_allclose(codes, want, rtol=1e-6)
        keys = evaluate.DISENTANGLEMENT_KEYS
        return {**{k: 0.1 * (i + 1) for i, k in enumerate(keys)}, "mig_gap_2": 0.25}

    return compute_all


def test_report_has_every_field(setup, tmp_path, monkeypatch):
    config, robot, dataset, test_idx = setup
    import dvae_jax.metrics as metrics_pkg

    sizes = factor_grid.factor_sizes(config.data)
    monkeypatch.setattr(
        metrics_pkg, "compute_all", _fake_compute_all(dataset, sizes), raising=False
    )
    params = _params([0.0, 0.01, 0.02], [-6.0, -6.0, -5.0])
    config = _config()
    config.eval.metrics_backend = "host"  # the fake replaces the host suite
    rep, ctx = evaluate.evaluate_models(config, _encode, _decode, params, MODELS, dataset, test_idx)
    report.write_report(rep, str(tmp_path))
    loaded = json.load(open(tmp_path / "report.json"))
    need = [
        "beta",
        "seed",
        "rec_loss",
        "rec_loss_std",
        "accuracy_m",
        "accuracy_m_std",
        "repeatability_m",
        "repeatability_m_std",
        *evaluate.DISENTANGLEMENT_KEYS,
    ]
    assert len(loaded["models"]) == 3
    for entry in loaded["models"]:
        assert all(entry[k] is not None for k in need), entry
    assert loaded["models"][0]["mig"] == pytest.approx(0.1)
    by = loaded["by_beta"]
    assert set(by) == {"1", "5"} and by["1"]["num_seeds"] == 2
    r0, r1 = (m["rec_loss"] for m in loaded["models"][:2])
    assert by["1"]["mean"]["rec_loss"] == pytest.approx((r0 + r1) / 2)
    assert by["1"]["std"]["rec_loss"] == pytest.approx(abs(r0 - r1) / math.sqrt(2))
    assert by["5"]["std"]["accuracy_m"] == 0.0
    md = (tmp_path / "report.md").read_text()
    assert "Table 3" in md and "0.015" in md and "0.206" in md and "not run" in md
    assert "53 ± 13" in md and "55 ± 39" in md  # the paper's AT, in mm
    # Per-factor rows: a value where the suite gave one, "—" where it gave none.
    assert "| MIG term, orientation | 0.25 ± 0 |" in md
    assert "| Best code pair's share of H(shape) | — |" in md
    assert loaded["paper"]["mig"] == {"1": 0.051, "5": 0.206, "10": 0.207}
    assert loaded["paper"]["accuracy_m"] == {"1": 0.053, "5": 0.055, "10": 0.08}
    assert loaded["settings"]["factor_sizes"] == list(sizes)


def test_figures_write_pngs(setup, tmp_path):
    # A small linear-tanh codec with 3 codes (the real VAE runs in the slow test).
    _, robot, dataset, test_idx = setup
    config = _config()
    a = np.random.default_rng(0).normal(0.0, 0.3, (2, T * J, 3)).astype(np.float32)
    params = {"A": jnp.asarray(a)}

    def enc(p, x):
        mu = x.reshape(x.shape[0], -1) @ p["A"]
        return mu, jnp.full_like(mu, -4.0)

    def dec(p, z):
        return jnp.tanh(z @ p["A"].T).reshape(z.shape[0], T, J)

    models = MODELS[:2]  # one beta: Figures 7-9 for its first seed only
    config.eval.disentanglement = False
    config.eval.figure_tasks_per_shape = 1
    rep, ctx = evaluate.evaluate_models(config, enc, dec, params, models, dataset, test_idx)
    rows = [
        {
            "step": s,
            "epoch": s / 10,
            "beta": m["beta"],
            "seed": m["seed"],
            "rec": 1.0 / (s + 1),
            "kl": 0.1 * s,
            **({"mig": 0.01 * s} if s % 2 else {}),
        }
        for s in range(1, 6)
        for m in models
    ]
    with open(tmp_path / "metrics.jsonl", "w") as f:
        f.write("".join(json.dumps(r) + "\n" for r in rows))
    paths = figures.write_figures(config, str(tmp_path), rep, ctx)
    assert len(paths) == 5  # Figs 5, 6, and 7-9 for the first seed of the one beta
    for p in paths:
        assert os.path.dirname(p) == str(tmp_path / "figures")
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    curves = figures.training_curves(rows, "mig")
    np.testing.assert_allclose(curves[1.0][1], [0.01, 0.03, 0.05])
    np.testing.assert_allclose(curves[1.0][0], [0.1, 0.3, 0.5])

    # The figure arrays' single encoder and decoder pass equals the per-figure passes
    # (canvas units and m, to float32 rounding of a different batch).
    n, key = int(config.eval.num_decodings), jax.random.key(3)
    rows7, rows9, ref_row = np.asarray(test_idx[:3]), np.asarray(test_idx[3:5]), int(test_idx[5])
    values = np.linspace(-2.0, 2.0, 3, dtype=np.float32)
    arrays_fn = figures.figure_arrays_fn(ctx, config.data, n)
    got = arrays_fn(params, 1, dataset.joints, rows7, ref_row, rows9, values, key)
    p1 = {"A": params["A"][1]}
    x7, x9 = dataset.joints[rows7], dataset.joints[rows9]
    mu_ref = enc(p1, dataset.joints[ref_row][None])[0][0]
    trav = dec(p1, decoding.traversal_codes(mu_ref, jnp.asarray(values)).reshape(-1, 3))
    xs, _, _ = decoding.sample_decodings(enc, dec, p1, x9, decoding.task_keys(key, rows9), n)

    def canvas(x):
        return data.robot_to_canvas(data.joints_to_paths(x, robot), config.data)

    def xy(x):
        return data.joints_to_paths(x, robot)[..., :2]

    want = {
        "dec7": canvas(decoding.decode_mean(enc, dec, p1, x7)),
        "trav": canvas(trav).reshape(3, 3, T, 2),
        "mean9": xy(decoding.decode_mean(enc, dec, p1, x9)),
        "samples9": xy(xs),
    }
    for k, v in want.items():
        np.testing.assert_allclose(got[k], v, rtol=1e-4, atol=1e-3, err_msg=k)  # float32 rounding


@pytest.mark.slow
def test_tiny_training_run_end_to_end(tmp_path):
    # configs/tiny.py trained for real, then --mode=evaluate's entry point with MJX replay.
    from configs import tiny
    from dvae_jax import train

    config = tiny.get_config()
    config.eval.num_decodings = 10
    config.eval.replay = True
    config.eval.metric_num_train = 200
    config.eval.metric_num_test = 100
    config.eval.figure_models = ()  # the default: the first seed of each beta (3 models)
    train.train(config, str(tmp_path))
    rep = evaluate.evaluate_workdir(config, str(tmp_path))
    loaded = json.load(open(tmp_path / "report.json"))
    assert [m["beta"] for m in loaded["models"]] == [1.0, 5.0, 10.0]
    assert set(loaded["by_beta"]) == {"1", "5", "10"}
    assert all(m["rec_loss"] > 0 and m["accuracy_m"] > 0 for m in loaded["models"])
    for k in evaluate.DISENTANGLEMENT_KEYS:  # the real metrics suite ran
        assert all(m[k] is not None and 0.0 <= m[k] <= 1.0 for m in loaded["models"]), k
    assert len(rep["replay"]) == 3 and rep["replay"][0]["num_tasks"] == len(
        decoding.select_tasks(data.split_indices(32, 0.25, 0)[1], 1000, jax.random.key(0))
    )
    assert "MJX replay" in (tmp_path / "report.md").read_text()
    pngs = sorted(os.listdir(tmp_path / "figures"))
    assert "fig5_tradeoff.png" in pngs and "fig6_training.png" in pngs
    assert sum(p.startswith("fig8_traversals") for p in pngs) == 3
    assert sum(p.startswith("fig_task_traversal") for p in pngs) == 3  # the figure models
    assert all(math.isfinite(m["task_score"]) for m in loaded["models"])
    assert all(m["orientation_ring_score"] is not None for m in loaded["models"])


def test_bad_eval_config_fails_before_compiling(setup):
    config, _, dataset, test_idx = setup
    config = _config()
    config.eval.num_decodings = 1
    with pytest.raises(ConfigError, match="num_decodings"):
        evaluate.evaluate_models(config, _encode, _decode, {}, MODELS, dataset, test_idx)


def test_traversal_codes_and_figure_models():
    mu = jnp.array([0.1, -0.2, 0.3])
    values = jnp.array([-2.5, 0.0, 2.5])
    z = np.asarray(decoding.traversal_codes(mu, values))
    assert z.shape == (3, 3, 3)
    for l in range(3):
        np.testing.assert_allclose(z[l, :, l], values)  # row l sweeps code l
        others = [k for k in range(3) if k != l]
        np.testing.assert_allclose(z[l][:, others], np.tile(np.asarray(mu)[others], (3, 1)))
    assert model_grid.figure_models(MODELS) == [0, 2]
    assert model_grid.figure_models(MODELS, (0, 1, 2)) == [0, 1, 2]
    assert model_grid.figure_models(MODELS, (1,)) == [1]


def test_figures_group_by_the_objectives_own_hyperparameter(tmp_path):
    # FactorVAE models all have beta = 1: grouping by beta would lump gamma 10 and 20.
    models = [
        {"index": 0, "sweep": "gamma", "gamma": 10.0, "beta": 1.0, "seed": 0},
        {"index": 1, "sweep": "gamma", "gamma": 10.0, "beta": 1.0, "seed": 1},
        {"index": 2, "sweep": "gamma", "gamma": 20.0, "beta": 1.0, "seed": 0},
    ]
    assert model_grid.figure_models(models, ()) == [0, 2]
    # metrics.jsonl rows carry the field (no "sweep" key).
    rows = [
        {"step": s, "epoch": s / 10, "gamma": g, "beta": 1.0, "seed": 0, "kl": g + s}
        for g in (10.0, 20.0)
        for s in (10, 20)
    ]
    curves = figures.training_curves(rows, "kl")
    assert sorted(curves) == [10.0, 20.0]
    np.testing.assert_allclose(curves[20.0][1], [30.0, 40.0])
    for m, (r, v) in zip(models, [(1e-3, 0.1), (2e-3, 0.2), (3e-3, 0.3)], strict=True):
        m.update(rec_loss=r, mig=v)
    path = figures.fig5_tradeoff(models, str(tmp_path / "fig5.png"))
    assert os.path.getsize(path) > 0
