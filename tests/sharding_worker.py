"""Tiny trainings on forced host CPU devices, for tests/test_sharding.py.

A separate process, because XLA_FLAGS=--xla_force_host_platform_device_count=D must be
set before jax starts (the test sets it):

    python tests/sharding_worker.py --out=DIR --jobs=plans,sweep,batch
    python tests/sharding_worker.py --out=DIR --jobs=continue --workdir=W
    python tests/sharding_worker.py --out=DIR --jobs=sweep --process_id=0 --num_processes=2
        --port=P   (one of the processes of a multi-process run; the test starts each)

Each job writes DIR/<job>.json (metrics rows, facts about the placement) and
DIR/<job>.npz (the final TrainState leaves, in jax.tree.leaves order). The facts
include which collectives the compiled (SPMD-partitioned) chunk holds.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
import sys

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import jax  # noqa: E402
import numpy as np  # noqa: E402

from configs import tiny  # noqa: E402
from dvae_jax import log, sharding, train  # noqa: E402


def sweep_config(mode: str = "models"):
    """The tiny run with M = 4 models: betas (1, 100) x seed ids (0, 1), a beta large
    enough to tell models of one seed id apart; chunks of one epoch (3 steps), so a run
    resumed after epoch 1 logs the same rows as an uninterrupted one; no MIG, and a
    checkpoint only at the end of each run (the slow parts of a tiny run)."""
    config = tiny.get_config()
    config.betas, config.num_seeds = (1.0, 100.0), 2
    config.steps_per_chunk = 3
    config.mig_every_epochs = 0
    config.checkpoint_every_chunks = 100
    config.sharding = mode
    return config


def batch_config(mode: str = "batch"):
    """One model (beta 1, seed id 0: model 0 of the sweep), batch 8 split over devices."""
    config = sweep_config(mode)
    config.betas, config.num_seeds = (1.0,), 1
    return config


class _CompileCounter(logging.Handler):
    """Counts XLA compilations of the training chunk (jax_log_compiles messages)."""

    def __init__(self):
        super().__init__()
        self.count = 0

    def emit(self, record):
        if record.getMessage().startswith("Compiling jit(train_chunk)"):
            self.count += 1


class _ChunkHLO:
    """Wraps train.jit_chunk to keep the compiled chunk's HLO text (the compilation is
    cached, so the run itself does not compile again)."""

    def __init__(self):
        self.real, self.texts = train.jit_chunk, []

    def __call__(self, placement):
        fn = self.real(placement)

        def call(*args, **kwargs):
            if not self.texts:
                self.texts.append(fn.lower(*args, **kwargs).compile().as_text())
            return fn(*args, **kwargs)

        return call

    def collectives(self) -> list[str]:
        ops = ("all-reduce", "all-gather", "all-to-all", "collective-permute", "reduce-scatter")
        return [op for op in ops if any(f" {op}(" in t for t in self.texts)]


def _dump(out: str, job: str, workdir: str, states, **facts) -> None:
    mesh = jax.tree.leaves(states)[0].sharding.mesh
    leaves = jax.tree.leaves(sharding.to_host(states, sharding.Placement(mesh)))
    if jax.process_index() == 0:
        np.savez(os.path.join(out, f"{job}.npz"), *[np.asarray(x) for x in leaves])
        rows = log.read_metrics(workdir)
        with open(os.path.join(out, f"{job}.json"), "w") as f:
            json.dump({"rows": rows, "devices": jax.device_count(), **facts}, f)


def _state_facts(states) -> dict:
    s = jax.tree.leaves(states)[0].sharding
    return {"spec": str(s.spec), "mesh_devices": int(s.mesh.devices.size)}


def job_plans(out: str) -> None:
    """Placement decisions for a few (mode, M, batch_size) on this host's devices."""
    cases = [("models", 4, 8), ("models", 8, 8), ("models", 6, 8), ("models", 3, 8)]
    cases += [("models", 5, 8), ("batch", 1, 8), ("batch", 1, 6), ("none", 4, 8)]
    got = []
    for mode, m, bsz in cases:
        config = sweep_config(mode)
        config.batch_size = bsz
        p = sharding.plan(config, m)
        got.append([mode, m, bsz, p.num_devices, p.split_models, p.split_batch])
    with open(os.path.join(out, "plans.json"), "w") as f:
        json.dump(got, f)


def job_sweep(out: str, root: str, distributed: dict | None = None) -> None:
    """1 epoch, a copy of the workdir (a checkpoint at step 3), then resume to 3 epochs;
    the chunk's compilations are counted across the fresh start and the resume."""
    counter, hlo = _CompileCounter(), _ChunkHLO()
    logging.getLogger("jax").addHandler(counter)
    train.jit_chunk = hlo
    jax.config.update("jax_log_compiles", True)
    config = sweep_config()
    if distributed:
        config.update(distributed)
    workdir = os.path.join(root, "sweep")
    config.num_epochs = 1
    train.train(config, workdir)
    if not distributed:
        shutil.copytree(workdir, os.path.join(root, "sweep_at_step3"))
    config.num_epochs = 3
    states, _ = train.train(config, workdir)
    jax.config.update("jax_log_compiles", False)
    train.jit_chunk = hlo.real
    facts = {"compiles": counter.count, "collectives": hlo.collectives()}
    _dump(out, "sweep", workdir, states, **facts, **_state_facts(states))


def job_batch(out: str, root: str) -> None:
    workdir, hlo = os.path.join(root, "batch"), _ChunkHLO()
    train.jit_chunk = hlo
    states, _ = train.train(batch_config(), workdir)
    train.jit_chunk = hlo.real
    facts = {"collectives": hlo.collectives()}
    _dump(out, "batch", workdir, states, **facts, **_state_facts(states))


def job_continue(out: str, workdir: str) -> None:
    """Resumes a copied sharded workdir (step 3) to 3 epochs on this host's devices."""
    states, _ = train.train(sweep_config(), workdir)
    _dump(out, "continue", workdir, states, **_state_facts(states))


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", required=True)
    parser.add_argument("--jobs", required=True)
    parser.add_argument("--workdir", default="")
    parser.add_argument("--process_id", type=int, default=-1)
    parser.add_argument("--num_processes", type=int, default=0)
    parser.add_argument("--port", type=int, default=0)
    args = parser.parse_args()
    distributed = None
    if args.num_processes:
        distributed = {
            "distributed": True,
            "coordinator_address": f"localhost:{args.port}",
            "num_processes": args.num_processes,
            "process_id": args.process_id,
        }
        # data.split_indices pins jax.devices("cpu")[0], process 0's device once CPU
        # devices are global; each process must use one of its own.
        real = jax.devices
        jax.devices = lambda backend=None: (
            jax.local_devices(backend=backend) if backend == "cpu" else real(backend)
        )
    root = args.workdir or args.out
    for job in args.jobs.split(","):
        if job == "plans":
            job_plans(args.out)
        elif job == "sweep":
            job_sweep(args.out, root, distributed)
        elif job == "batch":
            job_batch(args.out, root)
        elif job == "continue":
            job_continue(args.out, args.workdir)
        else:
            raise SystemExit(f"unknown job {job}")


if __name__ == "__main__":
    main()
