"""The device suite's SAP and explicitness, one solver per factor against one padded
solver for all factors (``compute_all_device(padded=...)``): first call (compile + run)
and a timed repeat, each layout in a fresh process so that neither finds the other's
compiled programs.

    python -m experiments.bench_padded                          # 1 model, 10,000 points
    python -m experiments.bench_padded --models=15 --num_train=1000

Random codes [M, 983,040, 10] of the full factor grid (4, 6, 40, 32, 32): the cost does
not depend on the codes. Prints one line per (metric, layout) and the padded/per-factor
ratios; the scores of the two layouts must agree (the script checks it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from absl import app, flags

from experiments import random_codes

_MODELS = flags.DEFINE_integer("models", 1, "M, models scored together.")
_NUM_TRAIN = flags.DEFINE_integer("num_train", 10000, "Train points (test: half).")
_METRICS = flags.DEFINE_list("metrics", ["sap", "explicitness"], "Device metrics to time.")
_ONE = flags.DEFINE_string("one", None, "Internal: 'metric,padded' in this process.")

SIZES = random_codes.SIZES


def _one(metric: str, padded: bool) -> dict:
    import jax

    from dvae_jax.metrics.device import suite

    codes, over = random_codes.random_codes(_MODELS.value, _NUM_TRAIN.value)

    def call():
        return suite.compute_all_device(
            codes, SIZES, jax.random.key(0), metrics=(metric,), padded=padded, **over
        )

    t0 = time.perf_counter()
    scores = call()
    t1 = time.perf_counter()
    call()
    t2 = time.perf_counter()
    return {"first": t1 - t0, "repeat": t2 - t1, "scores": [s[metric] for s in scores]}


def main(argv):
    del argv
    if _ONE.value:
        metric, padded = _ONE.value.split(",")
        print(json.dumps(_one(metric, padded == "1")))
        return
    import jax

    print(
        f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}, M = {_MODELS.value}, "
        f"{_NUM_TRAIN.value} points, load {os.getloadavg()[0]:.2f}"
    )
    for metric in _METRICS.value:
        out = {}
        for padded in ("0", "1"):
            cmd = [
                sys.executable,
                "-m",
                "experiments.bench_padded",
                f"--one={metric},{padded}",
                f"--models={_MODELS.value}",
                f"--num_train={_NUM_TRAIN.value}",
            ]
            run = subprocess.run(cmd, capture_output=True, text=True, check=True)
            out[padded] = json.loads(run.stdout.strip().splitlines()[-1])
            name = "padded" if padded == "1" else "per factor"
            print(
                f"{metric} {name}: first call {out[padded]['first']:.2f} s, "
                f"repeat {out[padded]['repeat']:.2f} s"
            )
        diff = max(abs(a - b) for a, b in zip(out["0"]["scores"], out["1"]["scores"], strict=True))
        if diff > 1e-9:
            raise SystemExit(f"{metric}: the layouts disagree by {diff}")
        print(
            f"{metric} padded / per factor: first call "
            f"{out['1']['first'] / out['0']['first']:.2f}x, repeat "
            f"{out['1']['repeat'] / out['0']['repeat']:.2f}x (scores equal to {diff:.1e})"
        )


if __name__ == "__main__":
    app.run(main)
