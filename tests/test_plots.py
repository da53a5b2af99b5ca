"""Canvas figures: Fig. 8's rows (each code one axes, its canvases side by side), and a
non-finite decoding drawn without its start arrow."""

import os

import numpy as np

from dvae_jax import figures, plots


def _drawn_fig8(monkeypatch, paths, kl, reference, h=100.0):
    drawn = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi=120: drawn.append(fig))
    steps = paths.shape[1]
    figures.fig8_traversals(paths, np.linspace(-2, 2, steps), kl, 0.01, reference, h, "-")
    return drawn[0]


def test_fig8_draws_each_code_as_one_row_of_shifted_clipped_canvases(monkeypatch):
    rng = np.random.default_rng(0)
    num_codes, steps, t, h = 3, 4, 8, 100.0
    paths = rng.uniform(-60, 60, size=(num_codes, steps, t, 2))
    paths[0, 1] += [250.0, 0.0]  # far right of its canvas: inside panel 2's place if unclipped
    reference = rng.uniform(-60, 60, size=(t, 2))
    kl = np.array([1.0, 0.5, 0.0])  # the last code inactive
    fig = _drawn_fig8(monkeypatch, paths, kl, reference, h)
    axes = fig.axes
    assert len(axes) == num_codes
    shift = figures._PITCH * h * np.arange(steps)  # panel s sits s pitches along x
    for l, ax in enumerate(axes):
        lines = [ln for ln in ax.get_lines() if ln.get_linewidth() == 1.4]
        refs = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        assert len(lines) == len(refs) == steps
        for s in range(steps):
            np.testing.assert_allclose(lines[s].get_xdata(), paths[l, s, :, 0] + shift[s])
            np.testing.assert_allclose(lines[s].get_ydata(), paths[l, s, :, 1])
            np.testing.assert_allclose(refs[s].get_xdata(), reference[:, 0] + shift[s])
            for line in (lines[s], refs[s]):  # clipped to panel s's own box, data units
                clip = (
                    line.get_clip_box().get_points()
                )  # display units (a Rectangle clips as a box)
                box = ax.transData.inverted().transform(clip)
                lo, hi = box.min(axis=0), box.max(axis=0)
                np.testing.assert_allclose(lo, [shift[s] - 1.05 * h, -1.05 * h], atol=1e-6)
                np.testing.assert_allclose(hi, [shift[s] + 1.05 * h, 1.05 * h], atol=1e-6)
        arrows = len(ax.texts) - (steps if l == 0 else 0)  # the top row's z titles
        if kl[l] >= 0.01:  # active: each start marked, an arrow where it stays in its panel
            assert all(list(ln.get_markevery()) == [0] for ln in lines)
            assert arrows == (steps - 1 if l == 0 else steps)
        else:  # inactive: grey, no starts
            assert arrows == 0 and all(ln.get_marker() in ("None", None, "") for ln in lines)
            assert all(ln.get_color() == "0.6" for ln in lines)
        lo, hi = ax.get_xlim()
        assert lo == -1.05 * h and hi == shift[-1] + 1.05 * h


def test_fig8_labels_x_on_the_bottom_row_and_titles_the_top_row(monkeypatch):
    num_codes, steps, t = 3, 4, 8
    paths = np.zeros((num_codes, steps, t, 2)) + np.linspace(-20, 20, t)[:, None]
    fig = _drawn_fig8(monkeypatch, paths, np.array([1.0, 0.5, 0.0]), paths[0, 0])
    axes = fig.axes
    ticks = [-50.0, 0.0, 50.0]
    for l, ax in enumerate(axes):
        np.testing.assert_array_equal(ax.get_yticks(), ticks)
        if l == num_codes - 1:
            shift = figures._PITCH * 100.0 * np.arange(steps)
            np.testing.assert_allclose(ax.get_xticks(), (shift[:, None] + ticks).ravel())
            labels = [lab.get_text() for lab in ax.get_xticklabels()]
            assert labels == ["\N{MINUS SIGN}50", "0", "50"] * steps  # as the y axis writes them
        else:
            assert len(ax.get_xticks()) == 0
    titles = [tx.get_text() for tx in axes[0].texts if tx.get_text().startswith("z = ")]
    assert titles == [f"z = {v:+.2g}" for v in np.linspace(-2, 2, steps)]


def test_canvas_figures_draw_a_non_finite_decoding_without_its_start_arrow(tmp_path):
    # A diverged decoder's NaN start point: matplotlib cannot draw an arrow from NaN
    # (StopIteration inside savefig), so that panel gets no arrow and the file is written.
    rng = np.random.default_rng(0)
    paths = rng.normal(size=(2, 3, 6, 2)) * 30
    paths[0, 1, 0] = np.nan
    kl = np.ones(2)
    fig8 = figures.fig8_traversals(
        paths, np.linspace(-1, 1, 3), kl, 0.01, paths[1, 0], 100.0, str(tmp_path / "f8.png")
    )
    fig, axes = plots.new_figure(1, 1, margins=(0.5, 0.1, 0.5, 0.1))
    plots.draw_canvas_paths(axes[0, 0], paths[0, 1], reference=paths[1, 0])
    assert not axes[0, 0].texts  # no arrow from the NaN start
    fig7 = plots.save_figure(fig, str(tmp_path / "f7.png"))
    assert os.path.getsize(fig8) > 0 and os.path.getsize(fig7) > 0
