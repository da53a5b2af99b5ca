"""experiments/compare_loss_curves.py: the loss-curve check of issue #18, on rows whose
answer is known by hand."""

import json
import math

import numpy as np
import pytest

from experiments import compare_loss_curves as clc


def _rows(values, betas=(1.0, 5.0), epochs=(0.5, 1.0, 1.5, 2.0)):
    """metrics.jsonl rows: values[beta][seed] -> loss at every logged epoch (+ epoch)."""
    rows, model = [], 0
    for beta in betas:
        for seed, v in enumerate(values[beta]):
            for ep in epochs:
                rows.append(dict(step=int(ep * 10), epoch=ep, model=model, beta=beta,
                                 seed=seed, sweep="beta", loss=v + ep))  # fmt: skip
            model += 1
    return rows


def test_z_is_the_difference_of_means_in_its_standard_error():
    # Seeds 1, 2, 3 against 4, 5, 6: means 3 apart, both stds 1, n = 3, so
    # z = 3 / (1 * sqrt(2 / 3)) in every window.
    a = _rows({1.0: [1.0, 2.0, 3.0], 5.0: [1.0, 2.0, 3.0]})
    b = _rows({1.0: [4.0, 5.0, 6.0], 5.0: [1.0, 2.0, 3.0]})
    entries = clc.agreement(a, b)
    by = {(e["group"], e["epoch"]): e for e in entries}
    assert sorted(by) == [("β=1", 0), ("β=1", 1), ("β=5", 0), ("β=5", 1)]
    for ep in (0, 1):
        assert by[("β=1", ep)]["z"] == pytest.approx(3 / math.sqrt(2 / 3))
        assert by[("β=5", ep)]["z"] == 0.0
    # Window (0, 1] holds the rows at epochs 0.5 and 1.0: mean offset 0.75 on seed 0.
    assert by[("β=5", 0)]["mean_a"] == pytest.approx(2.0 + 0.75)
    assert by[("β=5", 1)]["mean_a"] == pytest.approx(2.0 + 1.75)
    # 3 seeds: t with 4 degrees of freedom; Student's table gives 4.604 at 0.995 (one
    # window, 1 - 0.01 / 2) and 5.598 at 0.9975 (two windows, 1 - 0.01 / 4).
    assert clc.limit(entries[:1]) == pytest.approx(4.604, abs=1e-3)
    assert clc.limit(entries[:2]) == pytest.approx(5.598, abs=1e-3)
    assert clc.limit(entries) > clc.limit(entries[:2])  # more windows, a higher bar
    assert "within the seed" in clc.table(entries, ("base", "new"))  # 3.67 < 6.76 (4 windows)
    text = clc.table(entries, ("base", "new"), alpha=0.5)  # a looser bound: 1.94
    assert "OUTSIDE" in text and "3.67 (β=1, epoch 1)" in text


def test_float_rounding_drift_is_within_the_seed_noise():
    rng = np.random.default_rng(0)
    seeds = list(rng.normal(20.0, 0.5, size=5))
    a = _rows({1.0: seeds, 5.0: seeds})
    b = _rows({1.0: [v + 1e-4 for v in seeds], 5.0: [v - 1e-4 for v in seeds]})
    entries = clc.agreement(a, b)
    assert max(abs(e["z"]) for e in entries) < 0.01
    assert "within the seed noise" in clc.table(entries)


def test_one_seed_non_finite_loss_and_disjoint_runs_are_errors():
    one = _rows({1.0: [1.0], 5.0: [2.0]})
    with pytest.raises(ValueError, match="needs >= 2"):
        clc.agreement(one, one)
    bad = _rows({1.0: [1.0, 2.0], 5.0: [1.0, 2.0]})
    bad[3]["loss"] = math.nan
    with pytest.raises(ValueError, match="nan at step"):
        clc.agreement(bad, bad)
    early = _rows({1.0: [1.0, 2.0], 5.0: [1.0, 2.0]}, epochs=(0.5,))
    late = _rows({1.0: [1.0, 2.0], 5.0: [1.0, 2.0]}, epochs=(3.5,))
    with pytest.raises(ValueError, match="share no"):
        clc.agreement(early, late)


def test_reads_a_workdir_or_its_file(tmp_path):
    rows = _rows({1.0: [1.0, 2.0], 5.0: [3.0, 4.0]})
    (tmp_path / "metrics.jsonl").write_text("".join(f"{json.dumps(r)}\n" for r in rows))
    assert clc.read_rows(str(tmp_path)) == rows
    assert clc.read_rows(str(tmp_path / "metrics.jsonl")) == rows


def test_figure_draws_each_swept_value_and_the_bound(tmp_path):
    a = _rows({1.0: [1.0, 2.0, 3.0], 5.0: [1.0, 2.0, 3.0]})
    b = _rows({1.0: [4.0, 5.0, 6.0], 5.0: [1.0, 2.0, 3.0]})
    entries = clc.agreement(a, b)
    fig = clc.figure(entries, ("base", "new"))
    axes = fig.get_axes()
    assert [ax.get_title() for ax in axes[:2]] == ["β=1", "β=5"]  # row-major: top row first
    z_panel = axes[2]  # β=1's z by epoch, then the two bound lines
    assert list(z_panel.lines[0].get_ydata()) == pytest.approx([e["z"] for e in entries[:2]])
    bound = clc.limit(entries)
    assert sorted(line.get_ydata()[0] for line in z_panel.lines[1:]) == pytest.approx(
        [-bound, bound]
    )
    path = clc.plots.save_figure(fig, str(tmp_path / "curves.png"))
    assert open(path, "rb").read(8) == b"\x89PNG\r\n\x1a\n"
