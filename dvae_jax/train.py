"""Training: one model's pure step, the (beta x seed) grid vmapped once inside a scan chunk.

Models. The model axis M is the flattened (swept value x seed) grid of model_grid.py.
Every leaf of the stacked TrainState and every hparams array has M in front. The only
``jax.vmap`` over M is in :func:`train_chunk`. An objective's auxiliary network
(objectives.Auxiliary: FactorVAE's discriminator) and its optimiser state are TrainState
fields, updated in the same step by their own optimiser. This module knows nothing of
the evaluation: modes.py runs it after training.

Keys (typed, never stored): base = key(config.seed); model key = fold_in(base, seed id);
init key = fold_in(model key, INIT_TAG); step key = fold_in(model key, step); the data
order of epoch e = permutation by fold_in(fold_in(model key, SHUFFLE_TAG), e). So models
that share a seed id share their initial parameters and data order across beta (a beta
comparison is paired), and nothing about a model depends on M, on steps_per_chunk, or
on where a run was stopped and resumed (bit for bit on CPU; tests/test_train.py).

Data. The train split [N_train, T, J] stays on device. Step s uses batch b = s mod
steps_per_epoch of its epoch's permutation, positions [b B, (b+1) B); each epoch drops
the last N_train mod B positions (a different remainder every epoch). An objective of
input_kind "pairs" (objectives.Objective; weak supervision) draws its B pairs i.i.d. per
step instead, from fold_in(step key, pairs.PAIRS_TAG) over the train split's grid
indices (pairs.PairSpace, an unbatched input of the chunk): no permutation, and the
single-task objectives' data path is untouched. An epoch is still N_train // B steps.

Schedule. Adam at a constant learning rate (a per-model array injected every step):
nothing depends on num_epochs, so raising it on a finished run continues the run and
equals a run made with the larger value from the start.

Devices (sharding.py). States, hparams and keys are placed with M split over the
devices (``config.sharding = "models"``), or replicated with each model's batch split
(``"batch"``); the train split is replicated. The chunk is the same jitted function on
any placement: XLA partitions it from the inputs' shardings (tests/test_sharding.py).
"""

from __future__ import annotations

import dataclasses
import functools
import os
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax
from absl import logging

from dvae_jax import (
    checkpoint,
    config_checks,
    data,
    factor_grid,
    log,
    model_grid,
    models,
    objectives,
    pairs,
    sharding,
    train_state,
    watch,
)
from dvae_jax import robot as robot_lib

SHUFFLE_TAG = 0xFFFF_FFFE  # fold_in tags far above any step count, as train_state's


@dataclasses.dataclass(frozen=True)
class Setup:
    """What a chunk's trace depends on besides array shapes (a hashable static argument)."""

    model: models.VAE
    objective: str
    batch_size: int
    steps_per_epoch: int
    steps_per_chunk: int
    # sharding.Placement.batch: constrains each model's batch [B, T, J] to be split over
    # the devices (config.sharding = "batch"); None leaves placement to the inputs.
    batch_sharding: Any = None
    # objectives.auxiliary_network(config): (Auxiliary, its module), e.g. FactorVAE's
    # discriminator; None for objectives without one.
    aux: Any = None
    # How the scan is laid out (speed only; results do not depend on either):
    # unroll: lax.scan's unroll factor. gather: "step" gathers each step's batch from
    # the epoch permutation inside the scan (a cond draws the permutation at an epoch
    # start); "chunk" gathers every step's batch of the chunk before the scan.
    unroll: int = 1
    gather: str = "step"
    # mask_tail: steps >= end leave the states as they were (a select per state leaf and
    # step). False drops the mask: only for callers whose every chunk is whole (end - start
    # >= K), experiments/train_variants.py's timed chunks.
    mask_tail: bool = True
    # A "pairs" objective's pair law (objectives.pair_law: pairs.PairLaw); None for the
    # single-task objectives, whose batches are rows of the epoch permutation.
    pairs: Any = None
    # objectives.forward_options(config): static keywords of the objective's forward pass
    # (the weak objectives' selection), ((name, value), ...).
    options: tuple = ()


def train_step(
    state: train_state.TrainState,
    hparams: dict,
    batch,
    key,
    *,
    model,
    objective: str,
    aux=None,
    options=(),
):
    """One model, one Adam step (and, with an auxiliary network, its own step). Pure.

    Args:
      state: one model's TrainState.
      hparams: this model's scalars (beta, rec_sigma, learning_rate, ...).
      batch: [B, T, J] float32 normalised joints; for a "pairs" objective
        ``{"x": [B, 2, T, J], "changed": [B, K] bool}`` (:func:`pair_batch`).
      key: typed key for the reparameterisation noise (and the auxiliary step's, e.g.
        FactorVAE's code shuffle).
      model: the VAE module. objective: ``config.objective`` (an objectives.REGISTRY name).
      aux: ``objectives.auxiliary_network(config)``, (Auxiliary, module), else None.
      options: ``objectives.forward_options(config)``, static keywords of the forward.

    Returns:
      (new state, metrics): loss, rec, kl, mse scalars, kl_per_dim [L], and the
      objective's extra terms (objectives.loss_fn); with an auxiliary network also its
      loss (``Auxiliary.log_name``: factor_vae's disc_loss).
    """
    entry = objectives.get(objective)
    reads = () if aux is None else aux[0].reads

    def loss(params):
        out = objectives.forward(entry, model, params, batch, key, options)
        if aux is not None:
            # The auxiliary parameters are a constant of this loss: what reaches the
            # encoder through them never updates them.
            out = {**out, **aux[0].attach(aux[1], state.disc_params, out)}
        value, terms = objectives.loss_fn(objective, hparams, batch, out, state.step)
        return value, (terms, {k: out[k] for k in reads})

    (value, (terms, inputs)), grads = jax.value_and_grad(loss, has_aux=True)(state.params)
    hyper = {**state.opt_state.hyperparams, "learning_rate": hparams["learning_rate"]}
    opt_state = state.opt_state._replace(hyperparams=hyper)
    updates, opt_state = train_state.optimizer(hparams["learning_rate"]).update(
        grads, opt_state, state.params
    )
    params = optax.apply_updates(state.params, updates)
    new = state.replace(step=state.step + 1, params=params, opt_state=opt_state)
    metrics = {"loss": value, **terms}
    if aux is not None:
        new, metrics[aux[0].log_name] = auxiliary_step(
            new, hparams, inputs, jax.random.fold_in(key, train_state.DISC_TAG), aux=aux
        )
    return new, metrics


def auxiliary_step(state: train_state.TrainState, hparams: dict, inputs: dict, key, *, aux):
    """The auxiliary network's update on this step's VAE forward pass (FactorVAE: the
    discriminator on the codes z and their per-column shuffle).

    Both updates of a step start from the same auxiliary parameters, as the two
    ``minimize`` ops of disentanglement_lib's train op: the VAE step above leaves
    ``state.disc_params`` as they were.

    Args:
      state: one model's TrainState (disc_params, disc_opt_state are updated).
      hparams: this model's scalars (FactorVAE: disc_learning_rate, disc_b1, disc_b2).
      inputs: the forward pass's ``Auxiliary.reads`` (FactorVAE: z [B, L]); no gradient
        reaches the encoder from here.
      key: typed key of the auxiliary loss (FactorVAE: the per-column shuffle).
      aux: (Auxiliary, module).

    Returns:
      (new state, the auxiliary loss before its update).
    """
    entry, module = aux
    inputs = jax.lax.stop_gradient(inputs)

    def loss(disc_params):
        return entry.loss(module, disc_params, inputs, key)

    value, grads = jax.value_and_grad(loss)(state.disc_params)
    tx = entry.optimizer(hparams)
    updates, disc_opt_state = tx.update(grads, state.disc_opt_state, state.disc_params)
    disc_params = optax.apply_updates(state.disc_params, updates)
    return state.replace(disc_params=disc_params, disc_opt_state=disc_opt_state), value


def epoch_order(model_key, epoch, num_train: int):
    """One model's data order for an epoch: [N_train] int32 permutation."""
    key = jax.random.fold_in(jax.random.fold_in(model_key, SHUFFLE_TAG), epoch)
    return jax.random.permutation(key, num_train).astype(jnp.int32)


def pair_batch(train_x, space, step_key, batch_size: int, law):
    """One model's pair batch of a step: ``{"x": [B, 2, T, J], "changed": [B, K] bool}``.

    The pairs are ``law.sample(fold_in(step_key, pairs.PAIRS_TAG), B, space)``: the step
    key itself stays the forward pass's noise key.
    """
    idx1, idx2, changed = law.sample(
        jax.random.fold_in(step_key, pairs.PAIRS_TAG), batch_size, space
    )
    return {"x": pairs.gather(train_x, space, idx1, idx2), "changed": changed}


def train_chunk(states, hparams, train_x, model_keys, start, end, space=None, *, setup: Setup):
    """K = setup.steps_per_chunk steps of every model, as one lax.scan.

    Args:
      states: TrainState with M in front. hparams: dict of [M] arrays.
      train_x: [N_train, T, J] float32, shared by all models.
      model_keys: [M] typed keys. start, end: int32 [] global steps; steps >= end are
        computed but not applied (a run's last chunk), so every chunk has one trace.
      space: pairs.PairSpace of the train split (train_x's rows), shared by all models;
        needed with ``setup.pairs`` (a "pairs" objective), else None.

    Returns:
      (states after min(K, end - start) steps, metrics: name -> [K, M] or [K, M, L]).
    """
    bsz, spe = setup.batch_size, setup.steps_per_epoch
    num_train = train_x.shape[0]
    # aux only where there is one, so a step without it keeps its two keywords.
    extra = {} if setup.aux is None else {"aux": setup.aux}
    if setup.options:
        extra["options"] = setup.options
    step_fn = functools.partial(train_step, model=setup.model, objective=setup.objective, **extra)
    by_pairs = setup.pairs is not None  # the batch source, static
    if by_pairs and (space is None or setup.gather != "step"):
        raise ValueError(
            'a "pairs" objective draws its pairs per step: it needs space and gather = "step"'
        )

    def one_model(state, hp, order, model_key, step, refresh, batch):
        step_key = jax.random.fold_in(model_key, step)
        if by_pairs:
            batch = pair_batch(train_x, space, step_key, bsz, setup.pairs)
        elif batch is None:  # gather == "step"
            epoch, b = step // spe, step % spe
            order = jax.lax.cond(
                refresh | (b == 0),
                lambda: epoch_order(model_key, epoch, num_train),
                lambda: order,
            )
            batch = train_x[jax.lax.dynamic_slice_in_dim(order, b * bsz, bsz)]
        if setup.batch_sharding is not None:
            batch = jax.lax.with_sharding_constraint(batch, setup.batch_sharding)
        state, metrics = step_fn(state, hp, batch, step_key)
        return state, order, metrics

    # The one vmap over the model axis. step and refresh are shared (unbatched), so the
    # cond above stays a real branch: the permutation is drawn once per epoch. train_x
    # and space are closed over: every model reads the same arrays.
    all_models = jax.vmap(one_model, in_axes=(0, 0, 0, 0, None, None, 0))

    def body(carry, xs):
        states, orders = carry
        i, batches = xs
        step = start + i
        new, orders, metrics = all_models(
            states, hparams, orders, model_keys, step, i == 0, batches
        )
        # Masking instead of a cond: only the last chunk of a run has steps to drop, and
        # one program serves every chunk. Its selects cost ~1.5 % of an H100 step
        # (experiments/results/train_gpu.md, gather_unroll2_nomask), about what a second
        # program's compile for the last chunk would take back.
        if setup.mask_tail:
            keep = step < end
            new = jax.tree.map(lambda n, o: jnp.where(keep, n, o), new, states)
        return (new, orders), metrics

    num_models, k = model_keys.shape[0], setup.steps_per_chunk
    steps = jnp.arange(k, dtype=jnp.int32)
    if by_pairs:  # no permutation to carry
        xs, orders = (steps, None), jnp.zeros((num_models, 0), jnp.int32)
    elif setup.gather == "chunk":
        batches = jax.vmap(chunk_batches, in_axes=(0, None, None, None))(
            model_keys, train_x, start, setup
        )  # [M, K, B, T, J]
        xs, orders = (steps, jnp.swapaxes(batches, 0, 1)), jnp.zeros((num_models, 0), jnp.int32)
    else:
        xs, orders = (steps, None), jnp.zeros((num_models, num_train), jnp.int32)
    (states, _), metrics = jax.lax.scan(body, (states, orders), xs, unroll=setup.unroll)
    return states, metrics


def chunk_batches(model_key, train_x, start, setup: Setup):
    """One model's batches of the K steps from ``start``: [K, B, T, J], the same rows the
    per-step gather takes (epoch e's permutation, positions [b B, (b+1) B))."""
    bsz, spe, k = setup.batch_size, setup.steps_per_epoch, setup.steps_per_chunk
    first = start // spe
    # The chunk meets at most this many epochs (a static count).
    epochs = first + jnp.arange((k - 1) // spe + 2, dtype=jnp.int32)
    orders = jax.vmap(lambda e: epoch_order(model_key, e, train_x.shape[0]))(epochs)
    steps = start + jnp.arange(k, dtype=jnp.int32)
    rows = (steps % spe)[:, None] * bsz + jnp.arange(bsz, dtype=jnp.int32)[None]  # [K, B]
    return train_x[orders[(steps // spe - first)[:, None], rows]]


# --- the loop -------------------------------------------------------------------------


def chunk_layout(config) -> tuple[int, str]:
    """(scan unroll, batch gather) of config's chunks, "auto" and 0 resolved.

    batch_gather "auto": "chunk" (a chunk's batches gathered before its scan) on an
    accelerator for a single-task objective, else "step": a "pairs" objective draws its
    pairs per step, on a CPU the chunk gather gained nothing, and under
    ``sharding = "batch"`` (one model's batch split over devices) it is not measured.
    scan_unroll 0: 2 with the chunk gather, 1 with the step gather (the two combinations
    measured; configs/default.py).
    """
    gather = str(config.batch_gather)
    if gather == "auto":
        by_pairs = objectives.get(config.objective).input_kind == "pairs"
        chunk = not by_pairs and jax.default_backend() != "cpu" and config.sharding != "batch"
        gather = "chunk" if chunk else "step"
    return int(config.scan_unroll) or (2 if gather == "chunk" else 1), gather


def jit_chunk(placement: sharding.Placement):
    """:func:`train_chunk` under jit, states donated. The inputs arrive placed; the new
    states keep the model sharding and the metrics come back replicated, so every process
    of a multi-host run can read them."""
    return jax.jit(
        train_chunk,
        static_argnames="setup",
        donate_argnums=0,
        out_shardings=(placement.models, placement.replicated),
    )


def train(config, workdir: str):
    """Trains (or resumes) the whole grid in ``workdir``.

    Returns:
      (states with M in front, models table).
    """
    sharding.initialize_distributed(config)  # before anything touches a device
    train_idx, _ = config_checks.validate_config(config)
    os.makedirs(workdir, exist_ok=True)
    primary = jax.process_index() == 0  # the one process of a multi-host run that logs
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    train_x = dataset.joints[jnp.asarray(train_idx)]
    table = model_grid.model_table(config)
    num_models, bsz = len(table), int(config.batch_size)
    spe = len(train_idx) // bsz
    model, k = models.from_config(config), int(config.steps_per_chunk)
    unroll, gather = chunk_layout(config)
    placement = sharding.plan(config, num_models)
    setup = Setup(
        model,
        config.objective,
        bsz,
        spe,
        k,
        batch_sharding=placement.batch,
        aux=objectives.auxiliary_network(config),
        pairs=objectives.pair_law(config),
        options=objectives.forward_options(config),
        unroll=unroll,
        gather=gather,
    )
    # The sampler's view of the train split, built once (None for single tasks).
    space = None
    if setup.pairs is not None:
        space = pairs.pair_space(train_idx, factor_grid.factor_sizes(config.data))
    hp, keys = model_grid.model_hparams(config, table), model_grid.model_keys(config, table)

    mngr = checkpoint.manager(workdir, int(config.keep))
    meta = checkpoint.fingerprint(config, table)
    abstract = train_state.abstract_states(config, num_models, placement)
    states, step = checkpoint.restore(mngr, abstract, meta)
    if primary:  # only now: a refused resume (ConfigError above) leaves the old file
        checkpoint.write_config(config, workdir)
    if states is None:
        states = train_state.init_states(config, keys, placement)
    # Committed inputs carry the placement into the chunk; GSPMD propagates it inside.
    hp, keys = sharding.put((hp, keys), placement.models)
    train_x, space = sharding.put((train_x, space), placement.replicated)
    logging.info("placement: %s", placement.describe())
    num_steps = int(config.num_epochs) * spe
    grid = "; ".join(model_grid.describe_model(m) for m in table)
    logging.info(
        "%d models (%s), %d train tasks, %d steps/epoch", num_models, grid, len(train_idx), spe
    )
    logging.info(
        "step %d of %d, chunks of %d steps (scan unroll %d, %s gather)",
        step,
        num_steps,
        k,
        unroll,
        gather,
    )

    every = int(config.mig_every_epochs)
    mig = watch.mig_probe(config, dataset, setup.model) if every else None
    every = every if mig else 0

    chunk_fn = jit_chunk(placement)
    writer = log.MetricsWriter(workdir, step) if primary else None
    history = log.read_metrics(workdir) if writer else []  # rows <= step, after the writer
    level, factor = watch.loss_levels(history, num_models), float(config.divergence_factor)
    progress = log.Progress(num_steps, num_models * bsz, step)
    pending, chunks = [], 0
    try:
        while step < num_steps:
            end = min(step + setup.steps_per_chunk, num_steps)
            states, metrics = chunk_fn(
                states, hp, train_x, keys, jnp.int32(step), jnp.int32(end), space, setup=setup
            )
            metrics = {k: v[: end - step] for k, v in jax.device_get(metrics).items()}
            watch.check_finite(metrics["loss"], step, table, spe, level, factor)
            pending.append(metrics)
            prev, step, chunks = step, end, chunks + 1
            crossed = every and (step // spe) // every > (prev // spe) // every
            extra = {"mig": mig(sharding.to_host(states.params, placement))} if crossed else {}
            if chunks % int(config.log_every_chunks) == 0 or step == num_steps or extra:
                means = {
                    k: np.concatenate([p[k] for p in pending]).mean(axis=0) for k in pending[0]
                }
                rows = log.chunk_rows(step, step / spe, table, means, extra)
                if writer:
                    writer.write(rows)
                history = (history + rows)[-watch.RECENT_ROWS * num_models :]
                level = watch.loss_levels(history, num_models)
                rate, eta = progress.update(step)
                log.progress_line(step, num_steps, step / spe, rate, eta, means)
                pending = []
            if chunks % int(config.checkpoint_every_chunks) == 0 or step == num_steps:
                checkpoint.save(mngr, step, states, meta)
    finally:
        checkpoint.close(mngr)
        if writer:
            writer.close()
    return states, table
