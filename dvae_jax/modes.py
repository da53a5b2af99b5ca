"""The modes of ``python -m dvae_jax.main``: the one module that joins training, evaluation,
replay and the dataset export.

Each mode is ``mode(config, workdir)``; main.py dispatches ``--mode`` to the function of
that name. The layers below never call up into this one: train.py knows nothing of the
evaluation, the evaluation restores a trained grid through ``checkpoint.load_trained``.

- :func:`train`: trains (resuming from ``workdir``), then evaluates on one host.
- :func:`evaluate`: Table 3, the report and the figures of a trained workdir.
- :func:`dataset`: validates, builds and exports every task to ``workdir/dataset.npz``.
- :func:`replay`: MJX replay of dataset tasks (and of the models of a trained workdir).

Every mode checks the whole config first (``config_checks``), so a bad field fails before
anything is built, restored or trained. An evaluation is not redone when ``report.json``
says it was computed from the workdir's newest checkpoint (its step and the hash of its
integrity record, integrity.py) and from the same evaluation settings
(:func:`evaluation_hash`); ``--config.eval.force=True`` redoes it (needed after a change
of the code, which the hashes do not see).
"""

from __future__ import annotations

import json
import os

import jax
from absl import logging

from dvae_jax import checkpoint, config_checks, dataset_io, factor_grid, integrity, model_grid
from dvae_jax import evaluate as evaluate_lib
from dvae_jax import report as report_lib
from dvae_jax import train as train_lib
from dvae_jax.replay import report as replay_report

MODES = ("train", "evaluate", "dataset", "replay")

# The config groups the evaluation reads (with the models table, which holds the objective's
# swept values and the seeds); ``eval.force`` itself is left out.
EVAL_GROUPS = ("eval", "data", "robot", "model")


def check_config(config) -> None:
    """Every check a run and its evaluation need, before anything is built: the run
    (``config_checks.validate_config``), ``config.eval`` and Fig. 8's reference task.
    Raises ConfigError naming the bad fields."""
    _, test_idx = config_checks.validate_config(config)
    config_checks.check_eval_config(config.eval, len(test_idx))
    sizes = factor_grid.factor_sizes(config.data)
    factor_grid.reference_classes(config.eval.traversal_factors, sizes)


def evaluation_hash(config) -> str:
    """SHA-256 of the config fields the evaluation reads (:data:`EVAL_GROUPS`, the
    objective, the compute dtype, the models table, and ``config.replay`` when the
    evaluation replays)."""
    inputs = {g: json.loads(config[g].to_json_best_effort(sort_keys=True)) for g in EVAL_GROUPS}
    inputs["eval"].pop("force", None)
    inputs["objective"] = str(config.objective)
    inputs["dtype"] = str(config.get("dtype", "float32"))
    inputs["models"] = model_grid.model_table(config)
    if config.eval.iso_executed or config.eval.replay:
        inputs["replay"] = json.loads(config.replay.to_json_best_effort(sort_keys=True))
    return integrity.json_hash(inputs)


def provenance(config, workdir: str) -> dict | None:
    """What an evaluation of ``workdir`` is computed from: the newest checkpoint's step,
    the SHA-256 of its integrity record and :func:`evaluation_hash`; None where the
    checkpoint carries no hashes (nothing to compare a later run against)."""
    found = checkpoint.latest_record(workdir)
    if found is None or found[1] is None:
        return None
    step, record = found
    return {
        "checkpoint_step": step,
        "checkpoint_hash": integrity.json_hash(record),
        "config_hash": evaluation_hash(config),
    }


def cached_report(workdir: str, prov: dict | None) -> dict | None:
    """The workdir's report if it was computed from ``prov`` (and report.md is there)."""
    path = os.path.join(workdir, "report.json")
    if prov is None or not os.path.isfile(os.path.join(workdir, "report.md")):
        return None
    try:
        with open(path) as f:
            report = json.load(f)
    except (OSError, ValueError):
        return None
    return report if report.get("provenance") == prov else None


def _evaluate(config, workdir: str) -> dict:
    """The evaluation of a trained workdir, unless report.json is up to date."""
    prov = provenance(config, workdir)
    if not config.eval.get("force", False):
        report = cached_report(workdir, prov)
        if report is not None:
            logging.info(
                "evaluation up to date (report.json from step %d, same evaluation settings); "
                "--config.eval.force=True redoes it.",
                prov["checkpoint_step"],
            )
            return report
    report = evaluate_lib.evaluate_workdir(config, workdir)
    # After a fallback the unusable steps are set aside: the newest left is the one used.
    prov = provenance(config, workdir)
    if prov is None:
        logging.info("the checkpoint has no content hashes: a rerun evaluates again.")
    else:
        report["provenance"] = prov
        report_lib.write_report(report, workdir)
    return report


def train(config, workdir: str) -> None:
    """Trains (resuming from ``workdir``) and then evaluates the result."""
    check_config(config)
    train_lib.train(config, workdir)
    if jax.process_count() > 1:
        # The evaluation reads every model on one device and writes one report.
        logging.warning("multi-host run: evaluation skipped; run --mode=evaluate on one host.")
        return
    _evaluate(config, workdir)


def evaluate(config, workdir: str) -> dict:
    """``--mode=evaluate``: report.{json,md} and figures of the trained ``workdir``."""
    check_config(config)
    return _evaluate(config, workdir)


def dataset(config, workdir: str) -> str:
    """``--mode=dataset``: validate, build and export; returns the npz path."""
    return dataset_io.run_dataset_mode(config, workdir)


def replay(config, workdir: str) -> dict:
    """``--mode=replay``: replay.json and the replay figures of ``workdir``."""
    check_config(config)
    return replay_report.run_replay_mode(config, workdir)


def use_compilation_cache(path: str) -> None:
    """Turns on JAX's persistent compilation cache in ``path`` (``~`` expanded): every
    compile is written there and a later process on this machine loads it instead of
    compiling. ``""`` changes nothing. (No size limit: JAX's limit needs ``filelock``.)"""
    if not path:
        return
    from jax.experimental.compilation_cache import compilation_cache

    jax.config.update("jax_compilation_cache_dir", os.path.expanduser(path))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    # JAX decides at its first compile whether a cache is used; an import may have
    # compiled already.
    compilation_cache.reset_cache()


def run(config, workdir: str, mode: str):
    """Runs the mode named ``mode`` (one of :data:`MODES`)."""
    by_name = {"train": train, "evaluate": evaluate, "dataset": dataset, "replay": replay}
    if mode not in by_name:
        raise ValueError(f"mode = {mode!r} not in {MODES}")
    return by_name[mode](config, workdir)
