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


def test_fig8_draws_each_code_as_one_row_of_shifted_canvases(monkeypatch):
    rng = np.random.default_rng(0)
    num_codes, steps, t, h = 3, 4, 8, 100.0
    paths = rng.uniform(-60, 60, size=(num_codes, steps, t, 2))
    reference = rng.uniform(-60, 60, size=(t, 2))
    kl = np.array([1.0, 0.5, 0.0])  # the last code inactive
    fig = _drawn_fig8(monkeypatch, paths, kl, reference, h)
    axes = fig.axes
    assert len(axes) == num_codes
    shift = figures._PITCH * h * np.arange(steps)  # panel s sits s pitches along x
    for l, ax in enumerate(axes):
        (line,) = [ln for ln in ax.get_lines() if ln.get_linewidth() == 1.4]
        x = np.asarray(line.get_xdata()).reshape(steps, t + 1)
        y = np.asarray(line.get_ydata()).reshape(steps, t + 1)
        np.testing.assert_allclose(x[:, :t], paths[l, :, :, 0] + shift[:, None])
        np.testing.assert_allclose(y[:, :t], paths[l, :, :, 1])
        assert np.isnan(x[:, t]).all()  # a break between panels
        (ref,) = [ln for ln in ax.get_lines() if ln.get_linestyle() == "--"]
        rx = np.asarray(ref.get_xdata()).reshape(steps, t + 1)[:, :t]
        np.testing.assert_allclose(rx, reference[:, 0] + shift[:, None])
        starts = [ln for ln in ax.get_lines() if ln.get_marker() == "o"]
        if kl[l] >= 0.01:  # an active code: every panel's start marked, with an arrow
            np.testing.assert_allclose(starts[0].get_xdata(), paths[l, :, 0, 0] + shift)
            assert len(ax.texts) - (steps if l == 0 else 0) == steps
        else:  # an inactive code: grey, no starts
            assert not starts and line.get_color() == "0.6"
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
