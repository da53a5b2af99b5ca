"""Disentanglement in millimetres and degrees: latent traversals read back in task space.

For one model (``task_traversal``; ``task_traversal_all_models`` vmaps it over M):

1. from the encoder means μ [N, L] of N test tasks, code l is set to each of the S
   traversal values (``config.eval.traversal_range``, the others kept at μ), decoded
   (mean), FK'd onto the canvas and read back by ``task_estimator.estimate_task``:
   ``curves`` [L, S, N, K] in physical units (shape index, scale, deg, mm, mm);
2. per code l and factor k, the change along the traversal, averaged over the N tasks:
   the total variation ``Σ_s |f_{s+1} - f_s|`` (orientation: circular difference in
   (-180, 180]); shape: the number of steps whose shape class changes. Reported as
   ``change`` [L, K] in mm (pos_x, pos_y), % of the unit scale (scale 1.0 = 100 %),
   degrees, and for shape the rate of changes (changes / (S - 1));
3. normalised change ``C[l, k]`` = change / span of the factor's grid: 2 position_range
   (mm), max - min of the scales, 360 deg, and for shape num_shapes - 1 changes (1 = the
   traversal visits every shape once, in order). A code that sweeps a factor over its
   whole grid once has C = 1;
4. code l is *active* if its mean KL over the tasks is >= ``inactive_kl``, *moving* if
   ``Σ_k C[l, k] >= min_change``; it *controls* ``argmax_k C[l, k]`` (-1 if inactive or
   still); its *purity* is ``(max_k P[l, k] - 1/K) / (1 - 1/K)`` with
   ``P = C / Σ_k C`` (1: it moves exactly one factor; 0: every factor equally, or still);
5. the model's score = coverage x mean purity, coverage = fraction of factors controlled
   by some active code, the mean over active codes (0 without any). It is 1 exactly when
   every active code moves one factor only and every factor has such a code;
6. leakage of an active code: the change of the factors it does not control, in their
   units: ``leakage_mm`` = the norm of the (pos_x, pos_y) changes not controlled,
   ``leakage_deg`` (orientation), ``leakage_scale_pct``, ``leakage_shape_rate``; NaN
   where the code controls that factor or is inactive. Per model, their medians over the
   active codes (``median_leakage_mm``, ``median_leakage_deg``).

Total variation also counts estimation noise: an exact decoder gives 0 leakage to
rounding, a real one a floor from the wobble of the decoded paths.

**Read-back check** (always, in ``task_traversal_all_models``): the scores trust the
estimator's reading of decoded paths, which holds only if the model draws the tasks it
encodes. ``readback`` [K] compares the task read from each decoded mean decode(μ) with
the task's own (``readback_errors``: misread-shape fraction, RMS %, deg, mm), and
``readback_span`` divides it by the spans. A model whose reconstructions are misread (a
blend of outlines read as a smaller circle) shows it here before its scores mislead.

**The orientation ring as one unit** (``ring_pair`` given, e.g. the cyclic score's best
pair): a model that carries orientation in a ring of two codes cannot be read one code
at a time. Sweeping one code of the ring along a line crosses the ring's hole, where no
task lies and the decoder draws a shrunken blend: the trained models' ring codes then
"control" scale (scale falls and rises again) and orientation turns by at most 180 deg.
So, with the pair (i, j) standardised over the N tasks as the cyclic score does
(``u = (z - mean) / std``), each task's (u_i, u_j) is carried once round the circle
through it (its own radius, ``ring_steps`` angles from its own, the other codes at μ):
``ring_curves`` [S_r, N, K]; its change is the total variation round the closed loop
(a clean ring turns orientation by 360 deg: C = 1). ``ring_*`` repeats steps 4-6 with
the ring as one unit in place of its two codes (when both are active; else the ring is
left out and ``ring_score`` = ``score``): ``ring_score``, ``ring_coverage``,
``ring_mean_purity``, the ring's ``ring_change`` [K], ``ring_controls``,
``ring_purity`` and the medians of leakage over the units.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from dvae_jax import decoding, factor_grid, task_estimator
from dvae_jax import robot as robot_lib

K_SHAPE, K_SCALE, K_ORIENT, K_POS_X, K_POS_Y = range(5)
CHANGE_UNITS = ("changes/step", "%", "deg", "mm", "mm")


def traversal_codes(mu, values):
    """mu [N, L], values [S] -> z [L, S, N, L]: code l of block l set to each value."""
    num_codes = mu.shape[-1]
    z = jnp.broadcast_to(mu, (num_codes, values.shape[0], *mu.shape))
    eye = jnp.eye(num_codes, dtype=bool)[:, None, None, :]
    return jnp.where(eye, values.astype(mu.dtype)[None, :, None, None], z)


def traversal_curves(decode_fn, params, mu, values, data_cfg, robot):
    """Estimated factors along every code's traversal: -> [L, S, N, K] physical units.

    Args:
      decode_fn: (params, z [B, L]) -> normalised joints [B, T, J] (the decoded mean).
      mu: [N, L] encoder means; values: [S] code values.
      data_cfg: ``config.data`` or a TaskGrid; robot: a ``robot.Scara``.
    """
    grid = factor_grid.TaskGrid.from_config(data_cfg)
    z = traversal_codes(mu, values)
    joints = decode_fn(params, z.reshape(-1, z.shape[-1]))
    est = task_estimator.estimate_from_joints(joints, grid, robot)
    return task_estimator.physical_factors(est, grid).reshape(*z.shape[:3], -1)


def ring_codes(mu, pair, num_steps: int):
    """Each task carried once round the ring of codes ``pair`` (see the module docstring).

    Args:
      mu: [N, L] encoder means; pair: [2] int (i, j), may be traced; num_steps: S_r.

    Returns:
      z [S_r, N, L]: step 0 is μ itself; code i = mean_i + std_i ρ cos(a + 2π s / S_r),
      code j = mean_j + std_j ρ sin(...), with (ρ, a) the polar form of the task's
      standardised (u_i, u_j) (std over the N tasks, ddof 0; a constant code keeps
      std 1 and is only centred, as in ``metrics.cyclic.standardise``).
    """
    num_codes = mu.shape[-1]
    pick = jnp.stack([jax.nn.one_hot(pair[0], num_codes), jax.nn.one_hot(pair[1], num_codes)])
    pick = pick.astype(mu.dtype)  # [2, L]
    zij = mu @ pick.T  # [N, 2]
    centre = zij.mean(axis=0)
    std = jnp.sqrt(jnp.mean((zij - centre) ** 2, axis=0))
    std = jnp.where(std > 0, std, 1.0)
    u = (zij - centre) / std
    radius = jnp.sqrt((u * u).sum(axis=-1))
    angle = (
        jnp.arctan2(u[:, 1], u[:, 0])[None, :]
        + (2.0 * jnp.pi * jnp.arange(num_steps, dtype=mu.dtype) / num_steps)[:, None]
    )  # [S_r, N]
    ring = jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1) * radius[None, :, None]
    ring = centre + std * ring  # [S_r, N, 2]
    keep = 1.0 - pick.sum(axis=0)  # [L]: 0 on the pair's codes
    return mu[None] * keep + ring @ pick


def ring_curves(decode_fn, params, mu, pair, num_steps: int, data_cfg, robot):
    """Estimated factors once round the ring of ``pair``: -> [S_r, N, K] physical units."""
    grid = factor_grid.TaskGrid.from_config(data_cfg)
    z = ring_codes(mu, pair, num_steps)
    joints = decode_fn(params, z.reshape(-1, z.shape[-1]))
    est = task_estimator.estimate_from_joints(joints, grid, robot)
    return task_estimator.physical_factors(est, grid).reshape(*z.shape[:2], -1)


def readback_errors(read, truth):
    """How far the task read from the decoded means is from the task's own:
    [N, K] each (``physical_factors``) -> [K] in CHANGE_UNITS' scale: shape = the
    fraction of tasks read as another shape, scale = RMS in % of the unit scale,
    orientation = RMS circular difference in deg, pos_x / pos_y = RMS in mm."""
    d = read - truth
    d = d.at[:, K_ORIENT].set(jnp.mod(d[:, K_ORIENT] + 180.0, 360.0) - 180.0)
    d = d.at[:, K_SCALE].multiply(100.0)
    rms = jnp.sqrt((d * d).mean(axis=0))
    return rms.at[K_SHAPE].set((d[:, K_SHAPE] != 0).mean())


def factor_spans(data_cfg) -> np.ndarray:
    """[K] span of each factor's grid in the units of normalised change (see module)."""
    grid = factor_grid.TaskGrid.from_config(data_cfg)
    spans = np.array(
        [
            len(grid.shapes) - 1,
            100.0 * (max(grid.scales) - min(grid.scales)),
            360.0,
            2e3 * grid.position_range / grid.canvas_units_per_m,
            2e3 * grid.position_range / grid.canvas_units_per_m,
        ]
    )
    return np.where(spans > 0, spans, 1.0)  # a single-valued factor cannot be swept


def factor_changes(curves, closed: bool = False):
    """Total variation along S, mean over N: [L, S, N, K] -> (change [L, K] in
    CHANGE_UNITS, shape changes [L] as a count). ``closed``: the path is a loop, the
    step from the last value back to the first counts too (S steps, not S - 1)."""
    ends = jnp.concatenate([curves, curves[:, :1]], axis=1) if closed else curves
    d = jnp.diff(ends, axis=1)
    d = d.at[..., K_ORIENT].set(jnp.mod(d[..., K_ORIENT] + 180.0, 360.0) - 180.0)
    tv = jnp.abs(d).sum(axis=1).mean(axis=1)  # [L, K]
    shape_changes = (d[..., K_SHAPE] != 0).sum(axis=1).mean(axis=1)
    steps = max(d.shape[1], 1)
    change = tv.at[:, K_SHAPE].set(shape_changes / steps).at[:, K_SCALE].multiply(100.0)
    return change, shape_changes


def score_changes(change, shape_changes, active, spans, min_change: float):
    """Controls, purity, leakage and the model score from per-code changes.

    Args:
      change: [L, K] in CHANGE_UNITS; shape_changes: [L] count; active: [L] bool;
      spans: [K] (``factor_spans``); min_change: a code moves if Σ_k C >= this.
    """
    num_factors = change.shape[-1]
    normalised = (change.at[:, K_SHAPE].set(shape_changes)) / spans
    total = normalised.sum(axis=-1)
    moving = active & (total >= min_change)
    share = normalised / jnp.where(total > 0, total, 1.0)[:, None]
    purity = jnp.where(
        moving, (share.max(axis=-1) - 1.0 / num_factors) / (1.0 - 1.0 / num_factors), 0.0
    )
    controls = jnp.where(moving, jnp.argmax(normalised, axis=-1), -1)
    covered = (controls[:, None] == jnp.arange(num_factors)[None]).any(axis=0)
    num_active = active.sum()
    mean_purity = jnp.where(num_active > 0, (purity * active).sum() / jnp.maximum(num_active, 1), 0)
    coverage = covered.mean()

    nan = jnp.asarray(jnp.nan, change.dtype)
    pos_free = jnp.stack([controls != K_POS_X, controls != K_POS_Y], axis=-1)
    pos = jnp.where(pos_free, change[:, K_POS_X : K_POS_Y + 1], 0.0)

    def leak(value, k):
        return jnp.where(active & (controls != k), value, nan)

    out = {
        "active": active,
        "moving": moving,
        "change_normalised": normalised,
        "controls": controls,
        "purity": purity,
        "covered": covered,
        "leakage_mm": jnp.where(active, jnp.sqrt((pos * pos).sum(axis=-1)), nan),
        "leakage_deg": leak(change[:, K_ORIENT], K_ORIENT),
        "leakage_scale_pct": leak(change[:, K_SCALE], K_SCALE),
        "leakage_shape_rate": leak(change[:, K_SHAPE], K_SHAPE),
        "coverage": coverage,
        "mean_purity": mean_purity,
        "score": coverage * mean_purity,
    }
    out["median_leakage_mm"] = jnp.nanmedian(out["leakage_mm"])
    out["median_leakage_deg"] = jnp.nanmedian(out["leakage_deg"])
    out["max_leakage_mm"] = jnp.nanmax(out["leakage_mm"])
    out["max_leakage_deg"] = jnp.nanmax(out["leakage_deg"])
    return out


def ring_unit(change, shape_changes, active, pair, ring_change, ring_shape, spans, min_c):
    """``score_changes`` with the ring of ``pair`` as one unit in place of its two codes.

    Args:
      change, shape_changes, active: the codes' [L, K], [L], [L] (``score_changes``);
      pair: [2] int; ring_change [K], ring_shape (scalar count): ``factor_changes`` of
      the ring's closed loop; spans, min_c: as ``score_changes``.

    Returns:
      ``score_changes`` of the L + 1 units (the codes, then the ring, last), with
      ``valid``: both codes of the pair active and distinct. Without it the ring unit is
      inactive and the pair's codes stay in, so the result equals the codes' own.
    """
    num_codes = change.shape[0]
    in_pair = (jnp.arange(num_codes) == pair[0]) | (jnp.arange(num_codes) == pair[1])
    valid = active[pair[0]] & active[pair[1]] & (pair[0] != pair[1])
    units_active = jnp.append(active & ~(in_pair & valid), valid)
    out = score_changes(
        jnp.concatenate([change, ring_change[None]]),
        jnp.append(shape_changes, ring_shape),
        units_active,
        spans,
        min_c,
    )
    return {**out, "valid": valid}


def task_traversal(
    decode_fn,
    params,
    mu,
    kl,
    values,
    data_cfg,
    robot,
    inactive_kl=0.01,
    min_change=0.05,
    ring_pair=None,
    ring_steps: int = 16,
    truth=None,
):
    """The task-space traversal metric of one model (see the module docstring).

    Args:
      decode_fn: (params, z [B, L]) -> normalised joints [B, T, J].
      params: one model's params (anything decode_fn accepts).
      mu: [N, L] encoder means of the tasks; kl: [L] mean KL per code, nats.
      values: [S] traversal values; data_cfg: config.data / TaskGrid; robot: Scara.
      inactive_kl: nats; a code with kl below is inactive. min_change: see module.
      ring_pair: optional [2] int codes (i, j) of the orientation ring (e.g. the cyclic
        score's best pair); ring_steps: S_r angles round it (static).
      truth: optional [N, K] the tasks' own factors (``physical_factors`` of their
        joints): adds ``readback`` [K] (``readback_errors`` of the decoded means) and
        ``readback_span`` [K] (the same over ``factor_spans``; shape: the fraction).

    Returns:
      dict: ``curves`` [L, S, N, K], ``change`` [L, K] (CHANGE_UNITS), ``kl`` [L], the
      per-code arrays of ``score_changes`` and the model scalars ``score``, ``coverage``,
      ``mean_purity``, ``median_leakage_mm``, ``median_leakage_deg``. With ``ring_pair``
      also ``ring_pair``, ``ring_curves`` [S_r, N, K], ``ring_change`` [K] and
      ``ring_<key>`` for each key of ``ring_unit`` (per-unit arrays [L + 1], the ring last).
    """
    curves = traversal_curves(decode_fn, params, mu, values, data_cfg, robot)
    change, shape_changes = factor_changes(curves)
    spans = jnp.asarray(factor_spans(data_cfg), change.dtype)
    active = kl >= inactive_kl
    out = score_changes(change, shape_changes, active, spans, min_change)
    out = {"curves": curves, "change": change, "kl": kl, **out}
    if truth is not None:
        grid = factor_grid.TaskGrid.from_config(data_cfg)
        est = task_estimator.estimate_from_joints(decode_fn(params, mu), grid, robot)
        out["readback"] = readback_errors(task_estimator.physical_factors(est, grid), truth)
        out["readback_span"] = out["readback"] / spans.at[K_SHAPE].set(1.0)
    if ring_pair is None:
        return out
    ring_pair = jnp.asarray(ring_pair, jnp.int32)
    rc = ring_curves(decode_fn, params, mu, ring_pair, ring_steps, data_cfg, robot)
    ring_change, ring_shape = factor_changes(rc[None], closed=True)
    unit = ring_unit(
        change, shape_changes, active, ring_pair, ring_change[0], ring_shape[0], spans, min_change
    )
    out.update({f"ring_{k}": v for k, v in unit.items()})
    out.update({"ring_pair": ring_pair, "ring_curves": rc, "ring_change": ring_change[0]})
    return out


@functools.partial(jax.jit, static_argnums=(0, 1, 5, 6, 11))
def _all_models(
    encode_fn, decode_fn, params, x, values, grid, robot, kl, inactive_kl, min_c, pair, steps
):
    truth = task_estimator.physical_factors(
        task_estimator.estimate_from_joints(x, grid, robot), grid
    )  # the traversed tasks' own factors, once for all models

    def one(p, kl_m, pair_m):
        mu, logvar = encode_fn(p, x)
        if kl_m is None:
            kl_m = decoding.kl_per_code(mu, logvar).mean(axis=0)
        return task_traversal(
            decode_fn, p, mu, kl_m, values, grid, robot, inactive_kl, min_c, pair_m, steps, truth
        )

    return jax.vmap(one)(params, kl, pair)


def task_traversal_all_models(
    encode_fn,
    decode_fn,
    params,
    x,
    values,
    data_cfg,
    robot: robot_lib.Scara,
    inactive_kl: float = 0.01,
    kl=None,
    min_change: float = 0.05,
    ring_pair=None,
    ring_steps: int = 16,
):
    """``task_traversal`` of every model, one jitted vmap over the model axis M.

    Args:
      encode_fn: (params, x [N, T, J]) -> (μ, log σ²) [N, L]; decode_fn as above
        (``decoding.model_fns``; both hashable, they are static jit arguments).
      params: stacked params, model axis M first.
      x: [N, T, J] normalised joints of the traversed tasks (a seeded set of test tasks).
      values: [S] traversal values, e.g. ``linspace(*eval.traversal_range, steps)``.
      kl: optional [M, L] mean KL per code (e.g. over the whole test split); default:
        the mean KL over the N tasks ``x``.
      ring_pair: optional [M, 2] int, each model's orientation ring (the cyclic score's
        ``best_pair``); ring_steps: angles round it.

    Returns:
      the dict of ``task_traversal`` with every leaf stacked on a leading M.
    """
    grid = factor_grid.TaskGrid.from_config(data_cfg)
    values = jnp.asarray(values, jnp.result_type(float))
    if ring_pair is not None:
        ring_pair = jnp.asarray(ring_pair, jnp.int32)
    return _all_models(
        encode_fn,
        decode_fn,
        params,
        x,
        values,
        grid,
        robot,
        kl,
        inactive_kl,
        min_change,
        ring_pair,
        int(ring_steps),
    )


def _finite(v) -> float | None:
    v = float(v)
    return v if np.isfinite(v) else None


def summarize(result) -> list[dict]:
    """``task_traversal_all_models`` output -> one JSON-able dict per model (NaN -> None).

    Per model: ``task_score``, ``task_coverage``, ``task_mean_purity``,
    ``task_median_leakage_mm``, ``task_median_leakage_deg``, ``task_max_leakage_mm``,
    ``task_max_leakage_deg``, ``task_active_codes``; per code (lists of L)
    ``task_purity``, ``task_leakage_mm``, ``task_leakage_deg``, ``task_controls`` (factor
    name or None) and ``task_change`` (dict of factor -> change in CHANGE_UNITS). With
    the ring (``ring_pair`` given): ``task_ring_score``, ``task_ring_coverage``,
    ``task_ring_mean_purity``, ``task_ring_median_leakage_mm`` / ``_deg`` (the units'
    scores), ``task_ring_valid``, ``task_ring_pair`` and the ring unit's own
    ``task_ring_controls``, ``task_ring_purity``, ``task_ring_leakage_mm``,
    ``task_ring_leakage_scale_pct``, ``task_ring_orientation_deg``, ``task_ring_change``
    (the last two None where the ring is not valid: a code of its pair is inactive).
    With the read-back check (``readback``): ``task_readback_shape_misread`` (fraction),
    ``task_readback_scale_pct``, ``task_readback_deg``, ``task_readback_mm`` (the norm of
    the x and y RMS) and ``task_readback_worst_span`` (the largest RMS / span, shape's
    fraction included).
    """
    r = jax.device_get(result)
    out = []
    for m in range(np.asarray(r["score"]).shape[0]):
        controls = np.asarray(r["controls"][m])
        row = {
            "task_score": float(r["score"][m]),
            "task_coverage": float(r["coverage"][m]),
            "task_mean_purity": float(r["mean_purity"][m]),
            "task_median_leakage_mm": _finite(r["median_leakage_mm"][m]),
            "task_median_leakage_deg": _finite(r["median_leakage_deg"][m]),
            "task_max_leakage_mm": _finite(r["max_leakage_mm"][m]),
            "task_max_leakage_deg": _finite(r["max_leakage_deg"][m]),
            "task_active_codes": int(np.sum(r["active"][m])),
            "task_purity": [float(v) for v in r["purity"][m]],
            "task_leakage_mm": [_finite(v) for v in r["leakage_mm"][m]],
            "task_leakage_deg": [_finite(v) for v in r["leakage_deg"][m]],
            "task_controls": [factor_name(c) for c in controls],
            "task_change": [_change_dict(c) for c in np.asarray(r["change"][m])],
        }
        if "readback" in r:
            rb = np.asarray(r["readback"][m])
            row.update(
                {
                    "task_readback_shape_misread": float(rb[K_SHAPE]),
                    "task_readback_scale_pct": float(rb[K_SCALE]),
                    "task_readback_deg": float(rb[K_ORIENT]),
                    "task_readback_mm": float(np.hypot(rb[K_POS_X], rb[K_POS_Y])),
                    "task_readback_worst_span": float(np.max(np.asarray(r["readback_span"][m]))),
                }
            )
        if "ring_score" in r:
            valid = bool(r["ring_valid"][m])
            row.update(
                {
                    "task_ring_score": float(r["ring_score"][m]),
                    "task_ring_coverage": float(r["ring_coverage"][m]),
                    "task_ring_mean_purity": float(r["ring_mean_purity"][m]),
                    "task_ring_median_leakage_mm": _finite(r["ring_median_leakage_mm"][m]),
                    "task_ring_median_leakage_deg": _finite(r["ring_median_leakage_deg"][m]),
                    "task_ring_valid": valid,
                    "task_ring_pair": [int(v) for v in r["ring_pair"][m]],
                    "task_ring_controls": factor_name(np.asarray(r["ring_controls"][m])[-1]),
                    "task_ring_purity": float(np.asarray(r["ring_purity"][m])[-1]),
                    "task_ring_leakage_mm": _finite(np.asarray(r["ring_leakage_mm"][m])[-1]),
                    "task_ring_leakage_scale_pct": _finite(
                        np.asarray(r["ring_leakage_scale_pct"][m])[-1]
                    ),
                    # No ring to go round (a code of the pair inactive): no turn to report.
                    "task_ring_orientation_deg": (
                        float(r["ring_change"][m][K_ORIENT]) if valid else None
                    ),
                    "task_ring_change": (
                        _change_dict(np.asarray(r["ring_change"][m])) if valid else None
                    ),
                }
            )
        out.append(row)
    return out


def factor_name(index) -> str | None:
    """A factor index -> its name (None for -1: controls nothing; also the figures' rule)."""
    return factor_grid.FACTOR_NAMES[int(index)] if int(index) >= 0 else None


def _change_dict(change) -> dict:
    """[K] change in CHANGE_UNITS -> {"<factor>_<unit>": value}."""
    return {
        f"{name}_{unit}": float(v)
        for name, unit, v in zip(factor_grid.FACTOR_NAMES, CHANGE_UNITS, change, strict=True)
    }
