"""The paper's Figures 5-9 as PNG files in ``workdir/figures/``.

* Fig. 5 ``fig5_tradeoff.png``: Rec_loss against MIG, one point per model coloured by β
  (or the objective's swept hyperparameter), the per-value mean with its seed spread
  (± std) as error bars.
* Fig. 6 ``fig6_training.png``: training MSE (or the reconstruction term), KL and MIG
  over epochs, from ``metrics.jsonl``, per β (or swept value), mean over seeds.
* Fig. 7 ``fig7_reconstructions_<model>.png``: test tasks per shape on the canvas, the
  original dashed and the decoded mean solid, each panel around the task's position.
* Fig. 8 ``fig8_traversals_<model>.png``: one row per code, columns sweep that code over
  ``config.eval.traversal_range`` with the others at the μ of the reference task
  (``eval.traversal_factors``, fractions of each axis, ``factor_grid.reference_classes``:
  the same task on any grid); codes with mean KL below ``eval.inactive_kl`` are grey.
* Fig. 9 ``fig9_xy_<model>.png``: x(t) and y(t) of the commanded path, the decoded mean
  and the spread of the n decodings, one task per shape, with AT and RT.

The drawing functions take plain arrays (so tests need no model); ``write_figures``
computes those arrays from an ``evaluate.EvalContext``. Matplotlib's object API with the
Agg canvas (``plots.new_figure``), no pyplot state.
"""

from __future__ import annotations

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
from absl import logging
from matplotlib.patches import Rectangle

from dvae_jax import data, decoding, factor_grid, log, model_grid, plots

# Fig. 8: panel centres 2.4 half-widths apart along a code's row (0.4 h between canvases);
# an active code's paths mark their first point.
_PITCH = 2.4
_START_MARK = {"marker": "o", "markevery": [0], "ms": 4, "mfc": plots.START_COLOR,
               "mec": plots.START_COLOR}  # fmt: skip


def _seed_note(models) -> str:
    """What Fig. 5's diamonds are: a mean ± std only where some value has several seeds."""
    counts = {}
    for m in models:
        v = model_grid.sweep_of(m)[1]
        counts[v] = counts.get(v, 0) + 1
    if max(counts.values()) > 1:
        return "(diamonds: mean ± std over seeds)"
    return "(one seed per value: diamonds are that model, no spread over seeds)"


def fig5_tradeoff(models, path: str, objective: str = "beta_vae") -> str:
    """Rec_loss vs MIG: models = report entries with (sweep,) beta, seed, rec_loss, mig.

    One colour per value of the swept hyperparameter (β, or the objective's own).
    """
    fig, axes = plots.new_figure(1, 1, panel_inches=5.0)
    ax = axes[0, 0]
    name = model_grid.sweep_of(models[0])[0]
    symbol = model_grid.symbols().get(name, name)
    colours = plots.colours([model_grid.sweep_of(m)[1] for m in models])
    mig = np.asarray([m.get("mig", math.nan) for m in models], np.float64)
    use_mig = bool(np.isfinite(mig).any())
    for value, colour in colours.items():
        group = [m for m in models if model_grid.sweep_of(m)[1] == value]
        x = np.asarray([m["mig"] if use_mig else value for m in group], np.float64)
        y = np.asarray([m["rec_loss"] for m in group], np.float64)
        label = model_grid.sweep_label(name, value, objective)
        ax.scatter(
            x,
            y,
            color=colour,
            s=22,
            alpha=0.7,
            label=f"{label}, {len(group)} seed{'s' if len(group) > 1 else ''}",
        )
        ax.errorbar(
            np.nanmean(x),
            np.mean(y),
            xerr=plots.seed_std(x),
            yerr=plots.seed_std(y),
            fmt="D",
            color=colour,
            ms=8,
            mec="k",
            capsize=3,
        )
    ax.set_xlabel("MIG (higher = more disentangled)" if use_mig else f"{symbol} (MIG not computed)")
    ax.set_ylabel("Rec_loss: MSE of the decoded mean (normalised joints)")
    if not use_mig:
        ax.set_xscale("log")
    rec = np.asarray([m["rec_loss"] for m in models])
    if rec.min() > 0 and rec.max() / rec.min() > 10:
        ax.set_yscale("log")
    else:
        ax.ticklabel_format(axis="y", useOffset=False)
    ax.set_title(f"{symbol} trade-off: reconstruction vs disentanglement\n{_seed_note(models)}")
    ax.grid(True, lw=0.3, alpha=0.5)
    ax.legend(fontsize=8)
    return plots.save_figure(fig, path)


def training_curves(rows, field: str) -> dict:
    """Per swept value (β or the objective's own): (epochs [S], values [S]), the mean
    over seeds of ``field`` at each step."""
    acc: dict[float, dict[int, list]] = {}
    for r in rows:
        v = r.get(field)
        if v is None or not math.isfinite(float(v)):
            continue
        acc.setdefault(model_grid.sweep_of(r)[1], {}).setdefault(int(r["step"]), []).append(
            (float(r.get("epoch", r["step"])), float(v))
        )
    out = {}
    for value, steps in sorted(acc.items()):
        keys = sorted(steps)
        out[value] = (
            np.asarray([np.mean([e for e, _ in steps[k]]) for k in keys]),
            np.asarray([np.mean([v for _, v in steps[k]]) for k in keys]),
        )
    return out


def fig6_training(rows, path: str, objective: str = "beta_vae") -> str:
    """Reconstruction term, KL and MIG over epochs (per swept value, mean over seeds)."""
    fig, axes = plots.new_figure(1, 3, panel_inches=3.6)
    name = model_grid.sweep_of(rows[0])[0] if rows else "beta"
    colours = plots.colours([model_grid.sweep_of(r)[1] for r in rows])
    # The batch MSE in normalised joint units (the paper's Rec_loss) where it is logged,
    # else the reconstruction term of the loss, whose scale depends on rec_sigma.
    rec = "mse" if any("mse" in r for r in rows) else "rec"
    panels = (
        (rec, "training MSE (normalised joints)" if rec == "mse" else "reconstruction term", True),
        ("kl", "KL(q(z|x) ‖ N(0, I)) (nats)", True),
        ("mig", "MIG", False),
    )
    for ax, (field, ylabel, log_y) in zip(axes[0], panels, strict=True):
        curves = training_curves(rows, field)
        for key, (epoch, value) in curves.items():
            ax.plot(
                epoch,
                value,
                "-o" if len(epoch) < 30 else "-",
                ms=3,
                color=colours[key],
                label=model_grid.sweep_label(name, key, objective),
            )
        if not curves:
            ax.text(0.5, 0.5, f"no '{field}' in metrics.jsonl", ha="center", transform=ax.transAxes)
        elif log_y and all(np.all(v > 0) for _, v in curves.values()):
            ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_ylabel(ylabel)
        ax.grid(True, lw=0.3, alpha=0.5)
        if curves:
            ax.legend(fontsize=7)
    seeds = {(model_grid.sweep_of(r)[1], r.get("seed")) for r in rows}
    several = len(seeds) > len({v for v, _ in seeds})
    fig.suptitle("Training curves" + (" (mean over seeds)" if several else " (one seed per value)"))
    return plots.save_figure(fig, path)


def fig7_reconstructions(
    originals,
    decoded,
    row_labels,
    half_width,
    path,
    title="",
    zoom: float | None = 40.0,
    mm_per_unit: float = 2.0,
    positions=None,
) -> str:
    """Grid of canvases: originals and decoded [R][C] lists of [T, 2] canvas units.

    Rows may be short (a shape with fewer test tasks). ``positions`` [R][C] (x, y): each
    task's position factor (canvas units, the centre its shape is drawn around); None
    takes the centre of each original's bounding box. ``zoom``: each panel shows ± zoom
    canvas units around that point (None: the whole canvas), so the reconstruction error
    is visible at a glance; the title gives the task's position.
    """
    rows, cols = len(originals), max(1, max(len(r) for r in originals))
    # Fixed margins (room for the two-line suptitle and the row labels; each panel has its
    # own zoom, so its own ticks): constrained layout was ~40 % of this figure's time.
    fig, axes = plots.new_figure(
        rows, cols, panel_inches=2.4, margins=(0.85, 0.1, 0.45, 0.75), spacing=(0.3, 0.3)
    )
    for r in range(rows):
        for c in range(cols):
            ax = axes[r, c]
            if c >= len(originals[r]):
                ax.set_axis_off()
                continue
            orig = np.asarray(originals[r][c])
            plots.draw_canvas_paths(
                ax, decoded[r][c], reference=orig, half_width=half_width, axis_labels=False
            )
            if positions is not None:
                centre, what = np.asarray(positions[r][c], np.float64), "position"
            else:
                centre, what = 0.5 * (orig.min(axis=0) + orig.max(axis=0)), "box centre"
            if zoom is not None:
                ax.set_xlim(centre[0] - zoom, centre[0] + zoom)
                ax.set_ylim(centre[1] - zoom, centre[1] + zoom)
            ax.set_title(f"{what} ({centre[0]:.0f}, {centre[1]:.0f})", fontsize=7)
            if r == rows - 1:
                ax.set_xlabel("x (canvas units)")
            if c == 0:
                ax.set_ylabel(f"{row_labels[r]}\ny (canvas units)")
    view = "whole canvas" if zoom is None else f"±{zoom:g} units around each task"
    fig.suptitle(
        f"Reconstructions {title}; 1 canvas unit = {mm_per_unit:g} mm, {view}\n"
        "dashed grey: original, blue: decoded mean (z = μ), red: start",
        fontsize=9,
    )
    return plots.save_figure(fig, path)


def fig8_traversals(
    paths, values, kl, inactive_kl, reference, half_width, path, title="", reference_label=""
) -> str:
    """Latent traversals: paths [L, S, T, 2] canvas units, values [S], kl [L] nats;
    ``reference_label`` names the reference task (e.g. its factor values).

    One axes per code: its S canvases side by side, panel s shifted by s * ``_PITCH`` * h
    along x (h = half_width), each panel's path and reference clipped to the panel's box,
    the row's canvas squares and grid one line each. Drawn as L x S axes it took ~3x as
    long (most of it axes and ticks).
    """
    paths = np.asarray(paths, np.float64)
    num_codes, steps = paths.shape[:2]
    h = float(half_width)
    shifts = _PITCH * h * np.arange(steps)  # [S] x offset of each panel
    span = (-1.05 * h, shifts[-1] + 1.05 * h)
    panel = 1.2  # inches per canvas panel (2.1 h)
    fig, axes = plots.new_figure(
        num_codes,
        1,
        panel_inches=panel,
        panel_width=panel * (span[1] - span[0]) / (2.1 * h),
        margins=(0.8, 0.1, 0.35, 0.8),
        spacing=(0.0, 0.12),
    )
    ticks = np.array([-h / 2, 0.0, h / 2])
    offset = np.stack([shifts, np.zeros(steps)], -1)[:, None, :]  # [S, 1, 2]
    square = np.array([[-h, -h], [h, -h], [h, h], [-h, h], [-h, -h]])
    squares = _one_line(square + offset)
    refs = np.asarray(reference, np.float64) + offset  # [S, T, 2]
    grid_x, grid_y = _panel_grid(shifts, h, ticks)
    lead = max(1, paths.shape[2] // 12)  # the start arrow points along waypoints 0 -> lead
    for l in range(num_codes):
        ax, active = axes[l, 0], kl[l] >= inactive_kl
        row = paths[l] + offset  # [S, T, 2], each panel in its place
        ax.plot(grid_x, grid_y, color="0.69", lw=0.3, alpha=0.5, zorder=0)
        ax.plot(*squares.T, color="0.3", lw=0.8, zorder=0)
        colour = plots.PATH_COLOR if active else "0.6"
        for s, x0 in enumerate(shifts):
            # Clipped to its own panel's box, as an axes of its own would: a path that
            # leaves the canvas must not show in the gap or the next panel.
            box = Rectangle((x0 - 1.05 * h, -1.05 * h), 2.1 * h, 2.1 * h, transform=ax.transData)
            (ref,) = ax.plot(*refs[s].T, ls="--", lw=1.0, color=plots.REFERENCE_COLOR, zorder=1)
            marks = _START_MARK if active else {}
            (line,) = ax.plot(*row[s].T, lw=1.4, color=colour, zorder=2, **marks)
            ref.set_clip_path(box)
            line.set_clip_path(box)
            ends = row[s, [0, lead]]
            inside = (np.abs(ends - [x0, 0.0]) <= 1.05 * h).all()  # False for NaN too
            if active and paths.shape[2] > 1 and inside:
                arrow = dict(plots.START_ARROW)
                ax.annotate("", xy=ends[1], xytext=ends[0], arrowprops=arrow, zorder=3)
        ax.set_xlim(*span)
        ax.set_ylim(-1.05 * h, 1.05 * h)
        ax.set_aspect("equal")
        ax.set_frame_on(False)
        ax.set_yticks(ticks)
        if l == num_codes - 1:
            ax.set_xticks(
                (shifts[:, None] + ticks).ravel(),
                [f"{t:g}".replace("-", "\N{MINUS SIGN}") for t in ticks] * steps,
            )
        else:
            ax.set_xticks([])
        ax.tick_params(labelsize=5)
        if l == 0:
            for s in range(steps):
                label = f"z = {values[s]:+.2g}"
                ax.text(shifts[s], 1.08 * h, label, ha="center", va="bottom", fontsize=7)
        state = "" if active else "\ninactive"
        ax.set_ylabel(f"z{l}  KL {kl[l]:.2g}{state}", fontsize=7, color="k" if active else "0.5")
    fig.suptitle(
        f"Latent traversals {title}\nrow l: z_l swept, other codes at the reference task's μ"
        f" (dashed{'; ' + reference_label if reference_label else ''}); grey: mean KL"
        f" < {inactive_kl:g} nats",
        fontsize=8,
    )
    return plots.save_figure(fig, path, dpi=100)


def _one_line(panels):
    """[S, T, 2] panels -> [S * (T + 1), 2]: one line, a NaN row between panels
    (matplotlib breaks a line at NaN), so a row of S panels is one artist."""
    panels = np.asarray(panels, np.float64)
    out = np.full((panels.shape[0], panels.shape[1] + 1, 2), np.nan)
    out[:, :-1] = panels
    return out.reshape(-1, 2)


def _panel_grid(shifts, h, ticks):
    """Grid lines at ``ticks`` inside each panel (±1.05 h), as one NaN-separated line."""
    segments = []
    for x0 in shifts:
        for t in ticks:
            segments.append([(x0 - 1.05 * h, t), (x0 + 1.05 * h, t)])  # horizontal
            segments.append([(x0 + t, -1.05 * h), (x0 + t, 1.05 * h)])  # vertical
    return _one_line(segments).T


def fig9_xy(commanded, samples, mean, accuracy, repeatability, labels, path, title="") -> str:
    """x(t), y(t) in mm: commanded [B, T, 2], samples [B, n, T, 2], mean [B, T, 2] (m);
    accuracy, repeatability [B] m."""
    commanded, samples, mean = (np.asarray(a) * 1e3 for a in (commanded, samples, mean))
    b, t = commanded.shape[:2]
    # Fixed margins, with room between panels for every panel's own labels.
    fig, axes = plots.new_figure(
        b, 2, panel_inches=3.0, margins=(0.8, 0.15, 0.5, 0.65), spacing=(0.3, 0.35)
    )
    k = np.arange(t)
    for i in range(b):
        for j, axis in enumerate(("x", "y")):
            ax = axes[i, j]
            lo, hi = samples[i, :, :, j].min(0), samples[i, :, :, j].max(0)
            ax.fill_between(
                k,
                lo,
                hi,
                color="tab:blue",
                alpha=0.2,
                lw=0,
                label=f"{samples.shape[1]} decodings (min-max)",
            )
            for s in samples[i, : min(10, samples.shape[1]), :, j]:
                ax.plot(k, s, color="tab:blue", lw=0.4, alpha=0.4)
            ax.plot(k, commanded[i, :, j], "k--", lw=1.2, label="input (commanded)")
            ax.plot(k, mean[i, :, j], color="tab:orange", lw=1.4, label="decoded mean")
            ax.set_xlabel("waypoint (time step)")
            ax.set_ylabel(f"{axis} (mm, robot base frame)")
            ax.grid(True, lw=0.3, alpha=0.5)
            if j == 0:
                ax.set_title(
                    f"{labels[i]}: AT = {accuracy[i] * 1e3:.2f} mm, "
                    f"RT = {repeatability[i] * 1e3:.2f} mm",
                    fontsize=8,
                )
            if i == 0 and j == 1:
                ax.legend(fontsize=6)
    fig.suptitle(f"Pen-tip x and y over time {title}", y=1.0 - 0.1 / fig.get_figheight())
    return plots.save_figure(fig, path)


def _per_shape(iso_idx, factors, num_shapes, per_shape):
    """ISO-subset positions of the first ``per_shape`` tasks of each shape: [S] lists."""
    shape_of = np.asarray(factors)[np.asarray(iso_idx), 0]
    return [list(np.flatnonzero(shape_of == s)[:per_shape]) for s in range(num_shapes)]


def figure_arrays_fn(ctx, cfg_data, n: int):
    """A jitted function computing everything Figures 7-9 draw for one model.

    The function maps (stacked params, model position m, joints [N, T, J], rows7 [B7], ref_row,
    rows9 [B9], values [S], key) to a dict: ``orig7``, ``dec7`` [B7, T, 2], ``trav``
    [L, S, T, 2] and ``ref8`` [T, 2] in canvas units; ``cmd9``, ``mean9`` [B9, T, 2] and
    ``samples9`` [B9, n, T, 2] pen-tip x, y in m. rows7/rows9 are dataset rows of the
    Fig. 7 / Fig. 9 tasks, ref_row the Fig. 8 reference, key the ISO noise key.
    """

    def canvas(x):
        return data.robot_to_canvas(data.joints_to_paths(x, ctx.robot), cfg_data)

    def xy(x):
        return data.joints_to_paths(x, ctx.robot)[..., :2]

    def arrays(params, m, joints, rows7, ref_row, rows9, values, key):
        p = jax.tree.map(lambda a: a[m], params)  # inside the jit: no per-leaf compiles
        x7, x9, x_ref = joints[rows7], joints[rows9], joints[ref_row][None]
        b7, b9 = x7.shape[0], x9.shape[0]
        # One encoder and one decoder pass over every row the figures need: each pass is
        # its own convolution graph for XLA; four of each took 1.5x as long to compile
        # (quick.py on a 2-core CPU: 3.7 s against 2.4 s).
        mu, logvar = ctx.encode_fn(p, jnp.concatenate([x_ref, x7, x9]))
        mu7, mu9 = mu[1 : 1 + b7], mu[1 + b7 :]  # rows after the reference task's
        trav_z = decoding.traversal_codes(mu[0], values.astype(mu.dtype))  # [L, S, L]
        keys9 = decoding.task_keys(key, rows9)
        z9 = decoding.sample_codes(mu9, logvar[1 + b7 :], keys9, n)  # [B9, n, L]
        z = jnp.concatenate(
            [trav_z.reshape(-1, mu.shape[-1]), mu7, mu9, z9.reshape(-1, mu.shape[-1])]
        )
        dec = ctx.decode_fn(p, z)  # rows in z's order: traversals, μ7, μ9, samples of x9
        t7 = trav_z.shape[0] * trav_z.shape[1]  # the first row after the traversals
        t9 = t7 + b7
        return {
            "orig7": canvas(x7),
            "dec7": canvas(dec[t7:t9]),
            "trav": canvas(dec[:t7].reshape(*trav_z.shape[:2], *x7.shape[1:])),
            "ref8": canvas(x_ref)[0],
            "cmd9": xy(x9),
            "mean9": xy(dec[t9 : t9 + b9]),
            "samples9": xy(dec[t9 + b9 :].reshape(b9, n, *x9.shape[1:])),
        }

    return jax.jit(arrays)


def write_figures(config, workdir: str, report: dict, ctx) -> list[str]:
    """Figures 5-9 for the report's models into workdir/figures/; returns the paths."""
    ev, cfg_data = config.eval, config.data
    out_dir = os.path.join(workdir, "figures")
    half = float(cfg_data.canvas_half_width)
    models = report["models"]
    written = [fig5_tradeoff(models, os.path.join(out_dir, "fig5_tradeoff.png"), config.objective)]
    jsonl = os.path.join(workdir, "metrics.jsonl")
    if os.path.exists(jsonl):
        rows = log.read_metrics_jsonl(jsonl)
        written.append(
            fig6_training(rows, os.path.join(out_dir, "fig6_training.png"), config.objective)
        )
    else:
        logging.info("no %s: Fig. 6 skipped", jsonl)

    factors = np.asarray(ctx.dataset.factors)
    shape_names = tuple(cfg_data.shapes)
    groups = _per_shape(ctx.iso_idx, factors, len(shape_names), int(ev.figure_tasks_per_shape))
    rows7 = ctx.iso_idx[np.concatenate([np.asarray(g, np.int64) for g in groups])]
    splits = np.cumsum([len(g) for g in groups])[:-1]
    pos9 = np.asarray([g[0] for g in groups if g])
    rows9 = ctx.iso_idx[pos9]
    labels9 = [shape_names[int(factors[r, 0])] for r in rows9]
    sizes = factor_grid.factor_sizes(cfg_data)
    ref_classes = factor_grid.reference_classes(ev.traversal_factors, sizes)
    ref_row = int(np.ravel_multi_index(ref_classes, sizes))  # = factor_grid.factors_to_index
    ref_label = "reference: " + factor_grid.describe_task(ref_classes, cfg_data)
    pos7 = np.asarray(factor_grid.factor_values(factors[rows7], cfg_data))[:, 3:5]
    values = jnp.linspace(*(float(v) for v in ev.traversal_range), int(ev.traversal_steps))
    iso_key = jax.random.fold_in(ctx.key, 2)  # the decoding noise of evaluate_models
    arrays_fn = figure_arrays_fn(ctx, cfg_data, int(ev.num_decodings))

    for m in model_grid.figure_models(models, tuple(ev.figure_models)):
        entry = models[m]
        tag = model_grid.model_tag(entry)
        title = f"({model_grid.sweep_text(*model_grid.sweep_of(entry))}, seed {entry['seed']})"
        a = arrays_fn(ctx.params, m, ctx.dataset.joints, rows7, ref_row, rows9, values, iso_key)
        a = jax.device_get(a)
        orig, dec = np.split(a["orig7"], splits), np.split(a["dec7"], splits)
        path7 = os.path.join(out_dir, f"fig7_reconstructions_{tag}.png")
        mm = 1e3 / float(cfg_data.canvas_units_per_m)
        written.append(
            fig7_reconstructions(
                orig,
                dec,
                shape_names,
                half,
                path7,
                title,
                mm_per_unit=mm,
                positions=np.split(pos7, splits),
            )
        )
        kl = np.mean(ctx.iso["kl"][m], axis=0)
        path8 = os.path.join(out_dir, f"fig8_traversals_{tag}.png")
        written.append(
            fig8_traversals(
                a["trav"],
                np.asarray(values),
                kl,
                float(ev.inactive_kl),
                a["ref8"],
                half,
                path8,
                title,
                reference_label=ref_label,
            )
        )
        at, rt = ctx.iso["accuracy"][m][pos9], ctx.iso["repeatability"][m][pos9]
        path9 = os.path.join(out_dir, f"fig9_xy_{tag}.png")
        written.append(fig9_xy(a["cmd9"], a["samples9"], a["mean9"], at, rt, labels9, path9, title))
    return written
