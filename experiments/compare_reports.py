"""Two evaluations of the same sweep side by side: mean ± std over seeds per swept value.

    python -m experiments.compare_reports --before=experiments/results/table3/report.json \
        --after=DIR/report.json --labels=host,device > comparison.md

For each swept value (the report's ``by_<sweep>`` groups, e.g. beta = 1, 5, 10) and each
per-model metric present in both reports: the mean and the std over the group's models
(ddof = 1; 0 for one model) before and after, and the difference of the means in units
of the larger std (``|Δ| / std``, "—" where both stds are 0). Metrics only the later
report has (e.g. the task-space scores) are listed after, with their mean ± std. Lengths
in metres are shown in millimetres. Prints a markdown table.
"""

from __future__ import annotations

import json
import math

import numpy as np
from absl import app, flags

from dvae_jax import model_grid

_BEFORE = flags.DEFINE_string("before", None, "The earlier report.json.")
_AFTER = flags.DEFINE_string("after", None, "The later report.json.")
_LABELS = flags.DEFINE_list("labels", ["before", "after"], "Column labels for the two.")

# Per-model scalar keys that are settings or identities, not results.
_SKIP = {"index", "seed", "beta", "gamma", "sweep", "active_codes"}


def _is_length(key: str) -> bool:
    return key.endswith("_m") or "_m_" in key


def _groups(report: dict) -> dict[str, list[dict]]:
    """Swept value (``"β=5"``) -> that value's per-model rows, in the report's order."""
    out: dict[str, list[dict]] = {}
    for row in report["models"]:
        out.setdefault(model_grid.sweep_text(*model_grid.sweep_of(row)), []).append(row)
    return out


def _scalars(rows: list[dict]) -> dict[str, np.ndarray]:
    keys = [k for k, v in rows[0].items() if k not in _SKIP and isinstance(v, (int, float))]
    return {k: np.array([float(r.get(k, math.nan)) for r in rows]) for k in keys}


def _fmt(values: np.ndarray, key: str) -> tuple[float, float, str]:
    scale = 1e3 if _is_length(key) else 1.0
    mean = float(np.mean(values)) * scale
    std = float(np.std(values, ddof=1)) * scale if len(values) > 1 else 0.0
    return mean, std, f"{mean:.4g} ± {std:.2g}"


def compare(before: dict, after: dict, labels=("before", "after")) -> str:
    """The markdown comparison of two report dicts (see the module docstring)."""
    lines = []
    groups_b, groups_a = _groups(before), _groups(after)
    for name, rows_a in groups_a.items():
        rows_b = groups_b.get(name)
        lines += [f"### {name} ({len(rows_a)} models)", ""]
        sa = _scalars(rows_a)
        sb = _scalars(rows_b) if rows_b else {}
        common = [k for k in sa if k in sb]
        if common:
            head = f"| metric | {labels[0]} | {labels[1]} | abs(Δ) / std |"
            lines += [head, "|---|---:|---:|---:|"]
            for k in common:
                mb, db, tb = _fmt(sb[k], k)
                ma, da, ta = _fmt(sa[k], k)
                spread = max(db, da)
                ratio = f"{abs(ma - mb) / spread:.2f}" if spread > 0 else "—"
                unit = " (mm)" if _is_length(k) else ""
                lines.append(f"| {k}{unit} | {tb} | {ta} | {ratio} |")
            lines.append("")
        only = [k for k in sa if k not in sb]
        if only:
            lines += [f"Only in {labels[1]}:", "", "| metric | mean ± std |", "|---|---:|"]
            for k in only:
                unit = " (mm)" if _is_length(k) else ""
                lines.append(f"| {k}{unit} | {_fmt(sa[k], k)[2]} |")
            lines.append("")
    return "\n".join(lines)


def main(argv):
    del argv
    with open(_BEFORE.value) as f:
        before = json.load(f)
    with open(_AFTER.value) as f:
        after = json.load(f)
    print(compare(before, after, tuple(_LABELS.value)))


if __name__ == "__main__":
    flags.mark_flags_as_required(["before", "after"])
    app.run(main)
