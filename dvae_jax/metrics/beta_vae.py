"""beta-VAE score (Higgins et al. 2017), disentanglement_lib's ``beta_vae_sklearn``.

One point: draw a factor k, two batches of 64 factor tuples sharing factor k pairwise,
feature = mean over the 64 pairs of |z(a) − z(b)| (an L-vector, not standardised),
label = k. ``LogisticRegression`` with scikit-learn's defaults (lbfgs, C=1, 100
iterations, multinomial) is fitted on 10,000 points; the score is its accuracy on 5,000
fresh points (higher is better; chance 1/K). It saturates: an entangled code scores
almost as well as a disentangled one.

Shapes: P points, B pairs per point, K factors, L code dimensions.
"""

import warnings
from collections.abc import Sequence

import jax
import numpy as np
import sklearn.exceptions
import sklearn.linear_model

from dvae_jax.metrics import utils


def beta_vae_features(
    represent: utils.Represent,
    factor_sizes: Sequence[int],
    key,
    num_points: int,
    *,
    batch_size: int = 64,
    represent_batch: int = 8192,
):
    """(features [P, L], labels [P]) of ``num_points`` beta-VAE points."""
    sizes = utils.check_sizes(factor_sizes)
    k_index, k_a, k_b = jax.random.split(key, 3)
    index = utils.randint(k_index, (num_points,), sizes.size)
    rows = num_points * batch_size
    first = utils.sample_factors(k_a, rows, sizes).reshape(num_points, batch_size, -1)
    second = utils.sample_factors(k_b, rows, sizes).reshape(num_points, batch_size, -1)
    shared = np.arange(sizes.size)[None, None, :] == index[:, None, None]
    second = np.where(shared, first, second)
    per_call = max(1, represent_batch // (2 * batch_size))
    features = []
    for p0 in range(0, num_points, per_call):
        a = first[p0 : p0 + per_call].reshape(-1, sizes.size)
        b = second[p0 : p0 + per_call].reshape(-1, sizes.size)
        codes = utils.represent_batched(represent, np.concatenate([a, b]), represent_batch)
        za, zb = np.split(codes.astype(np.float64), 2)
        diff = np.abs(za - zb).reshape(-1, batch_size, codes.shape[1])
        features.append(diff.mean(axis=1))
    return np.concatenate(features), index


def beta_vae_from_features(train_x, train_y, eval_x, eval_y, seed: int = 0):
    """(train accuracy, eval accuracy) of the default LogisticRegression."""
    model = sklearn.linear_model.LogisticRegression(random_state=seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
        model.fit(train_x, train_y)
    return float(model.score(train_x, train_y)), float(model.score(eval_x, eval_y))


def beta_vae(
    represent: utils.Represent,
    factor_sizes: Sequence[int],
    key,
    *,
    batch_size: int = 64,
    num_train: int = 10000,
    num_eval: int = 5000,
    represent_batch: int = 8192,
) -> dict[str, float]:
    """beta-VAE score: ``beta_vae`` (eval accuracy) and ``beta_vae_train``."""
    k_train, k_eval, k_model = jax.random.split(key, 3)
    kwargs = {"batch_size": batch_size, "represent_batch": represent_batch}
    train_x, train_y = beta_vae_features(represent, factor_sizes, k_train, num_train, **kwargs)
    eval_x, eval_y = beta_vae_features(represent, factor_sizes, k_eval, num_eval, **kwargs)
    seed = int(utils.randint(k_model, (), 2**31 - 1))
    train, evaluation = beta_vae_from_features(train_x, train_y, eval_x, eval_y, seed)
    return {"beta_vae": evaluation, "beta_vae_train": train}
