"""Throughput of the MJX replay against batch size, with C MuJoCo as the baseline.

One run measures everything: MJX physics steps/s and trajectories/s for each batch size
(dataset tasks spread over the factors), the same replay stepped by C MuJoCo
(``mujoco.rollout``, float64, all CPU cores) for the ratio, and optionally the time for
all 983,040 dataset tasks. Prints a short table last; ``--out`` writes the numbers as
JSON.

    # CPU (small sizes):
    python -m experiments.bench_replay --batch_sizes=64,256,1024 --baseline_tasks=128
    # GPU (the lead's run on an H100):
    python -m experiments.bench_replay --batch_sizes=1024,8192,65536 --full \
        --chunk_size=65536 --out=experiments/results/replay_gpu.json

A physics step is one ``mjx.step`` of one task (2 ms of simulated time); a task is
(T - 1) x substeps of them (the replay steps one more held segment, which reads the
last waypoint's pen tip; it is not counted).
"""

import json
import os
import pathlib
import platform
import time

import jax
import mujoco
import numpy as np
from absl import app, flags, logging

from configs import default
from dvae_jax import data as data_lib
from dvae_jax import factor_grid
from dvae_jax import robot as robot_lib
from dvae_jax.replay import physics as replay
from dvae_jax.replay import summary as replay_summary

_BATCH_SIZES = flags.DEFINE_list("batch_sizes", ["1024", "8192", "65536"], "MJX batch sizes.")
_REPEATS = flags.DEFINE_integer("repeats", 3, "Timed calls per batch size (median kept).")
_BASELINE_TASKS = flags.DEFINE_integer("baseline_tasks", 256, "Tasks for the C baseline.")
_THREADS = flags.DEFINE_integer("baseline_threads", 0, "C rollout threads (0: all cores).")
_FULL = flags.DEFINE_bool("full", False, "Also replay all dataset tasks (use on a GPU).")
_CHUNK = flags.DEFINE_integer("chunk_size", 65536, "Chunk size of the --full replay.")
_SUBSTEPS = flags.DEFINE_integer("substeps", 10, "Physics steps per waypoint segment.")
_OUT = flags.DEFINE_string("out", None, "Write the results as JSON here.")


def cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def median_time(fn, repeats):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def main(argv):
    del argv
    config = default.get_config()
    config.replay.substeps = _SUBSTEPS.value
    robot = robot_lib.Scara.from_config(config.robot)
    rp = replay.build_replayer(config.replay, robot)
    sizes = factor_grid.factor_sizes(config.data)
    batch_sizes = [int(b) for b in _BATCH_SIZES.value]
    start = time.perf_counter()
    ds = data_lib.build_dataset(config.data, robot)
    joints_all = robot_lib.denormalize(ds.joints, robot)
    jax.block_until_ready(joints_all)
    logging.info("dataset: %d tasks in %.1f s", joints_all.shape[0], time.perf_counter() - start)
    t = joints_all.shape[1]
    steps_per_task = (t - 1) * rp.substeps
    pick = replay_summary.spread_indices(sizes, max(batch_sizes + [_BASELINE_TASKS.value]))
    tasks = np.asarray(joints_all[np.asarray(pick)])

    rows = []
    for b in batch_sizes:
        batch = jax.device_put(np.resize(tasks, (b,) + tasks.shape[1:]))
        start = time.perf_counter()
        res = replay.replay_batch(rp, batch)
        jax.block_until_ready(res)
        compile_s = time.perf_counter() - start
        seconds = median_time(lambda batch=batch: replay.replay_batch(rp, batch), _REPEATS.value)
        rows.append(
            {
                "impl": "mjx",
                "batch": b,
                "seconds": seconds,
                "compile_s": compile_s,
                "steps_per_s": b * steps_per_task / seconds,
                "tasks_per_s": b / seconds,
                "ok": int(np.asarray(res.ok).sum()),
            }
        )
        logging.info("mjx batch %d: %s", b, rows[-1])

    n_c = _BASELINE_TASKS.value
    threads = _THREADS.value or len(os.sched_getaffinity(0))
    _, c_seconds = replay.replay_reference_c(rp, tasks[:n_c], nthread=threads)
    c_row = {
        "impl": f"C mujoco.rollout, {threads} threads",
        "batch": n_c,
        "seconds": c_seconds,
        "compile_s": 0.0,
        "steps_per_s": n_c * steps_per_task / c_seconds,
        "tasks_per_s": n_c / c_seconds,
        "ok": None,
    }
    rows.append(c_row)

    full = None
    if _FULL.value:
        n = joints_all.shape[0]
        chunk = min(_CHUNK.value, n)
        jax.block_until_ready(replay.replay_batch(rp, joints_all[:chunk]))  # compile first
        start = time.perf_counter()
        out = replay.replay_tasks(rp, joints_all, chunk)
        seconds = time.perf_counter() - start
        full = {
            "num_tasks": n,
            "chunk_size": chunk,
            "seconds": seconds,
            "steps_per_s": n * steps_per_task / seconds,
            "num_ok": int(out["ok"].sum()),
            "mean_error_m": float(np.nanmean(out["mean_error"])),
            "max_error_m": float(np.nanmax(out["max_error"])),
        }

    best = max(r["steps_per_s"] for r in rows if r["impl"] == "mjx")
    result = {
        "date": time.strftime("%Y-%m-%d"),
        "device": str(jax.devices()[0]),
        "device_kind": jax.devices()[0].device_kind,
        "cpu": cpu_name(),
        "cpu_cores": len(os.sched_getaffinity(0)),
        "versions": {
            "jax": jax.__version__,
            "mujoco": mujoco.__version__,
            "python": platform.python_version(),
        },
        "num_points": t,
        "substeps": rp.substeps,
        "timestep_s": float(rp.mj_model.opt.timestep),
        "rows": rows,
        "full": full,
        "mjx_over_c": best / c_row["steps_per_s"],
    }
    if _OUT.value:
        pathlib.Path(_OUT.value).parent.mkdir(parents=True, exist_ok=True)
        pathlib.Path(_OUT.value).write_text(json.dumps(result, indent=2) + "\n")

    print(
        f"\nreplay: T={t}, {rp.substeps} substeps x {rp.mj_model.opt.timestep * 1e3:g} ms, "
        f"device {result['device_kind']}, jax {jax.__version__}, mujoco {mujoco.__version__}"
    )
    print(f"{'impl':<34}{'batch':>8}{'compile s':>11}{'s/call':>10}{'steps/s':>11}{'tasks/s':>10}")
    for r in rows:
        print(
            f"{r['impl']:<34}{r['batch']:>8}{r['compile_s']:>11.1f}{r['seconds']:>10.3f}"
            f"{r['steps_per_s']:>11.3g}{r['tasks_per_s']:>10.3g}"
        )
    if full:
        print(
            f"all {full['num_tasks']} tasks: {full['seconds']:.1f} s "
            f"({full['steps_per_s']:.3g} steps/s, {full['num_ok']} ok)"
        )
    print(f"best MJX / C: {result['mjx_over_c']:.2f}x")


if __name__ == "__main__":
    app.run(main)
