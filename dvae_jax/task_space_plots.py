"""The task-space traversal figure: per active code, the estimated factors against the
code value (rows: active codes; columns: shape, scale, orientation, pos_x, pos_y in
physical units). Drawn with matplotlib's object API (``plots.new_figure``, Agg canvas).

Each panel shows every traversed task as a thin line and their median as a bold one;
orientation is unwrapped along the traversal per task (period 360 deg), so a code that
turns the shape by a full circle draws a line, not a saw-tooth. The panel of the factor
a code controls (``task_space``: largest normalised change) is tinted. With the
orientation ring traversed as one unit, a last row draws it against the angle round the
ring (0-360 deg, the loop closed).
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from dvae_jax import plots, task_space

_LABELS = (
    "shape (index)",
    "scale (%)",
    "orientation (deg)",
    "pos_x (mm)",
    "pos_y (mm)",
)
_TASK_COLOR = "0.6"
_MEDIAN_COLOR = "tab:blue"
_CONTROLLED_FACE = "#fff3d6"


def _display(curves):
    """[S, N, K] physical -> [S, N, K] drawn values: scale in %, orientation unwrapped."""
    out = np.array(curves, dtype=np.float64)
    out[..., task_space.K_SCALE] *= 100.0
    out[..., task_space.K_ORIENT] = np.unwrap(out[..., task_space.K_ORIENT], period=360.0, axis=0)
    return out


def _ring_row(ring):
    """The ring's row: (x [S_r + 1] deg, curves [S_r + 1, N, K] closed, controls, label)."""
    curves = np.asarray(ring["curves"])
    steps = curves.shape[0]
    x = 360.0 * np.arange(steps + 1) / steps
    closed = np.concatenate([curves, curves[:1]], axis=0)
    i, j = (int(v) for v in ring["pair"])
    c = int(ring["controls"])
    label = f"ring z{i}, z{j}\n{_controls_text(c, ring['purity'])}"
    return x, closed, c, label, "angle round the ring (deg)"


def _controls_text(controls: int, purity) -> str:
    """ "→ <factor> (purity p)" of a row's label ("nothing" for -1)."""
    what = task_space.factor_name(controls) or "nothing"
    return f"→ {what} (purity {float(purity):.2f})"


def task_traversal_figure(
    curves,
    values,
    active,
    kl,
    controls,
    purity,
    *,
    ring=None,
    shape_names=None,
    max_tasks: int = 16,
    title: str = "",
) -> Figure:
    """The figure of one model.

    Args:
      curves: [L, S, N, K] estimated factors (``task_space`` curves: shape index, scale,
        deg, mm, mm); values: [S] code values; active: [L] bool; kl: [L] nats;
      controls: [L] int factor index (-1 none); purity: [L] in [0, 1].
      ring: optional dict of the orientation ring (``task_space``'s ring outputs of one
        model): ``curves`` [S_r, N, K], ``pair`` [2], ``controls``, ``purity``, ``valid``;
        drawn as a last row against the angle round the ring when valid.
      shape_names: optional S names for the shape axis ticks.
      max_tasks: thin lines drawn per panel (the median uses every task).
    """
    curves, values = np.asarray(curves), np.asarray(values, np.float64)
    rows = []
    for l in np.flatnonzero(np.asarray(active)):
        c = int(controls[l])
        label = f"z{l}  KL {float(kl[l]):.2g}\n{_controls_text(c, purity[l])}"
        rows.append((values, curves[l], c, label, "code value"))
    if ring is not None and bool(ring["valid"]):
        rows.append(_ring_row(ring))
    num_factors = curves.shape[-1]
    # Fixed margins (constrained layout took a third of this figure's time): room on the
    # left for the two-line row labels, between panels for each panel's own y ticks.
    fig, axes = plots.new_figure(
        max(len(rows), 1),
        num_factors,
        panel_inches=2.2,
        margins=(0.85, 0.1, 0.45, 0.55),
        spacing=(0.25, 0.22),
    )
    if not rows:
        for ax in axes[0]:
            ax.set_axis_off()
        axes[0, 0].text(0.0, 0.5, "no active code", transform=axes[0, 0].transAxes)
    for r, (x, row_curves, c, label, x_label) in enumerate(rows):
        drawn = _display(row_curves)
        for k in range(num_factors):
            ax = axes[r, k]
            ax.plot(x, drawn[:, :max_tasks, k], color=_TASK_COLOR, lw=0.6, alpha=0.7)
            ax.plot(x, np.median(drawn[:, :, k], axis=1), color=_MEDIAN_COLOR, lw=1.8)
            if c == k:
                ax.set_facecolor(_CONTROLLED_FACE)
            # At most ~4 ticks an axis: matplotlib builds each tick as four artists, and
            # with its default ~7 building them was ~40 % of this figure's time (a profile).
            ax.xaxis.set_major_locator(MaxNLocator(nbins=4))
            if k == task_space.K_SHAPE and shape_names is not None:
                ax.set_yticks(range(len(shape_names)), shape_names, fontsize=6)
                ax.set_ylim(-0.5, len(shape_names) - 0.5)
            else:
                ax.yaxis.set_major_locator(MaxNLocator(nbins=4))
            ax.grid(True, lw=0.3, alpha=0.5)
            ax.tick_params(labelsize=6)
            if r == 0:
                ax.set_title(_LABELS[k], fontsize=8)
            if r == len(rows) - 1 or x_label != rows[r + 1][4]:
                ax.set_xlabel(x_label, fontsize=7)
        axes[r, 0].set_ylabel(label, fontsize=7)
    top = 1.0 - 0.1 / fig.get_figheight()  # 0.1 in below the edge, above the column titles
    fig.suptitle(f"Traversals read back in task space {title}".strip(), fontsize=9, y=top)
    return fig


def write_task_traversal_figures(result, values, out_dir, tags, titles=None, shape_names=None):
    """One PNG per model from ``task_space.task_traversal_all_models`` output.

    Args:
      result: dict of [M, ...] arrays (host or device); values: [S] code values.
      out_dir: folder; tags: M file tags (``fig_task_traversal_<tag>.png``).
      titles: optional M titles (e.g. "(beta 5, seed 0)").

    Returns:
      the written paths.
    """
    written = []
    for m, tag in enumerate(tags):
        fig = task_traversal_figure(
            np.asarray(result["curves"][m]),
            values,
            np.asarray(result["active"][m]),
            np.asarray(result["kl"][m]),
            np.asarray(result["controls"][m]),
            np.asarray(result["purity"][m]),
            ring=_ring_of(result, m),
            shape_names=shape_names,
            title="" if titles is None else titles[m],
        )
        path = os.path.join(out_dir, f"fig_task_traversal_{tag}.png")
        written.append(plots.save_figure(fig, path))
    return written


def _ring_of(result, m):
    """Model m's ring dict for ``task_traversal_figure`` (None without ring outputs)."""
    if "ring_curves" not in result:
        return None
    return {
        "curves": np.asarray(result["ring_curves"][m]),
        "pair": np.asarray(result["ring_pair"][m]),
        "controls": int(np.asarray(result["ring_controls"][m])[-1]),
        "purity": float(np.asarray(result["ring_purity"][m])[-1]),
        "valid": bool(np.asarray(result["ring_valid"][m])),
    }
