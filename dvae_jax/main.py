"""Command line of dvae_jax: a config, a workdir and a mode; everything else is the library.

    python -m dvae_jax.main --config=configs/beta5.py --workdir=runs/beta5
    python -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep \
        --config.betas='(1.,5.,10.)' --config.num_seeds=3
    python -m dvae_jax.main --config=configs/beta5.py --workdir=runs/beta5 --mode=evaluate

Modes:
  train     train the (swept value x seed) grid, resuming from the workdir; evaluates at the end.
  evaluate  Table 3, report and figures for a trained workdir.
  dataset   build, validate and export all tasks to workdir/dataset.npz.
  replay    MJX replay of dataset tasks (and of decoded tasks, given a trained workdir).

Errors. An expected failure prints one line ``error: ...`` (what is wrong, what to do) on
stderr, no traceback, and exits 2 for bad input (a config field or value, a config file,
a flag, a workdir, a refused resume) or 1 for a run that failed on good input (a
non-finite or diverged loss, no checkpoint that verifies, an OSError while writing).
``--verbosity=1`` or ``DVAE_DEBUG=1`` shows the traceback as well. Anything else is a
bug and keeps its traceback.
"""

import os

from absl import app, flags
from ml_collections import config_flags

from dvae_jax.errors import debug, exit_on_error, fail

MODES = ("train", "evaluate", "dataset", "replay")

_CONFIG = config_flags.DEFINE_config_file(
    "config", None, "Path to a config file (configs/*.py).", lock_config=True
)
_WORKDIR = flags.DEFINE_string("workdir", None, "Directory for outputs; a rerun resumes it.")
_MODE = flags.DEFINE_enum("mode", "train", MODES, "What to run.")
flags.mark_flags_as_required(["config", "workdir"])


def run(config, workdir: str, mode: str) -> None:
    """Dispatches one mode; imports the modes lazily so that ``--help`` stays fast."""
    from dvae_jax import modes

    modes.use_compilation_cache(config.compilation_cache_dir)
    modes.run(config, workdir, mode)


def _cause(e: BaseException) -> str:
    """The innermost cause's first line (ml_collections wraps the real error twice)."""
    while e.__cause__ is not None or e.__context__ is not None:
        e = e.__cause__ or e.__context__
    lines = str(e).strip().splitlines()
    return lines[0].strip("\"' ") if lines else type(e).__name__


def parse_flags(argv):
    """absl's flag parsing, with a config override of an unknown field (raised by
    ml_collections as KeyError/AttributeError) or any other flag error as one line."""
    try:
        return flags.FLAGS(argv)
    except flags.Error as e:
        fail(f"{str(e).rstrip('.')}. See --helpshort.", 2, e)
    except Exception as e:  # ml_collections' errors while applying --config.* overrides
        bad = [a.split("=")[0] for a in argv[1:] if a.startswith("--config.")]
        fail(
            f"cannot apply {' '.join(bad) or 'the --config overrides'}: no such config field "
            f"or bad value ({type(e).__name__}: {_cause(e)}). The fields are listed in "
            "configs/default.py.",
            2,
            e,
        )


def _load_config():
    try:
        config = _CONFIG.value
        config.keys()  # the loading error surfaces on first use of the config
        return config
    except Exception as e:  # a missing file, or one that fails to import
        path = config_flags.get_config_filename(flags.FLAGS["config"])
        if os.path.isfile(path):
            fail(f"cannot load --config={path}: {_cause(e)}.", 2, e)
        fail(f"cannot load --config={path}: no such file (relative to {os.getcwd()}).", 2, e)


def main(argv):
    if len(argv) > 1:
        raise app.UsageError(f"Unexpected arguments: {argv[1:]}")
    config = _load_config()
    # Here, not at the top: a flag or config file error is reported before JAX loads.
    from dvae_jax import config_checks, log

    log.quiet_libraries(verbose=debug())

    def checked_run():
        config_checks.check_workdir(_MODE.value, _WORKDIR.value)
        run(config, _WORKDIR.value, _MODE.value)

    exit_on_error(checked_run, _WORKDIR.value)


if __name__ == "__main__":
    app.run(main, flags_parser=parse_flags)
