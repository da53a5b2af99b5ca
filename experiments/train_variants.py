"""Shared by the training benchmarks: the network's analytic work per sample, and the
chunk-layout variants of issue #18 (bench_train_floor.py measures them, profile_train.py
traces them), and :class:`ChunkRunner`, the timed chunk all three scripts run.

A variant is Setup overrides plus whether Adam runs on one raveled parameter vector per
model (``optax.flatten``); :func:`use_variant` installs the optimizer while a variant is
built and run.
"""

import contextlib
import time

import jax
import jax.numpy as jnp
import optax

from dvae_jax import model_grid, models, train, train_state

VARIANTS = {  # name -> (Setup overrides, flat Adam)
    # Setup's own defaults: unroll 1 and the per-step gather, the trainer's layout until
    # 2026-12-22 (since then configs/default.py's "auto" runs gather_unroll2 on an
    # accelerator for the single-task objectives; train.chunk_layout)
    "base": ({}, False),
    "unroll2": ({"unroll": 2}, False),
    "unroll4": ({"unroll": 4}, False),
    "chunk_gather": ({"gather": "chunk"}, False),
    # the two levers that leave the checkpoints' layout as it is (config.batch_gather,
    # config.scan_unroll)
    "gather_unroll2": ({"gather": "chunk", "unroll": 2}, False),
    # the same without the per-step mask of a run's last chunk (Setup.mask_tail; the
    # benchmarks' chunks are whole): what the mask's selects cost
    "gather_unroll2_nomask": ({"gather": "chunk", "unroll": 2, "mask_tail": False}, False),
    "flat_adam": ({}, True),
    "all": ({"gather": "chunk", "unroll": 2}, True),
}


def flat_optimizer(learning_rate) -> optax.GradientTransformation:
    """train_state.optimizer on one raveled vector: the same Adam, elementwise."""
    return optax.flatten(optax.inject_hyperparams(optax.adam)(learning_rate=learning_rate))


@contextlib.contextmanager
def use_variant(name: str):
    """Yields the variant's Setup overrides, with its optimizer installed meanwhile."""
    overrides, flat = VARIANTS[name]
    real = train_state.optimizer
    train_state.optimizer = flat_optimizer if flat else real
    jax.clear_caches()  # the jitted init and step look the optimizer up when traced
    try:
        yield overrides
    finally:
        train_state.optimizer = real
        jax.clear_caches()


def forward_macs(config) -> int:
    """Multiply-adds of one forward pass of one sample (convs, transposed convs, dense)."""
    m, t, j = config.model, config.data.num_points, 4
    chans, k, h, lat = tuple(m.channels), m.kernel_size, m.hidden_dim, m.latent_dim
    macs, c_in, length = 0, j, t
    for c in chans:  # stride 2: T/2 outputs, k C_in C_out each
        length //= 2
        macs += length * k * c_in * c
        c_in = c
    flat = length * chans[-1]
    macs += flat * h + h * 2 * lat  # encoder dense layers
    macs += lat * h + h * flat  # decoder dense layers
    for c in (*reversed(chans[:-1]), j):  # each input row meets all k taps
        macs += length * k * c_in * c
        length, c_in = length * 2, c
    return macs


class ChunkRunner:
    """``train.train_chunk`` of M β = 1 models of ``config`` on ``train_x``, jitted with
    donation, compiled and warmed by one chunk; :meth:`run` times further chunks.

    Args:
      config: the run config (its betas and num_seeds are set to (1.0,) and M).
      num_models: M. train_x: [N_train, T, J] on device. steps: K, at most an epoch.
      **overrides: Setup fields (a variant's layout).
    """

    def __init__(self, config, num_models: int, train_x, steps: int, **overrides):
        config.betas, config.num_seeds = (1.0,), num_models
        table = model_grid.model_table(config)
        self.keys = model_grid.model_keys(config, table)
        self.states = train_state.init_states(config, self.keys)
        self.hp = model_grid.model_hparams(config, table)
        self.num_params = sum(x.size for x in jax.tree.leaves(self.states.params)) // num_models
        self.train_x, self.samples_per_step = train_x, num_models * config.batch_size
        spe = train_x.shape[0] // config.batch_size
        self.setup = train.Setup(
            models.from_config(config),
            "beta_vae",
            config.batch_size,
            spe,
            min(steps, spe),
            **overrides,
        )
        self.k = self.setup.steps_per_chunk
        self._fn = jax.jit(train.train_chunk, static_argnames="setup", donate_argnums=0)
        self._chunks = 0
        t0 = time.perf_counter()
        self.run(1)
        self.compile_s = time.perf_counter() - t0  # the first chunk, compile included

    def run(self, chunks: int) -> float:
        """Runs ``chunks`` more chunks (no step is masked) and returns their seconds."""
        big = jnp.int32(2**30)
        t0 = time.perf_counter()
        for _ in range(chunks):
            start = jnp.int32(self._chunks * self.k)
            self.states, metrics = self._fn(
                self.states, self.hp, self.train_x, self.keys, start, big, setup=self.setup
            )
            self._chunks += 1
        jax.block_until_ready((self.states, metrics))
        return time.perf_counter() - t0
