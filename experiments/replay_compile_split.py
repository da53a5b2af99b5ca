"""Where the executed ISO's replay program spends its first call: trace (Python, holds
the GIL), lower, XLA compile and run, for ``configs/tiny.py``'s batch (600 trajectories
x 16 waypoints), then the same lowered program compiled with a few XLA options, each
checked bit for bit against the default and timed against it in the same process.
Last, whether compiles overlap: a small jitted draw (as the host βVAE's) and tiny.py's
VAE forward pass compiled alone, then on the main thread while the replay program
compiles on another.

    JAX_PLATFORMS=cpu python -m experiments.replay_compile_split
"""

import threading
import time

import jax
import jax.numpy as jnp
import numpy as np
from absl import app

from configs import tiny
from dvae_jax import models
from dvae_jax import robot as robot_lib
from dvae_jax.replay import physics

OPTIONS = (
    {"xla_llvm_disable_expensive_passes": True},
    {"xla_backend_optimization_level": 1},
    {"xla_backend_optimization_level": 0},
)


def _timed_compile(lowered, took: list) -> None:
    t = time.perf_counter()
    lowered.compile()
    took.append(time.perf_counter() - t)


def main(argv):
    del argv
    config = tiny.get_config()
    t0 = time.perf_counter()
    rp = physics.build_replayer(config.replay, robot_lib.Scara.from_config(config.robot))
    joints = jnp.broadcast_to(rp.params.q_rest, (600, 16, robot_lib.NUM_JOINTS))
    args = (rp.mjx_model, rp.data0, rp.params, joints.astype(jnp.float32))
    kw = dict(substeps=rp.substeps, site_id=rp.site_id, robot=rp.robot, return_paths=True)
    t1 = time.perf_counter()
    traced = physics._replay_batch.trace(*args, **kw)
    t2 = time.perf_counter()
    lowered = traced.lower()
    t3 = time.perf_counter()
    compiled = lowered.compile()
    t4 = time.perf_counter()
    ref = jax.block_until_ready(compiled(*args))
    t5 = time.perf_counter()
    print(f"device: {jax.devices()[0].device_kind}, jax {jax.__version__}")
    print(
        f"default: build {t1 - t0:.2f} s, trace {t2 - t1:.2f} s, lower {t3 - t2:.2f} s, "
        f"compile {t4 - t3:.2f} s, run {t5 - t4:.2f} s"
    )
    for opts in OPTIONS:
        a = time.perf_counter()
        again = lowered.compile(compiler_options=opts)
        b = time.perf_counter()
        out = jax.block_until_ready(again(*args))
        c = time.perf_counter()
        same = all(
            np.array_equal(x, y)
            for x, y in zip(jax.tree.leaves(out), jax.tree.leaves(ref), strict=True)
        )
        print(f"{opts}: compile {b - a:.2f} s, run {c - b:.2f} s, bit-identical {same}")

    model = models.from_config(config)
    x0 = jnp.zeros((4, config.data.num_points, robot_lib.NUM_JOINTS))
    params = model.init(jax.random.key(0), x0, jax.random.key(1))

    def small(i: int) -> float:  # a fresh program each time (another shape)
        f = jax.jit(lambda k: jax.random.randint(k, (2**17 + i,), 0, 10).sum())
        t = time.perf_counter()
        jax.block_until_ready(f(jax.random.key(i)))
        return time.perf_counter() - t

    def forward(i: int) -> float:  # tiny.py's VAE on a fresh batch size
        f = jax.jit(lambda p, x: model.apply(p, x, jax.random.key(2)))
        x = jnp.zeros((8 + i, *x0.shape[1:]))
        t = time.perf_counter()
        jax.block_until_ready(f(params, x))
        return time.perf_counter() - t

    for n, (name, fn) in enumerate((("a jitted draw", small), ("tiny.py's VAE forward", forward))):
        # a fresh replay program each time (another batch), so that its compile is real
        fresh_joints = jnp.broadcast_to(args[3][:1], (601 + n, *args[3].shape[1:]))
        fresh = physics._replay_batch.trace(*args[:3], fresh_joints, **kw).lower()
        alone = [fn(i) for i in range(3)]
        took = []
        background = threading.Thread(target=_timed_compile, args=(fresh, took))
        background.start()
        beside = [fn(10 + i) for i in range(3)]
        background.join()
        print(
            f"{name} compiled alone: " + ", ".join(f"{t:.2f}" for t in alone) + " s; beside "
            f"the replay's compile ({took[0]:.2f} s): "
            + ", ".join(f"{t:.2f}" for t in beside)
            + " s"
        )


if __name__ == "__main__":
    app.run(main)
