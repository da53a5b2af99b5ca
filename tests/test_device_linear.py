"""Device linear classifiers and the scores built on them, against scikit-learn and the
host metric functions on the same points."""

import functools
import importlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sklearn.exceptions
import sklearn.linear_model
import sklearn.metrics
import sklearn.svm

from dvae_jax.metrics.device import beta_vae, explicitness, linear, sap

# The package re-exports each metric under its module's name; reach the modules.
host_beta_vae = importlib.import_module("dvae_jax.metrics.beta_vae")
host_modularity = importlib.import_module("dvae_jax.metrics.modularity")
host_sap = importlib.import_module("dvae_jax.metrics.sap")

SIZES = (3, 4, 5)

# Module-level jitted scores, so tests on the same shapes share one compilation.
_sap = jax.jit(sap.sap_device, static_argnums=4)
_explicitness = jax.jit(explicitness.explicitness_device, static_argnums=4)
_sap_padded = jax.jit(functools.partial(sap.sap_device, padded=True), static_argnums=4)
_explicitness_padded = jax.jit(
    functools.partial(explicitness.explicitness_device, padded=True), static_argnums=4
)
_beta_vae = jax.jit(beta_vae.beta_vae_device, static_argnames="num_factors")


def _tight_logistic(x, y):
    """scikit-learn's optimum: the default problem, converged far past its defaults."""
    return sklearn.linear_model.LogisticRegression(tol=1e-12, max_iter=100000).fit(x, y)


def _problem(n, d, k, seed, noise=0.7):
    rng = np.random.default_rng(seed)
    x = rng.standard_normal((n, d))
    direction = rng.standard_normal(d)
    score = x @ direction / np.linalg.norm(direction) + noise * rng.standard_normal(n)
    y = np.clip(np.floor((score + 2.0) * k / 4.0), 0, k - 1).astype(np.int64)
    return x, y


# --- logistic regression --------------------------------------------------------------


# One static class count for every case (one compilation): fewer classes present is
# exactly scikit-learn's problem on the classes present, which the cases check too.
NUM_CLASSES = 40
_fit_logistic = jax.jit(linear.fit_logistic, static_argnums=2)
_fit_svc = jax.jit(linear.fit_svc_1d, static_argnums=2)


@pytest.mark.parametrize(
    ("k", "labels"),
    [(2, None), (5, None), (40, None), (5, (0, 1, 3, 39)), (2, (7, 30))],
)
def test_logistic_equals_sklearn_optimum(k, labels):
    x, y = _problem(2000, 10, k, seed=k)
    if labels is not None:  # only these of the static classes present (binary if two)
        y = np.asarray(labels)[y % len(labels)]
    ref = _tight_logistic(x, y)
    with jax.enable_x64(True):
        model = _fit_logistic(x, y, NUM_CLASSES)
        proba = np.asarray(linear.logistic_proba(model, jnp.asarray(x)))
        pred = np.asarray(linear.logistic_predict(model, jnp.asarray(x)))
    weights, intercept = np.asarray(model.weights), np.asarray(model.intercept)
    classes = ref.classes_
    if classes.size == 2:  # scikit-learn's one sigmoid row is the softmax rows' difference
        weights = weights[classes[1]] - weights[classes[0]]
        intercept = intercept[classes[1]] - intercept[classes[0]]
    else:
        weights, intercept = weights[classes], intercept[classes]
    scale = np.abs(ref.coef_).max()
    np.testing.assert_allclose(weights.reshape(ref.coef_.shape), ref.coef_, atol=1e-4 * scale)
    np.testing.assert_allclose(intercept.reshape(ref.intercept_.shape), ref.intercept_, atol=1e-4)
    np.testing.assert_allclose(proba[:, classes], ref.predict_proba(x), atol=1e-5)
    assert (proba[:, np.setdiff1d(np.arange(NUM_CLASSES), classes)] == 0).all()
    np.testing.assert_array_equal(pred, ref.predict(x))


# --- one-feature LinearSVC --------------------------------------------------------------


@pytest.mark.parametrize(
    ("k", "spread", "labels"), [(2, 0.5, (3, 9)), (4, 0.3, None), (40, 2.0, None)]
)
def test_svc_1d_equals_sklearn(k, spread, labels):
    rng = np.random.default_rng(k)
    n = 1500
    y = rng.integers(0, k, n)
    x = y * spread / k + rng.standard_normal(n) * 0.3 + 2.0
    x_test = rng.permutation(x) + 0.01 * rng.standard_normal(n)
    if labels is not None:
        y = np.asarray(labels)[y]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
        default = sklearn.svm.LinearSVC(C=0.01, class_weight="balanced").fit(x[:, None], y)
        tight = sklearn.svm.LinearSVC(
            C=0.01, class_weight="balanced", tol=1e-12, max_iter=100000
        ).fit(x[:, None], y)
    with jax.enable_x64(True):
        model = _fit_svc(x, y, NUM_CLASSES)
        pred = np.asarray(linear.svc_predict(model, jnp.asarray(x_test)))
    w, b = np.asarray(model.weight), np.asarray(model.intercept)
    classes = tight.classes_
    if classes.size == 2:  # scikit-learn keeps the row of classes_[1]; classes_[0]'s is −it
        np.testing.assert_allclose(
            [w[classes[1]], b[classes[1]]], [tight.coef_[0, 0], tight.intercept_[0]], 1e-6
        )
        np.testing.assert_allclose(w[classes[0]], -w[classes[1]], rtol=1e-9)
    else:
        np.testing.assert_allclose(w[classes], tight.coef_[:, 0], atol=1e-6)
        np.testing.assert_allclose(b[classes], tight.intercept_, atol=1e-6)
    assert abs(np.mean(pred == y) - np.mean(default.predict(x_test[:, None]) == y)) <= 1e-3
    assert np.mean(pred == tight.predict(x_test[:, None])) >= 0.999


# --- AUC ------------------------------------------------------------------------------


def test_auc_equals_sklearn_with_ties():
    rng = np.random.default_rng(0)
    positive = rng.random(500) < 0.3
    score = np.round(rng.standard_normal(500) + positive, 1)  # many tied scores
    labels = rng.integers(0, 4, 500)
    proba = rng.dirichlet(np.ones(4), 500).round(2)
    with jax.enable_x64(True):
        auc = float(jax.jit(linear.binary_auc)(positive, score))
        macro = float(jax.jit(linear.macro_auc)(labels, proba, np.ones(4, bool)))
    assert auc == pytest.approx(sklearn.metrics.roc_auc_score(positive, score), abs=1e-12)
    host = host_modularity._macro_auc(labels, proba, np.arange(4))
    assert macro == pytest.approx(host, abs=1e-12)


# --- scores against the host functions ------------------------------------------------


def _factors(n, sizes=SIZES, seed=0):
    rng = np.random.default_rng(seed)
    return np.stack([rng.integers(0, s, n) for s in sizes], axis=1)


def _codes(f, kind, seed=0):
    rng = np.random.default_rng(seed + 100)
    z = (f - f.mean(0)) / f.std(0) + 0.05 * rng.standard_normal(f.shape)
    if kind == "rotated":
        z = z @ (np.eye(z.shape[1]) - 2.0 / z.shape[1])
    elif kind == "random":
        z = rng.standard_normal(f.shape)
    return np.concatenate([z, rng.standard_normal((len(f), 1))], axis=1)


@pytest.mark.parametrize("kind", ["perfect", "rotated", "random", "absent"])
def test_sap_and_explicitness_equal_host(kind):
    f = _factors(1500, seed=1)
    z = _codes(f, "perfect" if kind == "absent" else kind)
    f_train, f_test = f[:1000].copy(), f[1000:].copy()
    if kind == "absent":  # factor 1 lacks class 3 in training, factor 2 class 4 in test
        f_train[f_train[:, 1] == 3, 1] = 2
        f_test[f_test[:, 2] == 4, 2] = 0
    args = (z[:1000], f_train, z[1000:], f_test)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
        host_train, host_test = host_modularity.explicitness(*args)
        host = host_sap.sap(*args)
    with jax.enable_x64(True):
        out = {**_explicitness(*args, SIZES), **_sap(*args, SIZES)}
    assert float(out["explicitness"]) == pytest.approx(host_test, abs=1e-3)
    assert float(out["explicitness_train"]) == pytest.approx(host_train, abs=1e-3)
    assert float(out["sap"]) == pytest.approx(host, abs=1e-3)


@pytest.mark.parametrize("kind", ["absent", "random"])
def test_padded_factors_give_the_per_factor_scores(kind):
    """All factors as one solver padded to the largest class count (``padded=True``):
    a padding class is absent, so every score is the per-factor one (SAP's accuracies
    exactly, explicitness's AUCs to float rounding), and so within 1e-3 of the host."""
    f = _factors(1500, seed=1)
    z = _codes(f, "perfect" if kind == "absent" else kind)
    f_train, f_test = f[:1000].copy(), f[1000:].copy()
    if kind == "absent":  # as in the test above: classes missing in train and in test
        f_train[f_train[:, 1] == 3, 1] = 2
        f_test[f_test[:, 2] == 4, 2] = 0
    args = (z[:1000], f_train, z[1000:], f_test)
    with jax.enable_x64(True):
        per_factor = {**_explicitness(*args, SIZES), **_sap(*args, SIZES)}
        padded = {**_explicitness_padded(*args, SIZES), **_sap_padded(*args, SIZES)}
    assert float(padded["sap"]) == float(per_factor["sap"])
    for key in ("explicitness", "explicitness_train"):
        assert float(padded[key]) == pytest.approx(float(per_factor[key]), rel=1e-10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
        assert float(padded["sap"]) == pytest.approx(host_sap.sap(*args), abs=1e-3)
        host_test = host_modularity.explicitness(*args)[1]
    assert float(padded["explicitness"]) == pytest.approx(host_test, abs=1e-3)


def _beta_points(codes_grid, num_points, seed):
    """Host-style beta-VAE points on a grid: features, labels, and the pair indices."""
    rng = np.random.default_rng(seed)
    grid = np.stack(np.meshgrid(*[np.arange(s) for s in SIZES], indexing="ij"), -1)
    grid = grid.reshape(-1, len(SIZES))
    k = rng.integers(0, len(SIZES), num_points)
    a = np.stack([rng.integers(0, s, (num_points, 16)) for s in SIZES], axis=-1)
    b = np.stack([rng.integers(0, s, (num_points, 16)) for s in SIZES], axis=-1)
    b = np.where(np.arange(len(SIZES)) == k[:, None, None], a, b)
    idx1 = np.ravel_multi_index(tuple(np.moveaxis(a, -1, 0)), SIZES)
    idx2 = np.ravel_multi_index(tuple(np.moveaxis(b, -1, 0)), SIZES)
    assert (
        grid[idx1][np.arange(num_points), :, k] == grid[idx2][np.arange(num_points), :, k]
    ).all()
    features = np.abs(codes_grid[idx1] - codes_grid[idx2]).mean(axis=1)
    return features, k, idx1, idx2


@pytest.mark.parametrize("kind", ["perfect", "rotated", "random"])
def test_beta_vae_equals_host(kind):
    grid = np.stack(np.meshgrid(*[np.arange(s) for s in SIZES], indexing="ij"), -1)
    codes_grid = _codes(grid.reshape(-1, len(SIZES)), kind)
    x_train, y_train, idx1, idx2 = _beta_points(codes_grid, 1000, seed=2)
    x_eval, y_eval, _, _ = _beta_points(codes_grid, 500, seed=3)
    with jax.enable_x64(True):
        features = beta_vae.beta_vae_features(jnp.asarray(codes_grid), idx1, idx2)
    np.testing.assert_allclose(np.asarray(features), x_train, rtol=1e-12)
    host_train, host_eval = host_beta_vae.beta_vae_from_features(x_train, y_train, x_eval, y_eval)
    with jax.enable_x64(True):
        out = _beta_vae(x_train, y_train, x_eval, y_eval, num_factors=len(SIZES))
    # scikit-learn's defaults stop at a gradient of 1e-4, so points near a boundary may
    # fall the other way (up to 2 of 1000 here, on random codes): close to the host,
    # equal to the tightly converged fit
    assert abs(float(out["beta_vae"]) - host_eval) <= 3e-3
    assert abs(float(out["beta_vae_train"]) - host_train) <= 3e-3
    tight = _tight_logistic(x_train, y_train)
    assert float(out["beta_vae_train"]) == tight.score(x_train, y_train)
    assert float(out["beta_vae"]) == tight.score(x_eval, y_eval)


@pytest.mark.slow  # mostly compiling the vmapped solvers: ~50 s on a loaded 2-core CPU
def test_scores_vmap_over_models_equal_single_calls():
    # the shapes of the host comparisons above, so the single calls reuse their compilation
    f = _factors(1500, seed=7)
    z = np.stack(
        [_codes(f, kind, seed=i) for i, kind in enumerate(["perfect", "rotated", "random"])]
    )
    args = (z[:, :1000], f[:1000], z[:, 1000:], f[1000:])
    with jax.enable_x64(True):
        stacked = {
            **jax.vmap(_sap, in_axes=(0, None, 0, None, None))(*args, SIZES),
            **jax.vmap(_explicitness, in_axes=(0, None, 0, None, None))(*args, SIZES),
        }
        single = [
            {
                **_sap(z[m, :1000], f[:1000], z[m, 1000:], f[1000:], SIZES),
                **_explicitness(z[m, :1000], f[:1000], z[m, 1000:], f[1000:], SIZES),
            }
            for m in range(3)
        ]
        grid = np.stack(np.meshgrid(*[np.arange(s) for s in SIZES], indexing="ij"), -1)
        points = [
            [
                _beta_points(_codes(grid.reshape(-1, len(SIZES)), kind, seed=i), n, seed)[:2]
                for n, seed in ((1000, 2), (500, 3))
            ]
            for i, kind in enumerate(["perfect", "rotated", "random"])
        ]
        x_tr, y_tr, x_ev, y_ev = (
            np.stack([p[a][b] for p in points]) for a in (0, 1) for b in (0, 1)
        )
        beta = jax.vmap(lambda *a: _beta_vae(*a, num_factors=len(SIZES)))(x_tr, y_tr, x_ev, y_ev)
        for m in range(3):
            single[m].update(_beta_vae(x_tr[m], y_tr[m], x_ev[m], y_ev[m], num_factors=len(SIZES)))
    stacked.update(beta)
    assert set(stacked) == {
        "sap",
        "explicitness",
        "explicitness_train",
        "beta_vae",
        "beta_vae_train",
    }
    for m, one in enumerate(single):
        for name, value in one.items():
            assert float(stacked[name][m]) == pytest.approx(float(value), abs=1e-9), name
