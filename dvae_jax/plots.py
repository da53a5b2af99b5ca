"""Figures, drawn with matplotlib's object API (Agg canvas, no pyplot state).

Figures are made with ``matplotlib.figure.Figure`` and written with ``save_figure``, so
nothing is registered with pyplot and nothing leaks between calls or threads.
"""

from __future__ import annotations

import os

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

# Path, reference and start styles shared by every canvas figure (and Fig. 8's rows).
PATH_COLOR = "tab:blue"
REFERENCE_COLOR = "0.55"
START_COLOR = "tab:red"
START_ARROW = {"arrowstyle": "-|>", "color": START_COLOR, "lw": 1.2, "mutation_scale": 12}


def colours(values) -> dict:
    """One viridis colour per distinct value (sorted), e.g. per β."""
    import matplotlib

    uniq = sorted({float(b) for b in values})
    cmap = matplotlib.colormaps["viridis"]
    return {b: cmap(i / max(1, len(uniq) - 1) * 0.85) for i, b in enumerate(uniq)}


def seed_std(v) -> float:
    """Std over seeds as in report.by_beta: ddof = 1, 0 for a single seed; NaNs ignored."""
    v = np.asarray(v, np.float64)
    v = v[np.isfinite(v)]
    return float(np.std(v, ddof=1)) if len(v) > 1 else 0.0


def new_figure(
    rows: int,
    cols: int,
    panel_inches: float = 2.6,
    margins=None,
    spacing=(0.15, 0.08),
    panel_width: float | None = None,
    **subplot_kw,
):
    """A Figure with a [rows, cols] grid of axes (always a 2-D array of Axes).

    panel_inches: each panel's height, and its width unless ``panel_width`` (inches) is
    given (e.g. Fig. 8's rows, each a strip of canvases).

    margins: None lays the figure out with matplotlib's constrained layout (which sizes
    every label, seconds for a grid of ~100 panels); or (left, right, bottom, top) in
    inches around the grid of panels, drawn several times faster. spacing: (wspace,
    hspace) between panels, as fractions of a panel (with margins only): the default
    sets them close together, for grids whose inner panels have no tick labels.
    """
    size = ((panel_width or panel_inches) * cols, panel_inches * rows)
    if margins is None:
        fig = Figure(figsize=size, layout="constrained")
    else:
        left, right, bottom, top = margins
        width, height = size[0] + left + right, size[1] + bottom + top
        fig = Figure(figsize=(width, height))
        fig.subplots_adjust(
            left=left / width,
            right=1 - right / width,
            bottom=bottom / height,
            top=1 - top / height,
            wspace=spacing[0],
            hspace=spacing[1],
        )
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False, **subplot_kw)
    return fig, axes


def save_figure(fig: Figure, path: str, dpi: int = 120) -> str:
    """Writes ``fig`` as PNG (creating the folder) and returns the path."""
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


def draw_canvas_paths(
    ax,
    paths,
    *,
    half_width: float = 100.0,
    reference=None,
    mark_start: bool = True,
    title: str | None = None,
    labels=None,
    color: str | None = None,
    axis_labels: bool = True,
):
    """Draws pen paths on the square drawing canvas.

    Args:
      ax: a matplotlib Axes.
      paths: [N, T, 2] or [T, 2] paths in canvas units (e.g. ``data.robot_to_canvas`` of
        FK positions).
      half_width: the canvas is drawn as the square +-half_width, canvas units.
      reference: optional [N, T, 2] / [T, 2] commanded paths, drawn dashed underneath
        (for reconstructions).
      mark_start: mark point 0 and an arrow along the first segment (the direction).
      title: axes title.
      labels: optional N legend labels.
      color: one colour for every path (default: blue for one path, a colour cycle else).
      axis_labels: label x and y with units.
    """
    paths = np.asarray(paths, dtype=np.float64)
    paths = paths[None] if paths.ndim == 2 else paths
    if reference is not None:
        ref = np.asarray(reference, dtype=np.float64)
        ref = ref[None] if ref.ndim == 2 else ref
        for r in ref:
            ax.plot(r[:, 0], r[:, 1], ls="--", lw=1.0, color=REFERENCE_COLOR, zorder=1)
    for n, p in enumerate(paths):
        c = color or (PATH_COLOR if len(paths) == 1 else f"C{n % 10}")
        label = None if labels is None else labels[n]
        ax.plot(p[:, 0], p[:, 1], lw=1.4, color=c, label=label, zorder=2)
        if mark_start:
            ax.plot(p[0, 0], p[0, 1], "o", ms=4, color=START_COLOR, zorder=3)
            # matplotlib cannot draw an arrow from or to NaN (a non-finite decoding)
            if len(p) > 1 and np.isfinite(p[[0, max(1, len(p) // 12)]]).all():
                ax.annotate(
                    "",
                    xy=p[max(1, len(p) // 12)],
                    xytext=p[0],
                    arrowprops=dict(START_ARROW),
                    zorder=3,
                )
    h = float(half_width)
    ax.plot([-h, h, h, -h, -h], [-h, -h, h, h, -h], color="0.3", lw=0.8, zorder=0)
    ax.set_xlim(-1.05 * h, 1.05 * h)
    ax.set_ylim(-1.05 * h, 1.05 * h)
    ax.set_aspect("equal")
    ax.grid(True, lw=0.3, alpha=0.5)
    if axis_labels:
        ax.set_xlabel("x (canvas units)")
        ax.set_ylabel("y (canvas units)")
    if title:
        ax.set_title(title, fontsize=8)
    if labels is not None:
        ax.legend(fontsize=6, loc="upper right")
    return ax


def canvas_grid_figure(
    paths,
    titles=None,
    *,
    half_width: float = 100.0,
    reference=None,
    row_labels=None,
    suptitle: str | None = None,
) -> Figure:
    """A grid of canvases, one path each (paper Fig. 3 / Fig. 7 layout).

    Args:
      paths: [R, C, T, 2] canvas paths.
      titles: optional [R][C] panel titles.
      reference: optional [R, C, T, 2] commanded paths, drawn dashed.
      row_labels: optional R labels prefixed to the y axis label of the first column.
    """
    paths = np.asarray(paths)
    rows, cols = paths.shape[:2]
    fig, axes = new_figure(rows, cols)
    for r in range(rows):
        for c in range(cols):
            ax = axes[r, c]
            draw_canvas_paths(
                ax,
                paths[r, c],
                half_width=half_width,
                reference=None if reference is None else reference[r][c],
                title=None if titles is None else titles[r][c],
                axis_labels=False,
            )
            if r == rows - 1:
                ax.set_xlabel("x (canvas units)")
            if c == 0:
                prefix = "" if row_labels is None else f"{row_labels[r]}\n"
                ax.set_ylabel(f"{prefix}y (canvas units)")
    if suptitle:
        fig.suptitle(suptitle)
    return fig


def replay_paths_figure(ref_tip, tip, labels, max_error, path, magnify: float = 10.0) -> None:
    """Commanded vs executed pen paths in the x-y plane, one panel per task, in mm.

    Sub-millimetre errors vanish at the scale of a 50 mm shape, so each panel also draws
    the executed path with its error magnified: ``ref + magnify * (tip - ref)``.

    Args:
      ref_tip: [N, T, 3] commanded pen tip (FK of the commanded waypoints), m.
      tip: [N, T, 3] executed pen tip at the waypoint times, m.
      labels: N panel titles (e.g. shape names).
      max_error: [N] worst waypoint error per task, m (shown in the title).
      path: output PNG.
    """
    n = len(labels)
    cols = min(n, 6)
    rows = -(-n // cols)
    fig = Figure(figsize=(2.6 * cols, 2.6 * rows))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    for i, ax in enumerate(axes.flat):
        if i >= n:
            ax.axis("off")
            continue
        ax.plot(
            1e3 * ref_tip[i, :, 0],
            1e3 * ref_tip[i, :, 1],
            "-",
            c="tab:green",
            lw=2.5,
            alpha=0.5,
            label="commanded",
        )
        ax.plot(
            1e3 * tip[i, :, 0],
            1e3 * tip[i, :, 1],
            ".-",
            c="tab:red",
            lw=0.8,
            ms=2,
            label="executed (MJX)",
        )
        big = 1e3 * (ref_tip[i] + magnify * (tip[i] - ref_tip[i]))
        ax.plot(
            big[:, 0], big[:, 1], "--", c="tab:blue", lw=0.7, label=f"executed, error x{magnify:g}"
        )
        ax.set_title(f"{labels[i]}: max {1e3 * max_error[i]:.2f} mm", fontsize=9)
        ax.set_aspect("equal", adjustable="datalim")
        ax.tick_params(labelsize=7)
        ax.set_xlabel("x (mm)", fontsize=8)
        ax.set_ylabel("y (mm)", fontsize=8)
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    save_figure(fig, str(path))


def dataset_samples_figure(idx, drawn, commanded, values, shapes, half_width: float) -> Figure:
    """Paper Fig. 3: sample tasks on the canvas, one row per shape.

    Solid: FK of the stored (normalised) joints; dashed: the commanded canvas path.

    Args:
      idx: [P] task indices, P = len(shapes) x per_shape, shape by shape
        (``dataset_io.sample_tasks``).
      drawn, commanded: [P, T, 2] canvas paths. values: [P, K] factor values (shape index,
        scale, orientation deg, pos_x, pos_y). shapes: the row labels.
      half_width: the canvas half width (canvas units).
    """
    num_shapes = len(shapes)
    per_shape = len(idx) // num_shapes
    titles = [
        f"s={v[1]:g} θ={v[2]:g}° pos=({v[3]:.0f}, {v[4]:.0f})\nidx {i}"
        for v, i in zip(values, idx, strict=True)
    ]
    shape_ = (num_shapes, per_shape)
    return canvas_grid_figure(
        drawn.reshape(*shape_, *drawn.shape[1:]),
        [titles[r * per_shape : (r + 1) * per_shape] for r in range(shape_[0])],
        half_width=half_width,
        reference=commanded.reshape(*shape_, *commanded.shape[1:]),
        row_labels=list(shapes),
        suptitle="Sample tasks (solid: FK of stored joints, dashed: commanded; dot: start)",
    )
