"""Times the per-model figures (Fig. 7, 8, 9 and the task-space figure) on synthetic data.

    python experiments/bench_task_figure.py --checkout=/tmp/old --out=/tmp/old
    python experiments/bench_task_figure.py --checkout=$PWD --out=/tmp/new --figures=fig8

Draws and saves each figure of ``--figures`` (default: all four) ``--repeats`` times with
the ``dvae_jax`` of ``--checkout`` (so two checkouts compare in one session, one after the
other) and prints the seconds of each draw; the last of each is left in ``--out`` (a
folder). Synthetic inputs, seeded: the same figure content for every checkout, sized as
the default config's (L = 10 codes, 9 traversal values, 4 shapes x 3 Fig. 7 tasks, 4
Fig. 9 tasks with 100 decodings, T = 64 waypoints, 16 task-space tasks).
"""

import argparse
import os
import sys
import time

import numpy as np

FIGURES = ("task", "fig7", "fig8", "fig9")
NUM_CODES, STEPS, T = 10, 9, 64


def _outline(rng, n):
    """n noisy circles of radius 30 canvas units about random centres: [n, T, 2]."""
    t = np.linspace(0, 2 * np.pi, T)
    circle = np.stack([30 * np.cos(t), 30 * np.sin(t)], -1)
    return circle + rng.uniform(-60, 60, size=(n, 1, 2)) + rng.normal(size=(n, T, 2))


def _drawers(rng, out):
    """name -> a function drawing and saving that figure into ``out``."""
    from dvae_jax import figures, plots, task_space_plots

    span = np.array([0.3, 0.1, 30.0, 40.0, 40.0])  # shape index, scale, deg, mm, mm
    curves = rng.normal(size=(NUM_CODES, STEPS, 16, 5)).cumsum(1) * span
    curves[..., 0] = np.clip(curves[..., 0] + 1.5, 0, 3)
    ring = {
        "curves": rng.normal(size=(16, 16, 5)) * 30.0,
        "pair": np.array([3, 4]),
        "controls": 2,
        "purity": 0.9,
        "valid": True,
    }
    kl, purity = rng.uniform(size=NUM_CODES), rng.uniform(size=NUM_CODES)
    values = np.linspace(-2.5, 2.5, STEPS)
    orig7 = [_outline(rng, 3) for _ in range(4)]
    dec7 = [o + rng.normal(size=o.shape) for o in orig7]
    trav = _outline(rng, 1)[None] + rng.normal(size=(NUM_CODES, STEPS, 1, 2)).cumsum(1) * 5
    cmd9 = _outline(rng, 4) * 1e-3
    samples9 = cmd9[:, None] + 1e-4 * rng.normal(size=(4, 100, T, 2))
    shapes = ("line", "square", "triangle", "circle")

    def task():
        fig = task_space_plots.task_traversal_figure(
            curves,
            values,
            np.arange(NUM_CODES) < 6,
            kl,
            np.array([3, 4, 2, -1, 1, 0, -1, -1, -1, -1]),
            purity,
            ring=ring,
            shape_names=shapes,
            title="(beta 5, seed 0)",
        )
        plots.save_figure(fig, os.path.join(out, "task.png"))

    def fig7():
        figures.fig7_reconstructions(
            orig7, dec7, shapes, 100.0, os.path.join(out, "fig7.png"), "(beta 5, seed 0)"
        )

    def fig8():
        kl8 = kl * 2
        kl8[6:] = 1e-3
        figures.fig8_traversals(
            trav, values, kl8, 0.01, trav[0, 0], 100.0, os.path.join(out, "fig8.png"),
            "(beta 5, seed 0)", reference_label="a circle",
        )  # fmt: skip

    def fig9():
        figures.fig9_xy(
            cmd9, samples9, samples9.mean(1), np.full(4, 1e-3), np.full(4, 2e-4), shapes,
            os.path.join(out, "fig9.png"), "(beta 5, seed 0)",
        )  # fmt: skip

    return {"task": task, "fig7": fig7, "fig8": fig8, "fig9": fig9}


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--checkout", required=True)
    parser.add_argument("--out", required=True, help="folder for the last drawing of each")
    parser.add_argument("--figures", default=",".join(FIGURES))
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    sys.path.insert(0, args.checkout)
    os.makedirs(args.out, exist_ok=True)
    drawers = _drawers(np.random.default_rng(0), args.out)
    for name in args.figures.split(","):
        for _ in range(args.repeats):
            start = time.perf_counter()
            drawers[name]()
            print(f"{name}: {time.perf_counter() - start:.2f} s", flush=True)


if __name__ == "__main__":
    main()
