"""Two training runs' loss curves, epoch by epoch, against the seeds' own spread.

    python -m experiments.compare_loss_curves --a=runs/base --b=runs/gather_unroll2 \
        --labels=base,gather_unroll2 > curves.md

Issue #18 asks that a changed chunk layout leave a 10-epoch GPU run's loss curve within
its seed noise. Both runs are the same sweep (swept values x seeds, ``metrics.jsonl``
of each workdir). For each swept value and each epoch e (the logged rows with epoch in
(e, e + 1]): each seed's mean ``--key`` over the window, then across the n seeds the
mean and std (ddof 1) of run A and of run B, and

    z = (mean_B - mean_A) / (s sqrt(2 / n)),  s = sqrt((std_A^2 + std_B^2) / 2),

the difference of the two means in units of its own standard error were the two runs
draws of one distribution of seeds (Student's t with 2n - 2 degrees of freedom). A
layout that changes a model only by float rounding keeps |z| small: the same seeds'
curves start equal and drift apart no more than seeds differ. The check fails when any
window's |z| exceeds the t quantile at a family-wise ``--alpha`` (1 %) over all W
windows, Bonferroni: t_{2n-2}(1 - alpha / 2W) (5.97 for 3 swept values x 10 epochs of
5 seeds); the script then says so and exits with status 1. Prints a markdown table;
``--plot=PATH.png`` also draws, per swept value, both runs' mean ± std over seeds and
the z of every epoch against the bound.
"""

from __future__ import annotations

import math
import os
import sys
from collections import defaultdict

import numpy as np
from absl import app, flags
from scipy import stats

from dvae_jax import log, model_grid, plots

_A = flags.DEFINE_string("a", None, "Run A: a workdir or its metrics.jsonl (the baseline).")
_B = flags.DEFINE_string("b", None, "Run B: a workdir or its metrics.jsonl.")
_LABELS = flags.DEFINE_list("labels", ["A", "B"], "Names of the two runs.")
_KEY = flags.DEFINE_string("key", "loss", "The metrics.jsonl field compared (loss, rec, kl).")
_ALPHA = flags.DEFINE_float("alpha", 0.01, "Family-wise false-alarm rate over all windows.")
_PLOT = flags.DEFINE_string("plot", None, "Also draw the curves and z to this PNG.")


def read_rows(path: str) -> list[dict]:
    """The rows of ``metrics.jsonl`` (``path`` is the file or the workdir holding it)."""
    if os.path.isdir(path):
        path = os.path.join(path, "metrics.jsonl")
    return log.read_metrics_jsonl(path)


def epoch_means(rows: list[dict], key: str) -> dict[str, dict[int, dict[int, float]]]:
    """swept value ("β=5") -> epoch e -> seed -> mean of ``key`` over its rows in
    (e, e + 1] epochs. Raises ValueError on a non-finite value (a curve to compare must
    be one that trained)."""
    sums: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for r in rows:
        value = float(r[key])
        if not math.isfinite(value):
            raise ValueError(f"{key} = {value} at step {r['step']}, model {r['model']}")
        group = model_grid.sweep_text(*model_grid.sweep_of(r))
        epoch = max(0, math.ceil(float(r["epoch"])) - 1)
        sums[group][epoch][int(r["seed"])].append(value)
    return {
        g: {e: {s: float(np.mean(v)) for s, v in seeds.items()} for e, seeds in epochs.items()}
        for g, epochs in sums.items()
    }


def agreement(rows_a: list[dict], rows_b: list[dict], key: str = "loss") -> list[dict]:
    """One entry per (swept value, epoch) both runs logged, with the seeds both ran:
    ``group, epoch, n, mean_a, std_a, mean_b, std_b, z`` (see the module docstring).
    Raises ValueError when the runs share no window or a window has fewer than 2 seeds
    (one seed has no spread to judge by)."""
    ma, mb = epoch_means(rows_a, key), epoch_means(rows_b, key)
    out = []
    for group in [g for g in ma if g in mb]:  # run A's order (by model)
        for epoch in sorted(set(ma[group]) & set(mb[group])):
            seeds = sorted(set(ma[group][epoch]) & set(mb[group][epoch]))
            if len(seeds) < 2:
                raise ValueError(
                    f"{group}, epoch {epoch}: {len(seeds)} seed(s) in both runs; the seed "
                    "noise needs >= 2 (--config.num_seeds)"
                )
            a = np.array([ma[group][epoch][s] for s in seeds])
            b = np.array([mb[group][epoch][s] for s in seeds])
            sa, sb = plots.seed_std(a), plots.seed_std(b)
            spread = math.sqrt((sa**2 + sb**2) / 2) * math.sqrt(2 / len(seeds))
            diff = float(np.mean(b) - np.mean(a))
            z = (
                diff / spread
                if spread > 0
                else (0.0 if diff == 0 else math.copysign(math.inf, diff))
            )
            out.append(
                dict(group=group, epoch=epoch, n=len(seeds), mean_a=float(np.mean(a)), std_a=sa,
                     mean_b=float(np.mean(b)), std_b=sb, z=z)
            )  # fmt: skip
    if not out:
        raise ValueError("the two runs share no swept value and epoch")
    return out


def limit(entries: list[dict], alpha: float = 0.01) -> float:
    """The largest |z| within the seed noise: Student's t quantile at 1 - alpha / 2W for
    W windows (Bonferroni), 2n - 2 degrees of freedom for the fewest seeds n."""
    n = min(e["n"] for e in entries)
    return float(stats.t.isf(alpha / (2 * len(entries)), df=2 * n - 2))


def table(entries: list[dict], labels=("A", "B"), key: str = "loss", alpha: float = 0.01) -> str:
    """The markdown table of :func:`agreement`'s entries and a verdict line."""
    la, lb = labels
    lines = [
        f"| swept | epoch | seeds | {key} {la} | {key} {lb} | z |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for e in entries:
        lines.append(
            f"| {e['group']} | {e['epoch'] + 1} | {e['n']} | {e['mean_a']:.5g} ± {e['std_a']:.2g}"
            f" | {e['mean_b']:.5g} ± {e['std_b']:.2g} | {e['z']:+.2f} |"
        )
    worst, bound = max(entries, key=lambda e: abs(e["z"])), limit(entries, alpha)
    where = f"{worst['group']}, epoch {worst['epoch'] + 1}"
    verdict = "within" if abs(worst["z"]) <= bound else "OUTSIDE"
    lines += [
        "",
        f"Largest |z|: {abs(worst['z']):.2f} ({where}) against {bound:.2f} "
        f"(family-wise {alpha:g} over {len(entries)} windows): {lb} is {verdict} the seed "
        f"noise of {la}.",
    ]
    return "\n".join(lines)


def figure(entries: list[dict], labels=("A", "B"), key: str = "loss", alpha: float = 0.01):
    """Per swept value (columns): both runs' mean ± std over seeds by epoch (top, log
    scale) and each epoch's z with the bound ±:func:`limit` (bottom). Returns the Figure."""
    groups = list(dict.fromkeys(e["group"] for e in entries))
    bound = limit(entries, alpha)
    fig, axes = plots.new_figure(2, len(groups), panel_inches=3.0)
    for col, group in enumerate(groups):
        rows = [e for e in entries if e["group"] == group]
        ep = np.array([e["epoch"] + 1 for e in rows])
        top, bottom = axes[0, col], axes[1, col]
        for side, label, colour in (("a", labels[0], "tab:blue"), ("b", labels[1], "tab:orange")):
            mean = np.array([e[f"mean_{side}"] for e in rows])
            std = np.array([e[f"std_{side}"] for e in rows])
            top.plot(ep, mean, color=colour, label=label, lw=1.2)
            top.fill_between(ep, mean - std, mean + std, color=colour, alpha=0.25, lw=0)
        top.set_yscale("log")
        top.set_title(group)
        bottom.plot(ep, [e["z"] for e in rows], color="0.2", lw=1.0)
        for sign in (1, -1):
            bottom.axhline(sign * bound, color="tab:red", ls="--", lw=0.8)
        bottom.set_xlabel("epoch")
        if col == 0:
            top.set_ylabel(f"{key}, mean ± std over seeds")
            bottom.set_ylabel(f"z (bound ±{bound:.2f})")
            top.legend(fontsize=8)
    return fig


def main(argv):
    del argv
    entries = agreement(read_rows(_A.value), read_rows(_B.value), _KEY.value)
    print(table(entries, tuple(_LABELS.value), _KEY.value, _ALPHA.value))
    if _PLOT.value:
        fig = figure(entries, tuple(_LABELS.value), _KEY.value, _ALPHA.value)
        plots.save_figure(fig, _PLOT.value)
    if max(abs(e["z"]) for e in entries) > limit(entries, _ALPHA.value):
        sys.exit(1)


if __name__ == "__main__":
    flags.mark_flags_as_required(["a", "b"])
    app.run(main)
