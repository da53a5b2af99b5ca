"""The four closed outlines of the dataset (DESIGN 3), resampled uniformly by arc length.

Every outline has circumradius ``radius`` (R0, canvas units), starts at its first vertex
at angle 0 on the +x axis and runs counter-clockwise:

| shape    | vertices (angle, radius), i = 0..V-1      | perimeter P                       |
|----------|-------------------------------------------|-----------------------------------|
| circle   | none (exact circle)                       | 2 pi R0                           |
| square   | (90 i deg, R0): a diamond, vertex on +x   | 4 sqrt(2) R0                      |
| triangle | (120 i deg, R0)                           | 3 sqrt(3) R0                      |
| star     | (36 i deg, R0 for even i, rho R0 for odd) | 10 R0 sqrt(1 + rho^2 - 2 rho c36) |

(rho = star_inner_ratio, c36 = cos 36 deg.)

Point k of T sits at arc length ``k P / (T - 1)``, k = 0..T-1, so point T-1 equals point 0
and the pen returns to its start. For the circle that arc length is exact (angle
``2 pi k / (T - 1)``); for polygons it is measured along the straight edges.

The outlines depend only on the config, so they are computed once, here, in float64
NumPy and enter the jitted dataset builder as constants. That keeps the arc-length
search (``np.interp``) out of the traced program, makes them exact to float64 whatever
the device's default dtype, and costs nothing at run time (S x T x 2 numbers).
"""

from __future__ import annotations

import math

import numpy as np

from dvae_jax.errors import ConfigError

SHAPE_NAMES = ("circle", "square", "triangle", "star")

# Regular polygons by vertex count; the circle and the star are special cases below.
_POLYGON_SIDES = {"square": 4, "triangle": 3}


def check_shape_names(names) -> None:
    """Raises ConfigError (a ValueError) naming any unknown or repeated shape name."""
    names = tuple(names)
    if not names:
        raise ConfigError("config.data.shapes is empty: at least one shape is needed.")
    unknown = [n for n in names if n not in SHAPE_NAMES]
    if unknown:
        raise ConfigError(
            f"Unknown shape name(s) {unknown} in config.data.shapes; known: {SHAPE_NAMES}."
        )
    if len(set(names)) != len(names):
        raise ConfigError(f"Repeated shape name in config.data.shapes: {names}.")


def polygon_vertices(name: str, radius: float, star_inner_ratio: float) -> np.ndarray:
    """Corner points of a polygonal outline, counter-clockwise from angle 0: -> [V, 2].

    Args:
      name: "square", "triangle" or "star" (the circle has no corners: ValueError).
      radius: circumradius R0, canvas units.
      star_inner_ratio: inner / outer radius of the star (ignored for other shapes).
    """
    if name == "star":
        k = np.arange(10)
        r = np.where(k % 2 == 0, radius, star_inner_ratio * radius)
        angle = k * (2.0 * math.pi / 10)
    elif name in _POLYGON_SIDES:
        n = _POLYGON_SIDES[name]
        k = np.arange(n)
        r = np.full(n, float(radius))
        angle = k * (2.0 * math.pi / n)
    else:
        raise ValueError(
            f"{name!r} has no polygon vertices; polygons: {('star', *_POLYGON_SIDES)}."
        )
    return np.stack([r * np.cos(angle), r * np.sin(angle)], axis=-1)


def perimeter(name: str, radius: float, star_inner_ratio: float) -> float:
    """Length P of the closed outline, canvas units (from its vertices; 2 pi R0 for circle)."""
    if name == "circle":
        return 2.0 * math.pi * radius
    v = polygon_vertices(name, radius, star_inner_ratio)
    return float(np.linalg.norm(np.roll(v, -1, axis=0) - v, axis=-1).sum())


def resample_closed(vertices: np.ndarray, num_points: int) -> np.ndarray:
    """Closed polygon [V, 2] -> [T, 2] points at arc lengths k P / (T - 1), k = 0..T-1."""
    closed = np.concatenate([vertices, vertices[:1]], axis=0)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=-1))])
    target = np.linspace(0.0, s[-1], num_points)
    return np.stack([np.interp(target, s, closed[:, i]) for i in range(2)], axis=-1)


def outline(name: str, num_points: int, radius: float, star_inner_ratio: float) -> np.ndarray:
    """One outline at scale 1, orientation 0, centred at the origin: -> [T, 2] float64."""
    if num_points < 2:
        raise ConfigError(f"num_points must be >= 2 (got {num_points}): a path needs two points.")
    if name == "circle":
        angle = np.linspace(0.0, 2.0 * math.pi, num_points)
        pts = radius * np.stack([np.cos(angle), np.sin(angle)], axis=-1)
        pts[-1] = pts[0]  # exactly closed, not only to rounding
        return pts
    return resample_closed(polygon_vertices(name, radius, star_inner_ratio), num_points)


def outlines(names, num_points: int, radius: float, star_inner_ratio: float) -> np.ndarray:
    """All outlines, in the order of ``names``: -> [S, T, 2] float64, canvas units."""
    check_shape_names(names)
    return np.stack([outline(n, num_points, radius, star_inner_ratio) for n in names])
