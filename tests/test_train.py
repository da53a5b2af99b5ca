"""The training loop on the tiny config: vmap, tracing, resume, extension, NaN, bad configs.

The tiny run: 24 train tasks, batch 8 -> 3 steps per epoch, chunks of 2 steps, 3 epochs =
9 steps = 5 chunks, the last one partial; betas (1, 5, 10) x 1 seed, so M = 3. The
uninterrupted run is computed once (module fixture) and the other runs compare to it;
runs with the same shapes share one compiled chunk.
"""

import time

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import tiny
from dvae_jax import checkpoint, data, log, model_grid, models, objectives, train, train_state
from dvae_jax import robot as robot_lib
from dvae_jax.errors import ConfigError
from dvae_jax.metrics.mig import mig
from tests.trees import assert_trees_equal as _assert_trees_equal
from tests.trees import counted_chunk, kill_after_second_save
from tests.trees import host as _host


@pytest.fixture(autouse=True)
def _fresh_trace_counter():
    chex.clear_trace_counter()
    yield
    chex.clear_trace_counter()


@pytest.fixture(scope="module")
def full(tmp_path_factory):
    """The uninterrupted tiny run, with the chunk's traces counted."""
    workdir = str(tmp_path_factory.mktemp("full"))
    traces = []
    chex.clear_trace_counter()
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(train, "train_chunk", counted_chunk(traces))
        states, table = train.train(tiny.get_config(), workdir)
    return {"states": _host(states), "table": table, "workdir": workdir, "traces": len(traces)}


def test_chunk_traces_once(full):
    steps = sorted({r["step"] for r in log.read_metrics(full["workdir"])})
    assert steps == [2, 4, 6, 8, 9]  # 5 chunks, the last partial
    assert full["traces"] == 1


def test_every_state_leaf_has_the_model_axis(full):
    for leaf in jax.tree.leaves(full["states"]):
        assert leaf.shape[0] == 3
    assert full["states"].step.dtype == np.int32
    np.testing.assert_array_equal(full["states"].step, [9, 9, 9])
    assert [(m["index"], m["beta"], m["seed"]) for m in full["table"]] == [
        (0, 1.0, 0),
        (1, 5.0, 0),
        (2, 10.0, 0),
    ]


def test_mig_is_logged_every_epoch(full):
    """The logged MIG equals metrics.mig on the encoder mean of all 32 tasks, recomputed."""
    rows = log.read_metrics(full["workdir"])
    assert sorted({r["step"] for r in rows if "mig" in r}) == [4, 6, 9]  # epochs 1, 2, 3
    config = tiny.get_config()
    dataset = data.build_dataset(config.data, robot_lib.Scara.from_config(config.robot))
    vae = models.from_config(config)
    for m in range(3):
        params = jax.tree.map(lambda a, m=m: a[m], full["states"].params)
        codes = vae.apply({"params": params}, dataset.joints, method=models.VAE.encode)[0]
        want = mig(np.asarray(codes), np.asarray(dataset.factors))
        got = [r["mig"] for r in rows if r["step"] == 9 and r["model"] == m]
        np.testing.assert_allclose(got, [want], rtol=1e-6)


def test_models_table_and_params_from_workdir(full):
    model, params, table = checkpoint.load_trained(tiny.get_config(), full["workdir"])
    assert table == full["table"] and model.latent_dim == 4
    _assert_trees_equal(_host(params), full["states"].params)


def test_vmapped_model_equals_its_single_run(full, tmp_path):
    config = tiny.get_config()
    config.betas = (5.0,)
    single, _ = train.train(config, str(tmp_path))
    for got, want in zip(
        jax.tree.leaves(full["states"].params), jax.tree.leaves(_host(single.params)), strict=True
    ):
        np.testing.assert_allclose(got[1], want[0], rtol=1e-5, atol=1e-6)


def test_models_sharing_a_seed_id_share_their_init():
    config = tiny.get_config()
    config.betas, config.num_seeds = (1.0, 5.0), 2  # models (1,0) (1,1) (5,0) (5,1)
    table = model_grid.model_table(config)
    assert [(m["beta"], m["seed"]) for m in table] == [(1.0, 0), (1.0, 1), (5.0, 0), (5.0, 1)]
    params = jax.tree.leaves(
        _host(train_state.init_states(config, model_grid.model_keys(config, table)))
    )
    for p in params:
        np.testing.assert_array_equal(p[0], p[2])
        np.testing.assert_array_equal(p[1], p[3])
    assert any(not np.array_equal(p[0], p[1]) for p in params)


def test_loss_falls(full):
    rows = log.read_metrics(full["workdir"])
    for m in range(3):
        loss = [r["loss"] for r in rows if r["model"] == m]
        assert loss[-1] < 0.7 * loss[0], loss  # 44e3 -> 26e3 nats in 9 steps


def test_resume_after_interruption_equals_uninterrupted(full, tmp_path, monkeypatch):
    workdir = str(tmp_path)
    kill_after_second_save(tiny.get_config(), workdir, monkeypatch)
    states, _ = train.train(tiny.get_config(), workdir)
    _assert_trees_equal(_host(states), full["states"])
    assert log.read_metrics(workdir) == log.read_metrics(full["workdir"])


def test_raising_num_epochs_continues_the_run(full, tmp_path):
    config = tiny.get_config()
    config.num_epochs = 1  # 3 steps: stops mid-chunk, so later chunk boundaries shift
    short, _ = train.train(config, str(tmp_path))
    np.testing.assert_array_equal(short.step, [3, 3, 3])
    config.num_epochs = 3
    states, _ = train.train(config, str(tmp_path))
    _assert_trees_equal(_host(states), full["states"])
    again, _ = train.train(config, str(tmp_path))  # finished: nothing more to do
    _assert_trees_equal(_host(again), full["states"])
    config.betas = (1.0, 5.0, 20.0)  # another grid in the same workdir is refused
    with pytest.raises(ConfigError, match="different models"):
        train.train(config, str(tmp_path))


def test_a_bfloat16_run_resumes_in_float32(full, tmp_path):
    """The recovery for a run that diverged in bfloat16 (README, Training): resume its last
    checkpoint with dtype = float32. The compute dtype is not part of what a resume must
    share, so the run continues from its step, not from scratch."""
    workdir = str(tmp_path)
    config = tiny.get_config()
    config.dtype, config.num_epochs = "bfloat16", 1
    train.train(config, workdir)  # steps 1-3 in bfloat16
    first = log.read_metrics(workdir)
    config.dtype, config.num_epochs = "float32", 3
    states, _ = train.train(config, workdir)
    np.testing.assert_array_equal(states.step, [9, 9, 9])
    rows = log.read_metrics(workdir)
    assert [r for r in rows if r["step"] <= 3] == first
    loss = {(r["model"], r["step"]): r["loss"] for r in rows}
    assert len(loss) == len(rows) and max(s for _, s in loss) == 9  # each row once
    # A float32 run from scratch is `full`: the resumed run differs from it at every
    # step it logs after 3, because it went on from the bfloat16 state.
    scratch = {(r["model"], r["step"]): r["loss"] for r in log.read_metrics(full["workdir"])}
    later = [k for k in loss if k[1] > 3 and k in scratch]
    assert len(later) >= 3 and all(loss[k] != scratch[k] for k in later)
    assert np.isfinite([loss[k] for k in later]).all()


@pytest.mark.parametrize(
    "change, match",
    [
        (lambda c: setattr(c, "betas", (1.0, -2.0)), "beta = -2.0"),
        (lambda c: setattr(c.model, "latent_dim", 0), "latent_dim"),
        (lambda c: setattr(c, "batch_size", 25), "exceeds the 24 tasks"),
        (lambda c: setattr(c.data, "num_points", 18), "divisible"),
        (lambda c: setattr(c, "num_seeds", 0), "num_seeds"),
        (lambda c: setattr(c, "rec_sigma", 0.0), "rec_sigma"),
        (lambda c: setattr(c, "dtype", "float16"), "dtype"),
        (lambda c: setattr(c, "objective", "vae"), "objective"),
    ],
)
def test_bad_config_raises_before_compiling(change, match, tmp_path, monkeypatch):
    traces = []
    monkeypatch.setattr(train, "train_chunk", counted_chunk(traces))
    config = tiny.get_config()
    change(config)
    t0 = time.perf_counter()
    with pytest.raises(ConfigError, match=match):
        train.train(config, str(tmp_path / "run"))
    assert time.perf_counter() - t0 < 5.0
    assert traces == [] and not (tmp_path / "run").exists()


def test_nan_stops_the_run_naming_the_model(tmp_path, monkeypatch):
    workdir = str(tmp_path)
    config = tiny.get_config()
    config.num_epochs = 1
    train.train(config, workdir)  # a good checkpoint at step 3

    real = objectives.loss_fn

    def nan_for_beta5(objective, hp, x, out, step=None):
        loss, aux = real(objective, hp, x, out, step)
        return jax.numpy.where(hp["beta"] == 5.0, jax.numpy.nan, loss), aux

    monkeypatch.setattr(objectives, "loss_fn", nan_for_beta5)
    config.num_epochs = 2
    config.steps_per_chunk = 1  # a new trace, so the patched loss is compiled in
    try:
        with pytest.raises(FloatingPointError, match=r"step 3 .*model 1 \(beta=5.0, seed=0\)"):
            train.train(config, workdir)
    finally:
        jax.clear_caches()  # do not leave the patched program in the jit cache
    mngr = checkpoint.manager(workdir, 3)
    assert max(mngr.all_steps()) == 3  # the bad state was not saved
    mngr.close()
    _, params, _ = checkpoint.load_trained(config, workdir)
    assert all(np.isfinite(p).all() for p in jax.tree.leaves(_host(params)))


def test_data_order_is_a_fresh_permutation_per_model_and_epoch(monkeypatch):
    """With a step that only reports its batch, the chunk's data path is visible: each
    epoch a model sees 9 of the 10 tasks once, in its own order; seed ids share orders."""

    def report_batch(state, hparams, batch, key, *, model, objective):
        return state.replace(step=state.step + 1), {"loss": batch[:, 0, 0]}

    monkeypatch.setattr(train, "train_step", report_batch)
    n, bsz, spe, k = 10, 3, 3, 4  # one task dropped per epoch; chunks cross epochs
    train_x = jnp.broadcast_to(jnp.arange(n, dtype=jnp.float32)[:, None, None], (n, 2, 1))
    config = tiny.get_config()
    table = [{"seed": s} for s in (0, 1, 0)]
    keys = model_grid.model_keys(config, table)
    states = train_state.TrainState(step=jnp.zeros(3, jnp.int32), params=jnp.zeros(3), opt_state=())
    setup = train.Setup(None, "none", bsz, spe, k)
    chunk = jax.jit(train.train_chunk, static_argnames="setup")
    seen = []
    for start in (0, 4, 8):
        end = min(start + k, 11)  # the last chunk stops after 3 of its 4 steps
        states, metrics = chunk(states, {}, train_x, keys, start, end, setup=setup)
        seen.append(np.asarray(metrics["loss"])[: end - start])
    np.testing.assert_array_equal(states.step, [11, 11, 11])
    seen = np.concatenate(seen).astype(int)  # [11 steps, M, B]
    for m in range(3):
        epochs = [seen[e * spe : (e + 1) * spe, m].ravel() for e in range(3)]
        for order in epochs:
            assert len(set(order)) == 9 and set(order) <= set(range(n))
        assert len({tuple(o) for o in epochs}) == 3  # a new order every epoch
    np.testing.assert_array_equal(seen[:, 0], seen[:, 2])  # same seed id, same data
    assert not np.array_equal(seen[:, 0], seen[:, 1])
