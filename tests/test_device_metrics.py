"""The device suite against the host suite (the reference), on the same sampled points.

The host functions (``dvae_jax.metrics``: NumPy histograms, scikit-learn's
``mutual_info_score``, the FactorVAE vote loop) are the independent truth: every device
score must equal theirs exactly or to float64 rounding, on the synthetic codes of
tests/test_metrics.py (near-perfect, rotated, random, with a constant code).
"""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from dvae_jax import metrics
from dvae_jax.metrics import utils
from dvae_jax.metrics.device import codes as codes_lib
from dvae_jax.metrics.device import information, sampling, suite

host_mig = importlib.import_module("dvae_jax.metrics.mig")
host_jemmig = importlib.import_module("dvae_jax.metrics.jemmig")
host_modularity = importlib.import_module("dvae_jax.metrics.modularity")
host_beta_vae = importlib.import_module("dvae_jax.metrics.beta_vae")
host_factor_vae = importlib.import_module("dvae_jax.metrics.factor_vae")

SIZES = (3, 4, 5)
SMALL = {"num_train": 2000, "num_test": 1000, "num_variance_estimate": 2000}
ROUNDING = 1e-12  # float64 sums in another order


def _grid(sizes):
    axes = np.meshgrid(*[np.arange(s) for s in sizes], indexing="ij")
    return np.stack([a.reshape(-1) for a in axes], axis=1)


def _grid_models(sizes=SIZES, seed=0):
    """[4, N_grid, 5] float32 codes: near-perfect, rotated, random, one code constant."""
    rng = np.random.default_rng(seed)
    f = _grid(sizes)
    good = (f - f.mean(0)) / f.std(0) + 0.02 * rng.standard_normal(f.shape)
    good = np.concatenate([good, rng.standard_normal((len(f), 2))], axis=1)
    rotation = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    rotated = np.concatenate([good[:, :3] @ rotation, good[:, 3:]], axis=1)
    noise = rng.standard_normal(good.shape)
    constant = good.copy()
    constant[:, 1] = 2.0
    return np.stack([good, rotated, noise, constant]).astype(np.float32)


def _host_suite(codes, key, sizes=SIZES, **overrides):
    """Host MIG/JEMMIG/pair shares, modularity and FactorVAE of one model's grid codes."""
    s = {**SMALL, **overrides}
    rep = utils.grid_representation(codes, sizes)
    out = metrics.compute_all(rep, sizes, key, metrics=("mig", "factor_vae"), **s)
    # Modularity alone (run_metric("modularity") also fits explicitness): its train set.
    k_train, _ = jax.random.split(jax.random.fold_in(key, metrics.METRIC_NAMES.index("modularity")))
    f = utils.sample_factors(k_train, s["num_train"], sizes)
    out["modularity"] = host_modularity.modularity(rep(f), f)
    return out


MINE = ("mig", "modularity", "factor_vae")


# --- histogram and information -------------------------------------------------------


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_histogram_labels_equal_numpy(dtype):
    rng = np.random.default_rng(1)
    cols = [
        rng.standard_normal(3000),
        np.arange(3000) % 41,  # many values exactly on bin edges
        10.0 + 1e-3 * rng.standard_normal(3000),  # a narrow range away from 0
        np.full(3000, -7.25),  # constant: NumPy's range ± 0.5, one bin
        rng.exponential(size=3000) * 3.0,
    ]
    z = np.stack(cols, axis=1).astype(dtype)
    with information.x64():
        labels = np.asarray(jax.jit(information.histogram_labels, static_argnums=1)(z, 20))
    np.testing.assert_array_equal(labels + 1, utils.histogram_discretize(z, 20))
    assert np.unique(labels[:, 3]).size == 1


def test_too_narrow_range_raises_as_numpy():
    # float32 cannot hold 20 distinct bin edges in [1e4, 1e4 + 3e-3]: NumPy raises.
    z = (1e4 + 1e-3 * np.random.default_rng(3).standard_normal((500, 1))).astype(np.float32)
    with pytest.raises(ValueError, match="Too many bins"):
        utils.histogram_discretize(z, 20)
    with information.x64():
        assert not bool(information.bins_resolved(jnp.asarray(z), 20))
        assert bool(information.bins_resolved(jnp.asarray(z.astype(np.float64)), 20))
    codes = _grid_models()  # the shapes and settings of the next test: one compilation
    codes[1, :, 0] = 1e4 + 1e-3 * np.random.default_rng(4).standard_normal(codes.shape[1])
    with pytest.raises(ValueError, match=r"models \[1\].*too narrow"):
        suite.compute_all_device(codes, SIZES, jax.random.key(0), metrics=MINE, **SMALL)


def test_mutual_info_and_entropy_equal_scikit_learn():
    rng = np.random.default_rng(2)
    f = np.stack([rng.integers(0, s, 1500) for s in (2, 7, 40)], axis=1)
    labels = np.stack(
        [(f[:, 1] + rng.integers(0, 3, 1500)) % 20, rng.integers(0, 20, 1500), np.full(1500, 4)],
        axis=1,
    )

    @jax.jit
    def info(labels, f):
        mi, h_y = information.mi_matrix(labels, f, 20, 40)
        return mi, h_y, information.entropy(information.value_counts(labels, 20))

    with information.x64():
        mi, h_y, h_z = info(labels, f)
    np.testing.assert_allclose(mi, utils.discrete_mutual_info(labels, f), rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(h_y, utils.discrete_entropy(f), rtol=0, atol=ROUNDING)
    np.testing.assert_allclose(h_z, utils.discrete_entropy(labels), rtol=0, atol=ROUNDING)
    assert np.all(np.asarray(mi)[2] == 0.0)  # a constant label: exactly 0, as the host


def test_mig_ceiling_grid_equals_host():
    # A perfect monotone code of factors with more values than bins (40, 32).
    grid = _grid((40, 32))
    z = ((grid - grid.mean(0)) / grid.std(0)).astype(np.float32)
    with information.x64():
        out = jax.jit(information.mig_scores, static_argnums=(2, 3))(z, grid, 20, 40)
    assert float(out["mig"]) == pytest.approx(host_mig.mig(z, grid), abs=ROUNDING)
    for k, v in host_jemmig.jemmig(z, grid).items():
        assert float(out[k]) == pytest.approx(v, abs=ROUNDING)
    pair = host_mig.pair_information(z, grid)
    np.testing.assert_allclose([out["pair_share_0"], out["pair_share_1"]], pair, atol=ROUNDING)


# --- sampling ------------------------------------------------------------------------


def _recording():
    seen = []

    def rep(factors):
        seen.append(np.asarray(factors))
        return np.zeros((len(factors), 2), np.float32) + np.asarray(factors)[:, :2]

    return rep, seen


def test_sampling_rows_equal_host_factor_samples():
    key = jax.random.key(7)
    s = {**metrics.DEFAULTS, **SMALL}  # the suite tests' shapes: the same compiled samplers
    drawn = sampling.draw(key, SIZES, s, metrics.METRIC_NAMES)

    def to_rows(f):
        return np.ravel_multi_index(tuple(np.asarray(f).reshape(-1, len(SIZES)).T), SIZES)

    def keyed(name):
        return jax.random.fold_in(key, metrics.METRIC_NAMES.index(name))

    rows, f = drawn["mig"]
    host = utils.sample_factors(keyed("mig"), s["num_train"], SIZES)
    np.testing.assert_array_equal(f, host)
    np.testing.assert_array_equal(rows, to_rows(host))
    for name in ("dci", "sap", "modularity"):
        k_train, k_test = jax.random.split(keyed(name))
        t = drawn[name]
        np.testing.assert_array_equal(
            t["train_factors"], utils.sample_factors(k_train, 2000, SIZES)
        )
        np.testing.assert_array_equal(t["train_rows"], to_rows(t["train_factors"]))
        np.testing.assert_array_equal(
            t["test_rows"], to_rows(utils.sample_factors(k_test, 1000, SIZES))
        )
    # beta-VAE: the host's features function records the tuples it represents.
    k_train, k_eval, k_model = jax.random.split(keyed("beta_vae"), 3)
    for k, num, part in ((k_train, 2000, "train"), (k_eval, 1000, "eval")):
        rep, seen = _recording()
        _, labels = host_beta_vae.beta_vae_features(rep, SIZES, k, num, batch_size=64)
        rows_a, rows_b, index = drawn["beta_vae"][part]
        np.testing.assert_array_equal(index, labels)
        # Each represent call holds a chunk's first tuples, then their partners.
        a, b = zip(*[np.split(c, 2) for c in seen], strict=True)
        np.testing.assert_array_equal(rows_a.reshape(-1), to_rows(np.concatenate(a)))
        np.testing.assert_array_equal(rows_b.reshape(-1), to_rows(np.concatenate(b)))
    assert int(drawn["beta_vae"]["seed"]) == int(jax.random.randint(k_model, (), 0, 2**31 - 1))
    # FactorVAE: the variance sample, then the train and eval votes, in the host's order.
    rep, seen = _recording()
    host_factor_vae.factor_vae(
        rep, SIZES, keyed("factor_vae"), batch_size=64, num_train=2000, num_eval=1000,
        num_variance_estimate=2000, prune_threshold=0.0,
    )  # fmt: skip
    v = drawn["factor_vae"]
    expected = np.concatenate([v["variance_rows"], v["train"][0].ravel(), v["eval"][0].ravel()])
    np.testing.assert_array_equal(expected, to_rows(np.concatenate(seen)))
    for vote_rows, fixed in (v["train"], v["eval"]):
        f = np.stack(np.unravel_index(np.asarray(vote_rows), SIZES), axis=-1)  # [P, B, K]
        shared = (f == f[:, :1]).all(axis=1)  # [P, K]
        assert shared[np.arange(len(fixed)), np.asarray(fixed)].all()


# --- the suite -----------------------------------------------------------------------


def test_suite_equals_host_for_each_model():
    codes = _grid_models()
    key = jax.random.key(0)
    device = suite.compute_all_device(codes, SIZES, key, metrics=MINE, **SMALL)
    assert len(device) == codes.shape[0]
    for m, row in enumerate(device):
        host = _host_suite(codes[m], key)
        assert set(row) == set(host)
        for k, v in host.items():
            if k.startswith("factor_vae"):
                assert row[k] == v, (m, k)  # counts of identical votes
            else:
                assert row[k] == pytest.approx(v, abs=ROUNDING), (m, k)
    # The known answers: near-perfect high, random low, the constant code inactive.
    assert device[0]["mig"] > 0.6 and device[2]["mig"] < 0.05
    assert device[3]["factor_vae_num_active_dims"] == 4.0


def test_vmapped_model_equals_single_model_call():
    codes = _grid_models(seed=3)
    key = jax.random.key(5)
    together = suite.compute_all_device(codes, SIZES, key, metrics=MINE, **SMALL)
    for m in (1, 3):
        alone = suite.compute_all_device(codes[m : m + 1], SIZES, key, metrics=MINE, **SMALL)[0]
        assert alone.keys() == together[m].keys()
        for k, v in alone.items():
            assert together[m][k] == pytest.approx(v, abs=ROUNDING), k


def test_bad_input_as_the_host():
    codes = _grid_models()[:1]
    key = jax.random.key(0)
    nan = codes.copy()
    nan[0, 5, 0] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        suite.compute_all_device(nan, SIZES, key, metrics=MINE)
    with pytest.raises(ValueError, match=">= 2"):
        suite.compute_all_device(codes[:, :12], (3, 1, 4), key)
    # num_train = 1: every factor takes a single value in MIG's sample (the host raises).
    with pytest.raises(ValueError, match="single value"):
        suite.compute_all_device(codes, SIZES, key, metrics=("mig",), num_train=1)
    with pytest.raises(ValueError, match="single value"):
        metrics.compute_all(
            utils.grid_representation(codes[0], SIZES), SIZES, key, metrics=("mig",), num_train=1
        )
    with pytest.raises(TypeError, match="unknown metric settings"):
        suite.compute_all_device(codes, SIZES, key, metrics=MINE, num_trian=5)
    with pytest.raises(ValueError, match="unknown metric"):
        suite.compute_all_device(codes, SIZES, key, metrics=("irs",))
    # All codes constant: no information, no active dimension; the host's defined values.
    flat = np.ones_like(codes)
    row = suite.compute_all_device(flat, SIZES, key, metrics=MINE, **SMALL)[0]
    host = _host_suite(flat[0], key)
    assert row == pytest.approx(host, abs=ROUNDING)
    assert row["modularity"] == 0.0 and row["mig"] == 0.0 and row["factor_vae"] == 0.0


def test_unavailable_metric_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(suite._PROVIDED, "sap", ("dvae_jax.metrics.device.no_such", "sap_device"))
    assert "sap" not in suite.available_metrics()
    with pytest.raises(ValueError, match="'sap' is not available"):
        suite.compute_all_device(_grid_models()[:1], SIZES, jax.random.key(0), metrics=("sap",))


# --- grid codes ----------------------------------------------------------------------


def test_grid_codes_equal_per_model_encoding():
    rng = np.random.default_rng(4)
    joints = jnp.asarray(rng.uniform(-1, 1, (37, 6, 4)), jnp.float32)  # 37: a padded chunk
    params = {"w": jnp.asarray(rng.standard_normal((3, 24, 5)), jnp.float32)}

    def encode_fn(p, x):
        mu = jnp.tanh(x.reshape(x.shape[0], -1) @ p["w"])
        return mu, jnp.zeros_like(mu)

    out = codes_lib.grid_codes(encode_fn, params, joints, batch=8)
    assert out.shape == (3, 37, 5) and out.dtype == jnp.float32
    for m in range(3):
        expected = encode_fn({"w": params["w"][m]}, joints)[0]
        np.testing.assert_allclose(out[m], expected, rtol=1e-6, atol=1e-6)
    rows = np.array([36, 0, 5, 5, 20, 11, 3, 30, 2, 1, 17])  # repeats, any order, 11 > batch
    picked = codes_lib.grid_codes(encode_fn, params, joints, batch=8, rows=rows)
    assert picked.shape == (3, len(rows), 5)
    np.testing.assert_allclose(picked, np.asarray(out)[:, rows], rtol=1e-6, atol=1e-6)


@pytest.mark.slow  # the trees' and solvers' compilation: minutes on a 2-core CPU
def test_full_suite_equals_host_compute_all():
    missing = set(suite.DEVICE_METRICS) - set(suite.available_metrics())
    if missing:
        pytest.skip(f"device metrics not available: {sorted(missing)}")
    codes = _grid_models()[:2]
    key = jax.random.key(0)
    kw = {"num_train": 1000, "num_test": 500, "num_variance_estimate": 1000}
    device = suite.compute_all_device(codes, SIZES, key, **kw)
    for m, row in enumerate(device):
        host = metrics.compute_all(utils.grid_representation(codes[m], SIZES), SIZES, key, **kw)
        assert set(row) == set(host)
        for k, v in host.items():
            tol = 1e-3 if k.startswith(("dci", "beta_vae", "sap", "explicitness")) else ROUNDING
            assert row[k] == pytest.approx(v, abs=tol), (m, k)


@pytest.mark.slow  # Linen VAE init and two compilations: ~5 s on a quiet 2-core CPU
def test_grid_codes_of_the_linen_vae_equal_its_encoder_mean():
    from configs import tiny
    from dvae_jax import decoding, models

    vae = models.from_config(tiny.get_config())
    joints = jnp.asarray(np.random.default_rng(5).uniform(-1, 1, (21, 16, 4)), jnp.float32)
    keys = jax.random.split(jax.random.key(0), 2)
    params = jax.jit(jax.vmap(lambda k: vae.init(k, joints[:2], k)["params"]))(keys)
    encode_fn, _ = decoding.model_fns(vae)
    out = codes_lib.grid_codes(encode_fn, params, joints, batch=8)
    one = jax.jit(lambda p, x: encode_fn(p, x)[0])  # one model, all rows in one batch
    for m in range(2):
        mu = one(jax.tree.map(lambda a, m=m: a[m], params), joints)
        np.testing.assert_allclose(out[m], mu, rtol=1e-5, atol=1e-6)


@pytest.mark.slow  # the host side runs the whole host suite (DCI, SAP, classifiers)
def test_models_end_to_end_equal_the_host_evaluation():
    from dvae_jax import evaluate

    rng = np.random.default_rng(6)
    joints = jnp.asarray(rng.uniform(-1, 1, (60, 3, 2)), jnp.float32)  # the 3 x 4 x 5 grid
    params = {"w": jnp.asarray(rng.standard_normal((2, 6, 4)), jnp.float32)}

    def encode_fn(p, x):
        mu = x.reshape(x.shape[0], -1) @ p["w"]
        return mu, jnp.zeros_like(mu)

    key = jax.random.key(8)
    small = {"num_train": 400, "num_test": 200, "num_variance_estimate": 400}
    device = suite.compute_all_models(encode_fn, params, joints, SIZES, key, metrics=MINE, **small)
    host = evaluate.disentanglement(encode_fn, params, joints, SIZES, key, small)
    for m in range(2):
        for k, v in device[m].items():
            assert v == pytest.approx(host[m][k], abs=ROUNDING), (m, k)
