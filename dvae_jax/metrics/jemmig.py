"""JEMMIG (Do & Tran, ICLR 2020), hard-binned like MIG; not in disentanglement_lib.

For factor k, with i* and j° the code dimensions with the largest and second largest
I(z̃; y_k) on the 20-bin histogram codes:

    JEMMIG_k = H(z̃_i*, y_k) − I(z̃_i*; y_k) + I(z̃_j°; y_k)          (nats, lower is better)

It is 0 only when z̃_i* and y_k determine each other and no other dimension knows y_k.
Since H(z̃, y) <= H(y) + log B, nJEMMIG_k = JEMMIG_k / (H(y_k) + log B) lies in [0, 1].
Reported: ``jemmig`` = 1 − mean_k nJEMMIG_k (higher is better, as the paper's table),
``jemmig_normalized`` = mean_k nJEMMIG_k and ``jemmig_raw_nats`` = mean_k JEMMIG_k.
With 20 bins a perfect code of factors with 4, 6, 40, 32 and 32 values has nJEMMIG 0.053.

Shapes: N points, L code dimensions, K factors.
"""

import numpy as np

from dvae_jax.metrics import utils


def jemmig(codes, factors, num_bins: int = 20) -> dict[str, float]:
    """JEMMIG scores of codes [N, L] for integer factors [N, K]."""
    codes = utils.check_codes(codes)
    factors = utils.check_factors(factors, codes.shape[0])
    labels = utils.histogram_discretize(codes, num_bins)
    mi = utils.discrete_mutual_info(labels, factors)
    h_y = utils.discrete_entropy(factors)
    h_z = utils.discrete_entropy(labels)
    order = np.argsort(-mi, axis=0, kind="stable")
    ks = np.arange(factors.shape[1])
    top = mi[order[0], ks]
    second = mi[order[1], ks] if mi.shape[0] > 1 else np.zeros_like(top)
    joint = h_z[order[0]] + h_y - top  # H(z̃_i*, y_k)
    raw = joint - top + second
    normalized = raw / (h_y + np.log(num_bins))
    return {
        "jemmig": float(1.0 - normalized.mean()),
        "jemmig_normalized": float(normalized.mean()),
        "jemmig_raw_nats": float(raw.mean()),
    }
