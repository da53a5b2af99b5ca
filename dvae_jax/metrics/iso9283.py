"""Path accuracy and repeatability in the manner of ISO 9283, point by point.

The paper scores a decoder like a robot: the same task is "executed" n times (n decodings,
z ~ q(z|x)) and the attained pen-tip points are compared with the commanded ones. Every
commanded point c_i of a task (i = 0..T-1) has n attained points x_ij (j = 1..n), matched
by index along the path (the decoder emits T points, so no nearest-point search):

- barycentre ``x̄_i = (1/n) Σ_j x_ij``;
- path accuracy ``AT = max_i ‖x̄_i − c_i‖``;
- ``l_ij = ‖x_ij − x̄_i‖``, ``l̄_i = (1/n) Σ_j l_ij``,
  ``S_i = sqrt(Σ_j (l_ij − l̄_i)² / (n − 1))``;
- path repeatability ``RT = max_i (l̄_i + 3 S_i)``.

ISO 9283 proper measures path deviation in planes normal to the commanded path; the
point-by-point correspondence is the paper's (and DESIGN 6's) reading for sampled paths,
and the two agree when the attained points stay near their commanded index.

All functions are pure jnp, batched over any leading shape, jit- and vmap-able. Units are
those of the inputs (m for pen-tip points).
"""

from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class PathScores(NamedTuple):
    """ISO 9283 scores of a batch of tasks; every field has the batch shape [...], in m."""

    accuracy: jnp.ndarray  # AT
    repeatability: jnp.ndarray  # RT


class PointScores(NamedTuple):
    """Per-point quantities behind :class:`PathScores`; fields [..., T] (barycentre [..., T, 3])."""

    barycentre: jnp.ndarray  # x̄_i, [..., T, 3]
    accuracy: jnp.ndarray  # ‖x̄_i − c_i‖
    mean_distance: jnp.ndarray  # l̄_i
    std_distance: jnp.ndarray  # S_i (n − 1 in the denominator)
    repeatability: jnp.ndarray  # l̄_i + 3 S_i


def _norm(v):
    # The plain Euclidean norm; written out so that a zero vector gives exactly 0.
    return jnp.sqrt(jnp.sum(v * v, axis=-1))


def point_scores(attained, commanded) -> PointScores:
    """Per-point ISO 9283 quantities.

    Args:
      attained: [..., n, T, 3] attained points, n >= 2 executions (decodings) per task.
      commanded: [..., T, 3] commanded points (broadcast against attained's batch shape).

    Returns:
      PointScores with fields of shape [..., T] (barycentre [..., T, 3]).
    """
    attained = jnp.asarray(attained)
    commanded = jnp.asarray(commanded, dtype=attained.dtype)
    if attained.ndim < 3:
        raise ValueError(f"attained must be [..., n, T, 3]; got shape {attained.shape}.")
    n = attained.shape[-3]
    if n < 2:
        raise ValueError(f"ISO 9283 repeatability needs n >= 2 executions; got n = {n}.")
    barycentre = jnp.mean(attained, axis=-3)
    accuracy = _norm(barycentre - commanded)
    dist = _norm(attained - barycentre[..., None, :, :])  # l_ij, [..., n, T]
    mean_dist = jnp.mean(dist, axis=-2)
    std_dist = jnp.sqrt(jnp.sum((dist - mean_dist[..., None, :]) ** 2, axis=-2) / (n - 1))
    return PointScores(barycentre, accuracy, mean_dist, std_dist, mean_dist + 3.0 * std_dist)


def path_scores(attained, commanded) -> PathScores:
    """AT and RT of each task: the worst point of its path.

    Args:
      attained: [..., n, T, 3] attained points, m.
      commanded: [..., T, 3] commanded points, m.

    Returns:
      PathScores(accuracy [...], repeatability [...]), m.
    """
    p = point_scores(attained, commanded)
    return PathScores(jnp.max(p.accuracy, axis=-1), jnp.max(p.repeatability, axis=-1))


def mean_std(values, axis: int = -1, ddof: int = 0):
    """Mean and standard deviation over tasks: [..., N] -> ([...], [...]).

    ddof = 0 by default: the spread of the test tasks themselves, not an estimate of a
    population's.
    """
    values = jnp.asarray(values)
    return jnp.mean(values, axis=axis), jnp.std(values, axis=axis, ddof=ddof)
