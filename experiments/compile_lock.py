"""How long a small compile waits while the executed ISO's replay compiles on another thread.

The evaluation compiles the MJX replay in a background thread
(``replay.models.start_replayer``) so that it overlaps the other stages. This measures
what that costs the main thread: it compiles a one-op program (``x + n``, new n each
time, so never cached) every ~0.3 s, and a pure-Python loop beside it, while the replay
of ``configs/tiny.py``'s executed-ISO batch traces and compiles; then the same alone.

    JAX_PLATFORMS=cpu PYTHONPATH=$PWD python experiments/compile_lock.py

Prints one line per probe: seconds since the replay started, the probe's compile time
and the Python loop's time. A compile that takes seconds while the loop stays at ~0.01 s
waits on the other compile, not on the GIL or the cores.
"""

import threading
import time

import jax
import jax.numpy as jnp

from configs import tiny
from dvae_jax import robot as robot_lib
from dvae_jax.replay import models as replay_models
from dvae_jax.replay import physics

_BATCH = 600  # tiny.py's executed ISO: 3 models x 2 tasks x 100 decodings


def _probe(n: int) -> tuple[float, float]:
    f = jax.jit(lambda x: x + n)
    t = time.time()
    f.lower(jnp.zeros(n)).compile()
    compile_s = time.time() - t
    t = time.time()
    sum(range(300_000))
    return compile_s, time.time() - t


def main():
    config = tiny.get_config()
    robot = robot_lib.Scara.from_config(config.robot)
    rp = replay_models.build_replayer(config.replay, robot)
    rest = jnp.broadcast_to(rp.params.q_rest, (_BATCH, config.data.num_points, 4))
    alone = [_probe(100 + i) for i in range(5)]
    print("alone: compile", [round(c, 2) for c, _ in alone])
    print("alone: python", [round(p, 3) for _, p in alone])
    t0 = time.time()
    done = {}

    def replay():
        jax.block_until_ready(physics.replay_batch(rp, rest, return_paths=True))
        done["s"] = time.time() - t0

    thread = threading.Thread(target=replay)
    thread.start()
    n = 1000
    while thread.is_alive():
        t = time.time() - t0
        c, p = _probe(n)
        print(f"t = {t:5.1f} s  compile {c:5.2f} s  python {p:5.3f} s", flush=True)
        n += 1
        time.sleep(0.3)
    thread.join()
    print(f"replay traced, compiled and run in {done['s']:.1f} s")


if __name__ == "__main__":
    main()
