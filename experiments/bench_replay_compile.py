"""The MJX replay's first-call cost: trace, XLA compile and run, for one batch shape.

On a CPU the executed ISO's replay costs its compile, not its physics (tiny.py: 600
tasks replay in ~0.5 s after ~12 s of trace and compile). This times the three apart
for ``configs/tiny.py``'s executed-ISO batch (3 models x 2 tasks x 100 decodings) of
dataset-like paths, and prints a digest of every output so that two checkouts can be
compared to the bit. For an A/B, run it in each checkout in turn (alternating, a fresh
process each time; nothing is cached between processes):

    JAX_PLATFORMS=cpu PYTHONPATH=<checkout> python experiments/bench_replay_compile.py
"""

import dataclasses
import hashlib
import time

import jax
import jax.numpy as jnp
import numpy as np

from configs import tiny
from dvae_jax import robot as robot_lib
from dvae_jax.replay import models as replay_models
from dvae_jax.replay import physics

_BATCH = 600  # tiny.py's executed ISO: 3 models x 2 tasks x 100 decodings


def _paths(rp, num_tasks: int, num_points: int) -> jax.Array:
    """[B, T, J] joint paths: small circles about the resting pose, a phase per task."""
    t = jnp.linspace(0.0, 2.0 * jnp.pi, num_points)[None, :, None]
    phase = jnp.linspace(0.0, 2.0 * jnp.pi, num_tasks)[:, None, None]
    wiggle = jnp.concatenate([jnp.sin(t + phase), jnp.cos(t + phase)], -1) * 0.05
    q = jnp.broadcast_to(rp.params.q_rest, (num_tasks, num_points, 4))
    return q.at[..., :2].add(wiggle)


def main():
    config = tiny.get_config()
    robot = robot_lib.Scara.from_config(config.robot)
    rp = replay_models.build_replayer(config.replay, robot)
    joints = _paths(rp, _BATCH, config.data.num_points)
    args = (rp.mjx_model, rp.data0, rp.params, joints)
    static = dict(substeps=rp.substeps, site_id=rp.site_id, robot=rp.robot, return_paths=True)
    t0 = time.perf_counter()
    lowered = physics._replay_batch.lower(*args, **static)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    result = jax.block_until_ready(compiled(*args))
    t3 = time.perf_counter()
    jax.block_until_ready(compiled(*args))
    t4 = time.perf_counter()
    digest = hashlib.sha256()
    for field in dataclasses.fields(result):
        digest.update(np.ascontiguousarray(np.asarray(getattr(result, field.name))).tobytes())
    print(
        f"batch {_BATCH} x T {config.data.num_points}: trace {t1 - t0:.2f} s, "
        f"compile {t2 - t1:.2f} s, first run {t3 - t2:.2f} s, second run {t4 - t3:.2f} s; "
        f"max error {float(jnp.nanmax(result.max_error)):.6g} m; outputs {digest.hexdigest()[:16]}"
    )


if __name__ == "__main__":
    main()
