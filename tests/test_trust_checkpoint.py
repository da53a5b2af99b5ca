"""Checkpoint integrity on the tiny run: garbled, truncated, emptied and silently wrong
(another step's state files, which read back without an error) checkpoints fall back to
the newest step that verifies (and the resumed run equals an uninterrupted one),
all-corrupt stops with a clean error, legacy checkpoints restore with a warning, a
refused resume names each field and leaves config.json alone, and a state restored as
garbage stops the run instead of training on.

The tiny run (3 epochs = 9 steps, a checkpoint per 2-step chunk, keep = 3) leaves steps
6, 8 and 9; it is trained once (module fixture) and each test works on a copy.
"""

import gc
import hashlib
import json
import os
import shutil

import jax
import numpy as np
import pytest

from configs import tiny
from dvae_jax import checkpoint, log, model_grid, sharding, train, train_state
from dvae_jax.errors import CheckpointError, ConfigError, TrainingDiverged
from tests.trees import assert_trees_equal as _assert_trees_equal
from tests.trees import host as _host

# A restore of a damaged checkpoint fails in one array's read; Orbax leaves the other
# arrays' read coroutines unawaited (and, once, a callback to its closed event loop), and
# Python reports them when they are collected: as warnings of whichever later test is
# running then. They are collected at the end of each test here, under these filters
# (the unawaited coroutine comes as a RuntimeWarning when gc finds it directly).
pytestmark = [
    pytest.mark.filterwarnings(
        "ignore:Exception ignored in:pytest.PytestUnraisableExceptionWarning"
    ),
    pytest.mark.filterwarnings("ignore:coroutine '.*' was never awaited:RuntimeWarning"),
]


@pytest.fixture(autouse=True)
def _collect_abandoned_reads():
    yield
    gc.collect()


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    workdir = str(tmp_path_factory.mktemp("trained"))
    states, _ = train.train(tiny.get_config(), workdir)
    return {"workdir": workdir, "states": _host(states), "rows": log.read_metrics(workdir)}


@pytest.fixture
def workdir(trained, tmp_path):
    path = str(tmp_path / "run")
    shutil.copytree(trained["workdir"], path)
    return path


def _restore(workdir, step=None):
    """checkpoint.restore of the tiny grid on one device: (host states, step)."""
    config = tiny.get_config()
    table = model_grid.model_table(config)
    mngr = checkpoint.manager(workdir, int(config.keep))
    try:
        abstract = train_state.abstract_states(config, len(table), sharding.single_device())
        states, got = checkpoint.restore(
            mngr, abstract, checkpoint.fingerprint(config, table), step=step
        )
    finally:
        checkpoint.close(mngr)
    return _host(states), got


def _largest_state_file(workdir, step):
    files = []
    for root, _, names in os.walk(os.path.join(workdir, "checkpoints", str(step), "state")):
        files += [os.path.join(root, n) for n in names]
    return max(files, key=os.path.getsize)


def _garble(path):
    """64 random bytes written over the middle of the file (its size unchanged)."""
    size = os.path.getsize(path)
    noise = np.random.default_rng(0).integers(0, 256, 64, dtype=np.uint8).tobytes()
    with open(path, "r+b") as f:
        f.seek(size // 2 - 32)
        f.write(noise)


def _truncate(path):
    with open(path, "r+b") as f:
        f.truncate(os.path.getsize(path) // 2)


def _empty(path):
    open(path, "w").close()


def _older_state(path):
    """Step 8's state files in step 9's place: every file reads back without an error
    (as garbled bytes that zstd does not notice), only the hashes tell."""
    shutil.rmtree(path)
    shutil.copytree(path.replace(os.path.join("9", "state"), os.path.join("8", "state")), path)


def _warnings(monkeypatch):
    seen = []
    real = checkpoint.logging.warning

    def record(msg, *args):
        seen.append(msg % args)
        real(msg, *args)

    monkeypatch.setattr(checkpoint.logging, "warning", record)
    return seen


def test_steps_kept_and_hashes_match_an_independent_sha256(trained):
    assert sorted(int(s) for s in os.listdir(os.path.join(trained["workdir"], "checkpoints"))) == [
        6,
        8,
        9,
    ]
    states, step = _restore(trained["workdir"])
    assert step == 9
    _assert_trees_equal(states, trained["states"])
    # The stored hash of one leaf, recomputed here with hashlib from the final states.
    with open(os.path.join(trained["workdir"], "checkpoints", "9", "integrity", "metadata")) as f:
        record = json.load(f)
    kernel = trained["states"].params["decoder"]["UpConv_1"]["kernel"]
    want = hashlib.sha256(f"float32|{kernel.shape}|".encode() + kernel.tobytes()).hexdigest()
    assert record["state"][".params['decoder']['UpConv_1']['kernel']"] == want
    assert len(record["state"]) == len(jax.tree.leaves(trained["states"]))


@pytest.mark.parametrize(
    "damage, where",
    [(_garble, "state"), (_truncate, "state"), (_empty, "meta"), (_older_state, "state")],
    ids=["garbled", "truncated", "emptied-meta", "silently-wrong-state"],
)
def test_a_damaged_checkpoint_falls_back_and_the_run_completes(
    damage, where, trained, workdir, monkeypatch
):
    if damage is _older_state:
        path = os.path.join(workdir, "checkpoints", "9", "state")
    elif where == "state":
        path = _largest_state_file(workdir, 9)
    else:
        path = os.path.join(workdir, "checkpoints", "9", "meta", "metadata")
    damage(path)
    warned = _warnings(monkeypatch)
    states, step = _restore(workdir)
    assert step == 8  # not the damaged 9
    assert any("step 9 is unusable" in w and os.path.join("9", where) in w for w in warned)
    assert any("restored the older checkpoint step 8" in w for w in warned)
    if damage is _older_state:
        assert any("does not match its saved hashes" in w for w in warned)
    # Set aside, out of the way of the step 9 that the resumed run saves again.
    assert os.path.isdir(os.path.join(workdir, "checkpoints_corrupt", "9"))
    assert not os.path.exists(os.path.join(workdir, "checkpoints", "9"))
    # Step 8 as the uninterrupted run left it: the resumed run ends where that run ended.
    done, _ = train.train(tiny.get_config(), workdir)
    _assert_trees_equal(_host(done), trained["states"])
    assert log.read_metrics(workdir) == trained["rows"]
    _, step = _restore(workdir)
    assert step == 9


def test_no_checkpoint_that_verifies_is_a_clean_error(workdir):
    for step in (6, 8, 9):
        _garble(_largest_state_file(workdir, step))
    with pytest.raises(CheckpointError) as err:
        _restore(workdir)
    msg = str(err.value)
    for step in (6, 8, 9):
        assert f"step {step}: " in msg and os.path.join("checkpoints", str(step), "state") in msg
    assert "Delete the broken step folders" in msg and "new --workdir" in msg
    # Nothing moved: the user decides.
    assert sorted(os.listdir(os.path.join(workdir, "checkpoints"))) == ["6", "8", "9"]


def test_a_legacy_checkpoint_without_hashes_restores_with_a_warning(trained, workdir, monkeypatch):
    for step in (6, 8, 9):
        shutil.rmtree(os.path.join(workdir, "checkpoints", str(step), "integrity"))
    warned = _warnings(monkeypatch)
    states, step = _restore(workdir)
    assert step == 9
    _assert_trees_equal(states, trained["states"])
    assert any("no content hashes" in w and "unverified" in w for w in warned)


@pytest.mark.parametrize(
    "change, fields",
    [
        (lambda c: setattr(c.model, "latent_dim", 6), ["model.latent_dim: 4 -> 6"]),
        (
            lambda c: setattr(c, "betas", (1.0, 5.0, 20.0)),
            ["models.2.beta: 10.0 -> 20.0"],
        ),
        (
            lambda c: (setattr(c, "seed", 3), setattr(c.data, "split_seed", 1)),
            ["data.split_seed: 0 -> 1", "seed: 0 -> 3"],
        ),
    ],
    ids=["latent_dim", "betas", "two-fields"],
)
def test_a_refused_resume_names_every_field_and_writes_nothing(change, fields, workdir):
    path = os.path.join(workdir, "config.json")
    before = open(path, "rb").read()
    config = tiny.get_config()
    change(config)
    with pytest.raises(ConfigError) as err:
        train.train(config, workdir)
    msg = str(err.value)
    for field in fields:
        assert field in msg
    # Exactly these fields: one "old -> new" per differing field.
    assert msg.count(" -> ") == len(fields) + 1, msg  # and "(saved -> this run)"
    assert open(path, "rb").read() == before


def test_a_state_restored_as_garbage_stops_instead_of_training_on(trained, workdir):
    """A checkpoint whose hashes verify but whose state is garbage (decoder output bias
    + 1000, finite): the first chunk's loss is orders of magnitude above the logged level."""
    config = tiny.get_config()
    table = model_grid.model_table(config)
    states, _ = _restore(workdir)
    bias = states.params["decoder"]["UpConv_1"]["bias"]
    states.params["decoder"]["UpConv_1"]["bias"] = bias + np.float32(1000.0)
    shutil.rmtree(os.path.join(workdir, "checkpoints", "9"))
    mngr = checkpoint.manager(workdir, int(config.keep))
    checkpoint.save(mngr, 9, jax.device_put(states), checkpoint.fingerprint(config, table))
    checkpoint.close(mngr)
    config.num_epochs = 4  # 3 more steps to train from step 9
    with pytest.raises(TrainingDiverged) as err:
        train.train(config, workdir)
    msg = str(err.value)
    assert msg.startswith("Diverged loss at step 9 (epoch 3) for model 0 (beta=1.0, seed=0)")
    assert "model 2 (beta=10.0, seed=0)" in msg and "running level" in msg
    # The level is the median |loss| of the logged rows: the tiny run logs ~2e4 nats.
    level = np.median([r["loss"] for r in trained["rows"] if r["model"] == 0][-10:])
    assert f"running level {level:.4g}" in msg
    # The garbage state was not trained on or saved, and no row was logged for it.
    assert sorted(int(s) for s in os.listdir(os.path.join(workdir, "checkpoints"))) == [6, 8, 9]
    assert max(r["step"] for r in log.read_metrics(workdir)) == 9
