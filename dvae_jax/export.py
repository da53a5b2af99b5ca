"""Trained parameters as plain npz files, to move a run between machines.

A checkpoint (parameters and Adam state) of a few models is ~11 MB per model; the
device machine returns files of at most 16 MB, and the evaluation needs the parameters
alone (3.5 MB per model of the default network). ``save_params`` writes the rows of some
models of the grid to one file, ``load_params`` stacks any number of such files back into
the model axis, so ``evaluate.evaluate_workdir(config, dir, (model, params, table))``
evaluates them where the checkpoint never was. ``load_runs`` does the same for several
runs at once (e.g. a sweep trained one β per device call), renumbering their models.

A file holds one array per parameter leaf (flattened name ``"encoder/Dense_0/kernel"``,
shape [S, ...] for its S models) and ``models_table``: the JSON of those models' rows of
``model_grid.model_table`` (``index`` is the model's place on the original axis).
"""

from __future__ import annotations

import glob
import json
import os
from collections.abc import Iterable, Sequence

import flax.traverse_util
import jax
import jax.numpy as jnp
import numpy as np


def save_params(path: str, params, table: Sequence[dict], rows: Iterable[int]) -> str:
    """Writes models ``rows`` (positions on the leading axis M of ``params``) to ``path``.

    Args:
      params: parameter pytree, every leaf [M, ...].
      table: the M rows of ``model_grid.model_table``, in axis order.
      rows: which models to write.
    Returns:
      path.
    """
    rows = list(rows)
    if not rows:
        raise ValueError(f"save_params({path!r}): no models to write")
    flat = flax.traverse_util.flatten_dict(params, sep="/")
    idx = np.asarray(rows)
    arrays = {k: np.asarray(v)[idx] for k, v in flat.items()}
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    np.savez(path, models_table=json.dumps([table[i] for i in rows]), **arrays)
    return path


def load_params(paths: Sequence[str]):
    """(params [M, ...] as jnp arrays, models table) of the files, in ``index`` order.

    Raises:
      FileNotFoundError: no paths; ValueError: files of different networks, or two
      files holding the same model index.
    """
    if not paths:
        raise FileNotFoundError("load_params: no parameter files given")
    parts, table = [], []
    for path in paths:
        with np.load(path, allow_pickle=False) as f:
            table += json.loads(str(f["models_table"]))
            parts.append({k: f[k] for k in f.files if k != "models_table"})
    keys = set(parts[0])
    if any(set(p) != keys for p in parts):
        raise ValueError(f"load_params: {list(paths)} hold different parameter trees")
    indices = [m["index"] for m in table]
    if len(set(indices)) != len(indices):
        raise ValueError(f"load_params: model indices repeat across files: {indices}")
    order = np.argsort(indices)
    flat = {k: np.concatenate([p[k] for p in parts])[order] for k in keys}
    params = flax.traverse_util.unflatten_dict(
        {k: jnp.asarray(v) for k, v in flat.items()}, sep="/"
    )
    return params, [table[i] for i in order]


def load_runs(dirs: Sequence[str], pattern: str = "params_*.npz"):
    """(params [M, ...], models table) of several runs' exported files, one model axis.

    Each folder holds one run's files (``load_params`` of its ``pattern`` matches); the
    runs are stacked in the order given and ``index`` renumbered 0..M-1 along the new
    axis (each run numbers its own models from 0), every other field kept.

    Raises:
      FileNotFoundError: a folder without matching files; ValueError: a folder listed
      twice, or runs of different networks.
    """
    if len({os.path.realpath(d) for d in dirs}) != len(dirs):
        raise ValueError(f"load_runs: a folder is listed twice in {list(dirs)}")
    runs = []
    for d in dirs:
        paths = sorted(glob.glob(os.path.join(d, pattern)))
        if not paths:
            raise FileNotFoundError(f"load_runs: no {pattern} in {d!r}")
        runs.append(load_params(paths))
    if not runs:
        raise FileNotFoundError("load_runs: no folders given")
    trees = {jax.tree.structure(p) for p, _ in runs}
    shapes = {tuple(x.shape[1:] for x in jax.tree.leaves(p)) for p, _ in runs}
    if len(trees) != 1 or len(shapes) != 1:
        raise ValueError(f"load_runs: {list(dirs)} hold different networks")
    table = [m for _, t in runs for m in t]
    table = [{**m, "index": i} for i, m in enumerate(table)]
    params = jax.tree.map(lambda *xs: jnp.concatenate(xs), *[p for p, _ in runs])
    return params, table
