"""The MJX replay's first-call cost (trace, XLA compile) and run time, against a baseline.

On a CPU the evaluation's executed ISO costs the replay's compile, not its physics
(tiny.py: 600 tasks replay in ~0.5 s after ~12 s of trace and compile). This times, in
one process, ``dvae_jax/replay/physics.py`` of this checkout and of a baseline checkout
(``--baseline``, e.g. a ``git worktree`` of an older commit): for each batch shape the
trace and the compile of both (taking turns at going first), then timed calls
alternating between the two (medians), and a digest of every output, so that equal
digests show the same results to the bit.

    git worktree add --detach /tmp/wt-base <commit>
    JAX_PLATFORMS=cpu PYTHONPATH=$PWD python experiments/bench_replay_compile.py \
        --baseline=/tmp/wt-base

Batch shapes: ``--batches`` as BxT; 600x16 is tiny.py's executed ISO (3 models x 2 tasks
x 100 decodings), 1024x64 the dataset's T. Paths: circles of 0.3 rad in (theta1, theta2)
about the resting pose, one phase per task.
"""

import dataclasses
import hashlib
import importlib.util
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np
from absl import app, flags

from configs import default
from dvae_jax import robot as robot_lib
from dvae_jax.replay import physics

_BASELINE = flags.DEFINE_string("baseline", None, "A checkout whose physics.py is the baseline.")
_BATCHES = flags.DEFINE_list("batches", ["600x16", "1024x64"], "Batch shapes, BxT.")
_REPEATS = flags.DEFINE_integer("repeats", 6, "Timed calls per side and shape.")


def _load(checkout: str):
    """That checkout's ``dvae_jax/replay/physics.py`` as a module of its own."""
    path = pathlib.Path(checkout) / "dvae_jax" / "replay" / "physics.py"
    spec = importlib.util.spec_from_file_location("baseline_physics", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def _paths(rp, num_tasks: int, num_points: int) -> jax.Array:
    """[B, T, J] joint paths, rad and m."""
    t = jnp.linspace(0.0, 2.0 * jnp.pi, num_points)[None, :, None]
    phase = jnp.linspace(0.0, 2.0 * jnp.pi, num_tasks)[:, None, None]
    wiggle = jnp.concatenate([jnp.sin(t + phase), jnp.cos(t + phase)], -1) * 0.3
    q = jnp.broadcast_to(rp.params.q_rest, (num_tasks, num_points, 4))
    return q.at[..., :2].add(wiggle)


def _digest(result) -> str:
    h = hashlib.sha256()
    for field in dataclasses.fields(result):
        h.update(np.ascontiguousarray(np.asarray(getattr(result, field.name))).tobytes())
    return h.hexdigest()[:16]


def main(argv):
    del argv
    sides = {"this": physics}
    if _BASELINE.value:
        sides["baseline"] = _load(_BASELINE.value)
    rp = physics.build_replayer(default.get_config().replay, robot_lib.Scara())
    static = dict(substeps=rp.substeps, site_id=rp.site_id, robot=rp.robot, return_paths=True)
    for i, shape in enumerate(_BATCHES.value):
        b, t = (int(n) for n in shape.split("x"))
        args = (rp.mjx_model, rp.data0, rp.params, _paths(rp, b, t))
        compiled, digests, times = {}, {}, {name: [] for name in sides}
        order = list(sides) if i % 2 == 0 else list(sides)[::-1]  # who compiles first
        for name in order:
            module = sides[name]
            t0 = time.perf_counter()
            lowered = module._replay_batch.lower(*args, **static)
            t1 = time.perf_counter()
            compiled[name] = lowered.compile()
            t2 = time.perf_counter()
            digests[name] = _digest(jax.block_until_ready(compiled[name](*args)))
            print(f"{shape} {name}: trace {t1 - t0:.2f} s, compile {t2 - t1:.2f} s", flush=True)
        for r in range(_REPEATS.value):
            for name in list(sides) if r % 2 == 0 else list(sides)[::-1]:
                t0 = time.perf_counter()
                jax.block_until_ready(compiled[name](*args))
                times[name].append(time.perf_counter() - t0)
        for name in sides:
            print(
                f"{shape} {name}: run median {np.median(times[name]):.3f} s "
                f"(of {np.round(times[name], 3).tolist()}), outputs {digests[name]}"
            )
        if len(sides) == 2:
            ratio = np.median(times["this"]) / np.median(times["baseline"])
            same = digests["this"] == digests["baseline"]
            print(f"{shape}: run this / baseline {ratio:.3f}; outputs identical: {same}")


if __name__ == "__main__":
    app.run(main)
