"""The factor grid (DESIGN 3): ``config.data`` as a TaskGrid, task index <-> factor classes.

Factors (K = 5), in row-major order as dSprites, so index <-> factors is arithmetic:

    index = (((shape * n_scale + scale) * n_orient + orient) * n_pos + pos_x) * n_pos + pos_y

| factor      | class k means                          | value unit   |
|-------------|----------------------------------------|--------------|
| shape       | ``config.data.shapes[k]``              | index        |
| scale       | ``config.data.scales[k]``              | 1            |
| orientation | ``k * 360 / num_orientations``         | deg          |
| pos_x/pos_y | ``linspace(-r, r, num_positions)[k]``  | canvas units |

Each task's commanded path and joints are built from its factors in data.py.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from dvae_jax import shapes
from dvae_jax.errors import ConfigError

FACTOR_NAMES = ("shape", "scale", "orientation", "pos_x", "pos_y")
FACTOR_UNITS = ("index", "1", "deg", "canvas units", "canvas units")


@dataclasses.dataclass(frozen=True)
class TaskGrid:
    """``config.data`` as a hashable value (a static jit argument). Units as in the config."""

    shapes: tuple[str, ...]
    scales: tuple[float, ...]
    num_orientations: int
    num_positions: int
    position_range: float
    num_points: int
    shape_radius: float
    star_inner_ratio: float
    canvas_units_per_m: float
    canvas_offset_m: tuple[float, float, float]
    canvas_half_width: float
    pen_yaw_deg: float

    @classmethod
    def from_config(cls, cfg) -> TaskGrid:
        """Checks ``config.data`` and converts it; raises ConfigError on a bad field."""
        if isinstance(cfg, TaskGrid):
            return cfg
        shapes.check_shape_names(cfg.shapes)
        grid = cls(
            shapes=tuple(str(s) for s in cfg.shapes),
            scales=tuple(float(s) for s in cfg.scales),
            num_orientations=int(cfg.num_orientations),
            num_positions=int(cfg.num_positions),
            position_range=float(cfg.position_range),
            num_points=int(cfg.num_points),
            shape_radius=float(cfg.shape_radius),
            star_inner_ratio=float(cfg.star_inner_ratio),
            canvas_units_per_m=float(cfg.canvas_units_per_m),
            canvas_offset_m=tuple(float(v) for v in cfg.canvas_offset_m),
            canvas_half_width=float(cfg.canvas_half_width),
            pen_yaw_deg=float(cfg.pen_yaw_deg),
        )
        problems = []
        if grid.num_points < 2:
            problems.append(f"num_points = {grid.num_points} < 2")
        for name, n in zip(FACTOR_NAMES, grid.sizes, strict=True):
            if n < 1:
                problems.append(f"factor {name} has {n} values (needs >= 1)")
        if any(s <= 0.0 for s in grid.scales):
            problems.append(f"scales must be > 0 (got {grid.scales})")
        if grid.shape_radius <= 0.0 or grid.canvas_units_per_m <= 0.0:
            problems.append("shape_radius and canvas_units_per_m must be > 0")
        if not 0.0 < grid.star_inner_ratio < 1.0:
            problems.append(f"star_inner_ratio = {grid.star_inner_ratio} not in (0, 1)")
        if len(grid.canvas_offset_m) != 3:
            problems.append(f"canvas_offset_m needs 3 values (x, y, z), got {cfg.canvas_offset_m}")
        if grid.num_tasks >= 2**31:
            problems.append(f"{grid.num_tasks} tasks do not fit int32 indices")
        if problems:
            raise ConfigError("Bad config.data: " + "; ".join(problems) + ".")
        return grid

    @property
    def sizes(self) -> tuple[int, ...]:
        n = self.num_positions
        return (len(self.shapes), len(self.scales), self.num_orientations, n, n)

    @property
    def num_tasks(self) -> int:
        return math.prod(self.sizes)

    def value_tables(self) -> tuple[np.ndarray, ...]:
        """Per factor, the value of each class (float64; units in FACTOR_UNITS)."""
        if self.num_positions == 1:  # linspace would put a single position at -r
            pos = np.zeros(1)
        else:
            pos = np.linspace(-self.position_range, self.position_range, self.num_positions)
        return (
            np.arange(len(self.shapes), dtype=np.float64),
            np.asarray(self.scales, dtype=np.float64),
            np.arange(self.num_orientations) * (360.0 / self.num_orientations),
            pos,
            pos.copy(),
        )

    def outlines(self) -> np.ndarray:
        """[S, T, 2] float64 outlines at scale 1, canvas units (see ``shapes``)."""
        return shapes.outlines(
            self.shapes, self.num_points, self.shape_radius, self.star_inner_ratio
        )


def _as_grid(data_cfg) -> TaskGrid:
    return TaskGrid.from_config(data_cfg)


def factor_sizes(data_cfg) -> tuple[int, ...]:
    """Number of classes per factor, in FACTOR_NAMES order, e.g. (4, 6, 40, 32, 32)."""
    return _as_grid(data_cfg).sizes


def _strides(sizes) -> tuple[int, ...]:
    return tuple(math.prod(sizes[i + 1 :]) for i in range(len(sizes)))


def index_to_factors(idx, sizes):
    """Task index -> factor classes, row-major: [N] int -> [N, K] int32."""
    idx = jnp.asarray(idx, jnp.int32)
    cols = [(idx // s) % n for s, n in zip(_strides(sizes), sizes, strict=True)]
    return jnp.stack(cols, axis=-1).astype(jnp.int32)


def factors_to_index(factors, sizes):
    """Factor classes -> task index, row-major: [N, K] int -> [N] int32."""
    factors = jnp.asarray(factors, jnp.int32)
    return jnp.sum(factors * jnp.asarray(_strides(sizes), jnp.int32), axis=-1)


def factor_values(classes, data_cfg):
    """Factor classes -> values: [N, K] int -> [N, K] float (shape index, scale, deg, units)."""
    return _factor_values(jnp.asarray(classes), _as_grid(data_cfg))


# One program per input shape. Called eagerly (the figures' positions and labels), the
# five table lookups and the stack compiled one by one took 0.3-0.5 s per shape on a
# 2-core CPU's first run, against ~0.07 s jitted.
@functools.partial(jax.jit, static_argnums=1)
def _factor_values(classes, grid: TaskGrid):
    tables = grid.value_tables()
    cols = [jnp.asarray(t, jnp.float32)[classes[..., i]] for i, t in enumerate(tables)]
    return jnp.stack(cols, axis=-1)


def reference_classes(fractions, sizes) -> tuple[int, ...]:
    """A task given as a fraction of each factor's axis -> its factor classes.

    ``fractions`` [K] in [0, 1]: 0 is a factor's first class, 1 its last, 0.5 its middle
    (the nearest class, halves rounded up), so the same fractions name the same kind of
    task on any grid: (1, 1, 0, 0.5, 0.5) is the last shape at the largest scale, 0°, at
    the canvas centre, i.e. classes (3, 5, 0, 16, 16) on the full grid and (3, 2, 0, 8, 8)
    on configs/quick.py's. Used for Fig. 8's reference task (``eval.traversal_factors``).

    Raises:
      ConfigError: not K fractions, or one outside [0, 1].
    """
    fractions = tuple(float(f) for f in fractions)
    if len(fractions) != len(sizes) or not all(0.0 <= f <= 1.0 for f in fractions):
        raise ConfigError(
            f"eval.traversal_factors = {fractions}: needs {len(sizes)} fractions in [0, 1], "
            f"one per factor {FACTOR_NAMES} (0 = first class, 1 = last, 0.5 = middle)."
        )
    return tuple(int(math.floor(f * (n - 1) + 0.5)) for f, n in zip(fractions, sizes, strict=True))


def describe_task(classes, data_cfg) -> str:
    """One task's factors in words, e.g. "star, scale 1, 0°, position (4.67, 4.67)"."""
    values = np.asarray(factor_values(np.asarray([classes]), data_cfg))[0]
    shape = tuple(data_cfg.shapes)[int(classes[0])]
    return (
        f"{shape}, scale {values[1]:g}, {values[2]:g}°, position ({values[3]:.3g}, {values[4]:.3g})"
    )
