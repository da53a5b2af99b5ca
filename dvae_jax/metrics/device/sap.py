"""SAP score on the device: the host ``metrics.sap`` (discrete factors) with each
(code, factor) ``LinearSVC(C=0.01, class_weight="balanced")`` solved by
``linear.fit_svc_1d`` to its optimum.

S[l, k] = test accuracy of the one-feature classifier of code l for factor k;
SAP = mean_k (top S − second S) over codes (0 with a single code). Pure and traceable,
so a caller can ``jax.vmap`` it over a leading model axis M; jit and call it inside
``with jax.enable_x64(True):`` for float64 (see ``beta_vae``). Static: ``factor_sizes``.

Shapes: N points, L code dimensions, K factors.
"""

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from dvae_jax.metrics.device import linear


def sap_matrix_device(
    z_train, f_train, z_test, f_test, factor_sizes: Sequence[int], *, padded: bool = False
):
    """Score matrix S [L, K] in the codes' dtype.

    Args:
      z_train: [N, L] codes; f_train: [N, K] integer factor classes, factor k in
        0..factor_sizes[k] − 1. z_test, f_test: the same for the test points.
      factor_sizes: K class counts (static). A class absent from training is never
        predicted (scikit-learn's ``classes_``); a factor with a single value in
        training, where the host raises, predicts that value.
      padded: (static) one solver vmapped over the factors, each padded to the largest
        class count, instead of one solver per factor at its own count. The same
        scores (a padding class is absent: its problem is solved and never predicted);
        one program to compile instead of K, at the work of the padding classes
        (experiments/bench_padded.py; experiments/results/evaluate_cpu.md).
    """

    if f_train.shape[1] != len(factor_sizes):
        raise ValueError(f"{f_train.shape[1]} factors for sizes {tuple(factor_sizes)}")

    def one(codes_train, codes_test, labels_train, labels_test, size):
        model = linear.fit_svc_1d(codes_train, labels_train, size)
        hits = linear.svc_predict(model, codes_test) == labels_test
        return jnp.mean(hits, dtype=codes_test.dtype)

    per_code = jax.vmap(one, in_axes=(1, 1, None, None, None))  # codes vmapped
    if padded:
        per_factor = jax.vmap(per_code, in_axes=(None, None, 1, 1, None), out_axes=1)
        return per_factor(z_train, z_test, f_train, f_test, max(int(k) for k in factor_sizes))
    columns = [
        per_code(z_train, z_test, f_train[:, k], f_test[:, k], int(size))
        for k, size in enumerate(factor_sizes)
    ]
    return jnp.stack(columns, axis=1)


def sap_from_matrix_device(scores):
    """Mean over factors of the gap between the two best codes of S [L, K]."""
    if scores.shape[0] < 2:
        return jnp.zeros((), scores.dtype)
    ordered = jnp.sort(scores, axis=0)
    return jnp.mean(ordered[-1] - ordered[-2])


def sap_device(
    z_train, f_train, z_test, f_test, factor_sizes: Sequence[int], *, padded: bool = False
):
    """``{"sap": SAP score}`` (a scalar, the suite's key) of train/test codes [N, L] and
    factors [N, K]; float64 when traced inside ``jax.enable_x64(True)``. ``padded``: as
    :func:`sap_matrix_device`."""
    scores = sap_matrix_device(
        jnp.asarray(z_train, float),
        jnp.asarray(f_train, jnp.int32),
        jnp.asarray(z_test, float),
        jnp.asarray(f_test, jnp.int32),
        factor_sizes,
        padded=padded,
    )
    return {"sap": sap_from_matrix_device(scores)}
