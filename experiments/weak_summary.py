"""The weak-supervision study's table (issue 19): one row per family, mean ± std over seeds.

    python -m experiments.weak_summary --out=experiments/results/weak \
        vae=runs/weak/vae factor_vae=runs/weak/factor_vae ada_gvae_k1=runs/weak/ada_gvae_k1 \
        ada_gvae_krand=runs/weak/ada_gvae_krand ada_ml_vae_k1=runs/weak/ada_ml_vae_k1

Each ``name=workdir`` is one family: the models of its ``report.json`` (one swept value,
its seeds; ``experiments/weak_study.sh`` writes them). Per family the mean and the std
over seeds (ddof = 1; 0 for one seed) of MIG, path accuracy AT and repeatability RT
(ISO 9283 on the decoded joints, and on the MJX-executed pen tip where the report has
it), DCI disentanglement, the per-factor MIG terms ``mig_gap_k`` and the best code
pair's share of each factor's entropy ``pair_share_k`` (metrics/suite.py), and where the
reports have them the task-space scores (:data:`TASK_KEYS`). Writes
``<out>/weak.json`` (report units: metres; each seed's MIG and AT too),
``<out>/weak.md`` (millimetres) and ``<out>/weak_tradeoff.png`` (MIG against AT, each
seed and each family's mean ± std, issue 19's target region marked), and prints the
table.
"""

from __future__ import annotations

import json
import math
import os
import sys

import numpy as np

from dvae_jax import factor_grid

FACTORS = factor_grid.FACTOR_NAMES
PER_MODEL_KEYS = (
    "mig",
    "accuracy_m",
    "repeatability_m",
    "dci_disentanglement",
    *(f"mig_gap_{k}" for k in range(len(FACTORS))),
    *(f"pair_share_{k}" for k in range(len(FACTORS))),
)
OPTIONAL_KEYS = ("accuracy_executed_m", "repeatability_executed_m")
# The task-space view (issue 20; evaluate.py writes them for every model): the traversal
# score in [0, 1], the median leakage of a code into the factors it does not control
# (mm of position, degrees of orientation), the same score with the orientation ring as
# one unit and what one turn round the ring does, the read-back check (the fraction of
# reconstructions read as another shape), and orientation's best code-pair ring score.
TASK_KEYS = (
    ("task_score", "task score", 1.0),
    ("task_median_leakage_mm", "median leakage (mm)", 1.0),
    ("task_median_leakage_deg", "median leakage (deg)", 1.0),
    ("task_ring_score", "task score, ring as one unit", 1.0),
    ("task_ring_orientation_deg", "orientation once round the ring (deg)", 1.0),
    ("task_ring_leakage_mm", "position drift round the ring (mm)", 1.0),
    ("task_readback_shape_misread", "reconstructions read as another shape", 1.0),
    ("orientation_ring_score", "orientation ring score", 1.0),
    ("mig_gap_2", "orientation MIG term", 1.0),
)


def _stats(values: list[float]) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    if v.size == 0:
        return math.nan, math.nan
    return float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else 0.0


def family_stats(report: dict) -> dict:
    """Mean and std over a family's models (its seeds) of every key that it reports."""
    models = report["models"]
    swept = sorted({(m.get("sweep", "beta"), float(m[m.get("sweep", "beta")])) for m in models})
    if len(swept) != 1:
        raise ValueError(f"a family is one swept value over seeds, got {swept}")
    out = {
        "objective": report.get("settings", {}).get("objective", "beta_vae"),
        "sweep": swept[0][0],
        "value": swept[0][1],
        "num_seeds": len(models),
        "mean": {},
        "std": {},
    }
    for key in dict.fromkeys(PER_MODEL_KEYS + OPTIONAL_KEYS + tuple(k for k, _, _ in TASK_KEYS)):
        if any(key in m for m in models):
            out["mean"][key], out["std"][key] = _stats([m.get(key) for m in models])
    # Each seed's own point of the trade-off figure (None where a model lacks it).
    out["per_seed"] = {k: [m.get(k) for m in models] for k in FIGURE_KEYS}
    out["seeds"] = [int(m.get("seed", i)) for i, m in enumerate(models)]
    return out


# The trade-off figure's axes, and issue 19's target region (AT <= 2 mm, MIG >= 0.30).
FIGURE_KEYS = ("accuracy_m", "mig")
TARGET_AT_MM, TARGET_MIG = 2.0, 0.30


def tradeoff_figure(families: dict, path: str) -> str:
    """MIG against path accuracy AT (mm): each seed a dot, each family its mean ± std
    over seeds as a cross, the target region shaded. Writes ``path`` (PNG)."""
    from dvae_jax import plots

    fig, axes = plots.new_figure(1, 1, panel_inches=4.2)
    ax = axes[0, 0]
    for i, (name, fam) in enumerate(families.items()):
        colour = f"C{i % 10}"
        at, mig = (
            np.asarray([np.nan if v is None else v for v in fam["per_seed"][k]], np.float64)
            for k in FIGURE_KEYS
        )
        ax.scatter(at * 1e3, mig, s=14, color=colour, alpha=0.6)
        ax.errorbar(
            fam["mean"]["accuracy_m"] * 1e3,
            fam["mean"]["mig"],
            xerr=fam["std"]["accuracy_m"] * 1e3,
            yerr=fam["std"]["mig"],
            color=colour,
            marker="o",
            capsize=3,
            label=f"{name} ({fam['num_seeds']} seeds)",
        )
    ax.axvspan(0.0, TARGET_AT_MM, color="0.9", zorder=0)
    ax.axhline(TARGET_MIG, color="0.5", lw=0.8, ls="--")
    ax.set_xlim(left=0.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("path accuracy AT (mm), lower is better")
    ax.set_ylabel("MIG")
    ax.set_title(
        f"target: AT ≤ {TARGET_AT_MM:g} mm (shaded)\nand MIG ≥ {TARGET_MIG:g} (dashed)", fontsize=9
    )
    ax.legend(fontsize=7, loc="best")
    return plots.save_figure(fig, path)


def _cell(fam: dict, key: str, scale: float = 1.0) -> str:
    mean, std = fam["mean"].get(key, math.nan), fam["std"].get(key, math.nan)
    if not math.isfinite(mean):
        return "—"
    return f"{mean * scale:.3g} ± {std * scale:.2g}"


def markdown(families: dict) -> str:
    """The study's table, then the per-factor MIG terms and pair shares."""
    main = [
        ("mig", "MIG", 1.0),
        ("accuracy_m", "AT (mm)", 1e3),
        ("repeatability_m", "RT (mm)", 1e3),
        ("accuracy_executed_m", "AT executed (mm)", 1e3),
        ("dci_disentanglement", "DCI-D", 1.0),
    ]
    lines = [
        "# Weak supervision study",
        "",
        "Mean ± std over seeds (ddof = 1). AT, RT: ISO 9283 on the decoded joints "
        "(executed: on the MJX-replayed pen tip).",
        "",
        "| family | objective | swept | seeds | " + " | ".join(h for _, h, _ in main) + " |",
        "|---|---|---|---:|" + "---:|" * len(main),
    ]
    for name, fam in families.items():
        swept = f"{fam['sweep']}={fam['value']:g}"
        cells = [name, fam["objective"], swept, str(fam["num_seeds"])]
        lines.append("| " + " | ".join(cells + [_cell(fam, k, s) for k, _, s in main]) + " |")
    task_only = [k for k, _, _ in TASK_KEYS if k not in PER_MODEL_KEYS]
    if any(k in fam["mean"] for fam in families.values() for k in task_only):
        lines += [
            "",
            "## In task space",
            "",
            "| family | " + " | ".join(h for _, h, _ in TASK_KEYS) + " |",
            "|---|" + "---:|" * len(TASK_KEYS),
        ]
        for name, fam in families.items():
            cells = [_cell(fam, k, s) for k, _, s in TASK_KEYS]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    for prefix, title in (("mig_gap", "MIG term"), ("pair_share", "Best code pair's share")):
        lines += [
            "",
            f"## {title} per factor",
            "",
            "| family | " + " | ".join(FACTORS) + " |",
            "|---|" + "---:|" * len(FACTORS),
        ]
        for name, fam in families.items():
            cells = [_cell(fam, f"{prefix}_{k}") for k in range(len(FACTORS))]
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def summarize(families: list[tuple[str, str]], out: str) -> dict:
    """Reads each ``(name, workdir)``'s report.json; writes out/weak.{json,md}."""
    result = {"families": {}}
    for name, workdir in families:
        with open(os.path.join(workdir, "report.json")) as f:
            result["families"][name] = family_stats(json.load(f))
        result["families"][name]["workdir"] = workdir
    os.makedirs(out, exist_ok=True)
    with open(os.path.join(out, "weak.json"), "w") as f:
        json.dump(result, f, indent=1)
    with open(os.path.join(out, "weak.md"), "w") as f:
        f.write(markdown(result["families"]))
    tradeoff_figure(result["families"], os.path.join(out, "weak_tradeoff.png"))
    return result


def main(argv: list[str]) -> None:
    outs = [a for a in argv if a.startswith("--out=")]
    pairs = [a.split("=", 1) for a in argv if not a.startswith("--out=")]
    if len(outs) != 1 or not pairs or any(len(p) != 2 for p in pairs):
        raise SystemExit(__doc__)
    out = outs[0].split("=", 1)[1]
    summarize([(n, w) for n, w in pairs], out)
    with open(os.path.join(out, "weak.md")) as f:
        print(f.read())


if __name__ == "__main__":
    main(sys.argv[1:])
