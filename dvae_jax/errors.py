"""The exception types ``main`` turns into one ``error: ...`` line (no traceback), and
:func:`exit_on_error`, which does it (main.py and the experiments' scripts that train).

Exit codes: 2 for bad input, fixed by changing the command (ConfigError and the flag
errors of absl / ml_collections); 1 for a run that failed on good input
(TrainingDiverged, CheckpointError, an OSError while writing). ``DVAE_DEBUG=1`` or
``--verbosity=1`` shows the traceback as well.
"""

import os
import sys
import traceback


class ConfigError(ValueError):
    """A config or input that cannot work; ``main`` prints it without a traceback.

    Raised before anything is compiled or trained, with a message that says what is wrong
    and what would be accepted.
    """


class TrainingDiverged(FloatingPointError):
    """A model's loss went non-finite or jumped far above its running level (train.py).

    The message names the model, the step and the values; the state that produced the
    loss is not saved, so the workdir's last checkpoint is the last good one.
    """


class CheckpointError(RuntimeError):
    """No checkpoint of a workdir can be read back and verified (checkpoint.restore).

    The message names each step folder, what failed in it, and what to do.
    """


def debug() -> bool:
    """Whether to show tracebacks: DVAE_DEBUG=1 or --verbosity >= 1 (once parsed)."""
    if os.environ.get("DVAE_DEBUG", "") not in ("", "0"):
        return True
    from absl import flags

    try:
        return int(flags.FLAGS["verbosity"].value) >= 1
    except (KeyError, TypeError, ValueError, flags.UnparsedFlagAccessError):
        return False


def fail(message: str, code: int, exc: BaseException | None = None):
    """One ``error:`` line on stderr (the traceback first, when debugging), then exit."""
    if exc is not None and debug():
        traceback.print_exception(exc)
    print(f"error: {' '.join(message.split())}", file=sys.stderr)
    sys.exit(code)


def exit_on_error(fn, workdir: str):
    """Returns ``fn()``; an expected failure (the types above, an OSError) instead ends
    the process with its one line and exit code (2 or 1). Anything else is a bug and
    keeps its traceback."""
    try:
        return fn()
    except ConfigError as e:
        fail(str(e), 2, e)
    except (FloatingPointError, CheckpointError) as e:  # TrainingDiverged is the former
        fail(str(e), 1, e)
    except OSError as e:  # e.g. a full disk, or a folder made read-only while running
        fail(f"{e}. Check that --workdir={workdir} is a writable folder.", 1, e)
