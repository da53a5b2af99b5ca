"""Times the task-space traversal figure on synthetic curves (10 codes, 6 active + ring).

    python experiments/bench_task_figure.py --checkout=/tmp/old --out=/tmp/old.png
    python experiments/bench_task_figure.py --checkout=$PWD --out=/tmp/new.png

Draws and saves the figure ``--repeats`` times with the ``dvae_jax`` of ``--checkout``
(so two checkouts compare in one session, one after the other) and prints the seconds
of each draw; the last figure is left in ``--out``. Synthetic inputs, seeded: the same
figure content for every checkout.
"""

import argparse
import sys
import time

import numpy as np


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkout", required=True)
    parser.add_argument("--out", required=True)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sys.path.insert(0, args.checkout)
    from dvae_jax import plots, task_space_plots

    rng = np.random.default_rng(0)
    num_codes, steps, tasks = 10, 9, 16
    span = np.array([0.3, 0.1, 30.0, 40.0, 40.0])  # shape index, scale, deg, mm, mm
    curves = rng.normal(size=(num_codes, steps, tasks, 5)).cumsum(1) * span
    curves[..., 0] = np.clip(curves[..., 0] + 1.5, 0, 3)
    ring = {
        "curves": rng.normal(size=(16, tasks, 5)) * 30.0,
        "pair": np.array([3, 4]),
        "controls": 2,
        "purity": 0.9,
        "valid": True,
    }
    kl, purity = rng.uniform(size=num_codes), rng.uniform(size=num_codes)
    for _ in range(args.repeats):
        start = time.perf_counter()
        fig = task_space_plots.task_traversal_figure(
            curves,
            np.linspace(-2.5, 2.5, steps),
            np.arange(num_codes) < 6,
            kl,
            np.array([3, 4, 2, -1, 1, 0, -1, -1, -1, -1]),
            purity,
            ring=ring,
            shape_names=("line", "square", "triangle", "circle"),
            title="(beta 5, seed 0)",
        )
        plots.save_figure(fig, args.out)
        print(f"task-space figure: {time.perf_counter() - start:.2f} s", flush=True)


if __name__ == "__main__":
    main()
