"""Decoding test tasks, batched: reconstruction errors and ISO 9283 scores of M models.

Every pass takes a codec as two pure functions, ``encode_fn(params, x [B, T, J]) ->
(μ, log σ²) [B, L]`` and ``decode_fn(params, z [B, L]) -> x̂ [B, T, J]`` (normalised
joints; ``model_fns`` adapts the Linen VAE), stacked params with the model axis M in
front, the dataset's joints on device and the dataset rows to score. One jitted chunk
function per pass, ``jax.vmap`` over the models inside it, a fixed chunk size (the last
chunk padded), so each pass compiles once; ``decode_batch`` decoder rows per model per
chunk bound memory.

* reconstruction: z = μ(x), decoded mean x̂; MSE in normalised joint units (the paper's
  Rec_loss), joint errors in rad / m, pen-tip error by FK in m;
* ISO 9283: n decodings z = μ + σ ε, attained = FK of the denormalised decodings,
  commanded = FK of the task's own joints, AT and RT per task (``metrics.iso9283``);
* for the MJX replay: the denormalised decoded means (``decoded_means``) and the n
  decodings of the ISO pass (``decodings``), as joint paths.

The noise of dataset row r is ``normal(fold_in(key, r))``: every model sees the same ε
for the same task (common random numbers), and scores do not depend on chunking.
"""

from __future__ import annotations

import functools
import time

import jax
import jax.numpy as jnp
import numpy as np
from absl import logging

from dvae_jax import data
from dvae_jax import robot as robot_lib
from dvae_jax.metrics import iso9283


@functools.cache
def model_fns(model):
    """(encode_fn, decode_fn) of a Linen VAE: (params, x [B,T,J]) -> (μ, log σ²) [B,L];
    (params, z [B,L]) -> x̂ [B,T,J], normalised."""
    enc = type(model).encode
    dec = type(model).decode

    def encode_fn(params, x):
        return model.apply({"params": params}, x, method=enc)

    def decode_fn(params, z):
        return model.apply({"params": params}, z, method=dec)

    # Cached per model (Linen modules hash by their fields): the same functions each call,
    # so the jitted chunks, which take them as static arguments, compile once per model.
    return encode_fn, decode_fn


def num_selected(num_available: int, num: int) -> int:
    """How many tasks :func:`select_tasks` returns from ``num_available`` (all when num <= 0)."""
    return num_available if num <= 0 else min(int(num), num_available)


def select_tasks(test_idx, num: int, key) -> np.ndarray:
    """A seeded subset of ``num`` test indices (all when num <= 0), sorted: -> [N] int32."""
    test_idx = np.asarray(test_idx, np.int32)
    if num_selected(len(test_idx), num) == len(test_idx):
        return test_idx
    pick = np.asarray(jax.random.permutation(key, len(test_idx)))[:num]
    return np.sort(test_idx[pick])


def reconstruction_task_stats(x, x_hat, robot: robot_lib.Scara):
    """Per-task reconstruction errors.

    Args:
      x, x_hat: [..., T, J] input and decoded joints, normalised to [-1, 1].

    Returns:
      dict of [...] arrays: ``mse`` (normalised), ``task_max``, ``task_sq`` (m, m²:
      max and mean square of the pen-tip distance over T), and [..., J] ``joint_max_abs``,
      ``joint_sq`` (rad or m, rad² or m²: over T).
    """
    err = x_hat - x
    lim = robot.limits_array(x.dtype)
    # The error scaled by the half-range, not a difference of two denormalised values,
    # so float32 cancellation does not add noise to a small error.
    q_err = err * (0.5 * (lim[:, 1] - lim[:, 0]))
    p_err = jnp.linalg.norm(
        data.joints_to_paths(x_hat, robot) - data.joints_to_paths(x, robot), axis=-1
    )
    return {
        "mse": jnp.mean(err * err, axis=(-2, -1)),
        "joint_max_abs": jnp.max(jnp.abs(q_err), axis=-2),
        "joint_sq": jnp.mean(q_err * q_err, axis=-2),
        "task_max": jnp.max(p_err, axis=-1),
        "task_sq": jnp.mean(p_err * p_err, axis=-1),
    }


def summarize_reconstruction(stats) -> list[dict]:
    """Per-task stats ([M, N] / [M, N, J] arrays) -> one dict of floats per model."""
    out = []
    for m in range(stats["mse"].shape[0]):
        row = {
            "rec_loss": float(np.mean(stats["mse"][m])),
            "rec_loss_std": float(np.std(stats["mse"][m])),
            "task_error_rms_m": float(np.sqrt(np.mean(stats["task_sq"][m]))),
            "task_error_max_m": float(np.max(stats["task_max"][m])),
        }
        for j, (name, unit) in enumerate(
            zip(robot_lib.JOINT_NAMES, robot_lib.JOINT_UNITS, strict=True)
        ):
            row[f"joint_rms_{name}_{unit}"] = float(np.sqrt(np.mean(stats["joint_sq"][m, :, j])))
            row[f"joint_max_abs_{name}_{unit}"] = float(np.max(stats["joint_max_abs"][m, :, j]))
        out.append(row)
    return out


def sample_decodings(encode_fn, decode_fn, params, x, keys, num_decodings: int):
    """n decodings per task, z = μ + σ ε with ε from the task's own key.

    Args:
      params: one model's params; x: [B, T, J] normalised; keys: [B] typed keys.

    Returns:
      (x_samples [B, n, T, J] normalised, μ [B, L], log σ² [B, L]).
    """
    mu, logvar = encode_fn(params, x)
    z = sample_codes(mu, logvar, keys, num_decodings)
    xs = decode_fn(params, z.reshape(-1, mu.shape[-1]))
    return xs.reshape(x.shape[0], num_decodings, *x.shape[1:]), mu, logvar


def sample_codes(mu, logvar, keys, num_decodings: int):
    """z = μ + σ ε, n codes per task with ε from the task's own key: μ, log σ² [B, L],
    keys [B] -> [B, n, L]."""
    eps = jax.vmap(lambda k: jax.random.normal(k, (num_decodings, mu.shape[-1]), mu.dtype))(keys)
    return mu[:, None] + jnp.exp(0.5 * logvar)[:, None] * eps


def decode_mean(encode_fn, decode_fn, params, x):
    """Decoded mean x̂ = decode(μ(x)) of one model: [B, T, J] -> [B, T, J] normalised."""
    return decode_fn(params, encode_fn(params, x)[0])


def task_keys(key, idx):
    """One key per dataset row: [B] int -> [B] typed keys (independent of batching)."""
    return jax.vmap(lambda i: jax.random.fold_in(key, i))(jnp.asarray(idx))


def kl_per_code(mu, logvar):
    """KL(q(z|x) ‖ N(0, I)) per code: [..., L] -> [..., L] nats."""
    return 0.5 * (mu * mu + jnp.exp(logvar) - logvar - 1.0)


def _padded_chunks(idx: np.ndarray, size: int) -> np.ndarray:
    """[N] -> [C, size]; the last chunk repeats the final index (its results are dropped)."""
    size = max(1, min(int(size), len(idx)))
    num = -(-len(idx) // size)
    pad = np.full(num * size - len(idx), idx[-1], idx.dtype)
    return np.concatenate([idx, pad]).reshape(num, size)


def _map_chunks(fn, args, idx: np.ndarray, size: int, what: str):
    """Runs jitted ``fn(*args, chunk)`` over chunks; concatenates outputs [M, C, ...].

    Chunk c + 1 is dispatched before chunk c is copied to the host, so the device does
    not wait on the copy; the log counts chunks whose results are on the host.
    """
    chunks = _padded_chunks(idx, size)
    outs, pending, t0 = [], None, time.time()

    def collect(res):
        outs.append(jax.device_get(res))
        c = len(outs)
        if c == 1 or c == len(chunks) or c % max(1, len(chunks) // 10) == 0:
            done = min(c * chunks.shape[1], len(idx))
            logging.info("%s: %d/%d tasks, %.1f s", what, done, len(idx), time.time() - t0)

    for chunk in chunks:
        res = fn(*args, jnp.asarray(chunk))
        if pending is not None:
            collect(pending)
        pending = res
    collect(pending)
    return jax.tree.map(lambda *a: np.concatenate(a, axis=1)[:, : len(idx)], *outs)


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _reconstruction_chunk(encode_fn, decode_fn, robot, params, joints, chunk):
    x = joints[chunk]

    def one(p):
        mu, _ = encode_fn(p, x)
        return reconstruction_task_stats(x, decode_fn(p, mu), robot)

    return jax.vmap(one)(params)


def reconstruction(encode_fn, decode_fn, params, joints, idx, robot, batch: int):
    """Decoded-mean errors of every model on tasks ``idx``: -> dict of [M, N(, J)] arrays."""
    fn = functools.partial(_reconstruction_chunk, encode_fn, decode_fn, robot)
    return _map_chunks(fn, (params, joints), idx, batch, "reconstruction")


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _iso_chunk(encode_fn, decode_fn, robot, num_decodings, params, joints, key, chunk):
    x = joints[chunk]
    keys = task_keys(key, chunk)
    commanded = data.joints_to_paths(x, robot)

    def one(p):
        xs, mu, logvar = sample_decodings(encode_fn, decode_fn, p, x, keys, num_decodings)
        s = iso9283.path_scores(data.joints_to_paths(xs, robot), commanded)
        return {
            "accuracy": s.accuracy,
            "repeatability": s.repeatability,
            "kl": kl_per_code(mu, logvar),
        }

    return jax.vmap(one)(params)


def iso_scores(encode_fn, decode_fn, params, joints, idx, robot, num_decodings, key, batch):
    """ISO 9283 AT, RT (m) and KL per code (nats) of every model on tasks ``idx``.

    Returns:
      dict with ``accuracy``, ``repeatability`` [M, N] m and ``kl`` [M, N, L] nats.
    """
    fn = functools.partial(_iso_chunk, encode_fn, decode_fn, robot, int(num_decodings))
    tasks_per_chunk = max(1, int(batch) // int(num_decodings))
    return _map_chunks(fn, (params, joints, key), idx, tasks_per_chunk, "ISO 9283")


@functools.partial(jax.jit, static_argnums=(0, 1, 2))
def _decoded_chunk(encode_fn, decode_fn, robot, params, joints, chunk):
    x = joints[chunk]

    def one(p):
        mu, logvar = encode_fn(p, x)
        return {
            "joints": robot_lib.denormalize(decode_fn(p, mu), robot),
            "kl": kl_per_code(mu, logvar),
        }

    return jax.vmap(one)(params)


def decoded_means(encode_fn, decode_fn, params, joints, idx, robot, batch: int):
    """Decoded means of every model on tasks ``idx``, denormalised (for the MJX replay).

    Returns:
      dict with ``joints`` [M, N, T, J] (rad, m) and ``kl`` [M, N, L] nats.
    """
    fn = functools.partial(_decoded_chunk, encode_fn, decode_fn, robot)
    return _map_chunks(fn, (params, joints), idx, batch, "decoded means")


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3))
def _decodings_chunk(encode_fn, decode_fn, robot, num_decodings, params, joints, key, chunk):
    x = joints[chunk]
    keys = task_keys(key, chunk)  # the noise of _iso_chunk: the same n decodings

    def one(p):
        xs, _, _ = sample_decodings(encode_fn, decode_fn, p, x, keys, num_decodings)
        return robot_lib.denormalize(xs, robot)

    return jax.vmap(one)(params)


def decodings(encode_fn, decode_fn, params, joints, idx, robot, num_decodings, key, batch):
    """The n decodings that :func:`iso_scores` scores, denormalised (for the MJX replay).

    Same key, same rows -> the same ε as ``iso_scores``. Returns [M, N, n, T, J] (rad, m).
    """
    fn = functools.partial(_decodings_chunk, encode_fn, decode_fn, robot, int(num_decodings))
    tasks_per_chunk = max(1, int(batch) // int(num_decodings))
    return _map_chunks(fn, (params, joints, key), idx, tasks_per_chunk, "decodings")


def summarize_iso(scores, inactive_kl: float) -> list[dict]:
    """ISO and KL arrays [M, N(, L)] -> one dict of floats per model (mean ± std over tasks)."""
    out = []
    for m in range(scores["accuracy"].shape[0]):
        at, rt = scores["accuracy"][m], scores["repeatability"][m]
        kl = np.mean(scores["kl"][m], axis=0)
        out.append(
            {
                "accuracy_m": float(np.mean(at)),
                "accuracy_m_std": float(np.std(at)),
                "accuracy_m_max": float(np.max(at)),
                "repeatability_m": float(np.mean(rt)),
                "repeatability_m_std": float(np.std(rt)),
                "repeatability_m_max": float(np.max(rt)),
                "kl_per_code": [float(v) for v in kl],
                "active_codes": int(np.sum(kl >= inactive_kl)),
            }
        )
    return out


def traversal_codes(mu_ref, values):
    """z for Fig. 8: mu_ref [L], values [S] -> [L, S, L], code l of row l set to values."""
    num_codes = mu_ref.shape[-1]
    z = jnp.broadcast_to(mu_ref, (num_codes, values.shape[0], num_codes))
    eye = jnp.eye(num_codes, dtype=bool)[:, None, :]
    return jnp.where(eye, values[None, :, None], z)
