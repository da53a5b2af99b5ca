"""The cheap canvas ticks of many-panel figures (plots.sparse_canvas_ticks, Fig. 8)."""

import numpy as np

from dvae_jax import figures, plots


def test_sparse_ticks_draw_the_grid_at_half_widths_and_label_only_the_asked_axes():
    fig, axes = plots.new_figure(1, 2, margins=(0.5, 0.1, 0.5, 0.1))
    plots.sparse_canvas_ticks(axes[0, 0], 100.0, label_x=True, label_y=False)
    plots.sparse_canvas_ticks(axes[0, 1], 100.0, label_x=False, label_y=False)
    np.testing.assert_array_equal(axes[0, 0].get_xticks(), [-50.0, 0.0, 50.0])
    assert len(axes[0, 0].get_yticks()) == 0 and len(axes[0, 1].get_xticks()) == 0
    (grid,) = axes[0, 1].get_lines()
    x, y = grid.get_xdata(), grid.get_ydata()
    segments = {  # (x0, x1, y0, y1) of each NaN-separated segment
        (x[i], x[i + 1], y[i], y[i + 1]) for i in range(0, len(x), 3)
    }
    lines = {(-105.0, 105.0, c, c) for c in (-50.0, 0.0, 50.0)}  # horizontal
    lines |= {(c, c, -105.0, 105.0) for c in (-50.0, 0.0, 50.0)}  # vertical
    assert segments == lines


def test_fig8_puts_ticks_on_the_outer_panels_only(monkeypatch):
    drawn = []
    monkeypatch.setattr(plots, "save_figure", lambda fig, path, dpi=120: drawn.append(fig))
    num_codes, steps, t = 3, 4, 8
    paths = np.zeros((num_codes, steps, t, 2)) + np.linspace(-20, 20, t)[:, None]
    kl = np.array([1.0, 0.5, 0.0])  # the last code inactive
    figures.fig8_traversals(paths, np.linspace(-2, 2, steps), kl, 0.01, paths[0, 0], 100.0, "-")
    axes = np.asarray(drawn[0].axes).reshape(num_codes, steps)
    bottom_row, first_column = np.zeros((2, num_codes, steps), bool)
    bottom_row[-1], first_column[:, 0] = True, True
    np.testing.assert_array_equal([[len(a.get_xticks()) > 0 for a in r] for r in axes], bottom_row)
    np.testing.assert_array_equal(
        [[len(a.get_yticks()) > 0 for a in r] for r in axes], first_column
    )
