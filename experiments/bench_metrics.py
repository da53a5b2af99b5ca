"""Times the disentanglement metric suite on a synthetic representation of the full grid.

    python -m experiments.bench_metrics                       # full size, with sklearn DCI
    python -m experiments.bench_metrics --skip-sklearn        # ours only (about a minute)
    python -m experiments.bench_metrics --num-train 2000 --num-test 1000 --sizes 4,6,10

The representation is fixed per grid point, like an encoder mean: "disentangled" codes
are the standardised factors plus N(0, noise²) in the first K dimensions and N(0, 1) in
the rest; "rotated" codes mix the first K dimensions by a random orthogonal matrix. Each
metric runs with the library's study defaults (METRICS.md). DCI is also computed with
scikit-learn's ``GradientBoostingClassifier()`` on the same points (the library's way),
giving the speed ratio and the agreement of D, C and I. The table comes last.
"""

import argparse
import os
import platform
import time

import jax
import numpy as np
import sklearn

from dvae_jax import metrics
from dvae_jax.metrics import utils


def synthetic_codes(sizes, num_codes, noise, rotate, seed):
    """[prod(sizes), L] float32 codes of every grid point (C order)."""
    rng = np.random.default_rng(seed)
    axes = np.meshgrid(*[np.arange(s, dtype=np.float32) for s in sizes], indexing="ij")
    grid = np.stack([a.reshape(-1) for a in axes], axis=1)
    z = (grid - grid.mean(0)) / grid.std(0)
    z = z + noise * rng.standard_normal(z.shape, dtype=np.float32)
    if rotate:
        q, _ = np.linalg.qr(rng.standard_normal((len(sizes), len(sizes))))
        z = z @ q.astype(np.float32)
    extra = rng.standard_normal((len(z), num_codes - len(sizes)), dtype=np.float32)
    return np.concatenate([z, extra], axis=1).astype(np.float32)


def dci_points(key, sizes, num_train, num_test):
    """The factor samples [num_train, K], [num_test, K] that ``run_metric``'s DCI draws
    (metric 1 of ``METRIC_NAMES``, so ``fold_in(key, 1)``), for fits on the same points."""
    k_train, k_test = jax.random.split(jax.random.fold_in(key, 1))
    return (
        utils.sample_factors(k_train, num_train, sizes),
        utils.sample_factors(k_test, num_test, sizes),
    )


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--sizes", default="4,6,40,32,32")
    parser.add_argument("--num-codes", type=int, default=10)
    parser.add_argument("--num-train", type=int, default=10000)
    parser.add_argument("--num-test", type=int, default=5000)
    parser.add_argument("--noise", type=float, default=0.1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--skip-sklearn", action="store_true")
    args = parser.parse_args()
    sizes = tuple(int(s) for s in args.sizes.split(","))
    settings = {"num_train": args.num_train, "num_test": args.num_test}
    key = jax.random.key(args.seed)
    print(
        f"python {platform.python_version()}, numpy {np.__version__}, scikit-learn "
        f"{sklearn.__version__}, jax {jax.__version__}; {os.cpu_count()} CPUs; "
        f"load average at start {os.getloadavg()[0]:.2f}"
    )

    rows, agreement = [], []
    for label, rotate in (("disentangled", False), ("rotated", True)):
        codes = synthetic_codes(sizes, args.num_codes, args.noise, rotate, args.seed)
        represent = metrics.grid_representation(codes, sizes)
        scores, total = {}, 0.0
        for i, name in enumerate(metrics.METRIC_NAMES):
            start, cpu = time.perf_counter(), time.process_time()
            out = metrics.run_metric(name, represent, sizes, jax.random.fold_in(key, i), **settings)
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
            total += seconds
            scores.update(out)
            rows.append((label, name, seconds, cpu, out))
            print(f"{label:12s} {name:10s} {seconds:7.2f} s ({cpu:.1f} s CPU)  {out}", flush=True)
        rows.append((label, "total", total, float("nan"), {}))
        if not args.skip_sklearn:
            f_train, f_test = dci_points(key, sizes, args.num_train, args.num_test)
            z_train, z_test = represent(f_train), represent(f_test)
            start, cpu = time.perf_counter(), time.process_time()
            ref = metrics.dci(z_train, f_train, z_test, f_test, classifier="sklearn")
            seconds, cpu = time.perf_counter() - start, time.process_time() - cpu
            ours = next(r for r in rows if r[0] == label and r[1] == "dci")
            rows.append((label, "dci sklearn", seconds, cpu, ref))
            agreement.append((label, ours[4], ref, seconds / ours[2]))
            print(f"{label:12s} dci sklearn {seconds:7.2f} s ({cpu:.1f} s CPU)  {ref}", flush=True)

    print(f"\nload average at end {os.getloadavg()[0]:.2f}")
    print("\n| code | metric | wall s | CPU s | scores |\n|---|---|---|---|---|")
    for label, name, seconds, cpu, out in rows:
        shown = ", ".join(f"{k} {v:.3f}" for k, v in out.items())
        print(f"| {label} | {name} | {seconds:.1f} | {cpu:.1f} | {shown} |")
    if agreement:
        print("\n| code | D ours / sklearn | C ours / sklearn | I ours / sklearn | speed-up |")
        print("|---|---|---|---|---|")
        for label, ours, ref, ratio in agreement:
            cells = [
                f"{ours[k]:.4f} / {ref[k]:.4f}"
                for k in ("dci_disentanglement", "dci_completeness", "dci_informativeness")
            ]
            print(f"| {label} | {' | '.join(cells)} | {ratio:.1f}x |")


if __name__ == "__main__":
    main()
