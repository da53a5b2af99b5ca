"""The host suite's sampling protocol as grid row indices, so the device scores the same
points as ``metrics.compute_all`` with the same key.

Metric ``name`` samples with ``fold_in(key, METRIC_NAMES.index(name))`` and, inside, the
same ``jax.random.split`` and ``randint`` calls as ``run_metric``, ``beta_vae.py`` and
``factor_vae.py``; the factor tuples are then mapped to rows of the full grid by
``factor_grid.factors_to_index`` (C order, the last factor fastest), where the codes
of ``codes.grid_codes`` are. ``randint`` is called with an explicit int32 dtype, as the
host's ``utils.randint`` is, so the draws are the same with 64-bit types on.

Every function is pure and jittable (sizes and counts static). Shapes: N points,
P points of beta-VAE / votes of FactorVAE, B tuples per point, K factors.
"""

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from dvae_jax import factor_grid
from dvae_jax.metrics.suite import METRIC_NAMES  # the host's order: index i is metric i's fold_in


def metric_key(key, name: str):
    """The key of metric ``name``, as ``compute_all`` folds it."""
    return jax.random.fold_in(key, METRIC_NAMES.index(name))


def sample_factors(key, num: int, factor_sizes: Sequence[int]):
    """[num, K] int32 classes, as the host's ``utils.sample_factors`` draws them."""
    sizes = jnp.asarray(tuple(factor_sizes), jnp.int32)
    return jax.random.randint(key, (num, len(factor_sizes)), 0, sizes, dtype=jnp.int32)


def rows(factors, factor_sizes: Sequence[int]):
    """Grid rows [...] int32 of factor classes [..., K]."""
    return factor_grid.factors_to_index(factors, tuple(factor_sizes))


def mig_points(key, num: int, factor_sizes):
    """(rows [N], factors [N, K]) of MIG's sample; ``key`` is MIG's metric key."""
    f = sample_factors(key, num, factor_sizes)
    return rows(f, factor_sizes), f


def train_test_points(key, num_train: int, num_test: int, factor_sizes):
    """DCI's, SAP's and modularity's sample (``run_metric``'s ``_train_test``):
    dict of ``train_rows`` [N], ``train_factors`` [N, K], ``test_rows``, ``test_factors``."""
    k_train, k_test = jax.random.split(key)
    f_train = sample_factors(k_train, num_train, factor_sizes)
    f_test = sample_factors(k_test, num_test, factor_sizes)
    return {
        "train_rows": rows(f_train, factor_sizes),
        "train_factors": f_train,
        "test_rows": rows(f_test, factor_sizes),
        "test_factors": f_test,
    }


def beta_vae_points(key, num_points: int, batch_size: int, factor_sizes):
    """(rows_a [P, B], rows_b [P, B], labels [P]) as ``beta_vae.beta_vae_features``:
    pair b of point p shares exactly factor labels[p]."""
    num_factors = len(factor_sizes)
    k_index, k_a, k_b = jax.random.split(key, 3)
    index = jax.random.randint(k_index, (num_points,), 0, num_factors, dtype=jnp.int32)
    first = sample_factors(k_a, num_points * batch_size, factor_sizes)
    second = sample_factors(k_b, num_points * batch_size, factor_sizes)
    first = first.reshape(num_points, batch_size, num_factors)
    second = second.reshape(num_points, batch_size, num_factors)
    shared = jnp.arange(num_factors)[None, None, :] == index[:, None, None]
    second = jnp.where(shared, first, second)
    return rows(first, factor_sizes), rows(second, factor_sizes), index


def beta_vae_sample(key, num_train: int, num_eval: int, batch_size: int, factor_sizes):
    """beta-VAE's sample (``beta_vae.beta_vae``), ``key`` its metric key: dict of
    ``train`` and ``eval`` (each ``beta_vae_points``) and ``seed`` (the host's
    LogisticRegression ``random_state``, int32 scalar; lbfgs does not use it)."""
    k_train, k_eval, k_model = jax.random.split(key, 3)
    return {
        "train": beta_vae_points(k_train, num_train, batch_size, factor_sizes),
        "eval": beta_vae_points(k_eval, num_eval, batch_size, factor_sizes),
        "seed": jax.random.randint(k_model, (), 0, 2**31 - 1, dtype=jnp.int32),
    }


def factor_vae_votes(key, num_votes: int, batch_size: int, factor_sizes):
    """(rows [P, B], fixed factor [P]) as ``factor_vae.factor_vae_votes``: the B tuples
    of vote p share factor fixed[p] with their first tuple."""
    num_factors = len(factor_sizes)
    k_index, k_factors = jax.random.split(key)
    index = jax.random.randint(k_index, (num_votes,), 0, num_factors, dtype=jnp.int32)
    f = sample_factors(k_factors, num_votes * batch_size, factor_sizes)
    f = f.reshape(num_votes, batch_size, num_factors)
    fixed = jnp.arange(num_factors)[None, None, :] == index[:, None, None]
    f = jnp.where(fixed, f[:, :1, :], f)
    return rows(f, factor_sizes), index


def factor_vae_sample(
    key, num_variance: int, num_train: int, num_eval: int, batch_size: int, factor_sizes
):
    """FactorVAE's sample (``factor_vae.factor_vae``), ``key`` its metric key: dict of
    ``variance_rows`` [N], ``train`` and ``eval`` (each ``factor_vae_votes``)."""
    k_var, k_train, k_eval = jax.random.split(key, 3)
    return {
        "variance_rows": rows(sample_factors(k_var, num_variance, factor_sizes), factor_sizes),
        "train": factor_vae_votes(k_train, num_train, batch_size, factor_sizes),
        "eval": factor_vae_votes(k_eval, num_eval, batch_size, factor_sizes),
    }


def _sample(kind: str, key, factor_sizes, sizes_of_sample: tuple):
    """One metric's sample from its metric key; ``sizes_of_sample`` as ``_SAMPLE_SIZES``."""
    if kind == "mig":
        return mig_points(key, *sizes_of_sample, factor_sizes)
    if kind == "train_test":
        return train_test_points(key, *sizes_of_sample, factor_sizes)
    if kind == "beta_vae":
        return beta_vae_sample(key, *sizes_of_sample, factor_sizes)
    return factor_vae_sample(key, *sizes_of_sample, factor_sizes)


# Per sample kind, the settings that fix its shapes (so metrics with the same shapes share
# one compiled sampler: DCI's, SAP's and modularity's differ only by their key).
_KIND = {"mig": "mig", "dci": "train_test", "sap": "train_test", "modularity": "train_test"}
_KIND.update(beta_vae="beta_vae", factor_vae="factor_vae")
_SAMPLE_SIZES = {
    "mig": ("num_train",),
    "train_test": ("num_train", "num_test"),
    "beta_vae": ("num_train", "num_test", "batch_size"),
    "factor_vae": ("num_variance_estimate", "num_train", "num_test", "batch_size"),
}

_sample_jit = jax.jit(_sample, static_argnums=(0, 2, 3))


def draw(key, factor_sizes, settings, names: Sequence[str], *, jit: bool = True) -> dict:
    """Every sample the named metrics need.

    Args:
      key: the suite's key (the one given to ``compute_all``).
      factor_sizes: K grid sizes; settings: the host's ``DEFAULTS`` with overrides (a
        dict or its items).
      names: host metric names (``METRIC_NAMES``) to draw for.
      jit: one jitted sampler per sample kind and shapes (compiled once, reused by
        every metric and call with those shapes); False traces inline (inside a jit).

    Returns:
      {name: that metric's sample} (see the functions above).
    """
    s = dict(settings)
    sizes = tuple(int(n) for n in factor_sizes)
    out = {}
    for name in names:
        if name not in _KIND:
            raise ValueError(f"unknown metric {name!r}; choose from {METRIC_NAMES}")
        kind = _KIND[name]
        shape = tuple(int(s[field]) for field in _SAMPLE_SIZES[kind])
        out[name] = (_sample_jit if jit else _sample)(kind, metric_key(key, name), sizes, shape)
    return out
