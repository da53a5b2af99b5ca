"""One thread group of tree rows against two, for DCI fits of several sizes (``fit_gbt``).

    JAX_PLATFORMS=cpu python -m experiments.bench_gbt_groups [--cases=...] [--repeats=2]

A stage's tree rows grow in ``learner._row_groups`` groups on threads; each group pays
the per-level Python overhead under the GIL, so small fits can be slower on two. For
each case (points N, code dimensions D, class counts of the factors) on synthetic codes
(a random linear map of the factors plus noise, float32), the fit is timed with one group
and with two, alternating, and the two fits are checked bit for bit. It prints the best
time of each, their ratio and the group count the default rule picks.
"""

import time

import numpy as np
from absl import app, flags

from dvae_jax.metrics.gbt import fit_gbt, learner

_CASES = flags.DEFINE_string(
    "cases",
    "500:4:2,2,2,2,2;2000:4:3,3,2,2,2;3000:6:4,6,5;10000:10:3,3,2,2,2;2000:10:4,3,10,16,16",
    "N:D:class counts per case, ';'-separated (tiny.py: 500:4:2,2,2,2,2; quick.py's "
    "factors: 2000:10:4,3,10,16,16)",
)
_REPEATS = flags.DEFINE_integer("repeats", 2, "timed fits per group count")


def _problem(n, d, sizes, seed=0):
    rng = np.random.default_rng(seed)
    f = np.stack([rng.integers(0, k, n) for k in sizes], 1)
    x = f @ rng.normal(size=(len(sizes), d)) + 0.3 * rng.normal(size=(n, d))
    return x.astype(np.float32), f


def _fit(x, f, groups):
    learner._WORKERS = groups
    learner._MIN_GROUP_ROWS = 1
    start = time.perf_counter()
    models = fit_gbt(x, list(f.T))
    return time.perf_counter() - start, models


def main(argv):
    del argv
    default_workers, default_min = learner._WORKERS, learner._MIN_GROUP_ROWS
    print("| N | D | classes | rows | one group (s) | two groups (s) | two / one | default |")
    print("|---:|---:|---|---:|---:|---:|---:|---:|")
    for case in _CASES.value.split(";"):
        n, d, sizes = case.split(":")
        sizes = [int(k) for k in sizes.split(",")]
        x, f = _problem(int(n), int(d), sizes)
        rows = sum(k if k > 2 else 1 for k in sizes)
        best = {1: np.inf, 2: np.inf}
        fits = {}
        for _ in range(_REPEATS.value):
            for groups in (1, 2):
                seconds, fits[groups] = _fit(x, f, groups)
                best[groups] = min(best[groups], seconds)
        for a, b in zip(fits[1], fits[2], strict=True):
            for field in ("feature", "threshold", "leaf_value", "train_raw"):
                np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
        learner._WORKERS, learner._MIN_GROUP_ROWS = default_workers, default_min
        picked = len(learner._row_groups(rows))
        print(
            f"| {n} | {d} | {','.join(map(str, sizes))} | {rows} | {best[1]:.2f} | "
            f"{best[2]:.2f} | {best[2] / best[1]:.2f} | {picked} |",
            flush=True,
        )


if __name__ == "__main__":
    app.run(main)
