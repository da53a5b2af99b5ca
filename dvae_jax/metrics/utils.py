"""Shared pieces of the disentanglement metrics, as disentanglement_lib's ``utils.py``.

Shapes: N points, L code dimensions, K factors, B histogram bins. Information is in nats.
"""

import concurrent.futures
import functools
import math
import os
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np
import sklearn.metrics

Represent = Callable[[np.ndarray], np.ndarray]


def thread_map(fn, items) -> list:
    """[fn(item) for item in items] on worker threads (scikit-learn's solvers and NumPy
    release the GIL); results keep the order of items."""
    items = list(items)
    workers = min(len(items), os.cpu_count() or 1)
    if workers <= 1:
        return [fn(item) for item in items]
    with concurrent.futures.ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fn, items))


def check_codes(codes) -> np.ndarray:
    """Codes as a finite 2-D array [N, L] (dtype kept, as the library's discretizer)."""
    codes = np.asarray(codes)
    if codes.ndim != 2:
        raise ValueError(f"codes must be [N, L], got shape {codes.shape}")
    if not np.isfinite(codes).all():
        raise ValueError("codes contain NaN or inf")
    return codes


def check_factors(factors, num_points: int | None = None) -> np.ndarray:
    """Integer factor classes [N, K]; every factor must take at least 2 values.

    A single-valued factor has H(y) = 0, which makes MIG divide by zero and the
    classifiers of DCI, SAP and explicitness undefined; we raise instead of returning NaN.
    """
    factors = np.asarray(factors)
    if factors.ndim != 2:
        raise ValueError(f"factors must be [N, K], got shape {factors.shape}")
    if num_points is not None and factors.shape[0] != num_points:
        raise ValueError(f"{factors.shape[0]} factor rows for {num_points} codes")
    if not np.issubdtype(factors.dtype, np.integer):
        if not np.array_equal(factors, np.round(factors)):
            raise ValueError("factors must be integer classes")
        factors = factors.astype(np.int64)
    for k in range(factors.shape[1]):
        if np.unique(factors[:, k]).size < 2:
            raise ValueError(f"factor {k} takes a single value in the sample; undefined")
    return factors


def histogram_discretize(codes, num_bins: int = 20) -> np.ndarray:
    """Bin labels [N, L] in 1..B: B equal-width bins between each dimension's sample min
    and max, ``np.digitize`` against the left edges (the maximum falls in bin B, a value
    on an interior edge in the upper bin; a constant dimension gets a single bin)."""
    codes = check_codes(codes)
    labels = np.zeros(codes.shape, dtype=np.int64)
    for i in range(codes.shape[1]):
        edges = np.histogram(codes[:, i], num_bins)[1][:-1]
        labels[:, i] = np.digitize(codes[:, i], edges)
    return labels


def discrete_mutual_info(labels, factors) -> np.ndarray:
    """Plug-in I(z̃_l; y_k) [L, K] in nats (sklearn's ``mutual_info_score``)."""
    labels, factors = np.asarray(labels), np.asarray(factors)
    out = np.zeros((labels.shape[1], factors.shape[1]))
    for i in range(labels.shape[1]):
        for k in range(factors.shape[1]):
            out[i, k] = sklearn.metrics.mutual_info_score(factors[:, k], labels[:, i])
    return out


def discrete_entropy(factors) -> np.ndarray:
    """Plug-in H(y_k) [K] in nats, as ``mutual_info_score(y, y)``."""
    factors = np.asarray(factors)
    return np.array([sklearn.metrics.mutual_info_score(f, f) for f in factors.T], dtype=np.float64)


def normalize_data(data, mean=None, std=None):
    """Standardise per dimension with the given (else the data's) mean and std (ddof 0).

    A constant dimension (std 0) is left centred rather than divided by zero (the library
    would return NaN there).
    """
    data = np.asarray(data, dtype=np.float64)
    if mean is None:
        mean = data.mean(axis=0)
    if std is None:
        std = data.std(axis=0)
        std = np.where(std > 0, std, 1.0)
    return (data - mean) / std, mean, std


def check_sizes(factor_sizes: Sequence[int]) -> np.ndarray:
    sizes = np.asarray(factor_sizes, dtype=np.int64)
    if sizes.ndim != 1 or sizes.size == 0 or (sizes < 2).any():
        raise ValueError(f"factor sizes must be >= 2 each, got {tuple(factor_sizes)}")
    return sizes


_MIN_DRAW = 1 << 16  # elements of the smallest padded draw of :func:`randint`


@functools.partial(jax.jit, static_argnums=1)
def _flat_randint(key, size: int, maxval):
    return jax.random.randint(key, (size,), 0, maxval, dtype=jnp.int32)


def randint(key, shape: Sequence[int], maxval) -> np.ndarray:
    """``jax.random.randint(key, shape, 0, maxval, dtype=int32)`` as a NumPy array, the
    same bits, from a few compiles for every shape.

    With JAX's partitionable threefry (its default) element i of a draw depends only on
    the key, its flat index i and its own maxval, so the first n elements of a longer draw
    are the draw of n elements: this draws the next power of two of at least 2**16
    elements and keeps the first n. (One compile per sample shape cost 0.2-0.6 s each on
    a 2-core CPU, seconds while another compile ends; the host suite draws 8 shapes.)

    Args:
      key: a JAX key; shape: the draw's shape; maxval: int or array broadcast to
        ``shape``, exclusive upper bounds (the lower bound is 0).
    """
    shape = tuple(int(n) for n in shape)
    n = math.prod(shape)
    if n == 0 or not jax.config.jax_threefry_partitionable:
        return np.asarray(jax.random.randint(key, shape, 0, maxval, dtype=jnp.int32))
    size = max(_MIN_DRAW, 1 << (n - 1).bit_length())
    bound = np.ones(size, np.int32)  # the padding's draws are dropped
    bound[:n] = np.broadcast_to(np.asarray(maxval, np.int32), shape).reshape(-1)
    return np.asarray(_flat_randint(key, size, bound))[:n].reshape(shape)


def sample_factors(key, num: int, factor_sizes: Sequence[int]) -> np.ndarray:
    """[num, K] factor classes, each factor independent and uniform, with replacement.

    The library's ``sample_factors`` (one ``randint`` per factor); here from a JAX key.
    """
    sizes = check_sizes(factor_sizes)
    return randint(key, (num, sizes.size), sizes).astype(np.int64)


def represent_batched(represent: Represent, factors, batch: int = 8192) -> np.ndarray:
    """Codes [N, L] of factor classes [N, K], calling ``represent`` on at most ``batch``
    rows at a time (the library calls it 16 or 64 at a time; only the speed differs)."""
    factors = np.asarray(factors)
    out = [np.asarray(represent(factors[i : i + batch])) for i in range(0, len(factors), batch)]
    return check_codes(np.concatenate(out, axis=0))


def grid_representation(codes_grid, factor_sizes: Sequence[int]) -> Represent:
    """A ``represent`` that looks codes up on the full factor grid.

    Args:
      codes_grid: [prod(sizes), L] codes of every grid point, in C order of the factors
        (the last factor varies fastest).
      factor_sizes: K grid sizes.
    """
    sizes = check_sizes(factor_sizes)
    codes_grid = np.asarray(codes_grid)
    if codes_grid.shape[0] != int(np.prod(sizes)):
        raise ValueError(f"{codes_grid.shape[0]} grid codes for sizes {tuple(sizes)}")

    def represent(factors):
        index = np.ravel_multi_index(tuple(np.asarray(factors).T), tuple(sizes))
        return codes_grid[index]

    return represent
