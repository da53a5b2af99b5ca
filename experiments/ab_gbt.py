"""A/B check of ``fit_gbt``: fits the benchmark's DCI inputs and saves or compares the fit.

    # inputs once, then one fit per checkout (PYTHONPATH picks the code), then compare
    python experiments/ab_gbt.py inputs /tmp/ab/inputs.npz
    PYTHONPATH=/tmp/gbt-base python experiments/ab_gbt.py fit /tmp/ab/inputs.npz /tmp/ab/base.npz
    PYTHONPATH=$PWD python experiments/ab_gbt.py fit /tmp/ab/inputs.npz /tmp/ab/new.npz
    python experiments/ab_gbt.py compare /tmp/ab/base.npz /tmp/ab/new.npz

Run it as a script, not with ``-m``: then ``PYTHONPATH`` alone decides which checkout's
``dvae_jax`` is imported (``-m`` would put the current directory first). The inputs are
exactly those of ``bench_metrics --skip-sklearn``'s DCI (its synthetic codes, the points
run_metric draws with ``fold_in(key, 1)``) for the "disentangled" and "rotated" codes. A
fit stores per target the importances, split features, thresholds, leaf values, training
raw scores, test raw scores and labels, and the wall time of each fit.
"""

import sys
import time

import jax
import numpy as np

from experiments.bench_metrics import dci_points, synthetic_codes

SIZES = (4, 6, 40, 32, 32)
CODES = ("disentangled", "rotated")


def make_inputs(path, num_train=10000, num_test=5000, seed=0):
    from dvae_jax import metrics

    f_train, f_test = (
        np.asarray(f) for f in dci_points(jax.random.key(seed), SIZES, num_train, num_test)
    )
    out = {"f_train": f_train, "f_test": f_test}
    for label in CODES:
        codes = synthetic_codes(SIZES, 10, 0.1, label == "rotated", seed)
        represent = metrics.grid_representation(codes, SIZES)
        out[f"{label}_train"] = np.asarray(represent(f_train))
        out[f"{label}_test"] = np.asarray(represent(f_test))
    np.savez(path, **out)


def fit(inputs, path):
    from dvae_jax.metrics import gbt
    from dvae_jax.metrics.gbt import fit_gbt

    print(f"fit_gbt from {gbt.__file__}", flush=True)

    data = np.load(inputs)
    out = {}
    for label in CODES:
        start = time.perf_counter()
        models = fit_gbt(data[f"{label}_train"], list(data["f_train"].T))
        out[f"{label}_seconds"] = time.perf_counter() - start
        for k, m in enumerate(models):
            p = f"{label}_{k}_"
            out[p + "importance"] = m.feature_importances_
            out[p + "feature"] = m.feature
            out[p + "threshold"] = m.threshold
            out[p + "leaf_value"] = m.leaf_value
            out[p + "train_raw"] = m.train_raw
            out[p + "test_raw"] = m.decision_function(data[f"{label}_test"])
            out[p + "test_pred"] = m.predict(data[f"{label}_test"])
            out[p + "train_pred"] = m.predict_train()
        print(f"{label}: fit {out[f'{label}_seconds']:.1f} s", flush=True)
    np.savez(path, **out)


def compare(path_a, path_b):
    a, b = np.load(path_a), np.load(path_b)
    worst = {}
    for name in a.files:
        if name.endswith("_seconds"):
            print(f"{name}: {a[name]:.1f} s vs {b[name]:.1f} s")
            continue
        kind = name.split("_", 2)[2]
        x, y = a[name], b[name]
        same = np.array_equal(x, y)  # +inf thresholds compare equal
        if np.issubdtype(x.dtype, np.floating):
            finite = np.isfinite(x) & np.isfinite(y)
            diff = float(np.max(np.abs(x[finite] - y[finite]), initial=0.0))
            diff = diff if np.array_equal(np.isfinite(x), np.isfinite(y)) else np.inf
        else:
            diff = float(np.sum(x != y))  # count of differing entries
        prev = worst.get(kind, (True, 0.0))
        worst[kind] = (prev[0] and same, max(prev[1], diff))
    for kind, (same, diff) in sorted(worst.items()):
        print(f"{kind:12s} bit-identical {same}  max |diff| (or count) {diff:.3g}")


if __name__ == "__main__":
    cmd, *paths = sys.argv[1:]
    {"inputs": make_inputs, "fit": fit, "compare": compare}[cmd](*paths)
