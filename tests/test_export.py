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


def test_runs_stack_in_given_order_and_renumber(grid, tmp_path):
    _, params, table = grid
    half = len(table) // 2
    # Two runs as two device calls would give them: each numbers its own models from 0.
    export.save_params(str(tmp_path / "a" / "params_beta1.npz"), params, table, range(half))
    rest = jax.tree.map(lambda x: x[half:], params)
    rest_table = [{**m, "index": i} for i, m in enumerate(table[half:])]
    export.save_params(
        str(tmp_path / "b" / "params_beta4.npz"), rest, rest_table, range(len(rest_table))
    )
    loaded, loaded_table = export.load_runs([str(tmp_path / "a"), str(tmp_path / "b")])
    assert loaded_table == table  # indices 0..M-1 again, beta and seed kept
    for x, y in zip(jax.tree.leaves(params), jax.tree.leaves(loaded), strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # The other order stacks the other way round.
    _, swapped = export.load_runs([str(tmp_path / "b"), str(tmp_path / "a")])
    assert [m["index"] for m in swapped] == list(range(len(table)))
    assert [(m["beta"], m["seed"]) for m in swapped] == [
        (m["beta"], m["seed"]) for m in table[half:] + table[:half]
    ]


def test_runs_of_different_networks_or_no_files_fail_clearly(grid, tmp_path):
    _, params, table = grid
    export.save_params(str(tmp_path / "a" / "params_beta1.npz"), params, table, [0])
    narrow = jax.tree.map(lambda x: x[..., :1] if x.ndim >= 2 else x, params)
    export.save_params(str(tmp_path / "b" / "params_beta1.npz"), narrow, table, [0])
    with pytest.raises(ValueError, match="different networks"):
        export.load_runs([str(tmp_path / "a"), str(tmp_path / "b")])
    with pytest.raises(ValueError, match="twice"):  # would count its models twice
        export.load_runs([str(tmp_path / "a"), str(tmp_path / "a") + "/"])
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="empty"):
        export.load_runs([str(tmp_path / "a"), str(tmp_path / "empty")])
    with pytest.raises(FileNotFoundError):
        export.load_runs([])
