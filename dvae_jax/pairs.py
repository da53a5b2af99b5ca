"""Pairs of tasks that share all but a few factors, drawn on device by index arithmetic.

Weak supervision (Locatello et al. 2020; docs/weak.md): a pair (x1, x2) of train tasks
whose factor classes differ in a few factors, nothing else known. Tasks are grid indices
(factor_grid.py, row-major); the train split is a subset of rows, so a pair is drawn as:

1. ``idx1`` uniform over the train rows;
2. per pair a count ``m`` of factors to redraw, and for each of ``num_tries`` candidates
   a uniform subset S of ``m`` factors and new classes for them (below);
3. ``idx2`` = the first candidate that is a train task (tries are i.i.d.), so given
   success, x2 follows the proposal law conditioned on "x2 in train". If no candidate is
   in train (probability (1 - p)^num_tries, p the proposal's train mass around x1; 1e-16
   on the full grid with 10 % test and 16 tries, but 1 for an x1 whose whole neighbourhood
   is test), the pair falls back to ``idx2 = idx1`` with no factor changed.

Laws (``law``, ``k``):

- ``"exact"``: m = k (``k`` an int in 1..K), or m uniform in 1..K-1 per pair
  (``k = "random"``); each factor of S is redrawn uniformly from its *other* classes, so
  exactly m factors differ (fallback pairs aside). m is drawn once per pair, before the
  retries, so its law is exactly the stated one.
- ``"dlib"``: disentanglement_lib's ``simple_dynamics`` (methods/weak/train_weak_lib.py):
  k_obs = k, or uniform in 1..K-1 for ``k = "random"`` (the library's ``k = -1``); m = 1 or
  k_obs with probability 1/2 each; each factor of S is redrawn uniformly from *all* its
  classes, old one included, so between 0 and m factors differ (x2 = x1 can happen).
  The library draws from the whole grid; here the same retries keep x2 in train.

``changed`` [B, K] is always the factors in which the two tasks actually differ (for
"dlib" a redrawn factor that kept its class is not changed; the library's own label is
the last factor of S, changed or not). Pure JAX, static shapes: meant to run per step
inside the training scan chunk from the step key.
"""

from __future__ import annotations

import dataclasses
import math

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from dvae_jax import factor_grid
from dvae_jax.errors import ConfigError

LAWS = ("exact", "dlib")
NUM_TRIES = 16  # candidates per pair; see the module docstring for the failure odds
# Folded into a model's step key for its pairs (the step key itself stays the VAE's noise);
# distinct from train_state's INIT_TAG/DISC_TAG and train.py's SHUFFLE_TAG and watch.py's MIG_TAG.
PAIRS_TAG = 0xFFFF_FFFB


@flax.struct.dataclass
class PairSpace:
    """The train split as seen by the sampler (a pytree; ``sizes`` is static).

    Attributes:
      train_idx: [N_train] int32 sorted grid indices of the train tasks (train_x's rows).
      row_of: [N] int32, row of each grid index in ``train_idx``; -1 for a test task.
      sizes: classes per factor, K entries (factor_grid.factor_sizes).
    """

    train_idx: jax.Array
    row_of: jax.Array
    sizes: tuple[int, ...] = flax.struct.field(pytree_node=False)


def pair_space(train_idx, sizes) -> PairSpace:
    """PairSpace of a train split (data.split_indices' first output) over a grid.

    Args:
      train_idx: [N_train] int grid indices, sorted or not (they are sorted here).
      sizes: K factor sizes; every factor needs >= 2 classes (else it cannot change).
    """
    sizes = tuple(int(n) for n in sizes)
    if any(n < 2 for n in sizes):
        raise ConfigError(f"pairs need every factor to have >= 2 classes, got sizes {sizes}.")
    train_idx = np.sort(np.asarray(train_idx, np.int64))
    num_tasks = math.prod(sizes)
    if train_idx.size == 0 or train_idx[0] < 0 or train_idx[-1] >= num_tasks:
        raise ConfigError(f"train_idx must be a non-empty subset of range({num_tasks}).")
    if np.any(np.diff(train_idx) == 0):
        raise ConfigError("train_idx has repeated indices.")
    row_of = np.full(num_tasks, -1, np.int32)
    row_of[train_idx] = np.arange(train_idx.size, dtype=np.int32)
    return PairSpace(
        train_idx=jnp.asarray(train_idx, jnp.int32), row_of=jnp.asarray(row_of), sizes=sizes
    )


def check_k(k, num_factors: int):
    """``k`` as the sampler takes it: an int in 1..K, or "random"; raises ConfigError."""
    if k == "random":
        if num_factors < 2:
            raise ConfigError('k = "random" draws from 1..K-1 and needs K >= 2 factors.')
        return k
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or not 1 <= k <= num_factors:
        raise ConfigError(f'k = {k!r} must be an int in 1..{num_factors} or "random".')
    return int(k)


def _draw_counts(key, batch_size: int, num_factors: int, k, law: str):
    """[B] int32 count m of factors to redraw per pair (the module docstring's law)."""
    key_k, key_coin = jax.random.split(key)
    if k == "random":
        k_obs = jax.random.randint(key_k, (batch_size,), 1, num_factors)  # 1..K-1
    else:
        k_obs = jnp.full((batch_size,), k, jnp.int32)
    if law == "dlib":  # the library's random_state.choice([1, k_observed])
        k_obs = jnp.where(jax.random.bernoulli(key_coin, 0.5, (batch_size,)), 1, k_obs)
    return k_obs.astype(jnp.int32)


def _candidates(key, f1, m, sizes, num_tries: int, law: str):
    """[B, R, K] int32 candidate classes of x2 given x1's classes f1 [B, K] and m [B]."""
    b, num_factors = f1.shape
    key_s, key_v = jax.random.split(key)
    # A uniform random subset of size m: the m factors of smallest rank in a uniform
    # random permutation (ranks of i.i.d. uniforms).
    u = jax.random.uniform(key_s, (b, num_tries, num_factors))
    rank = jnp.argsort(jnp.argsort(u, axis=-1), axis=-1)
    chosen = rank < m[:, None, None]
    n = jnp.asarray(sizes, jnp.int32)
    old = jnp.broadcast_to(f1[:, None, :], chosen.shape)
    if law == "exact":  # old + 1..n-1 (mod n): uniform over the other classes
        shift = jax.random.randint(key_v, chosen.shape, 1, n)
        new = (old + shift) % n
    else:  # "dlib": uniform over all classes, the old one included
        new = jax.random.randint(key_v, chosen.shape, 0, n)
    return jnp.where(chosen, new, old)


def sample_partners(key, idx1, space: PairSpace, k=1, *, law: str = "exact", num_tries=NUM_TRIES):
    """x2 for given x1: (idx2 [B] int32 grid indices, changed [B, K] bool).

    Args:
      key: typed PRNG key.
      idx1: [B] int32 grid indices of x1 (train tasks, though this is not checked).
      space: the train split (:func:`pair_space`).
      k: int in 1..K, or "random" (static). law: "exact" | "dlib" (static).
      num_tries: candidates per pair (static); see the module docstring.
    """
    if law not in LAWS:
        raise ConfigError(f"law = {law!r} not in {LAWS}.")
    sizes = space.sizes
    k = check_k(k, len(sizes))
    key_m, key_c = jax.random.split(key)
    f1 = factor_grid.index_to_factors(idx1, sizes)  # [B, K]
    m = _draw_counts(key_m, idx1.shape[0], len(sizes), k, law)
    cand = factor_grid.factors_to_index(_candidates(key_c, f1, m, sizes, num_tries, law), sizes)
    ok = space.row_of[cand] >= 0  # [B, R]
    first = jnp.argmax(ok, axis=1)  # the first train candidate (0 if none)
    pick = jnp.take_along_axis(cand, first[:, None], axis=1)[:, 0]
    idx2 = jnp.where(ok.any(axis=1), pick, idx1).astype(jnp.int32)
    changed = factor_grid.index_to_factors(idx2, sizes) != f1
    return idx2, changed


def sample_pairs(
    key, batch_size: int, space: PairSpace, k=1, *, law: str = "exact", num_tries=NUM_TRIES
):
    """B pairs of train tasks: (idx1 [B], idx2 [B] int32 grid indices, changed [B, K] bool).

    idx1 is uniform over the train rows; idx2 follows ``law`` and ``k`` given idx1 (module
    docstring). ``changed.any(-1)`` is False only for a fallback pair (and, with "dlib",
    for a pair whose redrawn factors all kept their classes). batch_size, k, law and
    num_tries are static. Rows of train_x: ``space.row_of[idx]`` (or :func:`gather`).
    """
    key_1, key_2 = jax.random.split(key)
    rows = jax.random.randint(key_1, (batch_size,), 0, space.train_idx.shape[0])
    idx1 = space.train_idx[rows]
    idx2, changed = sample_partners(key_2, idx1, space, k, law=law, num_tries=num_tries)
    return idx1, idx2, changed


def gather(train_x, space: PairSpace, idx1, idx2):
    """The pair batch x_pair [B, 2, T, J] from train_x [N_train, T, J] and grid indices [B].

    A test index (only possible if the caller passes one) maps to row -1, the last train
    row: the sampler never returns one.
    """
    rows = jnp.stack([space.row_of[idx1], space.row_of[idx2]], axis=1)  # [B, 2]
    return train_x[rows]


@dataclasses.dataclass(frozen=True)
class PairLaw:
    """The static arguments of :func:`sample_pairs` (hashable: part of train.Setup).

    Attributes:
      k: int in 1..K, or "random". law: "exact" | "dlib". num_tries: candidates per pair.
    """

    k: int | str = 1
    law: str = "exact"
    num_tries: int = NUM_TRIES

    def sample(self, key, batch_size: int, space: PairSpace):
        """:func:`sample_pairs` under this law: (idx1, idx2 [B] int32, changed [B, K])."""
        return sample_pairs(key, batch_size, space, self.k, law=self.law, num_tries=self.num_tries)
