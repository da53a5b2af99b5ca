"""Random codes of the full factor grid, for the device suite's benchmarks
(bench_padded.py, bench_suite_first_call.py): the suite's cost does not depend on them."""

SIZES = (4, 6, 40, 32, 32)  # the full grid's factor sizes


def random_codes(num_models: int, num_train: int):
    """Random normal codes [M, 983,040, 10] on the default device, and the suite's sample
    sizes: num_train points, half as many test points."""
    import jax
    import numpy as np

    rng = np.random.default_rng(0)
    shape = (num_models, int(np.prod(SIZES)), 10)
    codes = jax.numpy.asarray(rng.normal(size=shape).astype(np.float32))
    return codes, {"num_train": num_train, "num_test": num_train // 2}
