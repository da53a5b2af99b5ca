"""Codes of the full factor grid for all M models in one jitted, vmapped pass.

The suite reads every metric's points from these codes by grid row (``sampling``), so
the encoder runs once per grid row and model, never per metric sample. The host path
(``evaluate.disentanglement``) gives the metrics the same encoder means, row for row.
"""

import functools

import jax
import jax.numpy as jnp


@functools.partial(jax.jit, static_argnums=(0, 4))
def _grid_codes(encode_fn, params, joints, rows, batch: int):
    num_rows = joints.shape[0] if rows is None else rows.shape[0]
    num_chunks = -(-num_rows // batch)
    # The last chunk repeats the final row; its codes are cut off below.
    idx = jnp.minimum(jnp.arange(num_chunks * batch), num_rows - 1).reshape(num_chunks, batch)
    if rows is not None:
        idx = rows[idx]

    def chunk(chunk_rows):
        x = joints[chunk_rows]
        return jax.vmap(lambda p: encode_fn(p, x)[0])(params)  # [M, batch, L]

    out = jax.lax.map(chunk, idx)  # [C, M, batch, L]
    out = jnp.moveaxis(out, 0, 1).reshape(out.shape[1], num_chunks * batch, -1)
    return out[:, :num_rows].astype(jnp.float32)


def grid_codes(encode_fn, params, joints, batch: int = 8192, rows=None):
    """Encoder means of every grid row (or of the listed ``rows``) for every model.

    Args:
      encode_fn: ``(params, x [B, T, J]) -> (μ, log σ²) [B, L]`` of one model
        (``decoding.model_fns``); a static jit argument, so pass the same function
        each call (``model_fns`` caches it) to compile once.
      params: stacked params, the model axis M in front.
      joints: [N, T, J] normalised joints of the full grid in row order
        (``factor_grid.factors_to_index``), on device.
      batch: grid rows per model per chunk (bounds memory: M · batch rows at once).
      rows: optional [N'] int rows of ``joints`` to encode (gathered inside the jitted
        pass, so no eager gather compiles), in their order; None: all rows.

    Returns:
      [M, N, L] (or [M, N', L]) float32 codes, on device.
    """
    if rows is not None:
        rows = jnp.asarray(rows, jnp.int32)
    num_rows = joints.shape[0] if rows is None else rows.shape[0]
    batch = max(1, min(int(batch), int(num_rows)))
    return _grid_codes(encode_fn, params, joints, rows, batch)
