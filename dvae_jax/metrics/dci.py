"""DCI disentanglement, completeness, informativeness (Eastwood & Williams 2018), as
disentanglement_lib's ``dci.py``: one ``GradientBoostingClassifier()`` per factor on the
codes, importance matrix R[l, k] = |feature_importances_|.

- disentanglement = Σ_l ρ_l (1 − H_K(R[l, :] + 1e-11)), ρ_l = Σ_k R[l, k] / Σ R;
- completeness = Σ_k ρ_k (1 − H_L(R[:, k] + 1e-11)), ρ_k = Σ_l R[l, k] / Σ R;
- informativeness = mean over factors of the classifier's accuracy (train and test); the
  library reports accuracy (higher is better), not Eastwood & Williams' error.

Entropies H_K, H_L use log base K and L (scipy's ``entropy`` normalises the rows); if
Σ R = 0 the weights are uniform. Guards the library lacks: with K = 1 (L = 1) the entropy
base is 1, so per-code disentanglement (per-factor completeness) is defined as 1.

The classifier is our exact re-implementation (``gbt.fit_gbt``) by default, or
scikit-learn's own with ``classifier="sklearn"`` (several times slower on 10,000 points).

Shapes: N points, L code dimensions, K factors.
"""

import numpy as np
import scipy.stats
import sklearn.ensemble

from dvae_jax.metrics import gbt, utils


def disentanglement(importance) -> float:
    """Weighted per-code disentanglement of R [L, K]."""
    importance = np.asarray(importance, dtype=np.float64)
    num_factors = importance.shape[1]
    if num_factors == 1:
        per_code = np.ones(importance.shape[0])
    else:
        per_code = 1.0 - scipy.stats.entropy(importance.T + 1e-11, base=num_factors)
    if importance.sum() == 0.0:
        importance = np.ones_like(importance)
    weight = importance.sum(axis=1) / importance.sum()
    return float(np.sum(per_code * weight))


def completeness(importance) -> float:
    """Weighted per-factor completeness of R [L, K]."""
    importance = np.asarray(importance, dtype=np.float64)
    num_codes = importance.shape[0]
    if num_codes == 1:
        per_factor = np.ones(importance.shape[1])
    else:
        per_factor = 1.0 - scipy.stats.entropy(importance + 1e-11, base=num_codes)
    if importance.sum() == 0.0:
        importance = np.ones_like(importance)
    weight = importance.sum(axis=0) / importance.sum()
    return float(np.sum(per_factor * weight))


def importance_matrix(
    codes_train,
    factors_train,
    codes_test,
    factors_test,
    *,
    classifier: str = "gbt",
    block: int = 64,
):
    """(R [L, K], train accuracies [K], test accuracies [K]) of per-factor classifiers."""
    codes_train = utils.check_codes(codes_train)
    codes_test = utils.check_codes(codes_test)
    factors_train = utils.check_factors(factors_train, codes_train.shape[0])
    factors_test = np.asarray(factors_test)
    num_factors = factors_train.shape[1]
    train_acc, test_acc = np.zeros(num_factors), np.zeros(num_factors)
    importance = np.zeros((codes_train.shape[1], num_factors))
    if classifier == "gbt":
        models = gbt.fit_gbt(codes_train, list(factors_train.T), block=block)
        predictions = utils.thread_map(lambda m: m.predict(codes_test), models)
        for k, model in enumerate(models):
            importance[:, k] = np.abs(model.feature_importances_)
            train_acc[k] = np.mean(model.predict_train() == factors_train[:, k])
            test_acc[k] = np.mean(predictions[k] == factors_test[:, k])
    elif classifier == "sklearn":
        for k in range(num_factors):
            model = sklearn.ensemble.GradientBoostingClassifier()
            model.fit(codes_train, factors_train[:, k])
            importance[:, k] = np.abs(model.feature_importances_)
            train_acc[k] = np.mean(model.predict(codes_train) == factors_train[:, k])
            test_acc[k] = np.mean(model.predict(codes_test) == factors_test[:, k])
    else:
        raise ValueError(f"classifier must be 'gbt' or 'sklearn', got {classifier!r}")
    return importance, train_acc, test_acc


def dci(
    codes_train,
    factors_train,
    codes_test,
    factors_test,
    *,
    classifier: str = "gbt",
    block: int = 64,
) -> dict[str, float]:
    """DCI scores of train/test codes [N, L] and integer factors [N, K]."""
    importance, train_acc, test_acc = importance_matrix(
        codes_train,
        factors_train,
        codes_test,
        factors_test,
        classifier=classifier,
        block=block,
    )
    return {
        "dci_disentanglement": disentanglement(importance),
        "dci_completeness": completeness(importance),
        "dci_informativeness": float(test_acc.mean()),
        "dci_informativeness_train": float(train_acc.mean()),
    }
