"""The command line on bad input: one ``error: ...`` line on stderr, exit 2 for bad input
and 1 for a failed run, no traceback (unless DVAE_DEBUG=1), nothing created.

Each case is a real ``python -m dvae_jax.main`` process (3-5 s: Python and JAX start);
none trains except the slow divergence case. The workdirs with checkpoints are written
by checkpoint.save from initial states, in process.
"""

import json
import os
import shutil
import subprocess
import sys

import pytest

from configs import tiny
from dvae_jax import checkpoint, model_grid, train_state

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = "--config=configs/tiny.py"


def _cli(*args, debug=False, module="dvae_jax.main"):
    if TINY in args:  # the tests leave the user's compilation cache alone
        args = (*args, "--config.compilation_cache_dir=")
    env = {**os.environ, "PYTHONPATH": ROOT, "JAX_PLATFORMS": "cpu"}
    env.pop("DVAE_DEBUG", None)
    if debug:
        env["DVAE_DEBUG"] = "1"
    cmd = [sys.executable, "-m", module, *args]
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    errors = [ln for ln in out.stderr.splitlines() if ln.startswith("error: ")]
    return out.returncode, errors, out.stderr


def _assert_clean(rc, errors, stderr, code, *phrases):
    assert rc == code, stderr[-3000:]
    assert len(errors) == 1, stderr[-3000:]
    for p in phrases:
        assert p in errors[0], errors[0]
    assert "Traceback" not in stderr


@pytest.mark.parametrize(
    "args, phrases",
    [
        ([TINY, "--config.bogus=1"], ["--config.bogus", "no such config field"]),
        ([TINY, "--config.model.latent_dim=abc"], ["--config.model.latent_dim=abc", "int()"]),
        (["--config=configs/nope.py"], ["--config=configs/nope.py", "no such file"]),
        (
            [TINY, "--config.model.latent_dim=0", "--config.data.test_fraction=0"],
            ["Bad config", "model.latent_dim = 0", "leaves no test task"],
        ),
        ([TINY, "--mode=evaluate"], ["no checkpoints folder", "train first"]),
        ([TINY, "--mode=replay"], ["does not exist"]),
    ],
    ids=["bogus-field", "bad-value", "no-config-file", "bad-fields", "eval", "replay"],
)
def test_bad_input_is_one_line_and_exit_2(args, phrases, tmp_path):
    workdir = tmp_path / "run"
    rc, errors, stderr = _cli(*args, f"--workdir={workdir}")
    _assert_clean(rc, errors, stderr, 2, *phrases)
    assert not workdir.exists()  # nothing created


def test_a_file_in_the_way_and_the_debug_traceback(tmp_path):
    (tmp_path / "file").write_text("")
    workdir = tmp_path / "file" / "run"
    rc, errors, stderr = _cli(TINY, f"--workdir={workdir}")
    _assert_clean(rc, errors, stderr, 2, f"{tmp_path / 'file'} is a file")
    rc, errors, stderr = _cli(TINY, f"--workdir={workdir}", debug=True)
    assert rc == 2 and len(errors) == 1 and "Traceback" in stderr


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    """A workdir holding the tiny grid's initial states as checkpoints 2 and 3."""
    workdir = str(tmp_path_factory.mktemp("saved"))
    config = tiny.get_config()
    table = model_grid.model_table(config)
    states = train_state.init_states(config, model_grid.model_keys(config, table))
    checkpoint.write_config(config, workdir)
    mngr = checkpoint.manager(workdir, int(config.keep))
    for step in (2, 3):
        checkpoint.save(mngr, step, states, checkpoint.fingerprint(config, table))
    checkpoint.close(mngr)
    return workdir


def _copy(saved, tmp_path):
    path = str(tmp_path / "run")
    shutil.copytree(saved, path)
    return path


def test_a_refused_resume(saved, tmp_path):
    workdir = _copy(saved, tmp_path)
    before = open(os.path.join(workdir, "config.json"), "rb").read()
    rc, errors, stderr = _cli(TINY, f"--workdir={workdir}", "--config.model.latent_dim=6")
    _assert_clean(rc, errors, stderr, 2, "model.latent_dim: 4 -> 6", "new --workdir")
    assert open(os.path.join(workdir, "config.json"), "rb").read() == before


@pytest.mark.parametrize("mode", ["evaluate", "replay"])
def test_evaluate_and_replay_check_the_config_first(saved, tmp_path, mode):
    # Before modes.check_config: a ZeroDivisionError traceback from the restore.
    workdir = _copy(saved, tmp_path)
    before = sorted(os.listdir(workdir))
    rc, errors, stderr = _cli(
        TINY, f"--workdir={workdir}", f"--mode={mode}", "--config.model.latent_dim=0"
    )
    _assert_clean(rc, errors, stderr, 2, "Bad config", "model.latent_dim = 0")
    assert sorted(os.listdir(workdir)) == before  # nothing written


@pytest.mark.parametrize(
    "stage, code, phrases",
    [
        ("train", 2, ["Bad config", "model.latent_dim = 0"]),
        ("export", 1, ["No checkpoint in", "step 3:", "step 2:"]),
    ],
)
def test_table3_stages_fail_as_main_does(stage, code, phrases, saved, tmp_path):
    """experiments.table3 (the GPU half of a split study) reports a refused config or an
    unreadable checkpoint as main does: one line, its exit code, no traceback."""
    workdir = _copy(saved, tmp_path)
    for step in (2, 3):
        open(os.path.join(workdir, "checkpoints", str(step), "meta", "metadata"), "w").close()
    args = [TINY, f"--workdir={workdir}", f"--stage={stage}", f"--out={tmp_path / 'out'}"]
    if stage == "train":
        args.append("--config.model.latent_dim=0")
    rc, errors, stderr = _cli(*args, module="experiments.table3")
    _assert_clean(rc, errors, stderr, code, *phrases)


def test_no_checkpoint_that_verifies_exits_1(saved, tmp_path):
    workdir = _copy(saved, tmp_path)
    for step in (2, 3):
        open(os.path.join(workdir, "checkpoints", str(step), "meta", "metadata"), "w").close()
    rc, errors, stderr = _cli(TINY, f"--workdir={workdir}", "--mode=evaluate")
    _assert_clean(rc, errors, stderr, 1, "No checkpoint in", "step 3:", "step 2:", "Delete")


@pytest.mark.slow  # compiles the training chunk in a fresh process (~20-40 s)
def test_a_diverged_run_exits_1_with_a_quiet_log(saved, tmp_path):
    """Initial states with a logged history of losses 1000x below what they give: the
    first chunk is a 'divergence' (about 4.4e4 nats against a level of 40)."""
    workdir = _copy(saved, tmp_path)
    with open(os.path.join(workdir, "metrics.jsonl"), "w") as f:
        for m in range(3):
            f.write(json.dumps({"step": 3, "model": m, "loss": 40.0}) + "\n")
    rc, errors, stderr = _cli(TINY, f"--workdir={workdir}", "--config.divergence_factor=100.0")
    _assert_clean(rc, errors, stderr, 1, "Diverged loss at step 3", "model 0 (beta=1.0, seed=0)")
    info = [ln for ln in stderr.splitlines() if ln.startswith("I")]
    assert any("placement:" in ln for ln in info)  # our INFO lines stay
    # Orbax's INFO lines (restore, metadata store) are gone.
    assert not [ln for ln in info if "[process=" in ln or "MetadataStore" in ln]
