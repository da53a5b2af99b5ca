r"""β-TCVAE (Chen et al. 2018): rec + KL + (β − 1)·TC, TC by minibatch-weighted sampling.

    python -m dvae_jax.main --config=configs/beta_tcvae.py --workdir=runs/tcvae
    python -m dvae_jax.main --config=configs/beta_tcvae.py --workdir=runs/tcvae \
        --config.betas='(2.,6.)'

disentanglement_lib's study sweep, one vmapped model per value (configs/objectives.py):
β ∈ (1, 2, 4, 6, 8, 10); β = 1 is the plain VAE.
Everything else as configs/default.py (full grid, 100 epochs). Expected runtime on one
H100: to be measured (experiments/compare_objectives.py).
"""

from configs import objectives


def get_config():
    return objectives.get_config("beta_tcvae")
