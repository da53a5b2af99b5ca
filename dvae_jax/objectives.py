"""Training objectives: the Gaussian reconstruction NLL, the KL to N(0, I), and the
disentanglement_lib family (beta-VAE, beta-TCVAE, FactorVAE, DIP-VAE-I/II, AnnealedVAE).

Per sample x [T, J] (normalised joints) with decoder mean x_hat and a fixed observation
noise sigma (``config.rec_sigma``, normalised joint units):

    rec = sum_{t,j} (x - x_hat)^2 / (2 sigma^2)       (NLL without its constant
                                                       T J log(sigma sqrt(2 pi)))
    kl  = sum_l 0.5 (mu^2 + exp(logvar) - logvar - 1)

both in nats; below, rec and kl are their batch means (as disentanglement_lib's losses):

    beta_vae      rec + beta kl                                       (beta = 1: the ELBO)
    beta_tcvae    rec + kl + (beta - 1) TC_mws                        (Chen et al., eq. 4)
    factor_vae    rec + kl + gamma mean_b(D(z)_0 - D(z)_1)            (Kim & Mnih)
    dip_vae_i     rec + kl + lambda_od sum_{i!=j} C_ij^2 + lambda_d sum_i (C_ii - 1)^2,
                  C = Cov_batch(mu) (biased)                          (Kumar et al.)
    dip_vae_ii    the same with C = E_batch[diag(exp logvar)] + Cov_batch(mu)
    annealed_vae  rec + gamma |kl - C(t)|, C(t) = min(c_max, c_max t / iteration_threshold)

with t the model's optimiser step before the update and lambda_d = lambda_d_factor *
lambda_od. TC_mws is the minibatch-weighted-sampling estimate of the total correlation of
q(z) with the log(N B) constants dropped (they do not change gradients; the logged ``tc``
is offset by them). FactorVAE's discriminator D and its own Adam step live in train.py;
:func:`discriminator_loss` and :func:`shuffle_codes` are here.

Why sigma = 0.01 by default: 0.01 of normalised theta1 moves the pen by ~14 mm, so sigma
is "the error at which reconstruction starts to cost". For a locally linear decoder, an
active latent whose posterior noise is optimised under the beta-VAE loss adds
beta * sigma^2 to the summed squared error, so with L_a active latents the decoded noise
floor is MSE ~ beta L_a sigma^2 / (T J). The other objectives' weights (gamma, lambda,
c_max) likewise act against a reconstruction term on this scale, which is larger than
dSprites' Bernoulli term for which disentanglement_lib's sweeps were chosen.

Every hyperparameter an objective reads lives in the per-model ``hparams`` pytree of
[M] arrays (one scalar per model after train.py's vmap), so any of them can be swept.
Each objective sweeps one of them along the model axis (:data:`SWEEPS`); the others are
the same for every model.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp

from dvae_jax.errors import ConfigError

# objective -> (the hyperparameter swept along the model axis, the config field of its
# values). The first value of each is what the models table reports under that name.
SWEEPS = {
    "beta_vae": ("beta", "betas"),
    "beta_tcvae": ("beta", "betas"),
    "factor_vae": ("gamma", "gammas"),
    "dip_vae_i": ("lambda_od", "lambda_ods"),
    "dip_vae_ii": ("lambda_od", "lambda_ods"),
    "annealed_vae": ("c_max", "c_maxes"),
}
OBJECTIVES = tuple(SWEEPS)
PROB_CLIP = 1e-6  # FactorVAE: discriminator probabilities clipped to [1e-6, 1 - 1e-6]
_LOG_2PI = math.log(2.0 * math.pi)


def gaussian_nll(x, x_hat, sigma):
    """Summed Gaussian NLL up to its constant: [B, T, J] x2 -> [B] nats."""
    return jnp.sum(jnp.square(x - x_hat), axis=(1, 2)) / (2.0 * jnp.square(sigma))


def kl_per_dim(mu, logvar):
    """KL(N(mu, exp(logvar)) || N(0, 1)) per latent: [B, L] x2 -> [B, L] nats."""
    return 0.5 * (jnp.square(mu) + jnp.exp(logvar) - logvar - 1.0)


def gaussian_log_density(z, mu, logvar):
    """log N(z; mu, exp(logvar)) elementwise (broadcasting), nats."""
    return -0.5 * (_LOG_2PI + logvar + jnp.square(z - mu) * jnp.exp(-logvar))


def total_correlation(z, mu, logvar):
    """Minibatch-weighted-sampling estimate of TC(q(z)): [B, L] x3 -> scalar nats.

    ``mean_j [logsumexp_i sum_l log q(z_jl | x_i) - sum_l logsumexp_i log q(z_jl | x_i)]``,
    z_j the sample of batch element j, q(.|x_i) the posterior of element i; without the
    log(N B) constants of Chen et al.'s eq. (as disentanglement_lib).
    """
    log_q = gaussian_log_density(z[:, None, :], mu[None], logvar[None])  # [B_j, B_i, L]
    log_qz = jax.nn.logsumexp(jnp.sum(log_q, axis=-1), axis=1)  # [B_j]
    log_prod = jnp.sum(jax.nn.logsumexp(log_q, axis=1), axis=-1)  # [B_j]
    return jnp.mean(log_qz - log_prod)


def batch_covariance(mu):
    """Biased covariance over the batch: [B, L] -> [L, L], E[mu mu^T] - E[mu] E[mu]^T."""
    mean = jnp.mean(mu, axis=0)
    return jnp.mean(mu[:, :, None] * mu[:, None, :], axis=0) - mean[:, None] * mean[None, :]


def dip_penalty(cov, lambda_od, lambda_d):
    """lambda_od sum_{i!=j} C_ij^2 + lambda_d sum_i (C_ii - 1)^2: [L, L] -> scalar."""
    diag = jnp.diagonal(cov)
    off = cov - jnp.diag(diag)
    return lambda_od * jnp.sum(jnp.square(off)) + lambda_d * jnp.sum(jnp.square(diag - 1.0))


def capacity(step, c_max, iteration_threshold):
    """AnnealedVAE's target KL C(t) = min(c_max, c_max t / iteration_threshold), nats."""
    t = jnp.asarray(step, jnp.float32)
    return jnp.minimum(c_max, c_max * t / iteration_threshold)


def shuffle_codes(key, z):
    """Each latent column permuted independently within the batch: [B, L] -> [B, L].

    Samples of prod_l q(z_l) for FactorVAE's discriminator, from the same batch (as
    disentanglement_lib; the FactorVAE paper drew them from a second batch).
    """
    keys = jax.random.split(key, z.shape[1])
    perms = jax.vmap(lambda k: jax.random.permutation(k, z.shape[0]))(keys)  # [L, B]
    return jnp.take_along_axis(z, perms.T, axis=0)


def factor_tc(logits):
    """FactorVAE's TC estimate from the discriminator: [B, 2] -> mean(logit_0 - logit_1).

    Logit 0 scores "a sample of q(z)", logit 1 "a sample of prod_l q(z_l)"; their
    difference estimates log q(z) / prod_l q(z_l) at each sample.
    """
    return jnp.mean(logits[:, 0] - logits[:, 1])


def discriminator_loss(logits_z, logits_shuffled):
    """-(1/2 mean log p(z)_0 + 1/2 mean log p(z_shuffled)_1), probabilities clipped.

    Args:
      logits_z: [B, 2] discriminator logits of the encoder's samples z.
      logits_shuffled: [B, 2] logits of :func:`shuffle_codes` of the same z.
    """
    p_z = jnp.clip(jax.nn.softmax(logits_z), PROB_CLIP, 1.0 - PROB_CLIP)
    p_s = jnp.clip(jax.nn.softmax(logits_shuffled), PROB_CLIP, 1.0 - PROB_CLIP)
    return -(0.5 * jnp.mean(jnp.log(p_z[:, 0])) + 0.5 * jnp.mean(jnp.log(p_s[:, 1])))


def _terms(hp, x, out):
    """The terms every objective shares: (rec, kl) batch means and the logged aux."""
    rec = gaussian_nll(x, out["x_hat"], hp["rec_sigma"])
    kl_dims = kl_per_dim(out["mu"], out["logvar"])
    aux = {
        "rec": jnp.mean(rec),
        "kl": jnp.mean(jnp.sum(kl_dims, axis=-1)),
        "kl_per_dim": jnp.mean(kl_dims, axis=0),
        "mse": jnp.mean(jnp.square(x - out["x_hat"])),  # per value, normalised units^2
    }
    return aux["rec"], aux["kl"], aux


def loss_fn(objective: str, hp: dict, x, out: dict, step=None):
    """One model's loss on one batch.

    Args:
      objective: ``config.objective``.
      hp: this model's hyperparameters (scalars), see :func:`hparams`.
      x: [B, T, J] float32 targets.
      out: the VAE's dict: x_hat [B, T, J], mu, logvar, z [B, L]; for factor_vae also
        disc_logits [B, 2], the discriminator's logits of z (differentiable in z; train.py
        holds the discriminator's parameters constant here).
      step: int32 scalar optimiser step before this update; only annealed_vae reads it.

    Returns:
      (loss scalar, aux) with aux["rec"], aux["kl"] (scalars, nats, batch means),
      aux["kl_per_dim"] [L], aux["mse"] (scalar), and per objective: ``tc``
      (beta_tcvae, factor_vae), ``dip`` (the DIP penalty), ``capacity`` (C(t)).
    """
    if objective not in SWEEPS:
        raise ConfigError(f"objective = {objective!r} not in {OBJECTIVES}.")
    rec, kl, aux = _terms(hp, x, out)
    if objective == "beta_vae":
        return rec + hp["beta"] * kl, aux
    if objective == "beta_tcvae":
        aux["tc"] = total_correlation(out["z"], out["mu"], out["logvar"])
        return rec + kl + (hp["beta"] - 1.0) * aux["tc"], aux
    if objective == "factor_vae":
        aux["tc"] = factor_tc(out["disc_logits"])
        return rec + kl + hp["gamma"] * aux["tc"], aux
    if objective in ("dip_vae_i", "dip_vae_ii"):
        cov = batch_covariance(out["mu"])
        if objective == "dip_vae_ii":
            cov = cov + jnp.diag(jnp.mean(jnp.exp(out["logvar"]), axis=0))
        aux["dip"] = dip_penalty(cov, hp["lambda_od"], hp["lambda_d"])
        return rec + kl + aux["dip"], aux
    # annealed_vae: the batch-mean KL is held at the capacity, not each sample's.
    aux["capacity"] = capacity(step, hp["c_max"], hp["iteration_threshold"])
    return rec + hp["gamma"] * jnp.abs(kl - aux["capacity"]), aux


def sweep(config) -> tuple[str, tuple[float, ...]]:
    """(name of the swept hyperparameter, its values) for ``config.objective``."""
    if config.objective not in SWEEPS:
        raise ConfigError(f"objective = {config.objective!r} not in {OBJECTIVES}.")
    name, field = SWEEPS[config.objective]
    return name, tuple(float(v) for v in config[field])


def hparams(config, values) -> dict:
    """Per-model hyperparameter arrays for ``config.objective``.

    Args:
      config: the run config.
      values: [M] each model's value of the swept hyperparameter (:data:`SWEEPS`; beta
        for beta_vae), as model_grid.py's flattened (value x seed) grid.

    Returns:
      dict of float32 [M] arrays: rec_sigma and, per objective, beta (beta_vae,
      beta_tcvae); gamma, disc_learning_rate, disc_b1, disc_b2 (factor_vae); lambda_od,
      lambda_d (dip_vae_*); c_max, gamma, iteration_threshold (annealed_vae).
      model_grid.model_hparams adds the optimiser's (learning_rate).
    """
    if config.objective not in SWEEPS:
        raise ConfigError(f"objective = {config.objective!r} not in {OBJECTIVES}.")
    values = jnp.asarray(values, jnp.float32)
    full = lambda v: jnp.full(values.shape, v, jnp.float32)  # noqa: E731
    hp = {"rec_sigma": full(config.rec_sigma)}
    objective = config.objective
    if objective in ("beta_vae", "beta_tcvae"):
        hp["beta"] = values
    elif objective == "factor_vae":
        d = config.discriminator
        hp.update(
            gamma=values,
            disc_learning_rate=full(d.learning_rate),
            disc_b1=full(d.b1),
            disc_b2=full(d.b2),
        )
    elif objective in ("dip_vae_i", "dip_vae_ii"):
        hp.update(lambda_od=values, lambda_d=values * jnp.float32(config.lambda_d_factor))
    else:  # annealed_vae
        hp.update(
            c_max=values,
            gamma=full(config.annealed_gamma),
            iteration_threshold=full(config.iteration_threshold),
        )
    return hp


def config_problems(config) -> list[str]:
    """Every bad objective field of ``config`` (for config_checks.validate_config), or []."""
    if config.objective not in SWEEPS:
        return [f"objective = {config.objective!r} not in {OBJECTIVES}"]
    problems = []

    def need(ok, msg):
        if not ok:
            problems.append(msg)

    def finite(v, lo=0.0, strict=False):
        v = float(v)
        return math.isfinite(v) and (v > lo if strict else v >= lo)

    name, field = SWEEPS[config.objective]
    values = config[field]
    ok = isinstance(values, tuple | list) and len(values) > 0
    need(ok, f"{field} must be a non-empty tuple of floats, got {values!r}")
    for v in values if ok else ():
        need(finite(v), f"{name} = {v} must be finite, >= 0 ({field})")
    if config.objective == "factor_vae":
        d = config.discriminator
        need(int(d.num_layers) >= 0, f"discriminator.num_layers = {d.num_layers} must be >= 0")
        need(int(d.hidden_dim) >= 1, f"discriminator.hidden_dim = {d.hidden_dim} must be >= 1")
        lr = d.learning_rate
        need(finite(lr, strict=True), f"discriminator.learning_rate = {lr} must be > 0")
        for b in ("b1", "b2"):
            need(0.0 <= float(d[b]) < 1.0, f"discriminator.{b} = {d[b]} must be in [0, 1)")
        need(int(config.batch_size) >= 2, "factor_vae shuffles codes: batch_size must be >= 2")
    elif config.objective in ("dip_vae_i", "dip_vae_ii"):
        f = config.lambda_d_factor
        need(finite(f), f"lambda_d_factor = {f} must be finite, >= 0")
    elif config.objective == "annealed_vae":
        g, it = config.annealed_gamma, config.iteration_threshold
        need(finite(g), f"annealed_gamma = {g} must be finite, >= 0")
        need(int(it) >= 1, f"iteration_threshold = {it} must be >= 1 (steps)")
    return problems
