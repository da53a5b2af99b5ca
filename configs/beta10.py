"""The paper's beta = 10.0 model: batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/beta10.py --workdir=runs/beta10

Expected runtime on one H100: to be measured (training and evaluation).
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (10.0,)
    return config
