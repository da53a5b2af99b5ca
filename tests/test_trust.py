"""Checks before training, the divergence rule, and quiet library logs (no training here).

- an empty test split and off-canvas tasks fail config validation (the count and the
  overshoot checked against the drawn canvas paths of every task);
- check_workdir refuses a missing workdir for evaluate/replay and one that cannot be a
  writable folder, creating nothing;
- watch.check_finite / watch.loss_levels on hand-made losses;
- quiet_libraries drops Orbax's INFO records (a real checkpoint save) and keeps ours.
"""

import logging as std_logging
import os

import jax.numpy as jnp
import numpy as np
import pytest
from absl import logging

from configs import default, tiny
from dvae_jax import checkpoint, config_checks, data, factor_grid, log, watch
from dvae_jax.errors import ConfigError, TrainingDiverged


def test_an_empty_test_split_fails_validation():
    config = tiny.get_config()
    config.data.test_fraction = 0.0
    with pytest.raises(ConfigError, match="test_fraction = 0.0 leaves no test task of 32"):
        config_checks.validate_config(config)


def _drawn_overshoot(config):
    """Per task, how far its drawn canvas path reaches past +-canvas_half_width [N]."""
    grid = factor_grid.TaskGrid.from_config(config.data)
    idx = np.arange(grid.num_tasks)
    factors = np.asarray(factor_grid.index_to_factors(idx, grid.sizes))
    paths = np.asarray(data.canvas_paths(factors, config.data))  # [N, T, 2]
    return np.abs(paths).max(axis=(1, 2)) - grid.canvas_half_width


@pytest.mark.parametrize("position_range", [80.0, 95.0])
def test_off_canvas_tasks_are_counted_as_drawn(position_range):
    config = tiny.get_config()
    config.data.position_range = position_range
    over = _drawn_overshoot(config)
    num_off = int((over > 1e-6).sum())
    assert 0 < num_off  # 80: only the scale-1 circles at the corners; 95: all
    with pytest.raises(ConfigError) as err:
        config_checks.validate_config(config)
    msg = str(err.value)
    assert f"{num_off} of 32 tasks leave the drawable canvas" in msg
    assert f"by up to {over.max():.4g} canvas units" in msg


@pytest.mark.parametrize("get_config", [default.get_config, tiny.get_config])
def test_the_shipped_grids_stay_on_the_canvas(get_config):
    grid = factor_grid.TaskGrid.from_config(get_config().data)
    assert config_checks.canvas_problems(grid) == []
    if get_config is tiny.get_config:  # small enough to draw every task
        assert _drawn_overshoot(get_config()).max() <= 1e-6


def test_check_workdir_refuses_and_creates_nothing(tmp_path, monkeypatch):
    missing = str(tmp_path / "typo")
    with pytest.raises(ConfigError, match="no checkpoints folder.*train first"):
        config_checks.check_workdir("evaluate", missing)
    with pytest.raises(ConfigError, match="does not exist"):
        config_checks.check_workdir("replay", missing)
    assert os.listdir(tmp_path) == []
    config_checks.check_workdir("train", missing)  # can be created: fine
    config_checks.check_workdir("dataset", str(tmp_path / "a" / "b"))
    (tmp_path / "file").write_text("")
    with pytest.raises(ConfigError, match=f"{tmp_path / 'file'} is a file"):
        config_checks.check_workdir("train", str(tmp_path / "file" / "run"))
    # No write permission (this machine's tests may run as root, which os.access exempts).
    monkeypatch.setattr(os, "access", lambda path, mode: os.fspath(path) != str(tmp_path))
    with pytest.raises(ConfigError, match=f"no permission to create folders in {tmp_path}"):
        config_checks.check_workdir("train", missing)
    assert sorted(os.listdir(tmp_path)) == ["file"]


def test_divergence_factor_is_validated():
    config = tiny.get_config()
    config.divergence_factor = 1.0
    with pytest.raises(ConfigError, match="divergence_factor = 1.0 must be > 1"):
        config_checks.validate_config(config)


_TABLE = [{"index": 0, "beta": 1.0, "seed": 0}, {"index": 1, "beta": 5.0, "seed": 0}]


def test_loss_levels_are_the_median_of_the_last_rows():
    rows = [{"model": 0, "loss": v} for v in [1e9] + list(range(100, 110))]  # 1e9 too old
    rows += [{"model": 1, "loss": -0.25}]  # |loss| with a floor of 1 nat
    np.testing.assert_allclose(watch.loss_levels(rows, 3), [104.5, 1.0, np.nan])


def test_check_finite_stops_at_the_first_jump_or_nan():
    level = np.array([100.0, np.nan])  # model 1 has no level yet: only non-finite counts
    ok = np.array([[150.0, 1e30], [999.0, 5.0]])
    watch.check_finite(ok, 10, _TABLE, 3, level, 10.0)  # 999 < 10 x 100
    jump = np.array([[150.0, 1e30], [1001.0, 5.0], [np.nan, 5.0]])
    with pytest.raises(TrainingDiverged) as err:
        watch.check_finite(jump, 10, _TABLE, 3, level, 10.0)
    assert str(err.value).startswith(
        "Diverged loss at step 11 (epoch 3) for model 0 (beta=1.0, seed=0): loss 1001 > 10 x "
        "its running level 100."
    )
    nan = np.array([[150.0, np.inf]])
    with pytest.raises(FloatingPointError, match=r"Non-finite loss at step 10 .*model 1 "):
        watch.check_finite(nan, 10, _TABLE, 3, level, 10.0)


@pytest.fixture
def captured():
    """absl's logger at INFO with a handler that keeps every record it is handed."""
    records = []
    handler = std_logging.Handler()
    handler.emit = records.append
    absl_logger = logging.get_absl_logger()
    old = logging.get_verbosity()
    logging.set_verbosity(logging.INFO)
    absl_logger.addHandler(handler)
    yield records
    absl_logger.removeHandler(handler)
    logging.set_verbosity(old)
    log.quiet_libraries(verbose=True)  # leave the process as it was for other tests


def _save_a_checkpoint(workdir):
    mngr = checkpoint.manager(workdir, 1)
    checkpoint.save(mngr, 1, {"w": jnp.ones(3)}, {"models": []})
    checkpoint.close(mngr)
    log.progress_line(1, 2, 0.5, 10.0, 1.0, {"loss": np.ones(1), "rec": 1.0, "kl": 0.0})


def _orbax_info(records):
    return [r for r in records if "orbax" in r.pathname and r.levelno < std_logging.WARNING]


def test_quiet_libraries_drops_orbax_info_and_keeps_ours(captured, tmp_path):
    _save_a_checkpoint(str(tmp_path / "loud"))
    assert _orbax_info(captured)  # Orbax does log INFO lines when nothing quiets it
    captured.clear()
    log.quiet_libraries()
    _save_a_checkpoint(str(tmp_path / "quiet"))
    assert _orbax_info(captured) == []
    ours = [r for r in captured if r.pathname.endswith(os.path.join("dvae_jax", "log.py"))]
    assert len(ours) == 1 and "step 1/2" in ours[0].getMessage()
