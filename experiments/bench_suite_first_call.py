"""The device suite's first call (trace, compile and run of every metric) in the layouts
that shorten it: the metrics one after another (the baseline), on threads so that their
compiles overlap (``eval.device_suite_workers``), and with SAP's and explicitness's
classifiers as one padded solver (``eval.device_padded_classifiers``). Each layout runs
in a fresh process, so that none finds another's compiled programs, and is called twice
(the second call: the compiled programs alone).

    python -m experiments.bench_suite_first_call --models=15                  # GPU
    python -m experiments.bench_suite_first_call --models=2 --num_train=1000 \
        --metrics=mig,sap,modularity,explicitness,beta_vae,factor_vae        # CPU, small

Random codes [M, 983,040, 10] of the full factor grid (4, 6, 40, 32, 32): the cost does
not depend on the codes. Prints one line per layout and its ratio to the baseline of the
same run; the scores of every layout must equal the baseline's (to ``TOLERANCE``; the
script checks it).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

from absl import app, flags

from experiments import random_codes

_MODELS = flags.DEFINE_integer("models", 15, "M, models scored together.")
_NUM_TRAIN = flags.DEFINE_integer("num_train", 10000, "Train points (test: half).")
_METRICS = flags.DEFINE_list("metrics", [], "Device metrics (default: all, in suite order).")
_LAYOUTS = flags.DEFINE_list(
    "layouts", ["1:0", "0:0", "0:1"], "workers:padded per process; workers 0 = one per metric."
)
_ONE = flags.DEFINE_string("one", None, "Internal: the layout run in this process.")

SIZES = random_codes.SIZES
# Threads must give the baseline's scores exactly; the padded solver the same optimum to
# its tolerance (explicitness differed by 1.6e-7 at M = 2, 1,000 points), far inside
# issue 16's 1e-3 for the learner-based scores.
TOLERANCE = 1e-6
# Beyond it a layout is reported and timed, up to issue 16's 1e-3 for the learner-based
# scores: on an H100 a fresh process's βVAE train accuracy once differed by 1e-4 (one
# point of 10,000; the GEMM kernels a process picks can move a point across a boundary).
LEARNER_TOLERANCE = 1e-3


def _names():
    from dvae_jax import eval_metrics

    return tuple(_METRICS.value) or eval_metrics.DEVICE_ORDER


def _one(layout: str) -> dict:
    import jax

    from dvae_jax import eval_metrics

    workers, padded = (int(v) for v in layout.split(":"))
    names = _names()
    workers = workers or len(names)
    codes, over = random_codes.random_codes(_MODELS.value, _NUM_TRAIN.value)

    def call():
        return eval_metrics.device_suite_rows(
            codes, SIZES, jax.random.key(0), over, names, bool(padded), workers
        )

    t0 = time.perf_counter()
    rows = call()
    t1 = time.perf_counter()
    call()
    t2 = time.perf_counter()
    return {"first": t1 - t0, "repeat": t2 - t1, "rows": rows}


def main(argv):
    del argv
    if _ONE.value:
        print(json.dumps(_one(_ONE.value)))
        return
    import jax

    print(
        f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}, M = {_MODELS.value}, "
        f"{_NUM_TRAIN.value} points, metrics {','.join(_names())}, {os.cpu_count()} CPUs, "
        f"load {os.getloadavg()[0]:.2f}"
    )
    base = None
    for layout in _LAYOUTS.value:
        cmd = [
            sys.executable,
            "-m",
            "experiments.bench_suite_first_call",
            f"--one={layout}",
            f"--models={_MODELS.value}",
            f"--num_train={_NUM_TRAIN.value}",
            f"--metrics={','.join(_METRICS.value)}",
        ]
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode:
            print(f"layout {layout}: failed (rc {run.returncode}): {run.stderr.strip()[-800:]}")
            continue
        out = json.loads(run.stdout.strip().splitlines()[-1])
        base = base or out
        diff, key = max(
            (abs(a[k] - b[k]), k) for a, b in zip(out["rows"], base["rows"], strict=True) for k in a
        )
        if diff > LEARNER_TOLERANCE:
            raise SystemExit(f"layout {layout}: {key} differs from the baseline's by {diff}")
        if diff > TOLERANCE:  # a GPU process may pick other kernels: a vote flips
            print(f"layout {layout}: {key} differs from the baseline's by {diff:.1e}")
        print(
            f"workers:padded {layout}: first call {out['first']:.2f} s "
            f"({out['first'] / base['first']:.2f}x the first layout), "
            f"repeat {out['repeat']:.2f} s ({out['repeat'] / base['repeat']:.2f}x); "
            f"scores equal to {diff:.1e} ({key})"
        )


if __name__ == "__main__":
    app.run(main)
