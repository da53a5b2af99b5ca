"""export.py: parameters written to npz files come back exactly, in model order."""

import jax
import numpy as np
import pytest

from configs import tiny
from dvae_jax import export, model_grid, train_state


@pytest.fixture(scope="module")
def grid():
    config = tiny.get_config()
    config.num_seeds = 2  # models 0 and 1 (beta 1, seeds 0 and 1) start apart
    table = model_grid.model_table(config)
    states = train_state.init_states(config, model_grid.model_keys(config, table))
    return config, states.params, table


def test_split_files_load_back_exactly_in_index_order(grid, tmp_path):
    _, params, table = grid
    # Two files, rows out of order, read in the "wrong" order.
    a = export.save_params(str(tmp_path / "a.npz"), params, table, [4, 0, 3])
    b = export.save_params(str(tmp_path / "b.npz"), params, table, [1, 2, 5])
    loaded, loaded_table = export.load_params([b, a])
    assert loaded_table == table
    flat_in, tree_in = jax.tree.flatten(params)
    flat_out, tree_out = jax.tree.flatten(loaded)
    assert tree_in == tree_out
    for x, y in zip(flat_in, flat_out, strict=True):
        assert x.dtype == y.dtype
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # Distinct models really are distinct (so a row mix-up could not pass unseen).
    kernels = [np.asarray(x) for x in flat_in if np.asarray(x)[0].ndim >= 2]
    assert kernels and all(not np.array_equal(k[0], k[1]) for k in kernels)


def test_bad_file_sets_fail_clearly(grid, tmp_path):
    _, params, table = grid
    a = export.save_params(str(tmp_path / "a.npz"), params, table, [0, 1])
    b = export.save_params(str(tmp_path / "b.npz"), params, table, [1])
    with pytest.raises(ValueError, match="repeat"):
        export.load_params([a, b])
    with pytest.raises(FileNotFoundError):
        export.load_params([])
    with pytest.raises(ValueError, match="no models"):
        export.save_params(str(tmp_path / "c.npz"), params, table, [])
