"""modes.py: the evaluation of an unchanged workdir is not redone (report.json records the
checkpoint step, its integrity hash and the evaluation settings' hash), a changed eval
field, a new checkpoint or eval.force redoes it; every mode checks its config first;
Fig. 8's reference task is the grid centre on any grid (factor_grid.reference_classes)."""

import json
import os

import numpy as np
import pytest

from configs import default, quick, tiny
from dvae_jax import checkpoint, factor_grid, model_grid, modes, report, shapes, train_state
from dvae_jax.errors import ConfigError
from dvae_jax.replay import models as replay_models


@pytest.fixture(scope="module")
def states():
    config = tiny.get_config()
    table = model_grid.model_table(config)
    return train_state.init_states(config, model_grid.model_keys(config, table))


def _save(config, workdir, states, step):
    table = model_grid.model_table(config)
    mngr = checkpoint.manager(workdir, int(config.keep))
    checkpoint.save(mngr, step, states, checkpoint.fingerprint(config, table))
    checkpoint.close(mngr)


def _fake_evaluation(calls):
    """An evaluate_workdir that writes a hand-made report and counts its calls."""

    def evaluate_workdir(config, workdir, trained=None):
        calls.append(int(config.eval.num_decodings))
        models = [
            {**model_grid.model_fields(m), "rec_loss": 1e-4} for m in model_grid.model_table(config)
        ]
        rep = {"models": models, "by_beta": report.aggregate_by_beta(models), "settings": {}}
        report.write_report(rep, workdir)
        return rep

    return evaluate_workdir


def test_an_unchanged_evaluation_is_not_redone(states, tmp_path, monkeypatch):
    config, workdir = tiny.get_config(), str(tmp_path)
    _save(config, workdir, states, 3)
    calls = []
    monkeypatch.setattr(modes.evaluate_lib, "evaluate_workdir", _fake_evaluation(calls))
    modes.evaluate(config, workdir)
    saved = json.load(open(tmp_path / "report.json"))["provenance"]
    record = json.load(open(tmp_path / "checkpoints" / "3" / "integrity" / "metadata"))
    assert saved["checkpoint_step"] == 3
    # The hash of the integrity record checkpoint.save wrote (its leaf and meta hashes).
    from dvae_jax import integrity

    assert saved["checkpoint_hash"] == integrity.json_hash(record)
    assert saved["config_hash"] == modes.evaluation_hash(config)
    assert "checkpoint step 3" in (tmp_path / "report.md").read_text()
    assert calls == [100]

    # Unchanged: not recomputed (the evaluation would fail if called).
    def must_not_run(*a, **k):
        raise AssertionError("evaluation redone")

    monkeypatch.setattr(modes.evaluate_lib, "evaluate_workdir", must_not_run)
    lines = []
    monkeypatch.setattr(
        modes.logging, "info", lambda msg, *a: lines.append(str(msg) % a if a else str(msg))
    )
    rep = modes.evaluate(config, workdir)
    assert rep["provenance"] == saved
    assert any("evaluation up to date (report.json from step 3" in ln for ln in lines)
    # A field the evaluation does not read (training's log cadence) changes nothing.
    config.log_every_chunks = 7
    modes.evaluate(config, workdir)

    monkeypatch.setattr(modes.evaluate_lib, "evaluate_workdir", _fake_evaluation(calls))
    config.eval.num_decodings = 50  # an eval field: recomputed
    modes.evaluate(config, workdir)
    config.eval.force = True  # forced: recomputed though unchanged
    modes.evaluate(config, workdir)
    config.eval.force = False
    _save(config, workdir, states, 6)  # a newer checkpoint: recomputed
    modes.evaluate(config, workdir)
    assert calls == [100, 50, 50, 50]
    assert json.load(open(tmp_path / "report.json"))["provenance"]["checkpoint_step"] == 6
    modes.evaluate(config, workdir)  # and then up to date again
    assert len(calls) == 4
    # A rerun of a finished training job (nothing left to train) keeps the report too.
    monkeypatch.setattr(modes.train_lib, "train", lambda config, workdir: None)
    modes.train(config, workdir)
    assert len(calls) == 4


def test_every_mode_checks_the_config_first(tmp_path, monkeypatch):
    config = tiny.get_config()
    config.model.latent_dim = 0
    monkeypatch.setattr(modes.evaluate_lib, "evaluate_workdir", None)  # never reached
    for mode in ("evaluate", "replay", "train"):
        with pytest.raises(ConfigError, match="model.latent_dim = 0"):
            modes.run(config, str(tmp_path), mode)
    config = tiny.get_config()
    config.eval.traversal_factors = (3, 5, 0, 16, 16)  # classes, not fractions
    with pytest.raises(ConfigError, match="fractions in"):
        modes.check_config(config)
    assert not os.listdir(tmp_path)


def test_the_reference_task_is_the_grid_centre_on_any_grid():
    fractions = default.get_config().eval.traversal_factors
    # The full grid: the old literal classes (star, scale 1, 0 deg, the centre).
    assert factor_grid.reference_classes(fractions, (4, 6, 40, 32, 32)) == (3, 5, 0, 16, 16)
    cfg = quick.get_config()
    sizes = factor_grid.factor_sizes(cfg.data)
    ref = factor_grid.reference_classes(fractions, sizes)
    assert ref == (3, 2, 0, 8, 8)  # clamping gave (3, 2, 0, 15, 15): the grid corner
    pos = np.linspace(-cfg.data.position_range, cfg.data.position_range, cfg.data.num_positions)
    assert abs(pos[ref[3]]) == pytest.approx(np.min(np.abs(pos)))  # a class nearest the centre
    assert cfg.data.scales[ref[1]] == max(cfg.data.scales)
    # The star drawn there stays well inside the canvas (scale 1, radius 25 around 4.7).
    star = shapes.outlines(("star",), 64, cfg.data.shape_radius, cfg.data.star_inner_ratio)[0]
    assert np.max(np.abs(star + pos[ref[3]])) < 0.5 * cfg.data.canvas_half_width
    assert factor_grid.describe_task(ref, cfg.data) == "star, scale 1, 0°, position (4.67, 4.67)"
    # The MJX replay's traversal references: the same task drawn as every shape.
    rows, shape_ids = replay_models.traversal_references(cfg)
    got = np.asarray(factor_grid.index_to_factors(rows, sizes))
    np.testing.assert_array_equal(got[:, 0], np.arange(4))
    np.testing.assert_array_equal(got[:, 1:], np.tile(ref[1:], (4, 1)))
    np.testing.assert_array_equal(shape_ids, np.arange(4))


def test_the_compilation_cache_is_written_and_can_be_off(tmp_path):
    import jax
    import jax.numpy as jnp
    from jax.experimental.compilation_cache import compilation_cache

    assert default.get_config().compilation_cache_dir == "~/.cache/dvae_jax/jax"
    before = (
        jax.config.jax_compilation_cache_dir,
        jax.config.jax_persistent_cache_min_compile_time_secs,
    )
    modes.use_compilation_cache("")  # off: JAX's settings untouched
    assert before[0] == jax.config.jax_compilation_cache_dir
    try:
        modes.use_compilation_cache(str(tmp_path / "xla"))
        jax.jit(lambda x: x * 3.0 + 1.0)(jnp.arange(7.0)).block_until_ready()
        assert os.listdir(tmp_path / "xla")  # even a tiny compile is kept
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])
        compilation_cache.reset_cache()
