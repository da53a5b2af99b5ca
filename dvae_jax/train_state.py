"""Training state: the per-model state pytree, and how states are created, stacked and placed.

One model's TrainState holds its step count, the VAE's parameters and their Adam state
(optax.inject_hyperparams, so the learning rate is a per-model array) and, for
factor_vae, FactorVAE's discriminator and its own Adam state; no PRNG key. The two
optimisers are defined here; train.py's step applies them.

Creation. :func:`create_train_state` builds one model's state from the config and an
init key. :func:`init_states` runs one jitted init per model, on init key =
fold_in(model key, INIT_TAG) (the discriminator's: fold_in(init key, DISC_TAG)), and
stacks the states along the model axis M, so M cannot change a model.
:func:`abstract_states` is the same stacked pytree as ShapeDtypeStructs, the target of
a checkpoint restore.

Devices (sharding.py). Both use the Placement's model sharding (by default
``sharding.plan(config, M)``), so fresh and restored states agree and a resumed run does
not compile the chunk again.
"""

from __future__ import annotations

import functools
from typing import Any

import flax.struct
import jax
import jax.numpy as jnp
import optax

from dvae_jax import models, sharding

INIT_TAG = 0xFFFF_FFFF  # fold_in tags far above any step count
DISC_TAG = 0xFFFF_FFFC  # FactorVAE: discriminator init (init key), code shuffle (step key)


@flax.struct.dataclass
class TrainState:
    """One model's state (M in front of every leaf once stacked). No PRNG key inside.

    Attributes:
      step: int32 [] optimiser updates done (strong type: a weak one recompiles on resume).
      params: the VAE's parameters, float32.
      opt_state: optax.inject_hyperparams(adam) state.
      disc_params, disc_opt_state: FactorVAE's discriminator and its own Adam state
        (optax.adam; its hyperparameters come from hparams); None for other objectives.
    """

    step: jax.Array
    params: Any
    opt_state: Any
    disc_params: Any = None
    disc_opt_state: Any = None


def optimizer(learning_rate) -> optax.GradientTransformation:
    return optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate)


def disc_optimizer(hp: dict) -> optax.GradientTransformation:
    """FactorVAE's discriminator Adam from this model's hparams (its state does not
    depend on them, so they are per-model arrays, not part of the checkpoint)."""
    return optax.adam(hp["disc_learning_rate"], b1=hp["disc_b1"], b2=hp["disc_b2"], eps=1e-8)


@functools.partial(jax.jit, static_argnums=0, static_argnames="disc")
def _init_state(model: models.VAE, learning_rate, key, disc=None) -> TrainState:
    x = jnp.zeros((1, model.num_points, model.num_joints), jnp.float32)
    params = model.init(key, x, key)["params"]
    opt_state = optimizer(learning_rate).init(params)
    state = TrainState(step=jnp.zeros((), jnp.int32), params=params, opt_state=opt_state)
    if disc is None:
        return state
    z = jnp.zeros((1, model.latent_dim), jnp.float32)
    disc_params = disc.init(jax.random.fold_in(key, DISC_TAG), z)["params"]
    disc_opt_state = optax.adam(1.0).init(disc_params)  # no hyperparameter in the state
    return state.replace(disc_params=disc_params, disc_opt_state=disc_opt_state)


def create_train_state(config, key) -> TrainState:
    """One model's initial state from ``config.model`` (and ``config.discriminator`` for
    factor_vae) and an init key."""
    disc = models.discriminator_from_config(config)
    model, lr = models.from_config(config), jnp.float32(config.learning_rate)
    return _init_state(model, lr, key, disc=disc)


def _state_sharding(config, num_models: int, placement=None):
    # Fresh and restored states must agree on this (committed) placement, or the chunk
    # compiles again after a resume.
    placement = sharding.plan(config, num_models) if placement is None else placement
    return placement.models


def init_states(config, keys, placement: sharding.Placement | None = None) -> TrainState:
    """Stacked initial states, one jitted init per model (so M cannot change a model).

    Args:
      keys: [M] model keys, not yet placed. placement: default ``sharding.plan(config, M)``.
    """
    model, lr = models.from_config(config), jnp.float32(config.learning_rate)
    disc = models.discriminator_from_config(config)  # FactorVAE's, else None
    one = [_init_state(model, lr, jax.random.fold_in(k, INIT_TAG), disc=disc) for k in keys]
    stacked = jax.tree.map(lambda *xs: jnp.stack(xs), *one)
    return sharding.put(stacked, _state_sharding(config, len(one), placement))


def abstract_states(config, num_models: int, placement: sharding.Placement | None = None):
    """ShapeDtypeStructs of the stacked states, placed as :func:`init_states` places them."""
    model, lr = models.from_config(config), jnp.float32(config.learning_rate)
    disc = models.discriminator_from_config(config)  # FactorVAE's, else None
    one = jax.eval_shape(functools.partial(_init_state, model, disc=disc), lr, jax.random.key(0))
    where = _state_sharding(config, num_models, placement)
    return jax.tree.map(
        lambda s: jax.ShapeDtypeStruct((num_models, *s.shape), s.dtype, sharding=where), one
    )
