"""The disentanglement suite of all M models at once: one ``jax.vmap`` over M, jitted.

``compute_all_device(codes, factor_sizes, key, **overrides)`` gives, per model, the keys
and (to float rounding) the values of the host's ``metrics.compute_all`` with the same
key and settings: ``sampling`` draws the host's points as grid rows, every model is
scored on them from its grid codes (``codes.grid_codes``), and the one-model metric
functions are vmapped over the model axis here and nowhere else.

Metrics (``DEVICE_METRICS``): ``mig`` (with JEMMIG, ``mig_gap_k``, ``pair_share_k``),
``modularity`` and ``factor_vae`` are in this package (``information``,
``factor_vae``); ``dci``, ``sap``, ``explicitness`` and ``beta_vae`` come from the
modules below when they provide these one-model functions (pure, vmappable, traced
with 64-bit types enabled; scalars may be float32 or float64):

- ``dci.dci_arrays(z_train [N, L], f_train [N, K], z_test [Nt, L], f_test [Nt, K],
  ranks, *, factor_sizes) -> {"dci_disentanglement", "dci_completeness",
  "dci_informativeness", "dci_informativeness_train"}``, ``ranks`` =
  ``gbt.tie_ranks(factor_sizes, L)`` (the host learner's tie order, computed once here)
- ``sap.sap_device(z_train, f_train, z_test, f_test, factor_sizes, *, padded) -> {"sap"}``
- ``explicitness.explicitness_device(z_train, f_train, z_test, f_test, factor_sizes, *,
  padded) -> {"explicitness", "explicitness_train"}`` (on modularity's sample, as the
  host); ``padded``: ``compute_all_device``'s
- ``beta_vae.beta_vae_device(x_train [P, L], y_train [P], x_eval [Pe, L], y_eval [Pe],
  *, num_factors) -> {"beta_vae", "beta_vae_train"}``, x the host's features: the mean
  over the B pairs of |z(a) − z(b)| in float64, y the shared factor.

Codes z are float32 [N, L] (the grid codes' dtype), factors f int32 classes,
``factor_sizes`` a static tuple of K ints. ``metrics=`` runs a subset; by default all
that are available; naming one that is not raises a ValueError.

``compute_all_models(encode_fn, params, joints, factor_sizes, key, ...)`` is the same
from the encoder: ``grid_codes`` then ``compute_all_device`` (the counterpart of
``evaluate.disentanglement``).

Bad input as the host: NaN or inf codes raise (here anywhere in the grid, the host only
where sampled), factor sizes below 2 raise, a factor with a single value in a sample
raises (all before the jitted suite, from cheap checks); a code range too narrow for B
distinct float32 bin edges raises after it (NumPy's "Too many bins for data range");
a constant code gets the host's defined values (no information: it adds nothing to
MIG, scores 0 in modularity, is inactive for FactorVAE).
"""

import functools
import importlib
from collections.abc import Sequence

import jax
import jax.numpy as jnp
import numpy as np

from dvae_jax.metrics import utils
from dvae_jax.metrics.device import codes as codes_lib
from dvae_jax.metrics.device import factor_vae, information, sampling
from dvae_jax.metrics.suite import DEFAULTS

DEVICE_METRICS = ("mig", "dci", "sap", "modularity", "explicitness", "beta_vae", "factor_vae")

# Settings that only pace the host: kept out of the static jit arguments (no recompiles).
_HOST_ONLY = ("represent_batch", "gbt_block", "dci_classifier")

# The host metric whose sample (and fold_in) each device metric uses.
_SAMPLE_OF = {"explicitness": "modularity"}

# Metrics of the other device modules: (module, function).
_PROVIDED = {
    "dci": ("dvae_jax.metrics.device.dci", "dci_arrays"),
    "sap": ("dvae_jax.metrics.device.sap", "sap_device"),
    "explicitness": ("dvae_jax.metrics.device.explicitness", "explicitness_device"),
    "beta_vae": ("dvae_jax.metrics.device.beta_vae", "beta_vae_device"),
}


def _provider(name: str):
    module, fn = _PROVIDED[name]
    try:
        return getattr(importlib.import_module(module), fn)
    except (ImportError, AttributeError):
        return None


def available_metrics() -> tuple[str, ...]:
    """The device metrics that can run now, in ``DEVICE_METRICS`` order."""
    return tuple(n for n in DEVICE_METRICS if n not in _PROVIDED or _provider(n) is not None)


def _one_model(codes, samples, *, sizes, names, s, padded):
    """Scores of one model's grid codes [N_grid, L] on the drawn samples."""
    num_bins, num_classes = s["num_bins"], max(sizes)
    out, resolved = {}, []

    def train_test(name):
        t = samples[_SAMPLE_OF.get(name, name)]
        return (codes[t["train_rows"]], t["train_factors"], codes[t["test_rows"]])

    for name in names:
        if name == "mig":
            rows, f = samples["mig"]
            scores = information.mig_scores(codes[rows], f, num_bins, num_classes)
            resolved.append(scores.pop("_bins_resolved"))
            out.update(scores)
        elif name == "modularity":
            z, f, _ = train_test(name)
            scores = information.modularity(z, f, num_bins, num_classes)
            resolved.append(scores.pop("_bins_resolved"))
            out.update(scores)
        elif name == "dci":
            t = samples["dci"]
            z_train, f_train, z_test = train_test(name)
            fn = _provider(name)
            out.update(
                fn(z_train, f_train, z_test, t["test_factors"], t["ranks"], factor_sizes=sizes)
            )
        elif name in ("sap", "explicitness"):
            z_train, f_train, z_test = train_test(name)
            f_test = samples[_SAMPLE_OF.get(name, name)]["test_factors"]
            out.update(_provider(name)(z_train, f_train, z_test, f_test, sizes, padded=padded))
        elif name == "beta_vae":
            b = samples["beta_vae"]

            def features(points):
                rows_a, rows_b, labels = points
                za = codes[rows_a].astype(jnp.float64)
                zb = codes[rows_b].astype(jnp.float64)
                return jnp.mean(jnp.abs(za - zb), axis=1), labels

            train, evaluation = features(b["train"]), features(b["eval"])
            out.update(_provider(name)(*train, *evaluation, num_factors=len(sizes)))
        elif name == "factor_vae":
            v = samples["factor_vae"]
            out.update(
                factor_vae.factor_vae_from_codes(
                    codes[v["variance_rows"]],
                    codes[v["train"][0]],
                    v["train"][1],
                    codes[v["eval"][0]],
                    v["eval"][1],
                    num_factors=len(sizes),
                    prune_threshold=float(s["prune_threshold"]),
                )
            )
    if resolved:
        out["_bins_resolved"] = jnp.all(jnp.stack(resolved))
    return out


@functools.partial(jax.jit, static_argnums=(2, 3, 4, 5))
def _suite(codes, samples, sizes, names, settings, padded):
    one = functools.partial(_one_model, sizes=sizes, names=names, s=dict(settings), padded=padded)
    return jax.vmap(one, in_axes=(0, None))(codes, samples)


def _check_samples(samples, names):
    """The host's ``check_factors`` on the samples it checks (MIG's and the train sets
    of DCI, SAP, modularity and explicitness): each factor must take two values."""
    for name in names:
        host = _SAMPLE_OF.get(name, name)
        if host == "mig":
            factors = samples["mig"][1]
        elif host in ("dci", "sap", "modularity"):
            factors = samples[host]["train_factors"]
        else:
            continue
        factors = np.asarray(factors)
        for k in range(factors.shape[1]):
            if factors[:, k].min() == factors[:, k].max():
                raise ValueError(f"factor {k} takes a single value in the sample; undefined")


def compute_all_device(
    codes,
    factor_sizes: Sequence[int],
    key,
    *,
    metrics: Sequence[str] | None = None,
    padded: bool = False,
    **overrides,
) -> list[dict[str, float]]:
    """The whole suite of M models from their grid codes.

    Args:
      codes: [M, N_grid, L] codes of every grid row (``codes.grid_codes``; C order of
        the factors, the last fastest), float32 (or float64).
      factor_sizes: K grid sizes (each >= 2).
      key: a JAX key, the one given to the host's ``compute_all``.
      metrics: names from ``DEVICE_METRICS``; default ``available_metrics()``.
      padded: SAP's and explicitness's classifiers of all factors as one solver at the
        largest class count (``sap.sap_matrix_device``): the same scores, a shorter
        compile, more work per call.
      **overrides: any of the host's ``DEFAULTS`` (e.g. ``num_train=2000``); those that
        only pace the host (``represent_batch``, ``gbt_block``, ``dci_classifier``) are
        accepted and ignored.

    Returns:
      One dict of floats per model, keyed as ``compute_all``'s output for these metrics.
    """
    unknown = set(overrides) - set(DEFAULTS)
    if unknown:
        raise TypeError(f"unknown metric settings {sorted(unknown)}")
    sizes = tuple(int(n) for n in utils.check_sizes(factor_sizes))
    names = available_metrics() if metrics is None else tuple(metrics)
    for name in names:
        if name not in DEVICE_METRICS:
            raise ValueError(f"unknown metric {name!r}; choose from {DEVICE_METRICS}")
        if name not in available_metrics():
            raise ValueError(f"device metric {name!r} is not available (its module is missing)")
    if np.ndim(codes) != 3 or np.shape(codes)[1] != int(np.prod(sizes)):
        raise ValueError(f"codes must be [M, {int(np.prod(sizes))}, L], got {np.shape(codes)}")
    codes = jnp.asarray(codes)
    if not bool(jnp.isfinite(codes).all()):
        raise ValueError("codes contain NaN or inf")
    s = {**DEFAULTS, **overrides}
    if "factor_vae" in names and s["batch_size"] < 2:
        raise ValueError("batch_size must be >= 2 for a ddof=1 variance")
    settings = tuple(sorted((k, v) for k, v in s.items() if k not in _HOST_ONLY))
    host_names = tuple(dict.fromkeys(_SAMPLE_OF.get(n, n) for n in names))
    with information.x64():
        samples = sampling.draw(key, sizes, s, host_names)
        if "dci" in names:  # the host learner's tie order: the same for every model
            gbt = importlib.import_module("dvae_jax.metrics.device.gbt")
            samples["dci"] = {**samples["dci"], "ranks": gbt.tie_ranks(sizes, codes.shape[-1])}
        _check_samples(samples, names)
        scores = jax.device_get(_suite(codes, samples, sizes, names, settings, bool(padded)))
    resolved = scores.pop("_bins_resolved", np.ones(1, bool))
    if not np.all(resolved):
        bad = [int(m) for m in np.flatnonzero(~resolved)]
        raise ValueError(
            f"models {bad}: a code's range is too narrow for {s['num_bins']} histogram bins "
            "(NumPy: 'Too many bins for data range'); the host raises too"
        )
    num_models = codes.shape[0]
    return [{k: float(v[m]) for k, v in scores.items()} for m in range(num_models)]


def compute_all_models(
    encode_fn,
    params,
    joints,
    factor_sizes: Sequence[int],
    key,
    *,
    batch: int = 8192,
    metrics: Sequence[str] | None = None,
    **overrides,
) -> list[dict[str, float]]:
    """``compute_all_device`` of the encoder means of the full grid: the device
    counterpart of ``evaluate.disentanglement(encode_fn, params, joints, sizes, key,
    overrides)`` (same arguments; ``batch`` grid rows per model per encoder chunk)."""
    codes = codes_lib.grid_codes(encode_fn, params, joints, batch)
    return compute_all_device(codes, factor_sizes, key, metrics=metrics, **overrides)
