"""The weak objectives in the training loop (issue 19): a tiny Ada-GVAE run, its pairs.

The tiny pair run: configs/tiny.py's 24 train tasks, batch 8 pairs -> 3 steps per epoch,
chunks of 2 steps, 3 epochs = 9 steps = 5 chunks (the last partial), beta (1, 4) x 1
seed, a 1-layer network (fast compiles). It is trained once (module fixture); the single
run, the resumed run and the pair-path check compare to it or to the sampler itself.
"""

import json
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import tiny
from dvae_jax import (
    data,
    factor_grid,
    log,
    model_grid,
    modes,
    pairs,
    report,
    train,
    train_state,
)
from dvae_jax.errors import ConfigError
from experiments import weak_summary
from tests.trees import assert_trees_equal as _assert_trees_equal
from tests.trees import counted_chunk, kill_after_second_save
from tests.trees import host as _host


def _config(objective: str = "ada_gvae"):
    config = tiny.get_config()
    config.objective = objective
    config.betas = (1.0, 4.0)
    config.model.channels = (8,)
    config.model.hidden_dim = 16
    config.mig_every_epochs = 0
    return config


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted tiny Ada-GVAE run, with the chunk's traces counted."""
    workdir = str(tmp_path_factory.mktemp("ada"))
    traces = []
    chex.clear_trace_counter()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train, "train_chunk", counted_chunk(traces))
        states, table = train.train(_config(), workdir)
    chex.clear_trace_counter()
    return {"states": _host(states), "table": table, "workdir": workdir, "traces": len(traces)}


def test_pair_run_traces_once_and_names_beta(full):
    rows = log.read_metrics(full["workdir"])
    assert sorted({r["step"] for r in rows}) == [2, 4, 6, 8, 9]  # 5 chunks, the last partial
    assert full["traces"] == 1
    assert [(m["sweep"], m["beta"], m["seed"]) for m in full["table"]] == [
        ("beta", 1.0, 0),
        ("beta", 4.0, 0),
    ]
    np.testing.assert_array_equal(full["states"].step, [9, 9])
    # k = 1, adaptive rule: a pair shares between 0 and L - 1 = 3 of its 4 dims.
    assert all(0.0 <= r["shared_dims"] <= 3.0 for r in rows)


def test_pair_run_lowers_its_loss(full):
    rows = log.read_metrics(full["workdir"])
    for m in range(2):
        loss = [r["loss"] for r in rows if r["model"] == m]
        assert loss[-1] < 0.8 * loss[0], loss


def test_vmapped_pair_model_equals_its_single_run(full, tmp_path):
    config = _config()
    config.betas = (4.0,)  # model 1 of the grid: seed id 0, so the same pairs and noise
    single, _ = train.train(config, str(tmp_path))
    for got, want in zip(
        jax.tree.leaves(full["states"].params), jax.tree.leaves(_host(single.params)), strict=True
    ):
        np.testing.assert_allclose(got[1], want[0], rtol=1e-5, atol=1e-6)


def test_pair_resume_after_interruption_equals_uninterrupted(full, tmp_path, monkeypatch):
    workdir = str(tmp_path)
    kill_after_second_save(_config(), workdir, monkeypatch)
    states, _ = train.train(_config(), workdir)
    _assert_trees_equal(_host(states), full["states"])
    assert log.read_metrics(workdir) == log.read_metrics(full["workdir"])


def test_resume_with_another_pair_law_is_refused(full, tmp_path):
    config = _config()
    config.num_epochs = 1
    train.train(config, str(tmp_path))
    config.num_epochs, config.pair_k = 3, 2
    with pytest.raises(ConfigError, match="different pairs"):
        train.train(config, str(tmp_path))


@pytest.mark.parametrize("k", [1, "random"])
def test_chunk_pairs_are_the_samplers_for_the_step_key(k, monkeypatch):
    """With a step that only reports its batch, the chunk's pair path is visible: model m
    at step s sees exactly pairs.sample_pairs(fold_in(fold_in(key_m, s), PAIRS_TAG)),
    gathered from the rows the grid indices name (train_x[r] = r); the factors of the two
    rows differ where ``changed`` says (by NumPy's unravel of the train split's indices)."""

    def report_batch(state, hparams, batch, key, *, model, objective):
        x = batch["x"][:, :, 0, 0]  # [B, 2] the rows
        return state.replace(step=state.step + 1), {"rows": x, "changed": batch["changed"]}

    monkeypatch.setattr(train, "train_step", report_batch)
    config = tiny.get_config()
    sizes = factor_grid.factor_sizes(config.data)  # (2, 2, 2, 2, 2): 32 tasks
    train_idx, _ = data.split_indices(math.prod(sizes), 0.25, 0)
    space = pairs.pair_space(train_idx, sizes)
    n, bsz, spe, steps = len(train_idx), 5, 4, 3
    train_x = jnp.broadcast_to(jnp.arange(n, dtype=jnp.float32)[:, None, None], (n, 2, 1))
    keys = model_grid.model_keys(config, [{"seed": s} for s in (0, 1, 0)])
    states = train_state.TrainState(step=jnp.zeros(3, jnp.int32), params=jnp.zeros(3), opt_state=())
    law = pairs.PairLaw(k, "exact", 16)
    setup = train.Setup(None, "none", bsz, spe, steps, pairs=law)
    chunk = jax.jit(train.train_chunk, static_argnames="setup")
    got = []
    for start in (0, 3):
        states, metrics = chunk(states, {}, train_x, keys, start, start + steps, space, setup=setup)
        got.append(jax.device_get(metrics))
    np.testing.assert_array_equal(states.step, [6, 6, 6])
    rows = np.concatenate([g["rows"] for g in got]).astype(int)  # [6, M, B, 2]
    changed = np.concatenate([g["changed"] for g in got])  # [6, M, B, K]
    train_np = np.asarray(train_idx)
    for s in range(6):
        for m in range(3):
            key = jax.random.fold_in(jax.random.fold_in(keys[m], s), pairs.PAIRS_TAG)
            idx1, idx2, ch = law.sample(key, bsz, space)
            want = np.stack([np.asarray(space.row_of)[idx1], np.asarray(space.row_of)[idx2]], -1)
            np.testing.assert_array_equal(rows[s, m], want)
            np.testing.assert_array_equal(changed[s, m], np.asarray(ch))
            f1 = np.stack(np.unravel_index(train_np[rows[s, m, :, 0]], sizes), -1)
            f2 = np.stack(np.unravel_index(train_np[rows[s, m, :, 1]], sizes), -1)
            np.testing.assert_array_equal(changed[s, m], f1 != f2)
            if k == 1:
                assert (changed[s, m].sum(-1) == 1).all()
    np.testing.assert_array_equal(rows[:, 0], rows[:, 2])  # same seed id, same pairs
    assert not np.array_equal(rows[:, 0], rows[:, 1])
    assert len({rows[s, 0].tobytes() for s in range(6)}) == 6  # fresh pairs every step


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda c: setattr(c, "pair_k", 0), "pair_k = 0"),
        (lambda c: setattr(c, "pair_law", "nope"), "pair_law"),
        (lambda c: setattr(c, "weak_selection", "aligned"), "latent_dim >= K = 5"),  # L = 4
        (lambda c: setattr(c, "betas", (-1.0,)), "beta = -1.0"),
    ],
)
def test_bad_pair_config_raises_before_training(change, match, tmp_path):
    config = _config()
    change(config)
    with pytest.raises(ConfigError, match=match):
        train.train(config, str(tmp_path / "run"))
    assert not (tmp_path / "run").exists()


def test_pairs_need_the_step_gather():
    setup = train.Setup(None, "none", 2, 1, 1, pairs=pairs.PairLaw(), gather="chunk")
    with pytest.raises(ValueError, match="pairs"):
        train.train_chunk(None, {}, jnp.zeros((4, 2, 1)), None, 0, 1, None, setup=setup)


def test_a_weak_beta_1_model_is_not_named_the_vae():
    models = [
        {"index": i, "beta": 1.0, "seed": i, "sweep": "beta", "mig": 0.1 * (i + 1)}
        for i in range(2)
    ]
    rep = {"models": models, "by_beta": report.aggregate_by_beta(models)}
    for objective, label in (("ada_gvae", "β=1"), ("beta_vae", "VAE (β=1)")):
        assert model_grid.sweep_label("beta", 1.0, objective) == label
        md = report.render_markdown({**rep, "settings": {"objective": objective}})
        assert f"| {label} ours (2 seeds) |" in md
    assert "VAE (β=1)" not in report.render_markdown(
        {**rep, "settings": {"objective": "ada_ml_vae"}}
    )


# --- the study's summary ---------------------------------------------------------------


def _fake_report(path, objective, rows):
    models = [
        {"index": i, "beta": 1.0, "seed": i, "sweep": "beta", **r} for i, r in enumerate(rows)
    ]
    path.mkdir(parents=True)
    (path / "report.json").write_text(
        json.dumps({"models": models, "settings": {"objective": objective}})
    )


def test_weak_summary_means_and_stds_over_seeds(tmp_path):
    keys = weak_summary.PER_MODEL_KEYS
    rng = np.random.default_rng(0)  # test data only
    values = {
        "vae": rng.uniform(0.001, 0.5, (3, len(keys))),
        "ada_gvae_k1": rng.uniform(0.001, 0.5, (2, len(keys))),
    }
    for fam, v in values.items():
        rows = [dict(zip(keys, map(float, r), strict=True)) for r in v]
        _fake_report(tmp_path / fam, "beta_vae" if fam == "vae" else "ada_gvae", rows)
    out = tmp_path / "summary"
    families = [(fam, str(tmp_path / fam)) for fam in values]
    summary = weak_summary.summarize(families, str(out))
    loaded = json.loads((out / "weak.json").read_text())
    assert loaded == json.loads(json.dumps(summary))
    for fam, v in values.items():
        got = loaded["families"][fam]
        assert got["num_seeds"] == len(v)
        for j, key in enumerate(keys):
            np.testing.assert_allclose(got["mean"][key], v[:, j].mean(), rtol=1e-12)
            np.testing.assert_allclose(got["std"][key], v[:, j].std(ddof=1), rtol=1e-12)
        # The figure's points are each seed's own values.
        for key in weak_summary.FIGURE_KEYS:
            assert got["per_seed"][key] == [float(x) for x in v[:, keys.index(key)]]
    assert (out / "weak_tradeoff.png").stat().st_size > 0
    md = (out / "weak.md").read_text()
    mm = f"{values['vae'][:, keys.index('accuracy_m')].mean() * 1000:.3g}"
    assert "ada_gvae_k1" in md and mm in md
    assert "In task space" not in md  # these reports have no task-space keys


def test_weak_summary_task_space_table(tmp_path):
    rows = [
        {
            **dict.fromkeys(weak_summary.PER_MODEL_KEYS, 0.1),
            "task_score": s,
            "orientation_ring_score": r,
        }
        for s, r in ((0.2, 0.9), (0.4, 0.7))
    ]
    _fake_report(tmp_path / "vae", "beta_vae", rows)
    summary = weak_summary.summarize([("vae", str(tmp_path / "vae"))], str(tmp_path / "out"))
    fam = summary["families"]["vae"]
    np.testing.assert_allclose(fam["mean"]["task_score"], 0.3, rtol=1e-12)
    np.testing.assert_allclose(fam["std"]["orientation_ring_score"], np.std([0.9, 0.7], ddof=1))
    md = (tmp_path / "out" / "weak.md").read_text()
    assert "In task space" in md and "0.3 ± 0.14" in md and "0.8 ± 0.14" in md
    assert "median leakage (mm)" in md and "—" in md  # a key these reports lack


@pytest.mark.slow
def test_ada_ml_vae_trains_and_evaluates_end_to_end(tmp_path):
    """modes.train on the tiny grid for ada_ml_vae: report.json names beta, the real
    metrics suite ran on the pair model's encoder, and the summariser reads it."""
    config = _config("ada_ml_vae")
    config.betas, config.num_seeds = (1.0,), 2  # one family of two seeds, as the study
    config.num_epochs = 2
    config.eval.num_decodings = 4
    config.eval.metric_num_train, config.eval.metric_num_test = 200, 100
    config.eval.iso_executed = False
    config.eval.figures = False
    modes.train(config, str(tmp_path / "run"))
    rep = json.loads((tmp_path / "run" / "report.json").read_text())
    assert rep["settings"]["objective"] == "ada_ml_vae"
    assert [(m["sweep"], m["beta"], m["seed"]) for m in rep["models"]] == [
        ("beta", 1.0, 0),
        ("beta", 1.0, 1),
    ]
    assert set(rep["by_beta"]) == {"1"}
    for m in rep["models"]:
        assert m["rec_loss"] > 0 and m["accuracy_m"] > 0 and 0.0 <= m["mig"] <= 1.0
    assert "| β=1 ours (2 seeds) |" in (tmp_path / "run" / "report.md").read_text()
    summary = weak_summary.summarize([("ada_ml_vae", str(tmp_path / "run"))], str(tmp_path))
    fam = summary["families"]["ada_ml_vae"]
    assert fam["num_seeds"] == 2
    mig = [m["mig"] for m in rep["models"]]
    np.testing.assert_allclose(fam["mean"]["mig"], np.mean(mig), rtol=1e-12)
