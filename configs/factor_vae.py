r"""FactorVAE (Kim & Mnih 2018): rec + KL + γ·TC, TC from a density-ratio discriminator.

    python -m dvae_jax.main --config=configs/factor_vae.py --workdir=runs/fvae
    python -m dvae_jax.main --config=configs/factor_vae.py --workdir=runs/fvae \
        --config.gammas='(20.,40.)'

disentanglement_lib's study sweep, one vmapped model per value (configs/objectives.py):
γ ∈ (10, 20, 30, 40, 50, 100); discriminator 6 × 1000 leaky-ReLU units, its own Adam
(1e-4, b1 0.5, b2 0.9): --config.discriminator.hidden_dim=256 etc.
Everything else as configs/default.py (full grid, 100 epochs). Measured: 3 models × 100
epochs of γ = 10 train at 4.1e5 samples/s in bfloat16 and 3.8e5 in float32 on an H200,
≈ 11.5 min (experiments/results/weak/). In that bfloat16 run one seed diverged at
epoch 80 (the run stops and keeps its last checkpoint); resumed from it with
--config.dtype=float32 it finished. float32 (the default) is the safe choice for long runs.
"""

from configs import objectives


def get_config():
    return objectives.get_config("factor_vae")
