"""Training objectives: Gaussian reconstruction NLL, KL to N(0, I), and beta-VAE (eq. 4).

Per sample x [T, J] (normalised joints) with decoder mean x_hat and a fixed observation
noise sigma (``config.rec_sigma``, normalised joint units):

    rec = sum_{t,j} (x - x_hat)^2 / (2 sigma^2)       (NLL without its constant
                                                       T J log(sigma sqrt(2 pi)))
    kl  = sum_l 0.5 (mu^2 + exp(logvar) - logvar - 1)
    beta_vae:  loss = rec + beta * kl                  (beta = 1: the ELBO)

all in nats and averaged over the batch. Why sigma = 0.01 by default: 0.01 of normalised
theta1 moves the pen by ~14 mm, so sigma is "the error at which reconstruction starts to
cost". For a locally linear decoder, an active latent whose posterior noise is optimised
under this loss adds beta * sigma^2 to the summed squared error (its posterior variance
settles at beta sigma^2 / |d x_hat / d z|^2), so with L_a active latents the decoded
noise floor is MSE ~ beta L_a sigma^2 / (T J): beta trades reconstruction precision and
ISO 9283 repeatability against latent information linearly, at a scale set by sigma.

Every hyperparameter an objective reads lives in the per-model ``hparams`` pytree of
[M] arrays (one scalar per model after train.py's vmap), so any of them can be swept.
A new objective adds its branch to :func:`loss_fn`, its fields to :func:`hparams`, and
its config fields to the objective section of configs/default.py.
"""

from __future__ import annotations

import jax.numpy as jnp

from dvae_jax.errors import ConfigError

OBJECTIVES = ("beta_vae",)


def gaussian_nll(x, x_hat, sigma):
    """Summed Gaussian NLL up to its constant: [B, T, J] x2 -> [B] nats."""
    return jnp.sum(jnp.square(x - x_hat), axis=(1, 2)) / (2.0 * jnp.square(sigma))


def kl_per_dim(mu, logvar):
    """KL(N(mu, exp(logvar)) || N(0, 1)) per latent: [B, L] x2 -> [B, L] nats."""
    return 0.5 * (jnp.square(mu) + jnp.exp(logvar) - logvar - 1.0)


def _beta_vae(hp, x, out):
    rec = gaussian_nll(x, out["x_hat"], hp["rec_sigma"])
    kl_dims = kl_per_dim(out["mu"], out["logvar"])
    kl = jnp.sum(kl_dims, axis=-1)
    loss = jnp.mean(rec + hp["beta"] * kl)
    aux = {
        "rec": jnp.mean(rec),
        "kl": jnp.mean(kl),
        "kl_per_dim": jnp.mean(kl_dims, axis=0),
        "mse": jnp.mean(jnp.square(x - out["x_hat"])),  # per value, normalised units^2
    }
    return loss, aux


def loss_fn(objective: str, hp: dict, x, out: dict, step=None):
    """One model's loss on one batch.

    Args:
      objective: ``config.objective``.
      hp: this model's hyperparameters (scalars), see :func:`hparams`.
      x: [B, T, J] float32 targets.
      out: the VAE's dict: x_hat [B, T, J], mu, logvar, z [B, L].
      step: int32 scalar training step, for objectives with a schedule (AnnealedVAE);
        beta_vae ignores it.

    Returns:
      (loss scalar, aux) with aux["rec"], aux["kl"] (scalars, nats, batch means),
      aux["kl_per_dim"] [L] and aux["mse"] (scalar).
    """
    del step  # no schedule in beta_vae
    if objective == "beta_vae":
        return _beta_vae(hp, x, out)
    raise ConfigError(f"objective = {objective!r} not in {OBJECTIVES}.")


def hparams(config, betas) -> dict:
    """Per-model hyperparameter arrays for ``config.objective``.

    Args:
      config: the run config.
      betas: [M] the beta of each model (train.py's flattened beta x seed grid).

    Returns:
      dict of float32 [M] arrays; keys depend on the objective (beta_vae: beta,
      rec_sigma). train.py adds the optimiser's (learning_rate).
    """
    betas = jnp.asarray(betas, jnp.float32)
    full = lambda v: jnp.full(betas.shape, v, jnp.float32)  # noqa: E731
    if config.objective == "beta_vae":
        return {
            "beta": betas,
            "rec_sigma": full(config.rec_sigma),
        }
    raise ConfigError(f"objective = {config.objective!r} not in {OBJECTIVES}.")
