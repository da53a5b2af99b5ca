"""Table 3 across two machines: train on the GPU, fetch the parameters, evaluate anywhere.

The device machine returns at most 8 files of 16 MB, and a checkpoint (parameters plus
Adam state) of 9 models is ~100 MB, so the GPU run exports the parameters alone, one
``params_beta<b>.npz`` per beta (~11 MB for 3 seeds), and the evaluation rebuilds the
models from them.

    # on the GPU machine, all of it in one call (training, periodic export to $OUT):
    OUT=$OUT bash experiments/table3_device.sh
    # or by hand, after training configs/sweep.py into runs/table3:
    python -m experiments.table3 --stage=export --config=configs/sweep.py \
        --config.num_seeds=3 --workdir=runs/table3 --out=$OUT
    # here: report.{json,md} and figures from the fetched files, with the training's
    # own --config flags (betas, num_seeds, dtype: table3_device.sh's card.txt has them)
    python -m experiments.table3 --stage=evaluate --config=configs/sweep.py \
        --config.num_seeds=3 --config.dtype=bfloat16 \
        --workdir=experiments/results/table3 --params_dir=DIR
    # a sweep trained in several calls (e.g. one beta per call): list their folders; the
    # models are stacked in that order and renumbered along one axis
    python -m experiments.table3 --stage=evaluate ... --params_dir=DIR1,DIR2
    # training alone (resuming the workdir), no evaluation after it: a GPU call's
    # training half when the evaluation runs elsewhere (experiments/weak_device.sh)
    python -m experiments.table3 --stage=train --config=configs/ada_gvae.py ... \
        --workdir=runs/weak/ada_gvae_k1
"""

import os
import shutil

from absl import app, flags, logging
from ml_collections import config_flags

from dvae_jax import checkpoint, evaluate, models, modes, train
from dvae_jax import export as export_lib
from dvae_jax.errors import exit_on_error

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Trained workdir (export) or output (evaluate).")
_STAGE = flags.DEFINE_enum("stage", None, ["train", "export", "evaluate"], "What to do.")
_OUT = flags.DEFINE_string("out", None, "export: folder for the npz files.")
_PARAMS_DIR = flags.DEFINE_list(
    "params_dir", None, "evaluate: folder(s) of the npz files, one per training run."
)


def export(config, workdir: str, out: str) -> None:
    """Writes out/params_beta<b>.npz (export.save_params), one per beta, and the logs."""
    _, params, table = checkpoint.load_trained(config, workdir)
    for beta in sorted({m["beta"] for m in table}):
        rows = [m["index"] for m in table if m["beta"] == beta]
        path = export_lib.save_params(
            os.path.join(out, f"params_beta{beta:g}.npz"), params, table, rows
        )
        logging.info("wrote %s (%d models)", path, len(rows))
    for name in ("metrics.jsonl", "config.json"):
        if os.path.exists(os.path.join(workdir, name)):
            shutil.copy(os.path.join(workdir, name), os.path.join(out, name))


def evaluate_exported(config, workdir: str, params_dirs: list[str]) -> dict:
    """evaluate.evaluate_workdir, with the parameters read from the exported files of one
    or more runs (``export.load_runs``); their metrics.jsonl are joined for Fig. 6, which
    averages over seeds by swept value and so does not need the renumbered indices."""
    params, table = export_lib.load_runs(params_dirs, "params_beta*.npz")
    os.makedirs(workdir, exist_ok=True)
    logs = [os.path.join(d, "metrics.jsonl") for d in params_dirs]
    if any(os.path.exists(p) for p in logs):
        with open(os.path.join(workdir, "metrics.jsonl"), "w") as out:
            for path in filter(os.path.exists, logs):
                with open(path) as f:
                    text = f.read()
                out.write(text if text.endswith("\n") or not text else text + "\n")
    return evaluate.evaluate_workdir(config, workdir, (models.from_config(config), params, table))


def train_only(config, workdir: str) -> None:
    """``--mode=train`` without the evaluation after it: the compilation cache and the
    config checks as main.py, then train.train (which resumes ``workdir`` and
    checkpoints at its end)."""
    modes.use_compilation_cache(config.compilation_cache_dir)
    modes.check_config(config)
    train.train(config, workdir)


def main(argv):
    """Runs the stage; an expected failure (a diverged loss, a refused resume, a bad
    config) is one ``error:`` line and exit 1 or 2, as main.py's."""
    del argv
    stages = {
        "train": lambda: train_only(_CONFIG.value, _WORKDIR.value),
        "export": lambda: export(_CONFIG.value, _WORKDIR.value, _OUT.value),
        "evaluate": lambda: evaluate_exported(_CONFIG.value, _WORKDIR.value, _PARAMS_DIR.value),
    }
    exit_on_error(stages[_STAGE.value], _WORKDIR.value)


if __name__ == "__main__":
    flags.mark_flags_as_required(["config", "workdir", "stage"])
    app.run(main)
