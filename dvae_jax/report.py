"""``report.json`` and ``report.md``: Table 3 laid out as the paper's, with its numbers beside.

The JSON holds one entry per model (``models``: index, beta, seed and every metric as a
float, units in the key: ``_m`` metres, ``_rad`` radians; ``X_std`` is the spread of X
over test tasks), ``by_beta``: per β, the mean and the standard deviation over seeds
(ddof = 1; 0 for a single seed) of every numeric field, ``paper`` (:func:`paper_table`)
and ``settings`` (with :func:`run_settings`: the grid, seeds and metric sample sizes).
The Markdown opens with what was measured (:func:`header`), then Table 3 with rows =
metrics and columns = β (ours: mean ± std over seeds; beside it the paper's Table 3 as
printed for its VAE, β = 5 and β = 10, ``paper.py``), then the rows beyond the paper,
then every model; every length is shown in mm (:func:`display`). For an objective that
sweeps another hyperparameter (``sweep`` in each entry: gamma, lambda_od or c_max),
``by_beta`` and the columns are per value of that one (keys such as ``"gamma=10"``), and
the paper's β-VAE numbers are left out.
"""

from __future__ import annotations

import json
import math
import os
import re

import numpy as np

from dvae_jax import factor_grid, model_grid
from dvae_jax import robot as robot_lib
from dvae_jax.model_grid import beta_key, group_key, group_label, sweep_of
from dvae_jax.paper import PAPER, PAPER_BETAS, PAPER_FACTOR_SIZES, PAPER_NOTES

# (key, label) of the paper's Table 3 rows, then of the rows beyond the paper.
TABLE3_ROWS = (
    ("rec_loss", "Rec_loss (normalised joint MSE)"),
    ("accuracy_m", "Path accuracy AT (m)"),
    ("repeatability_m", "Path repeatability RT (m)"),
    ("mig", "MIG"),
    ("dci_disentanglement", "DCI disentanglement"),
    ("dci_completeness", "DCI completeness"),
    ("dci_informativeness", "DCI informativeness"),
    ("jemmig", "JEMMIG (1 − normalised; higher = better)"),
    ("beta_vae", "βVAE score"),
    ("factor_vae", "FactorVAE score"),
)
EXTRA_ROWS = (
    ("sap", "SAP"),
    ("modularity", "Modularity"),
    ("explicitness", "Explicitness"),
    ("active_codes", "Active codes"),
    ("task_error_rms_m", "Pen-tip error of the decoded mean, RMS (m)"),
    ("task_error_max_m", "Pen-tip error of the decoded mean, max (m)"),
    ("accuracy_m_max", "Worst task's AT (m)"),
    ("repeatability_m_max", "Worst task's RT (m)"),
    *(
        (f"joint_{stat}_{name}_{unit}", f"{name} error, {stat.replace('_', '-')} ({unit})")
        for name, unit in zip(robot_lib.JOINT_NAMES, robot_lib.JOINT_UNITS, strict=True)
        for stat in ("rms", "max_abs")
    ),
    # Per factor (metrics.compute_all): where MIG's mean comes from, and whether a pair
    # of codes carries what no single code does (orientation is cyclic: a ring).
    *((f"mig_gap_{k}", f"MIG term, {name}") for k, name in enumerate(factor_grid.FACTOR_NAMES)),
    *(
        (f"pair_share_{k}", f"Best code pair's share of H({name})")
        for k, name in enumerate(factor_grid.FACTOR_NAMES)
    ),
)
# --- issue 20 (wired by evaluate.py / eval_metrics.py): task-space and cyclic rows ---
TASK_SPACE_ROWS = (
    ("task_score", "Task-space score (1 = each code moves one task factor)"),
    ("task_median_leakage_mm", "Task-space leakage, median over codes (mm)"),
    ("task_median_leakage_deg", "Task-space leakage, median over codes (deg)"),
    ("task_readback_shape_misread", "Reconstructions read back as another shape (fraction)"),
    ("task_readback_scale_pct", "Scale read back from the reconstructions, RMS error (%)"),
    ("task_ring_score", "Task-space score, the orientation ring as one unit"),
    ("task_ring_median_leakage_mm", "Task-space leakage with the ring as one unit (mm)"),
    ("task_ring_orientation_deg", "Orientation turned once round the ring (deg)"),
    ("task_ring_leakage_mm", "Position drift once round the ring (mm)"),
    ("orientation_ring_score", "Orientation ring score (best code pair's I / H)"),
    ("orientation_mig_term", "Orientation MIG term (same sample)"),
)
EXTRA_ROWS = EXTRA_ROWS + TASK_SPACE_ROWS
# Above this read-back error (RMS / the factor's span; shape: the misread fraction) the
# task-space scores describe the estimator's misreading more than the codes.
READBACK_LIMIT = 0.1


def readback_note(models) -> str | None:
    """A report note naming the models whose reconstructions the task estimator misreads
    (``task_readback_worst_span`` > READBACK_LIMIT), or None if there are none."""
    bad = [
        (i, m)
        for i, m in enumerate(models)
        if _is_number(m.get("task_readback_worst_span"))
        and m["task_readback_worst_span"] > READBACK_LIMIT
    ]
    if not bad:
        return None
    i, worst = max(bad, key=lambda b: b[1]["task_readback_worst_span"])
    return (
        f"Task-space scores of {len(bad)} of {len(models)} models are unreliable: the task "
        f"read back from their reconstructions is off by more than {READBACK_LIMIT:g} of a "
        f"factor's span (worst, model {i}: {worst['task_readback_shape_misread']:.0%} read "
        f"as another shape, scale off by {worst['task_readback_scale_pct']:.3g} % RMS, "
        f"orientation {worst['task_readback_deg']:.3g} deg, position "
        f"{worst['task_readback_mm']:.3g} mm). Their codes' changes of those factors mix "
        "the misreading with what the codes do (docs/task_space.md, read-back check)."
    )


# Per-model table columns: key, header, and the key of its spread over tasks (or None).
# Labels give the unit of the key (SI, as in report.json); the Markdown shows every
# length in mm (:func:`display`).
MODEL_COLUMNS = (
    ("rec_loss", "Rec_loss", "rec_loss_std"),
    ("accuracy_m", "AT (m)", "accuracy_m_std"),
    ("repeatability_m", "RT (m)", "repeatability_m_std"),
    ("mig", "MIG", None),
    ("dci_disentanglement", "DCI-D", None),
    ("dci_completeness", "DCI-C", None),
    ("dci_informativeness", "DCI-I", None),
    ("jemmig", "JEMMIG", None),
    ("beta_vae", "βVAE", None),
    ("factor_vae", "FactorVAE", None),
    ("active_codes", "active", None),
)


def _is_number(v) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)


def aggregate_by_beta(models) -> dict:
    """Per value of the swept hyperparameter (β, or γ, λ_od, C_max for the other
    objectives; see :func:`group_key`): seeds, and mean / std over seeds (ddof = 1) of
    every numeric model field. A field is numeric if no model of the group holds
    anything else in it (a missing value or None counts as NaN); a field that is a
    number for one seed and a name for another (a ring that controls nothing on one
    seed, ``"scale"`` on the next) is not averaged."""
    groups: dict[str, list[dict]] = {}
    for entry in models:
        groups.setdefault(group_key(entry), []).append(entry)
    out = {}
    for key in sorted(groups, key=lambda k: sweep_of(groups[k][0])[1]):
        rows = groups[key]
        name, value = sweep_of(rows[0])
        skip = ("beta", "seed", "index", name)
        fields = [
            k
            for k in rows[0]
            if k not in skip
            and any(_is_number(r.get(k)) for r in rows)
            and all(r.get(k) is None or _is_number(r.get(k)) for r in rows)
        ]
        mean, std = {}, {}
        for k in fields:
            vals = np.asarray([math.nan if r.get(k) is None else r[k] for r in rows], np.float64)
            mean[k] = float(np.mean(vals))
            std[k] = float(np.std(vals, ddof=1)) if len(vals) > 1 else 0.0
        out[key] = {
            "beta": float(rows[0]["beta"]),
            "sweep": name,
            "value": value,
            "seeds": [int(r["seed"]) for r in rows],
            "num_seeds": len(rows),
            "mean": mean,
            "std": std,
        }
    return out


def paper_table() -> dict:
    """PAPER with JSON keys: ``{metric: {beta_key: value}}`` and, where the paper prints a
    ±, ``{metric + "_std": {beta_key: std}}`` (units of our keys: m, no unit)."""
    out: dict = {}
    for k, by in PAPER.items():
        out[k] = {beta_key(b): v for b, (v, _) in by.items()}
        stds = {beta_key(b): sd for b, (_, sd) in by.items() if sd is not None}
        if stds:
            out[f"{k}_std"] = stds
    return out


def run_settings(config) -> dict:
    """What the evaluation of ``config`` measures on, for the report's header: the factor
    grid, the seeds and the metric sample sizes actually used (``eval.metric_num_*``, 0 =
    the suite's defaults, disentanglement_lib's 10,000 / 5,000)."""
    from dvae_jax.metrics import suite

    ev = config.eval
    sizes = tuple(int(n) for n in factor_grid.factor_sizes(config.data))
    return {
        "factor_sizes": list(sizes),
        "num_tasks": math.prod(sizes),
        "full_grid": sizes == PAPER_FACTOR_SIZES,
        "num_seeds": int(config.num_seeds),
        "disentanglement": bool(ev.disentanglement),
        "metric_num_train": int(ev.metric_num_train) or int(suite.DEFAULTS["num_train"]),
        "metric_num_test": int(ev.metric_num_test) or int(suite.DEFAULTS["num_test"]),
        "metric_default_num_train": int(suite.DEFAULTS["num_train"]),
        "metric_default_num_test": int(suite.DEFAULTS["num_test"]),
    }


def is_length(key: str) -> bool:
    """Whether a report key holds a length in metres (``accuracy_m``, ``_m_std``, ...)."""
    return re.search(r"_m(_|$)", key) is not None


def display(key: str, label: str) -> tuple[str, float]:
    """(label, factor) of a row as a person reads it: lengths in mm, the rest as stored."""
    if is_length(key):
        return label.replace("(m)", "(mm)"), 1e3
    return label, 1.0


def to_jsonable(obj):
    """Plain JSON values: NumPy scalars and arrays to Python, NaN and inf to None."""
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [to_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return to_jsonable(obj.tolist())
    if isinstance(obj, bool | np.bool_):
        return bool(obj)
    if isinstance(obj, int | np.integer):
        return int(obj)
    if isinstance(obj, float | np.floating):
        return float(obj) if math.isfinite(obj) else None
    return obj


def fmt(v) -> str:
    """A table cell: 3 significant digits, '—' for a missing or non-finite value."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    if isinstance(v, int | np.integer):
        return str(int(v))
    return f"{float(v):.3g}"


def _ours(agg: dict, key: str, scale: float) -> str:
    mean, std = agg["mean"].get(key), agg["std"].get(key)
    if mean is None or not math.isfinite(mean):
        return "—"
    if agg["num_seeds"] > 1:
        return f"{fmt(mean * scale)} ± {fmt(std * scale)}"
    return fmt(mean * scale)


def _paper(key: str, beta: float, scale: float) -> str:
    if beta not in PAPER.get(key, {}):
        return "n/a"
    value, std = PAPER[key][beta]
    return fmt(value * scale) + ("" if std is None else f" ± {fmt(std * scale)}")


def _columns(
    by_beta: dict, with_paper: bool, objective: str = "beta_vae"
) -> list[tuple[str, dict | None, float | None]]:
    """(label, our group or None, paper β or None) per column pair: our groups, and with
    the paper the union of our β values and the paper's three models, in β order."""
    cols = {sweep_of_group(a): (group_label(a, objective), a) for a in by_beta.values()}
    if with_paper:
        for b in PAPER_BETAS:
            if b not in cols:
                cols[b] = (model_grid.sweep_label("beta", b), None)
    return [
        (label, agg, b if with_paper and b in PAPER_BETAS else None)
        for b, (label, agg) in sorted(cols.items())
    ]


def sweep_of_group(agg: dict) -> float:
    """The swept value of a by_beta group (β, or the objective's own)."""
    return float(agg.get("value", agg["beta"]))


def _table(rows, by_beta, with_paper: bool, settings: dict | None = None) -> list[str]:
    objective = (settings or {}).get("objective", "beta_vae")
    columns = _columns(by_beta, with_paper, objective)
    head, rule = ["Metric"], ["---"]
    for label, agg, _ in columns:
        if agg is not None:
            seeds = f"{agg['num_seeds']} seed{'s' if agg['num_seeds'] > 1 else ''}"
            head.append(f"{label} ours ({seeds})")
        else:
            head.append(f"{label} ours")
        rule.append("---:")
        if with_paper:
            head.append(f"{label} paper")
            rule.append("---:")
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(rule) + "|"]
    for key, label in rows:
        label, scale = display(key, label)
        if key == "active_codes" and settings and "inactive_kl_nats" in settings:
            label += f" (mean KL ≥ {settings['inactive_kl_nats']:g} nats)"
        cells = [label]
        for _, agg, paper_beta in columns:
            cells.append("not run" if agg is None else _ours(agg, key, scale))
            if with_paper:
                cells.append("—" if paper_beta is None else _paper(key, paper_beta, scale))
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _model_table(models) -> list[str]:
    name = sweep_of(models[0])[0] if models else "beta"
    head = ["model", model_grid.symbols().get(name, name), "seed"] + [
        display(key, h)[0] for key, h, _ in MODEL_COLUMNS
    ]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(["---:"] * len(head)) + "|"]
    for m in models:
        cells = [str(m["index"]), f"{sweep_of(m)[1]:g}", str(m["seed"])]
        for key, _, spread in MODEL_COLUMNS:
            scale = display(key, "")[1]
            v = m.get(key)
            cell = fmt(None if v is None else v * scale) if _is_number(v) else fmt(v)
            if spread and m.get(spread) is not None and cell != "—":
                cell += f" ± {fmt(m[spread] * scale)}"
            cells.append(cell)
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def _count(n) -> str:
    return f"{int(n):,}"


def header(report: dict) -> list[str]:
    """The report's opening: what was measured, on which grid, samples and seeds."""
    s = report.get("settings", {})
    objective = s.get("objective", "beta_vae")
    by_beta = report.get("by_beta", {})
    seeds = sorted({int(a["num_seeds"]) for a in by_beta.values()}) or [s.get("num_seeds", "?")]
    seed_text = " to ".join(str(n) for n in seeds)
    out = [
        f"{len(report['models'])} models ({objective}), {seed_text} seed"
        f"{'s' if seeds != [1] else ''} per value. Reconstruction on "
        f"{s.get('num_rec_tasks', '?')} test tasks (decoded mean, z = μ). ISO 9283 on "
        f"{s.get('num_test_tasks', '?')} test tasks with n = {s.get('num_decodings', '?')} "
        "decodings each (z ~ q(z|x)), attained = FK of the decoded joints; AT and RT are "
        "means over tasks of each task's worst point. Lengths in mm (report.json keeps "
        "metres, keys ending in _m)."
    ]
    sizes, cut = s.get("factor_sizes"), False
    if sizes:
        names = ("shapes", "scales", "orientations", "x positions", "y positions")
        grid = " × ".join(f"{n} {w}" for n, w in zip(sizes, names, strict=True))
        paper = " × ".join(str(n) for n in PAPER_FACTOR_SIZES)
        which = (
            "the paper's full factor grid"
            if s.get("full_grid")
            else f"a reduced grid; the paper's full grid is {paper} = "
            f"{_count(math.prod(PAPER_FACTOR_SIZES))} tasks"
        )
        out.append(f"Factor grid: {grid} = {_count(s['num_tasks'])} tasks ({which}).")
    if not s.get("disentanglement", True):
        out.append("Disentanglement metrics: not computed (eval.disentanglement = False).")
    elif "metric_num_train" in s:
        n_tr, n_te = s["metric_num_train"], s["metric_num_test"]
        d_tr, d_te = s["metric_default_num_train"], s["metric_default_num_test"]
        cut = (n_tr, n_te) != (d_tr, d_te)
        out.append(
            "Disentanglement metrics on the encoder mean of factor samples drawn from this "
            f"grid: {_count(n_tr)} train / {_count(n_te)} test points"
            + (
                f" (cut down: disentanglement_lib uses {_count(d_tr)} / {_count(d_te)})."
                if cut
                else " (disentanglement_lib's sizes)."
            )
        )
    if "inactive_kl_nats" in s:
        out.append(
            f"A code is active if its mean KL(q(z_l|x) ‖ N(0, 1)) over the ISO test tasks is "
            f"≥ {s['inactive_kl_nats']:g} nats (eval.inactive_kl)."
        )
    if (sizes and not s.get("full_grid")) or cut:
        out.append(
            "With a reduced grid or smaller metric samples these numbers are not comparable "
            "with the paper's."
        )
    prov = report.get("provenance")
    if prov:
        out.append(
            f"Computed from checkpoint step {prov.get('checkpoint_step')} (integrity record "
            f"sha256 {str(prov.get('checkpoint_hash'))[:12]}…) with evaluation settings "
            f"sha256 {str(prov.get('config_hash'))[:12]}…; a rerun with both unchanged "
            "keeps this report (--config.eval.force=True redoes it)."
        )
    return [" ".join(out[:1]), "", *[f"- {line}" for line in out[1:]]]


def _replay_table(replay: list[dict]) -> list[str]:
    name = sweep_of(replay[0])[0]
    lines = [
        "## Physical validation: MJX replay of the decoded means",
        "",
        "Tracking error of the executed pen tip against the FK of the decoded waypoints.",
        "",
        f"| model | {model_grid.symbols().get(name, name)} | seed | mean error (mm)"
        " | mean worst waypoint (mm) | worst (mm) | ok / tasks |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in replay:
        a = r.get("all", {})
        mm = [a.get(k) for k in ("mean_error_m", "mean_max_error_m", "max_error_m")]
        mm = [fmt(None if v is None else v * 1e3) for v in mm]
        lines.append(
            f"| {r['index']} | {sweep_of(r)[1]:g} | {r['seed']} | {' | '.join(mm)}"
            f" | {a.get('num_ok', '—')} / {a.get('num_tasks', '—')} |"
        )
    return [*lines, ""]


def render_markdown(report: dict) -> str:
    """Report as Markdown: Table 3 (ours beside the paper's), extra rows, every model."""
    s = report.get("settings", {})
    by_beta = report["by_beta"]
    # The paper's numbers are beta-VAE's: beside another objective they would mislead.
    paper = s.get("objective", "beta_vae") == "beta_vae"
    lines = [
        "# dvae_jax evaluation report",
        "",
        *header(report),
        "",
        "## Table 3",
        "",
        "Ours: mean ± std over seeds of each model's value"
        + (
            "; paper: its Table 3 as printed, ± over its test tasks (notes below the table)."
            if paper
            else "; the paper's numbers are β-VAE's and are left out here."
        ),
        "",
        *_table(TABLE3_ROWS, by_beta, with_paper=paper, settings=s),
        "",
        *([f"- {n}" for n in PAPER_NOTES] + [""] if paper else []),
        "## Beyond the paper",
        "",
        *_table(EXTRA_ROWS, by_beta, with_paper=False, settings=s),
        "",
        "## Every model",
        "",
        "Rec_loss, AT and RT: mean ± std over test tasks.",
        "",
        *_model_table(report["models"]),
        "",
    ]
    if report.get("replay"):
        lines += _replay_table(report["replay"])
    if report.get("notes"):
        lines += ["## Notes", "", *[f"- {n}" for n in report["notes"]], ""]
    return "\n".join(lines)


def write_report(report: dict, workdir: str) -> tuple[str, str]:
    """Writes workdir/report.json and workdir/report.md; returns their paths."""
    os.makedirs(workdir, exist_ok=True)
    json_path = os.path.join(workdir, "report.json")
    md_path = os.path.join(workdir, "report.md")
    with open(json_path, "w") as f:
        json.dump(to_jsonable(report), f, indent=1, allow_nan=False)
    with open(md_path, "w") as f:
        f.write(render_markdown(report))
    return json_path, md_path
