"""FactorVAE score (Kim & Mnih 2018), disentanglement_lib's ``factor_vae_score``.

Global variances s² (ddof 1) of the codes of 10,000 random points; dimensions with
s >= 0.05 are active. One vote: draw a factor k and 64 tuples that share factor k's value,
take the code dimension with the smallest variance (ddof 1) relative to s² among the
active ones, and count a vote (k, dimension). The classifier is the majority factor of
each dimension on 10,000 training votes; the score is its accuracy on 5,000 fresh votes
(higher is better). No active dimension: all scores 0.

As in the library, the winning index is one into the active subset, stored as a column
of the K×L vote matrix (harmless: train and eval use the same mapping).
``factor_vae_num_active_dims`` is the real count (the library reports L, a bug).

Shapes: P votes, B points per vote, K factors, L code dimensions.
"""

from collections.abc import Sequence

import jax
import numpy as np

from dvae_jax.metrics import utils


def factor_vae_votes(
    represent: utils.Represent,
    factor_sizes: Sequence[int],
    key,
    num_votes: int,
    global_variance,
    active,
    *,
    batch_size: int = 64,
    represent_batch: int = 8192,
) -> np.ndarray:
    """Vote counts [K, L] of ``num_votes`` FactorVAE votes."""
    sizes = utils.check_sizes(factor_sizes)
    if batch_size < 2:
        raise ValueError("batch_size must be >= 2 for a ddof=1 variance")
    k_index, k_factors = jax.random.split(key)
    index = utils.randint(k_index, (num_votes,), sizes.size)
    factors = utils.sample_factors(k_factors, num_votes * batch_size, sizes)
    factors = factors.reshape(num_votes, batch_size, -1)
    fixed = np.arange(sizes.size)[None, None, :] == index[:, None, None]
    factors = np.where(fixed, factors[:, :1, :], factors)
    per_call = max(1, represent_batch // batch_size)
    votes = np.zeros((sizes.size, len(global_variance)), dtype=np.int64)
    for v0 in range(0, num_votes, per_call):
        chunk = factors[v0 : v0 + per_call]
        codes = utils.represent_batched(represent, chunk.reshape(-1, sizes.size), represent_batch)
        codes = codes.astype(np.float64).reshape(chunk.shape[0], batch_size, -1)
        local = np.var(codes, axis=1, ddof=1)
        winner = np.argmin(local[:, active] / global_variance[active], axis=1)
        np.add.at(votes, (index[v0 : v0 + per_call], winner), 1)
    return votes


def factor_vae_from_votes(train_votes, eval_votes):
    """(train accuracy, eval accuracy) of the majority-vote classifier."""
    classifier = np.argmax(train_votes, axis=0)
    columns = np.arange(train_votes.shape[1])
    train = train_votes[classifier, columns].sum() / train_votes.sum()
    evaluation = eval_votes[classifier, columns].sum() / eval_votes.sum()
    return float(train), float(evaluation)


def factor_vae(
    represent: utils.Represent,
    factor_sizes: Sequence[int],
    key,
    *,
    batch_size: int = 64,
    num_train: int = 10000,
    num_eval: int = 5000,
    num_variance_estimate: int = 10000,
    prune_threshold: float = 0.05,
    represent_batch: int = 8192,
) -> dict[str, float]:
    """FactorVAE score: ``factor_vae`` (eval accuracy), ``factor_vae_train``,
    ``factor_vae_num_active_dims``."""
    k_var, k_train, k_eval = jax.random.split(key, 3)
    points = utils.sample_factors(k_var, num_variance_estimate, factor_sizes)
    codes = utils.represent_batched(represent, points, represent_batch).astype(np.float64)
    global_variance = np.var(codes, axis=0, ddof=1)
    active = np.sqrt(global_variance) >= prune_threshold
    if prune_threshold <= 0.0:
        active &= global_variance > 0.0  # a constant dimension would divide by zero
    if not active.any():
        return {"factor_vae": 0.0, "factor_vae_train": 0.0, "factor_vae_num_active_dims": 0.0}
    kwargs = {"batch_size": batch_size, "represent_batch": represent_batch}
    train = factor_vae_votes(
        represent, factor_sizes, k_train, num_train, global_variance, active, **kwargs
    )
    evaluation = factor_vae_votes(
        represent, factor_sizes, k_eval, num_eval, global_variance, active, **kwargs
    )
    train_acc, eval_acc = factor_vae_from_votes(train, evaluation)
    return {
        "factor_vae": eval_acc,
        "factor_vae_train": train_acc,
        "factor_vae_num_active_dims": float(active.sum()),
    }
