"""SAP score (Kumar et al. 2018), disentanglement_lib's ``sap_score`` with discrete
factors: S[l, k] = test accuracy of ``LinearSVC(C=0.01, class_weight="balanced")`` fitted
on the single code dimension l to predict factor k; SAP = mean_k (top S − second S)
(higher is better). A 1-D linear classifier cannot separate 32–40 classes, so even a
perfect code scores low.

Shapes: N points, L code dimensions, K factors.
"""

import warnings

import numpy as np
import sklearn.exceptions
import sklearn.svm

from dvae_jax.metrics import utils


def sap_matrix(codes_train, factors_train, codes_test, factors_test) -> np.ndarray:
    """Score matrix S [L, K] of one-feature linear SVMs."""
    codes_train = utils.check_codes(codes_train)
    codes_test = utils.check_codes(codes_test)
    factors_train = utils.check_factors(factors_train, codes_train.shape[0])
    factors_test = np.asarray(factors_test)
    num_codes, num_factors = codes_train.shape[1], factors_train.shape[1]

    def one_pair(index):
        i, k = divmod(index, num_factors)  # code outer, factor inner, as the library
        model = sklearn.svm.LinearSVC(C=0.01, class_weight="balanced")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
            model.fit(codes_train[:, i : i + 1], factors_train[:, k])
        return np.mean(model.predict(codes_test[:, i : i + 1]) == factors_test[:, k])

    scores = utils.thread_map(one_pair, range(num_codes * num_factors))
    return np.asarray(scores, dtype=np.float64).reshape(num_codes, num_factors)


def sap_from_matrix(scores) -> float:
    """Mean over factors of the gap between the two best dimensions (0 with one code)."""
    ordered = np.sort(scores, axis=0)
    if ordered.shape[0] < 2:
        return 0.0
    return float(np.mean(ordered[-1] - ordered[-2]))


def sap(codes_train, factors_train, codes_test, factors_test) -> float:
    """SAP score of train/test codes [N, L] and integer factors [N, K]."""
    return sap_from_matrix(sap_matrix(codes_train, factors_train, codes_test, factors_test))
