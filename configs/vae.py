"""The paper's VAE (beta = 1.0): batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/vae.py --workdir=runs/vae

Expected runtime on one H100: to be measured (training and evaluation).
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0,)  # the default already; explicit, as this config's one job
    return config
