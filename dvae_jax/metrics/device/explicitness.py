"""Explicitness (Ridgeway & Mozer 2018) on the device: the host
``metrics.modularity.explicitness`` with its per-factor ``LogisticRegression()`` solved
by ``linear.fit_logistic`` to the same optimum.

Codes standardised with the train mean and std (ddof 0; a constant code centred, not
divided by 0, as the host); per factor the macro one-vs-rest ROC AUC of the predicted
probabilities over the training classes with positives and negatives in the set scored
(0.5 if none); mean over factors. Pure and traceable, so a caller can ``jax.vmap`` it
over a leading model axis M; jit and call it inside ``with jax.enable_x64(True):`` for
float64 (see ``beta_vae``). Static: ``factor_sizes``, ``num_steps``.

Shapes: N points, L code dimensions, K factors.
"""

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from dvae_jax.metrics.device import linear


def standardize(z_train, z_test):
    """(train, test) codes standardised with the train mean and std."""
    mean = jnp.mean(z_train, axis=0)
    std = jnp.std(z_train, axis=0)
    std = jnp.where(std > 0, std, 1.0)
    return (z_train - mean) / std, (z_test - mean) / std


def explicitness_device(
    z_train,
    f_train,
    z_test,
    f_test,
    factor_sizes: Sequence[int],
    *,
    num_steps: int = 200,
    padded: bool = False,
) -> dict[str, jax.Array]:
    """``{"explicitness": test, "explicitness_train": train}`` (scalars, the suite's
    keys), float64 when traced inside ``jax.enable_x64(True)``.

    Args:
      z_train: [N, L] codes; f_train: [N, K] integer factor classes, factor k in
        0..factor_sizes[k] − 1. z_test, f_test: the same for the test points.
      factor_sizes: K class counts (static). A class absent from training gets
        probability 0 and is not scored (the host's ``model.classes_``).
      num_steps: L-BFGS steps (static) per factor.
      padded: (static) one solver vmapped over the factors, each padded to the largest
        class count (its padding classes absent: zero probability, not scored), instead
        of one per factor: the same scores to float rounding, one program to compile
        instead of K, at the work of the padding classes (experiments/bench_padded.py).
    """
    x_train, x_test = standardize(jnp.asarray(z_train, float), jnp.asarray(z_test, float))
    f_train = jnp.asarray(f_train, jnp.int32)
    f_test = jnp.asarray(f_test, jnp.int32)
    if f_train.shape[1] != len(factor_sizes):
        raise ValueError(f"{f_train.shape[1]} factors for sizes {tuple(factor_sizes)}")

    def one(labels_train, labels_test, size):
        """(train, test) macro AUC of one factor's classifier."""
        model = linear.fit_logistic(x_train, labels_train, size, num_steps=num_steps)
        return tuple(
            linear.macro_auc(labels, linear.logistic_proba(model, x), model.present)
            for x, labels in ((x_train, labels_train), (x_test, labels_test))
        )

    if padded:
        size = max(int(k) for k in factor_sizes)
        train, test = jax.vmap(one, in_axes=(1, 1, None))(f_train, f_test, size)
    else:  # one solver per factor at its own class count
        per_factor = [one(f_train[:, k], f_test[:, k], int(n)) for k, n in enumerate(factor_sizes)]
        train, test = (jnp.stack(v) for v in zip(*per_factor, strict=True))
    return {"explicitness": jnp.mean(test), "explicitness_train": jnp.mean(train)}
