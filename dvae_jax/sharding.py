"""Where the training arrays live: a 1-D device mesh and the NamedShardings on it.

Two ways to use several devices, chosen by ``config.sharding``:

- ``"models"`` (default): the model axis M of every TrainState leaf, of the hparams and
  of the model keys is split over a mesh axis ``"models"``, M / D models per device. The
  train split [N_train, T, J] is replicated. Models never talk to each other, so the
  compiled chunk has no collectives in its steps; only the chunk's metrics [K, M] are
  gathered (replicated on output, so every host can read them).
- ``"batch"``: for one big model (or few), every leaf is replicated and each model's
  batch [B, T, J] is split over a mesh axis ``"batch"`` by a sharding constraint inside
  the chunk; GSPMD turns the batch mean of the loss into an all-reduce of the gradients.
- ``"none"``: one device (every device, replicated, when several processes run).

Nothing here vmaps, maps or communicates by hand: the chunk is the same jitted function
whatever the placement, and XLA's SPMD partitioner propagates the input shardings.

If the split axis (M, or B) is not a multiple of the D devices, a single process uses the
largest divisor of it that is <= D devices (one device if that is 1), with a warning; a
multi-process run, whose mesh must span every process, replicates instead.

Several hosts: ``config.distributed = True`` makes :func:`initialize_distributed` call
``jax.distributed.initialize`` before anything touches a device; every process then runs
the same program on the global mesh (``jax.devices()`` lists all hosts' devices).
"""

from __future__ import annotations

import dataclasses
import os

import jax
import numpy as np
from absl import logging
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from dvae_jax.errors import ConfigError

MODES = ("models", "batch", "none")


@dataclasses.dataclass(frozen=True)
class Placement:
    """A 1-D mesh and what is split over it. Hashable (a jit static argument may hold it).

    Attributes:
      mesh: 1-D ``jax.sharding.Mesh``; its axis is named ``"models"`` or ``"batch"``.
      split_models: the leading M axis of states, hparams and keys is split over the mesh.
      split_batch: each model's [B, ...] batch is split over the mesh.
    """

    mesh: Mesh
    split_models: bool = False
    split_batch: bool = False

    @property
    def num_devices(self) -> int:
        return int(self.mesh.devices.size)

    @property
    def replicated(self) -> NamedSharding:
        """Every device holds the whole array (the train split, the chunk's metrics)."""
        return NamedSharding(self.mesh, P())

    @property
    def models(self) -> NamedSharding:
        """For arrays with M in front: TrainState leaves, hparams [M], keys [M]."""
        return NamedSharding(self.mesh, P("models")) if self.split_models else self.replicated

    @property
    def batch(self) -> NamedSharding | None:
        """The constraint on one model's batch [B, T, J] inside the chunk, or None."""
        return NamedSharding(self.mesh, P("batch")) if self.split_batch else None

    def describe(self) -> str:
        what = "models" if self.split_models else "batch" if self.split_batch else "nothing"
        kind = self.mesh.devices.flat[0].platform
        return f"{self.num_devices} {kind} device(s), {what} split over them"


def initialize_distributed(config) -> None:
    """``jax.distributed.initialize`` if ``config.distributed``; call before any device use.

    Coordinator address, process count and process id come from the config fields when
    set (``coordinator_address``, ``num_processes`` > 0, ``process_id`` >= 0), else from
    ``JAX_COORDINATOR_ADDRESS`` / ``JAX_NUM_PROCESSES`` / ``JAX_PROCESS_ID``, else from
    JAX's cluster auto-detection (SLURM, Open MPI, Kubernetes, TPU). Calling it twice
    (train, then evaluate in the same process) is harmless.
    """
    if not config.distributed or jax.distributed.is_initialized():
        return

    def pick(value, env: str, unset):
        if value != unset:
            return value
        raw = os.environ.get(env)
        return type(unset)(raw) if raw else None

    kwargs = {
        "coordinator_address": pick(str(config.coordinator_address), "JAX_COORDINATOR_ADDRESS", ""),
        "num_processes": pick(int(config.num_processes), "JAX_NUM_PROCESSES", 0),
        "process_id": pick(int(config.process_id), "JAX_PROCESS_ID", -1),
    }
    jax.distributed.initialize(**kwargs)
    logging.info(
        "jax.distributed: process %d of %d, %d local / %d global devices",
        jax.process_index(),
        jax.process_count(),
        jax.local_device_count(),
        jax.device_count(),
    )


def _largest_divisor(n: int, at_most: int) -> int:
    return max(d for d in range(1, min(n, at_most) + 1) if n % d == 0)


def _mesh(devices, axis: str) -> Mesh:
    return Mesh(np.asarray(devices, dtype=object), (axis,))


def single_device() -> Placement:
    """Everything on the first device (evaluation, and the one-device fallback)."""
    return Placement(_mesh(jax.devices()[:1], "models"))


def plan(config, num_models: int) -> Placement:
    """The placement of a run of ``num_models`` models from ``config.sharding``.

    Logs a warning saying why when not every device gets an equal share.
    """
    mode = str(config.sharding)
    if mode not in MODES:
        raise ConfigError(f"sharding = {mode!r} not in {MODES}.")
    devices = jax.devices()
    multi = jax.process_count() > 1
    if mode == "none":
        return Placement(_mesh(devices, "models")) if multi else single_device()
    axis, size = ("models", num_models) if mode == "models" else ("batch", int(config.batch_size))
    what = "the number of models M" if axis == "models" else "batch_size"
    split = {"split_models": axis == "models", "split_batch": axis == "batch"}
    d = len(devices)
    if size % d == 0:
        return Placement(_mesh(devices, axis), **split)
    if multi:
        logging.warning(
            "sharding=%r: %s = %d is not a multiple of the %d devices of %d processes; "
            "replicating on all of them instead (no speed-up). Choose a multiple of %d.",
            mode, what, size, d, jax.process_count(), d,
        )  # fmt: skip
        return Placement(_mesh(devices, axis))
    use = _largest_divisor(size, d)
    logging.warning(
        "sharding=%r: %s = %d is not a multiple of the %d devices; using %d device(s) "
        "(%d each). Choose a multiple of %d to use them all.",
        mode, what, size, d, use, size // use, d,
    )  # fmt: skip
    if use == 1:
        return single_device()
    return Placement(_mesh(devices[:use], axis), **split)


def put(tree, sharding: NamedSharding):
    """``tree`` with every leaf placed on ``sharding`` (typed PRNG keys included).

    One process: ``jax.device_put``. Several: each leaf must hold the same value on every
    process (it is built from the config there); each process places the parts its own
    devices hold, from a host copy.
    """
    if jax.process_count() == 1:
        return jax.device_put(tree, sharding)

    def one(x):
        if jax.dtypes.issubdtype(x.dtype, jax.dtypes.prng_key):
            impl = jax.random.key_impl(x)
            return jax.random.wrap_key_data(one(jax.random.key_data(x)), impl=impl)
        host = np.asarray(x)
        return jax.make_array_from_callback(host.shape, sharding, lambda idx: host[idx])

    return jax.tree.map(one, tree)


def gather(tree, placement: Placement):
    """``tree`` replicated on every device of the placement, so any host can read it."""
    return jax.jit(lambda t: t, out_shardings=placement.replicated)(tree)


def to_host(tree, placement: Placement):
    """NumPy copy of ``tree``; arrays split over several processes are gathered first."""
    if all(x.is_fully_addressable for x in jax.tree.leaves(tree)):
        return jax.device_get(tree)
    return jax.device_get(gather(tree, placement))
