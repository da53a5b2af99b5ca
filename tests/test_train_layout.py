"""The scan chunk's layout options (speed only): results equal the default layout's.

``Setup.gather = "chunk"`` gathers every step's batch before the scan instead of inside
it, and ``Setup.unroll`` unrolls the scan; neither may change a model. Checked on the
data path alone, exactly (a step that reports its batch, chunks that cross one and several
epoch boundaries), and on the real tiny models to float rounding: another layout is
another XLA program, whose fusions may round differently (seen: 1 ulp), as the vmapped
and the single run of test_train.py.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from configs import ada_gvae, tiny
from dvae_jax import model_grid, models, train, train_state
from dvae_jax.errors import ConfigError


def _report_batch(state, hparams, batch, key, *, model, objective):
    return state.replace(step=state.step + 1), {"loss": batch[:, 0, 0]}


@pytest.mark.parametrize("k", [2, 4, 7])  # within an epoch, across one, across two
def test_chunk_gather_sees_the_rows_of_the_step_gather(k, monkeypatch):
    monkeypatch.setattr(train, "train_step", _report_batch)
    n, bsz, spe = 10, 3, 3
    train_x = jnp.broadcast_to(jnp.arange(n, dtype=jnp.float32)[:, None, None], (n, 2, 1))
    keys = model_grid.model_keys(tiny.get_config(), [{"seed": s} for s in (0, 1)])
    seen = {}
    for gather in ("step", "chunk"):
        states = train_state.TrainState(
            step=jnp.zeros(2, jnp.int32), params=jnp.zeros(2), opt_state=()
        )
        setup = train.Setup(None, "none", bsz, spe, k, gather=gather)
        out = []
        for start in range(0, 12, k):
            states, metrics = train.train_chunk(
                states, {}, train_x, keys, start, start + k, setup=setup
            )
            out.append(np.asarray(metrics["loss"]))
        seen[gather] = np.concatenate(out)
    np.testing.assert_array_equal(seen["chunk"], seen["step"])


def test_the_tail_mask_only_drops_the_steps_past_the_end(monkeypatch):
    # Truth: the step counter, which _report_batch advances once per applied step.
    monkeypatch.setattr(train, "train_step", _report_batch)
    train_x = jnp.zeros((10, 2, 1))
    keys = model_grid.model_keys(tiny.get_config(), [{"seed": s} for s in (0, 1)])
    counts = {}
    for mask_tail in (True, False):
        setup = train.Setup(None, "none", 3, 3, 4, gather="chunk", mask_tail=mask_tail)
        for end in (4, 2):  # a whole chunk, then a run's last chunk with 2 steps to drop
            states = train_state.TrainState(
                step=jnp.zeros(2, jnp.int32), params=jnp.zeros(2), opt_state=()
            )
            states, _ = train.train_chunk(states, {}, train_x, keys, 0, end, setup=setup)
            counts[mask_tail, end] = np.asarray(states.step).tolist()
    assert counts == {(True, 4): [4, 4], (False, 4): [4, 4], (True, 2): [2, 2], (False, 2): [4, 4]}


def test_layout_options_leave_the_models_unchanged():
    config = tiny.get_config()
    table = model_grid.model_table(config)
    keys, hp = model_grid.model_keys(config, table), model_grid.model_hparams(config, table)
    x = jax.random.uniform(jax.random.key(0), (24, config.data.num_points, 4), minval=-1)
    model = models.from_config(config)
    results = []
    for unroll, gather in ((1, "step"), (2, "chunk")):
        setup = train.Setup(model, config.objective, 8, 3, 4, unroll=unroll, gather=gather)
        states = train_state.init_states(config, keys)
        for start in (0, 4):  # 8 steps: crosses two epoch boundaries
            states, metrics = train.train_chunk(states, hp, x, keys, start, 7, setup=setup)
        results.append((jax.device_get(states), jax.device_get(metrics)))
    (states, metrics), (states2, metrics2) = results
    for a, b in zip(jax.tree.leaves(states), jax.tree.leaves(states2), strict=True):
        # Adam's moments of the summed NLL reach ~1e2; rounding is relative to that scale.
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6 + 1e-6 * np.abs(a).max())
    for name in metrics:  # summed losses (~1e2 nats) carry the rounding further
        np.testing.assert_allclose(metrics[name], metrics2[name], rtol=1e-4, atol=1e-4)


def test_the_config_fields_choose_the_layout(tmp_path, monkeypatch):
    # Truth: the Setup every chunk of train.train was traced with.
    seen = set()
    real = train.train_chunk

    def recording(*args, setup, **kw):
        seen.add((setup.unroll, setup.gather))
        return real(*args, setup=setup, **kw)

    monkeypatch.setattr(train, "train_chunk", recording)
    config = tiny.get_config()
    config.num_epochs, config.scan_unroll, config.batch_gather = 1, 2, "chunk"  # not a CPU's
    train.train(config, str(tmp_path))
    assert seen == {(2, "chunk")}


def test_the_auto_layout_gathers_per_chunk_on_an_accelerator_unless_pairs(monkeypatch):
    # Truth: the objectives' input kinds ("pairs" for Ada-GVAE and the other weak ones)
    # and the rule that unroll 0 follows the gather.
    for backend, single in (("gpu", (2, "chunk")), ("tpu", (2, "chunk")), ("cpu", (1, "step"))):
        monkeypatch.setattr(jax, "default_backend", lambda b=backend: b)
        assert train.chunk_layout(tiny.get_config()) == single
        assert train.chunk_layout(ada_gvae.get_config()) == (1, "step")
        config = tiny.get_config()
        config.batch_gather, config.scan_unroll = "chunk", 4
        assert train.chunk_layout(config) == (4, "chunk")
        config.batch_gather, config.scan_unroll = "step", 0
        assert train.chunk_layout(config) == (1, "step")
        config.batch_gather, config.sharding = "auto", "batch"  # a batch split over devices
        assert train.chunk_layout(config) == (1, "step")


@pytest.mark.parametrize(
    "field, value, objective",
    [
        ("batch_gather", "batch", "beta_vae"),
        ("batch_gather", "chunk", "ada_gvae"),
        ("scan_unroll", -1, "beta_vae"),
    ],
)
def test_bad_layout_fields_are_config_errors(field, value, objective, tmp_path):
    config = (ada_gvae if objective == "ada_gvae" else tiny).get_config()
    config[field] = value
    with pytest.raises(ConfigError, match=field):
        train.train(config, str(tmp_path))
