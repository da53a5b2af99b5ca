"""Disentanglement metrics on codes whose answer is known."""

import fractions
import importlib
import math

import jax
import numpy as np
import pytest
import sklearn.metrics

from dvae_jax import metrics
from dvae_jax.metrics import utils

# The package re-exports each metric under its module's name; reach the module itself.
beta_vae_mod = importlib.import_module("dvae_jax.metrics.beta_vae")

SIZES = (3, 4, 5)


def _factors(n, sizes=SIZES, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.integers(0, s, n) for s in sizes], axis=1)


def _standardised(f):
    return (f - f.mean(0)) / f.std(0)


def _good_codes(f, seed=0, noise=0.02, extra=2):
    rng = np.random.default_rng(seed + 100)
    z = _standardised(f) + noise * rng.standard_normal(f.shape)
    return np.concatenate([z, rng.standard_normal((len(f), extra))], axis=1)


def _grid(sizes):
    axes = np.meshgrid(*[np.arange(s) for s in sizes], indexing="ij")
    return np.stack([a.reshape(-1) for a in axes], axis=1)


# --- shared utilities -------------------------------------------------------------


def test_histogram_discretize_semantics():
    z = np.array([[0.0], [0.5], [1.0], [2.0], [4.0]])
    # 4 bins over [0, 4]: left edges 0, 1, 2, 3; an edge value goes up; the max in bin 4.
    np.testing.assert_array_equal(utils.histogram_discretize(z, 4)[:, 0], [1, 1, 2, 3, 4])
    constant = utils.histogram_discretize(np.full((6, 1), 3.0), 20)
    assert np.unique(constant).size == 1


def test_discrete_mutual_info_is_plug_in_nats():
    f = _factors(500)
    labels = utils.histogram_discretize(_good_codes(f), 20)
    mi = utils.discrete_mutual_info(labels, f)
    joint = np.histogram2d(labels[:, 0], f[:, 0], bins=[np.arange(0.5, 21), np.arange(-0.5, 3)])[0]
    p = joint / joint.sum()
    outer = p.sum(1, keepdims=True) * p.sum(0, keepdims=True)
    nz = p > 0
    assert mi[0, 0] == pytest.approx(np.sum(p[nz] * np.log(p[nz] / outer[nz])))
    assert utils.discrete_entropy(f)[0] == pytest.approx(
        sklearn.metrics.mutual_info_score(f[:, 0], f[:, 0])
    )


def test_sampling_is_uniform_and_keyed():
    f = utils.sample_factors(jax.random.key(1), 20000, (4, 40))
    assert f.min() == 0 and f[:, 0].max() == 3 and f[:, 1].max() == 39
    counts = np.bincount(f[:, 1], minlength=40)
    assert counts.min() > 400 and counts.max() < 600  # 500 expected, sd 22
    again = utils.sample_factors(jax.random.key(1), 20000, (4, 40))
    np.testing.assert_array_equal(f, again)


@pytest.mark.parametrize(
    "shape, maxval",
    [
        ((), 2**31 - 1),  # beta-VAE's LogisticRegression seed
        ((7,), 5),  # a vote's fixed factor
        ((1000, 5), np.array([4, 6, 40, 32, 32])),  # factor tuples, one bound per factor
        ((2**16 + 3, 2), np.array([3, 1000])),  # past the smallest padded draw
    ],
)
def test_padded_randint_is_jax_randint_bit_for_bit(shape, maxval):
    # The metric samplers draw padded to a size class (fewer compiles); the draws must
    # be the ones jax.random.randint gives for the exact shape, which the device suite's
    # sampling (and every recorded score) uses.
    key = jax.random.fold_in(jax.random.key(3), 2)
    want = np.asarray(jax.random.randint(key, shape, 0, maxval, dtype=np.int32))
    got = utils.randint(key, shape, maxval)
    assert got.shape == want.shape and got.dtype == np.int32
    np.testing.assert_array_equal(got, want)


# --- MIG and JEMMIG -------------------------------------------------------------------


def _binned_entropy_ratio(n, bins):
    """I(z̃; y)/H(y) of a perfect monotone code of n uniform values, in exact arithmetic.

    The values 0..n−1 fall into equal-width bins [i·w, (i+1)·w), w = (n−1)/bins (the
    maximum into the last bin); z̃ is a function of y, so I = H(z̃).
    """
    width = fractions.Fraction(n - 1, bins)
    counts = np.zeros(bins)
    for v in range(n):
        counts[min(int(fractions.Fraction(v) / width), bins - 1)] += 1
    p = counts[counts > 0] / n
    return float(-(p * np.log(p)).sum() / math.log(n))


def test_mig_ceiling_from_the_bin_count():
    per_factor = [_binned_entropy_ratio(n, 20) for n in (4, 6, 40, 32, 32)]
    np.testing.assert_allclose(per_factor, [1, 1, 0.812, 0.850, 0.850], atol=6e-4)
    assert np.mean(per_factor) == pytest.approx(0.902, abs=5e-4)
    # The implementation reaches exactly that on a full grid with more values than bins.
    grid = _grid((40, 32))
    expected = np.mean([_binned_entropy_ratio(40, 20), _binned_entropy_ratio(32, 20)])
    assert metrics.mig(_standardised(grid), grid) == pytest.approx(expected, abs=1e-12)
    # nJEMMIG of that code: (H(y) − H(z̃)) / (H(y) + log 20), 0 for a factor below 20 values.
    nj = [
        (1 - r) * math.log(n) / (math.log(n) + math.log(20))
        for r, n in zip(per_factor, (4, 6, 40, 32, 32), strict=True)
    ]
    assert np.mean(nj) == pytest.approx(0.053, abs=5e-4)
    out = metrics.jemmig(_standardised(grid), grid)
    assert out["jemmig_normalized"] == pytest.approx(np.mean(nj[2:4]), abs=1e-12)
    assert out["jemmig"] == pytest.approx(1 - out["jemmig_normalized"])


def test_mig_disentangled_random_and_duplicated():
    f = _factors(2000)
    assert metrics.mig(_good_codes(f), f) > 0.95
    noise = np.random.default_rng(5).standard_normal((2000, 5))
    assert metrics.mig(noise, f) < 0.02
    z = _good_codes(f)
    assert metrics.mig(np.concatenate([z, z[:, :1]], axis=1), f) < 0.7  # factor 0 duplicated


def test_pair_information_sees_a_ring_that_single_codes_fold():
    # A cyclic factor of 40 values as (cos, sin): the pair identifies every value (all 40
    # fall in distinct cells of the 21 x 21 grid), while each single code confuses k with
    # its mirror image, so it cannot exceed 1 - (38/40) log 2 / log 40 = 0.82 of H.
    from dvae_jax.metrics.mig import mig_matrix, pair_information

    k = np.arange(40)
    ring = np.stack([np.cos(2 * np.pi * k / 40), np.sin(2 * np.pi * k / 40)], axis=1)
    noise = np.random.default_rng(0).normal(size=(40, 1))
    codes, factors = np.concatenate([ring, noise], axis=1), k[:, None]
    assert pair_information(codes, factors)[0] == pytest.approx(1.0, abs=1e-12)
    mi, entropy = mig_matrix(codes, factors)
    assert np.all(mi[:2, 0] / entropy[0] <= 1 - 38 / 40 * np.log(2) / np.log(40) + 1e-12)
    with pytest.raises(ValueError, match="at least 2 codes"):
        pair_information(codes[:, :1], factors)


def test_mig_invariant_to_permutation_and_positive_rescaling():
    f = _factors(1500)
    z = _good_codes(f, noise=0.3)
    moved = z[:, [3, 0, 4, 2, 1]] * np.array([2.0, 0.5, 7.0, 1.0, 3.0]) + 1.5
    assert metrics.mig(moved, f) == pytest.approx(metrics.mig(z, f), abs=1e-12)
    assert metrics.jemmig(moved, f) == pytest.approx(metrics.jemmig(z, f), abs=1e-12)
    assert metrics.modularity(moved, f) == pytest.approx(metrics.modularity(z, f), abs=1e-12)


def test_jemmig_perfect_code_with_few_values_is_zero():
    grid = _grid(SIZES)
    out = metrics.jemmig(np.concatenate([_standardised(grid), np.zeros((len(grid), 1))], 1), grid)
    assert out["jemmig_normalized"] == pytest.approx(0.0, abs=1e-12)
    assert out["jemmig_raw_nats"] == pytest.approx(0.0, abs=1e-12)


# --- DCI ----------------------------------------------------------------------------


def test_dci_formulas_known_matrices():
    assert metrics.disentanglement(np.eye(3)) == pytest.approx(1.0, abs=1e-8)
    assert metrics.completeness(np.eye(3)) == pytest.approx(1.0, abs=1e-8)
    assert metrics.disentanglement(np.ones((4, 3))) == pytest.approx(0.0, abs=1e-12)
    assert metrics.completeness(np.ones((4, 3))) == pytest.approx(0.0, abs=1e-12)
    # One code used by two of four factors equally: D = 1 − log_4 2 for it; C per factor 1.
    r = np.zeros((3, 4))
    r[0, :2] = 0.5
    r[1, 2] = r[2, 3] = 1.0
    d_expected = (1 * (1 - math.log(2, 4)) + 1 + 1) / 3
    assert metrics.disentanglement(r) == pytest.approx(d_expected, abs=1e-8)
    assert metrics.completeness(r) == pytest.approx(1.0, abs=1e-8)
    assert metrics.disentanglement(np.zeros((3, 2))) == pytest.approx(0.0, abs=1e-9)
    assert metrics.disentanglement(np.ones((3, 1))) == 1.0  # K = 1: base-1 entropy guarded


def test_dci_disentangled_versus_rotated():
    f = _factors(1500, seed=1)
    z = _good_codes(f, noise=0.05)
    good = metrics.dci(z[:1000], f[:1000], z[1000:], f[1000:])
    assert good["dci_disentanglement"] > 0.9 and good["dci_completeness"] > 0.9
    assert good["dci_informativeness"] > 0.97
    rot = z.copy()
    rot[:, :3] = _standardised(f) @ (np.eye(3) - 2 / 3)  # a reflection mixing all three
    bad = metrics.dci(rot[:1000], f[:1000], rot[1000:], f[1000:])
    assert bad["dci_disentanglement"] < 0.6
    assert bad["dci_informativeness"] > 0.9
    assert metrics.mig(rot, f) < 0.4


def test_dci_random_codes_give_chance_accuracy():
    f = _factors(1500, seed=2)
    z = np.random.default_rng(3).standard_normal((1500, 4))
    out = metrics.dci(z[:1000], f[:1000], z[1000:], f[1000:])
    chance = np.mean([1 / s for s in SIZES])
    assert abs(out["dci_informativeness"] - chance) < 0.06
    assert out["dci_informativeness_train"] > out["dci_informativeness"]


# --- beta-VAE, FactorVAE ------------------------------------------------------------


def _noise_represent(seed):
    rng = np.random.default_rng(seed)
    return lambda factors: rng.standard_normal((len(factors), 4))


def test_beta_and_factor_vae_disentangled_and_random():
    grid = _grid(SIZES)
    rep = metrics.grid_representation(_good_codes(grid, extra=1), SIZES)
    key = jax.random.key(0)
    kw = {"num_train": 300, "num_eval": 200}
    assert metrics.beta_vae(rep, SIZES, key, **kw)["beta_vae"] > 0.95
    fv = metrics.factor_vae(rep, SIZES, key, **kw)
    assert fv["factor_vae"] > 0.95 and fv["factor_vae_num_active_dims"] == 4
    noise = _noise_represent(1)
    assert metrics.beta_vae(noise, SIZES, key, **kw)["beta_vae"] < 0.5  # chance 1/3
    assert metrics.factor_vae(noise, SIZES, key, **kw)["factor_vae"] < 0.55


def test_beta_vae_pairs_share_exactly_the_chosen_factor():
    seen = []

    def rep(factors):
        seen.append(np.asarray(factors))
        return np.asarray(factors, dtype=np.float64)

    x, y = beta_vae_mod.beta_vae_features(rep, SIZES, jax.random.key(2), 7, batch_size=5)
    a, b = np.split(np.concatenate(seen), 2)
    same = (a == b).reshape(7, 5, 3).all(axis=1)
    assert same[np.arange(7), y].all()
    np.testing.assert_allclose(x, np.abs(a - b).reshape(7, 5, 3).mean(axis=1))


def test_factor_vae_without_active_dims_is_zero():
    out = metrics.factor_vae(
        lambda f: np.zeros((len(f), 3)), SIZES, jax.random.key(0), num_train=50, num_eval=50
    )
    assert out == {"factor_vae": 0.0, "factor_vae_train": 0.0, "factor_vae_num_active_dims": 0.0}


# --- SAP, modularity, explicitness --------------------------------------------------


def test_sap_binary_factors():
    # Two binary factors, each copied by one code: S = 1 on its code, 0.5 elsewhere.
    f = _factors(1200, sizes=(2, 2), seed=4)
    z = np.concatenate(
        [
            f + 0.01 * np.random.default_rng(0).standard_normal(f.shape),
            np.random.default_rng(1).standard_normal((1200, 1)),
        ],
        axis=1,
    )
    assert metrics.sap(z[:800], f[:800], z[800:], f[800:]) == pytest.approx(0.5, abs=0.06)


def test_modularity_and_explicitness():
    f = _factors(1500, seed=5)
    z = _good_codes(f, extra=0)
    assert metrics.modularity(z, f) > 0.95
    train, test = metrics.explicitness(z[:1000], f[:1000], z[1000:], f[1000:])
    assert test > 0.95 and train > 0.95
    noise = np.random.default_rng(6).standard_normal((1500, 3))
    _, test_noise = metrics.explicitness(noise[:1000], f[:1000], noise[1000:], f[1000:])
    assert abs(test_noise - 0.5) < 0.05
    # A class absent from the test set, and a constant code, do not raise.
    keep = f[1000:, 2] != 4
    z_const = np.concatenate([z, np.ones((1500, 1))], axis=1)
    train, test = metrics.explicitness(
        z_const[:1000], f[:1000], z_const[1000:][keep], f[1000:][keep]
    )
    assert np.isfinite([train, test]).all()


# --- degenerate inputs --------------------------------------------------------------


def test_degenerate_inputs_defined_or_clear_errors():
    f = _factors(600)
    z = _good_codes(f)
    z[:, 1] = 2.0  # a constant code
    values = [
        metrics.mig(z, f),
        metrics.modularity(z, f),
        *metrics.jemmig(z, f).values(),
        *metrics.dci(z[:400], f[:400], z[400:], f[400:]).values(),
    ]
    assert np.isfinite(values).all()
    constant = np.ones((600, 3))
    out = metrics.dci(constant[:400], f[:400], constant[400:], f[400:])
    assert out["dci_disentanglement"] == pytest.approx(0.0, abs=1e-9)
    assert metrics.modularity(constant, f) == 0.0
    one_valued = f.copy()
    one_valued[:, 1] = 0
    for fn in (metrics.mig, metrics.modularity):
        with pytest.raises(ValueError, match="single value"):
            fn(z, one_valued)
    with pytest.raises(ValueError, match="single value"):
        metrics.dci(z[:400], one_valued[:400], z[400:], one_valued[400:])
    with pytest.raises(ValueError, match="NaN"):
        metrics.mig(np.full((600, 2), np.nan), f)
    with pytest.raises(ValueError, match=">= 2"):
        metrics.compute_all(lambda x: x, (3, 1), jax.random.key(0))


# --- the suite ----------------------------------------------------------------------


def test_compute_all_tiny():
    sizes = (3, 4)
    grid = _grid(sizes)
    # No extra code: a fixed random code per point of a 12-point grid is informative.
    rep = metrics.grid_representation(_good_codes(grid, extra=0), sizes)
    out = metrics.compute_all(rep, sizes, jax.random.key(0), num_train=400, num_test=200)
    expected = {
        "mig",
        "jemmig",
        "jemmig_normalized",
        "jemmig_raw_nats",
        "dci_disentanglement",
        "dci_completeness",
        "dci_informativeness",
        "dci_informativeness_train",
        "sap",
        "modularity",
        "explicitness",
        "explicitness_train",
        "beta_vae",
        "beta_vae_train",
        "factor_vae",
        "factor_vae_train",
        "factor_vae_num_active_dims",
        "mig_gap_0",
        "mig_gap_1",
        "pair_share_0",
        "pair_share_1",
    }
    assert set(out) == expected
    # The per-factor terms are MIG's own: their mean is the MIG.
    assert np.mean([out["mig_gap_0"], out["mig_gap_1"]]) == pytest.approx(out["mig"], abs=1e-12)
    # A pair holds at least what its best code holds, which is at least the MIG term.
    assert out["pair_share_0"] >= out["mig_gap_0"] and out["pair_share_1"] >= out["mig_gap_1"]
    assert all(isinstance(v, float) and np.isfinite(v) for v in out.values())
    assert out["mig"] > 0.9 and out["dci_disentanglement"] > 0.9 and out["beta_vae"] > 0.9
    again = metrics.compute_all(
        rep, sizes, jax.random.key(0), num_train=400, num_test=200, metrics=("mig",)
    )
    assert again["mig"] == out["mig"]
    with pytest.raises(TypeError):
        metrics.compute_all(rep, sizes, jax.random.key(0), num_trian=3)
