"""Modularity and explicitness (Ridgeway & Mozer 2018), disentanglement_lib's
``modularity_explicitness`` (both higher is better).

Modularity: with M[l, k] = I(z̃_l; y_k) on 20-bin histogram codes, per code
δ_l = (Σ_k M² − max_k M²) / (max_k M² · (K − 1)), score_l = 1 − δ_l, or 0 when the code
carries no information (max_k M = 0); modularity = mean_l score_l.

Explicitness: codes standardised with the train mean/std; per factor the default
``LogisticRegression`` predicts class probabilities, scored by the macro ROC AUC over
one-hot classes; mean over factors. Guards the library lacks: a constant code is centred,
not divided by its zero std; classes absent from a set, or unseen in training, no longer
raise: AUC is averaged over the training classes that have both positives and negatives
in the set scored.

Shapes: N points, L code dimensions, K factors.
"""

import warnings

import numpy as np
import sklearn.exceptions
import sklearn.linear_model
import sklearn.metrics

from dvae_jax.metrics import utils


def modularity_from_mi(mutual_info) -> float:
    """Modularity of a mutual information matrix [L, K]."""
    squared = np.square(np.asarray(mutual_info, dtype=np.float64))
    max_sq = squared.max(axis=1)
    num_factors = squared.shape[1]
    score = np.zeros(squared.shape[0])
    informative = max_sq > 0.0
    if num_factors == 1:
        score[informative] = 1.0
    else:
        delta = (squared.sum(axis=1) - max_sq)[informative] / (
            max_sq[informative] * (num_factors - 1.0)
        )
        score[informative] = 1.0 - delta
    return float(score.mean())


def modularity(codes, factors, num_bins: int = 20) -> float:
    """Modularity of codes [N, L] for integer factors [N, K]."""
    codes = utils.check_codes(codes)
    factors = utils.check_factors(factors, codes.shape[0])
    labels = utils.histogram_discretize(codes, num_bins)
    return modularity_from_mi(utils.discrete_mutual_info(labels, factors))


def _macro_auc(labels, proba, classes) -> float:
    aucs = []
    for c, cls in enumerate(classes):
        positive = labels == cls
        if positive.any() and not positive.all():
            aucs.append(sklearn.metrics.roc_auc_score(positive, proba[:, c]))
    return float(np.mean(aucs)) if aucs else 0.5


def explicitness(codes_train, factors_train, codes_test, factors_test, seed: int = 0):
    """(train, test) explicitness of codes [N, L] and integer factors [N, K]."""
    codes_train = utils.check_codes(codes_train)
    codes_test = utils.check_codes(codes_test)
    factors_train = utils.check_factors(factors_train, codes_train.shape[0])
    factors_test = np.asarray(factors_test)
    x_train, mean, std = utils.normalize_data(codes_train)
    x_test, _, _ = utils.normalize_data(codes_test, mean, std)

    def one_factor(k):
        model = sklearn.linear_model.LogisticRegression(random_state=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", sklearn.exceptions.ConvergenceWarning)
            model.fit(x_train, factors_train[:, k])
        return (
            _macro_auc(factors_train[:, k], model.predict_proba(x_train), model.classes_),
            _macro_auc(factors_test[:, k], model.predict_proba(x_test), model.classes_),
        )

    train, test = zip(*utils.thread_map(one_factor, range(factors_train.shape[1])), strict=True)
    return float(np.mean(train)), float(np.mean(test))
