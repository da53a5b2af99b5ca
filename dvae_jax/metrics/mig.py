"""Mutual Information Gap, disentanglement_lib's ``discrete_mig`` (higher is better).

MIG = mean_k (I(z̃_(1); y_k) − I(z̃_(2); y_k)) / H(y_k), with z̃ the 20-bin histogram of
each code dimension and (1), (2) the dimensions with the largest and second largest
information about factor k. A factor with more values than bins cannot reach 1: a
perfect monotone code of factors with 4, 6, 40, 32 and 32 values scores 0.902.

Shapes: N points, L code dimensions, K factors.
"""

import numpy as np

from dvae_jax.metrics import utils


def mig_matrix(codes, factors, num_bins: int = 20):
    """(I(z̃_l; y_k) [L, K], H(y_k) [K]) on the histogram-discretised codes."""
    codes = utils.check_codes(codes)
    factors = utils.check_factors(factors, codes.shape[0])
    labels = utils.histogram_discretize(codes, num_bins)
    return utils.discrete_mutual_info(labels, factors), utils.discrete_entropy(factors)


def gaps(mutual_info, entropy) -> np.ndarray:
    """Per-factor normalised gap [K]; with a single code the runner-up counts as 0."""
    ordered = np.sort(mutual_info, axis=0)[::-1]
    second = ordered[1] if ordered.shape[0] > 1 else np.zeros(ordered.shape[1])
    return (ordered[0] - second) / entropy


def mig(codes, factors, num_bins: int = 20) -> float:
    """MIG of codes [N, L] for integer factors [N, K] (cheap: use it during training)."""
    return float(np.mean(gaps(*mig_matrix(codes, factors, num_bins))))


def pair_information(codes, factors, num_bins: int = 20) -> np.ndarray:
    """[K] max over code pairs i < j of I((z̃_i, z̃_j); y_k) / H(y_k) (not in the library).

    A pair's two histogram labels form one variable of (B + 1)² cells. It tells a factor
    spread over two codes from one that no code carries, e.g. a cyclic factor encoded as
    a ring (cos, sin), which any single monotone code must fold in half. The plug-in
    estimate's upward bias is about (occupied cells - 1)(|y_k| - 1) / (2N) nats.
    """
    codes = utils.check_codes(codes)
    factors = utils.check_factors(factors, codes.shape[0])
    labels = utils.histogram_discretize(codes, num_bins)
    num_codes = labels.shape[1]
    if num_codes < 2:
        raise ValueError(f"pair_information needs at least 2 codes, got {num_codes}")
    pairs = [(i, j) for i in range(num_codes) for j in range(i + 1, num_codes)]
    joint = np.stack([labels[:, i] * (num_bins + 1) + labels[:, j] for i, j in pairs], axis=1)
    mutual_info = utils.discrete_mutual_info(joint, factors)  # [P, K]
    return mutual_info.max(axis=0) / utils.discrete_entropy(factors)
