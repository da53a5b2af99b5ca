"""The grid of models: the (swept value x seed) grid flattened into the model axis M.

``config.betas`` x ``range(config.num_seeds)`` is flattened beta-major into the model
axis M: model m has beta = betas[m // num_seeds] and seed id m % num_seeds. Objectives
other than beta_vae sweep their own hyperparameter the same way in place of beta
(objectives.SWEEPS: gammas, lambda_ods, c_maxes). This module holds the models table,
each model's key and its hyperparameter arrays [M]; train.py vmaps over M.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from dvae_jax import objectives


def model_table(config) -> list[dict]:
    """The models of the grid, value-major: m = (values[m // num_seeds], m % num_seeds).

    Returns:
      [{"index": m, "sweep": name, name: value, "beta": beta, "seed": seed id}] for m in
      0..M-1, where name is the hyperparameter ``config.objective`` sweeps
      (objectives.SWEEPS: "beta" for beta_vae and beta_tcvae, so then one key). ``beta``
      is the objective's beta where it has one, else 1.0 (the KL weight of factor_vae
      and dip_vae_*; annealed_vae has none).
    """
    name, values = objectives.sweep(config)
    s = int(config.num_seeds)
    return [
        # For name == "beta" the second "beta" entry is the one kept.
        {"index": i * s + j, "sweep": name, "beta": 1.0, name: float(v), "seed": j}
        for i, v in enumerate(values)
        for j in range(s)
    ]


def describe_model(m: dict) -> str:
    """``"beta=5.0, seed=0"`` (the swept hyperparameter and the seed id) of a table row."""
    name = m.get("sweep", "beta")
    return f"{name}={m[name]}, seed={m['seed']}"


def model_keys(config, table: list[dict]):
    """[M] typed keys, fold_in(key(config.seed), seed id)."""
    base = jax.random.key(int(config.seed))
    return jnp.stack([jax.random.fold_in(base, m["seed"]) for m in table])


def model_hparams(config, table: list[dict]) -> dict:
    """Per-model hyperparameter arrays [M]: the objective's plus the learning rate."""
    hp = objectives.hparams(config, [m[m["sweep"]] for m in table])
    hp["learning_rate"] = jnp.full((len(table),), config.learning_rate, jnp.float32)
    return hp
