"""The paper's VAE (beta = 1.0): batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/vae.py --workdir=runs/vae

Runtime on one H100: as configs/beta5.py (same network, same cost per step; beta does
not change it): ~3.3 min of training at the 4.5e5 samples/s measured for beta5.py, plus
~2 min of startup, compilation and evaluation (experiments/results/beta5_h100/).
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0,)  # the default already; explicit, as this config's one job
    return config
