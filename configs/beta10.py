"""The paper's beta = 10.0 model: batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/beta10.py --workdir=runs/beta10

Runtime on one H100: as configs/beta5.py (same network, same cost per step; beta does
not change it): ~3.3 min of training at the 4.5e5 samples/s measured for beta5.py, plus
~2 min of startup, compilation and evaluation (experiments/results/beta5_h100/).
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (10.0,)
    return config
