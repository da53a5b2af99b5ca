"""report.md from hand-made report dicts: the paper's full Table 3 beside ours, lengths in
mm, a header that states the grid, the metric sample sizes, the seeds and the active-code
threshold; run_settings against the configs' own numbers."""

import math
import re

import pytest

from configs import default, quick
from dvae_jax import report

# DESIGN.md 6, the paper's Table 3 as printed, one cell per (row label, model): the strings
# the Markdown must show (AT and RT in mm; Rec_loss as stored, x10^-3 written out).
PAPER_CELLS = {
    "Rec_loss": ("0.000346 ± 0.000345", "0.00209 ± 0.00271", "0.00497 ± 0.00702"),
    "Path accuracy AT (mm)": ("53 ± 13", "55 ± 39", "80 ± 65"),
    "Path repeatability RT (mm)": ("17 ± 2", "30 ± 7", "39 ± 10"),
    "MIG": ("0.051", "0.206", "0.207"),
    "DCI disentanglement": ("0.5", "0.914", "0.786"),
    "DCI completeness": ("0.128", "0.216", "0.302"),
    "DCI informativeness": ("0.122", "0.213", "0.21"),
    "JEMMIG": ("0.192", "0.297", "0.292"),
    "βVAE score": ("0.546", "0.617", "0.612"),
    "FactorVAE score": ("0.611", "0.647", "0.759"),
}


def _model(index, beta, seed, at):
    return {
        "index": index,
        "beta": beta,
        "seed": seed,
        "sweep": "beta",
        "rec_loss": 2e-5,
        "rec_loss_std": 1e-5,
        "accuracy_m": at,
        "accuracy_m_std": 0.004,
        "repeatability_m": 0.0131,
        "repeatability_m_std": 0.0075,
        "task_error_rms_m": 0.0084,
        "joint_rms_d3_m": 0.000128,
        "mig": 0.035,
        "active_codes": 7,
    }


def _report(models, settings):
    return {
        "models": models,
        "by_beta": report.aggregate_by_beta(models),
        "settings": {
            "objective": "beta_vae",
            "num_rec_tasks": 3072,
            "num_test_tasks": 300,
            "num_decodings": 100,
            "inactive_kl_nats": 0.25,
            **settings,
        },
    }


def _row(md: str, label: str) -> list[str]:
    """The cells of the first table row whose label starts with ``label``."""
    for line in md.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("|") and cells[0].startswith(label):
            return cells
    raise AssertionError(f"no row {label!r} in\n{md}")


QUICK = report.run_settings(quick.get_config())


def test_run_settings_state_the_grid_and_the_samples_used():
    assert QUICK["factor_sizes"] == [4, 3, 10, 16, 16] and QUICK["num_tasks"] == 30720
    assert not QUICK["full_grid"] and QUICK["num_seeds"] == 1
    assert (QUICK["metric_num_train"], QUICK["metric_num_test"]) == (2000, 1000)
    full = report.run_settings(default.get_config())
    assert full["full_grid"] and full["num_tasks"] == 4 * 6 * 40 * 32 * 32
    # 0 = the suite's defaults, disentanglement_lib's 10,000 / 5,000.
    assert (full["metric_num_train"], full["metric_num_test"]) == (10000, 5000)


def test_the_papers_full_table_3_beside_ours_in_mm():
    md = report.render_markdown(
        _report([_model(0, 1.0, 0, 0.0154), _model(1, 10.0, 0, 0.0252)], QUICK)
    )
    head = _row(md, "Metric")
    assert head[1:] == [
        "VAE (β=1) ours (1 seed)",
        "VAE (β=1) paper",
        "β=5 ours",  # the paper's β = 5 model, which this run did not train
        "β=5 paper",
        "β=10 ours (1 seed)",
        "β=10 paper",
    ]
    for label, (vae, b5, b10) in PAPER_CELLS.items():
        cells = _row(md, label)
        assert (cells[2], cells[4], cells[6]) == (vae, b5, b10), cells
        assert cells[3] == "not run"
    assert _row(md, "Path accuracy AT (mm)")[1] == "15.4"  # 0.0154 m
    assert _row(md, "Path accuracy AT (mm)")[5] == "25.2"
    # The VAE's MIG: the table's 0.051 shown, the text's 0.015 noted; Rec_loss's unit.
    assert "0.051 in the paper's Table 3" in md and "give 0.015" in md
    assert "3.4 × 10⁻⁵ m" in md and "unit of the paper's number is not known" in md
    # Every length a person reads is in mm: no "(m)" label, the pen-tip and d3 rows scaled.
    assert "(m)" not in md
    assert _row(md, "Pen-tip error of the decoded mean, RMS (mm)")[1] == "8.4"
    assert _row(md, "d3 error, rms (mm)")[1] == "0.128"
    every = _row(md, "0")  # the first model's row
    assert every[4] == "15.4 ± 4"  # Every model: AT (mm) ± its spread over tasks, in mm


def test_header_states_grid_samples_seeds_and_the_active_threshold():
    md = report.render_markdown(_report([_model(0, 1.0, 0, 0.01)], QUICK))
    assert "1 seed per value" in md
    assert "4 shapes × 3 scales × 10 orientations × 16 x positions × 16 y positions" in md
    assert "= 30,720 tasks (a reduced grid" in md and "full factor grid" not in md
    assert (
        "2,000 train / 1,000 test points (cut down: disentanglement_lib uses 10,000 / 5,000)" in md
    )
    assert "these numbers are not comparable with the paper's" in md
    # A 0.1-nat code is not active under the stated threshold.
    assert "≥ 0.25 nats" in md and _row(md, "Active codes (mean KL ≥ 0.25 nats)")[1] == "7"
    full = report.run_settings(default.get_config())
    models = [_model(i, 1.0, i, 0.01) for i in range(3)]
    md = report.render_markdown(_report(models, {**full, "num_seeds": 3}))
    assert "the paper's full factor grid" in md and "reduced" not in md
    assert "(disentanglement_lib's sizes)" in md and "numbers are not comparable" not in md
    assert "3 seeds per value" in md and _row(md, "Metric")[1] == "VAE (β=1) ours (3 seeds)"


def test_paper_table_json_and_replay_table_in_mm():
    paper = report.paper_table()
    assert paper["mig"] == {"1": 0.051, "5": 0.206, "10": 0.207}
    assert paper["accuracy_m_std"] == {"1": 0.013, "5": 0.039, "10": 0.065}
    assert "mig_std" not in paper  # the paper prints no ± for the metrics
    assert set(paper) >= {k for k, _ in report.TABLE3_ROWS}
    rep = _report([_model(0, 1.0, 0, 0.01)], QUICK)
    rep["replay"] = [
        {
            "index": 0,
            "beta": 1.0,
            "seed": 0,
            "sweep": "beta",
            "all": {
                "mean_error_m": 0.0021,
                "mean_max_error_m": 0.0146,
                "max_error_m": 0.03,
                "num_ok": 9,
                "num_tasks": 10,
            },
        }
    ]
    md = report.render_markdown(rep)
    assert "| 0 | 1 | 0 | 2.1 | 14.6 | 30 | 9 / 10 |" in md
    assert "mean error (mm)" in md


@pytest.mark.parametrize(
    "key, length",
    [
        ("accuracy_m", True),
        ("accuracy_m_std", True),
        ("repeatability_m_max", True),
        ("joint_rms_d3_m", True),
        ("rec_loss", False),
        ("mig_gap_0", False),
        ("joint_rms_theta1_rad", False),
        ("tip_mm", False),
    ],
)
def test_which_keys_are_lengths(key, length):
    assert report.is_length(key) is length
    label, scale = report.display(key, "x (m)")
    assert (label, scale) == (("x (mm)", 1e3) if length else ("x (m)", 1.0))


def test_the_provenance_line():
    rep = _report([_model(0, 1.0, 0, 0.01)], QUICK)
    rep["provenance"] = {
        "checkpoint_step": 2160,
        "checkpoint_hash": "ab" * 32,
        "config_hash": "cd" * 32,
    }
    md = report.render_markdown(rep)
    assert re.search(r"checkpoint step 2160 \(integrity record sha256 abababababab", md)
    assert math.isfinite(rep["by_beta"]["1"]["mean"]["accuracy_m"])


def test_figure_titles_say_whether_there_is_a_spread_over_seeds():
    from dvae_jax import figures

    one = [{"beta": b, "seed": 0, "sweep": "beta"} for b in (1.0, 10.0)]
    assert figures._seed_note(one).startswith("(one seed per value")
    two = [*one, {"beta": 1.0, "seed": 1, "sweep": "beta"}]
    assert figures._seed_note(two) == "(diamonds: mean ± std over seeds)"


def test_seeds_whose_ring_controls_nothing_beside_a_named_one_aggregate():
    # The weak study's Ada-ML-VAE (2026-12-21): seed 0's ring unit controls no factor
    # (NaN, as the report's rows held it then), seed 2's controls "scale". Such a field
    # is a name, not averaged; a number
    # that one seed lacks (None) counts as NaN; the others are plain means over seeds.
    models = [_model(i, 1.0, i, at) for i, at in enumerate((0.002, 0.004, 0.009))]
    for m, controls, ring in zip(models, (math.nan, None, "scale"), (0.5, None, 1.0), strict=True):
        m["task_ring_controls"] = controls
        m["task_ring_score"] = ring
    (agg,) = report.aggregate_by_beta(models).values()
    assert "task_ring_controls" not in agg["mean"]
    assert agg["mean"]["accuracy_m"] == pytest.approx(0.005)
    assert agg["std"]["accuracy_m"] == pytest.approx(math.sqrt(13e-6))  # ddof = 1
    assert math.isnan(agg["mean"]["task_ring_score"])
    assert agg["num_seeds"] == 3 and agg["seeds"] == [0, 1, 2]
