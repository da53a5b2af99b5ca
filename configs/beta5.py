"""The paper's beta = 5.0 model: batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/beta5.py --workdir=runs/beta5

Runtime on one H100 (measured 2026-12-13, experiments/results/beta5_h100/): one epoch
end to end took 2 min 14 s — startup 11 s, compilation 13 s, training at 4.5e5
samples/s (3,500 steps/s), evaluation 105 s (the metric suite 59 s of it). At that rate
the 100 epochs (691,200 steps) train in about 3.3 min, so the whole run takes ~5.5 min
(the 100-epoch run itself was not timed).
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (5.0,)
    return config
