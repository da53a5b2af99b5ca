"""Sharding over devices (dvae_jax/sharding.py) on CPU with forced host devices.

XLA_FLAGS=--xla_force_host_platform_device_count=D must be set before jax starts, so the
multi-device runs happen in tests/sharding_worker.py subprocesses, started with 4 (2)
devices; this process (one device, ``sharding = "none"``) computes the references.
The run: configs/tiny.py with M = 4 models (betas (1, 100) x seed ids (0, 1)), 3 epochs
of 3 steps in chunks of 3 (rows logged at steps 3, 6, 9). The 4-device worker starts
first and runs while the reference trains here.
"""

import json
import os
import shutil
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

from dvae_jax import checkpoint, log, model_grid, sharding, train, train_state
from dvae_jax.errors import ConfigError
from tests.sharding_worker import batch_config, sweep_config

WORKER = os.path.join(os.path.dirname(os.path.abspath(__file__)), "sharding_worker.py")


def _start(devices: int, out, jobs: str, *extra: str) -> subprocess.Popen:
    env = dict(os.environ, JAX_PLATFORMS="cpu")
    flag = f"--xla_force_host_platform_device_count={devices}"
    env["XLA_FLAGS"] = f"{env.get('XLA_FLAGS', '')} {flag}".strip()  # the last one wins
    cmd = [sys.executable, WORKER, f"--out={out}", f"--jobs={jobs}", *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _finish(proc: subprocess.Popen, timeout: float = 600) -> None:
    try:
        _, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        _, err = proc.communicate()
    assert proc.returncode == 0, err.decode(errors="replace")[-4000:]


def _load(out, job: str):
    with open(os.path.join(out, f"{job}.json")) as f:
        facts = json.load(f)
    with np.load(os.path.join(out, f"{job}.npz")) as z:
        leaves = [z[f"arr_{i}"] for i in range(len(z.files))]
    return facts, leaves


def _assert_states_close(got: list, want: list, model=None) -> None:
    """Leaf by leaf (``model``: compare got's only model with want's model ``model``).

    Sharded and one-device programs round differently (another partitioning of the same
    sums); after 9 Adam steps that is <= 4e-5 on leaves of scale ~100 (the Adam moments of
    rec = SSE / (2 sigma^2)), hence a tolerance relative to each leaf's scale. A model
    mixed up with another, or a wrong key or batch, differs at the leaf's scale.
    """
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        g, w = (g[0], w[model]) if model is not None else (g, w)
        np.testing.assert_allclose(g, w, rtol=1e-4, atol=1e-6 * max(np.abs(w).max(), 1.0))


def _leaves(states):
    return [np.asarray(x) for x in jax.tree.leaves(jax.device_get(states))]


def _assert_rows_close(got: list[dict], want: list[dict], models=None):
    """Same (step, model) rows with close losses; ``models`` maps got's to want's."""
    models = models or {r["model"]: r["model"] for r in want}
    want = {(r["step"], r["model"]): r for r in want}
    assert got
    for r in got:
        w = want[(r["step"], models[r["model"]])]
        for k in ("loss", "rec", "kl", "mse"):
            np.testing.assert_allclose(r[k], w[k], rtol=1e-5, err_msg=f"{k} {r}")
    assert sorted({r["step"] for r in got}) == [3, 6, 9]
    assert len(got) == len([k for k in want if k[1] in models.values()])


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """The 4-device worker (placement plans, the sharded sweep with a resume, the batch-
    sharded single model) and, meanwhile, the one-device reference sweep here."""
    root = tmp_path_factory.mktemp("sharding")
    out4 = root / "4dev"
    out4.mkdir()
    proc = _start(4, out4, "plans,sweep,batch")
    try:
        states, _ = train.train(sweep_config("none"), str(root / "ref"))
    except BaseException:
        proc.kill()
        raise
    _finish(proc)
    ref = {"leaves": _leaves(states), "rows": log.read_metrics(str(root / "ref"))}
    return {"root": root, "out4": out4, "ref": ref}


def test_plan_splits_over_the_devices_that_divide(runs):
    with open(runs["out4"] / "plans.json") as f:
        plans = {(mode, m, b): tuple(rest) for mode, m, b, *rest in json.load(f)}
    # (devices, split models, split batch) on a 4-device host
    assert plans == {
        ("models", 4, 8): (4, True, False),
        ("models", 8, 8): (4, True, False),
        ("models", 6, 8): (3, True, False),  # the largest divisor of M that fits
        ("models", 3, 8): (3, True, False),
        ("models", 5, 8): (1, False, False),  # prime M: one device
        ("batch", 1, 8): (4, False, True),
        ("batch", 1, 6): (3, False, True),
        ("none", 4, 8): (1, False, False),
    }


def test_sweep_sharded_over_4_devices_equals_one_device(runs):
    facts, leaves = _load(runs["out4"], "sweep")
    assert facts["devices"] == 4 and facts["mesh_devices"] == 4
    assert facts["spec"] == "P('models',)"
    # Models never exchange data: the only collective gathers the chunk's metrics.
    assert facts["collectives"] == ["all-gather"]
    _assert_states_close(leaves, runs["ref"]["leaves"])
    _assert_rows_close(facts["rows"], runs["ref"]["rows"])


def test_the_comparison_tells_the_models_apart(runs):
    """So that a sharded run that mixed up models could not pass the tests above."""
    want = runs["ref"]["leaves"]
    for order in ([2, 1, 0, 3], [1, 0, 2, 3]):  # another beta / another seed id
        with pytest.raises(AssertionError):
            _assert_states_close([w[order] for w in want], want)


def test_sharded_resume_lands_on_the_fresh_shardings(runs):
    """The worker's sweep stops after 1 epoch and resumes: one compilation in all."""
    facts, _ = _load(runs["out4"], "sweep")
    assert facts["compiles"] == 1


def test_4_device_checkpoint_continues_on_one_device(runs, tmp_path):
    workdir = str(tmp_path / "run")
    shutil.copytree(runs["out4"] / "sweep_at_step3", workdir)
    config = sweep_config("none")
    placement = sharding.plan(config, 4)
    mngr = checkpoint.manager(workdir, 3)
    try:
        abstract = train_state.abstract_states(config, 4, placement)
        meta = checkpoint.fingerprint(config, model_grid.model_table(config))
        restored, step = checkpoint.restore(mngr, abstract, meta)
    finally:
        checkpoint.close(mngr)
    assert step == 3
    fresh = train_state.init_states(
        config, model_grid.model_keys(config, model_grid.model_table(config))
    )
    for r, f in zip(jax.tree.leaves(restored), jax.tree.leaves(fresh), strict=True):
        assert r.sharding == f.sharding == placement.models
        assert r.dtype == f.dtype and r.weak_type == f.weak_type
    states, _ = train.train(config, workdir)
    _assert_states_close(_leaves(states), runs["ref"]["leaves"])
    _assert_rows_close(log.read_metrics(workdir), runs["ref"]["rows"])


def test_batch_sharding_equals_unsharded(runs):
    """One model, its batch of 8 split over 4 devices, equals model 0 of the reference
    (beta 1, seed id 0; a model does not depend on the others of its run)."""
    facts, leaves = _load(runs["out4"], "batch")
    assert facts["spec"] == "P()" and facts["mesh_devices"] == 4  # parameters replicated
    assert "all-reduce" in facts["collectives"]  # the gradients are summed over devices
    _assert_states_close(leaves, runs["ref"]["leaves"], model=0)
    _assert_rows_close(facts["rows"], runs["ref"]["rows"], models={0: 0})


def test_bad_sharding_is_a_config_error(tmp_path):
    config = batch_config("pipeline")
    with pytest.raises(ConfigError, match="sharding = 'pipeline'"):
        train.train(config, str(tmp_path / "run"))
    assert not (tmp_path / "run").exists()


def test_distributed_arguments_come_from_config_then_env(monkeypatch):
    calls = []
    monkeypatch.setattr(jax.distributed, "is_initialized", lambda: False)
    monkeypatch.setattr(jax.distributed, "initialize", lambda **kw: calls.append(kw))
    for var in ("JAX_COORDINATOR_ADDRESS", "JAX_NUM_PROCESSES", "JAX_PROCESS_ID"):
        monkeypatch.delenv(var, raising=False)
    config = sweep_config()
    sharding.initialize_distributed(config)  # distributed = False: nothing
    assert calls == []
    config.distributed = True
    sharding.initialize_distributed(config)  # all unset: JAX's cluster auto-detection
    monkeypatch.setenv("JAX_NUM_PROCESSES", "4")
    monkeypatch.setenv("JAX_PROCESS_ID", "2")
    sharding.initialize_distributed(config)
    config.coordinator_address, config.process_id = "10.0.0.1:1234", 0
    sharding.initialize_distributed(config)
    assert calls == [
        {"coordinator_address": None, "num_processes": None, "process_id": None},
        {"coordinator_address": None, "num_processes": 4, "process_id": 2},
        {"coordinator_address": "10.0.0.1:1234", "num_processes": 4, "process_id": 0},
    ]


@pytest.mark.slow
def test_4_device_checkpoint_continues_on_2_devices(runs, tmp_path):
    workdir = tmp_path / "run"
    shutil.copytree(runs["out4"] / "sweep_at_step3", workdir)
    _finish(_start(2, tmp_path, "continue", f"--workdir={workdir}"))
    facts, leaves = _load(tmp_path, "continue")
    assert facts["mesh_devices"] == 2 and facts["spec"] == "P('models',)"
    _assert_states_close(leaves, runs["ref"]["leaves"])
    _assert_rows_close(facts["rows"], runs["ref"]["rows"])


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("localhost", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_of_2_devices_equal_one_device(runs, tmp_path):
    """jax.distributed on one machine: 2 processes x 2 CPU devices, one 4-device mesh."""
    port = _free_port()
    extra = ("--num_processes=2", f"--port={port}", f"--workdir={tmp_path}")
    procs = [_start(2, tmp_path, "sweep", f"--process_id={i}", *extra) for i in range(2)]
    for p in procs:
        _finish(p)
    facts, leaves = _load(tmp_path, "sweep")
    assert facts["devices"] == 4 and facts["spec"] == "P('models',)"
    assert facts["compiles"] == 1
    _assert_states_close(leaves, runs["ref"]["leaves"])
    _assert_rows_close(facts["rows"], runs["ref"]["rows"])  # one writer: no duplicates
