r"""DIP-VAE-I (Kumar et al. 2018): rec + KL + λ_od Σ_{i≠j} C_ij² + λ_d Σ_i (C_ii − 1)², C = Cov(μ).

    python -m dvae_jax.main --config=configs/dip_vae_i.py --workdir=runs/dip1
    python -m dvae_jax.main --config=configs/dip_vae_i.py --workdir=runs/dip1 \
        --config.lambda_ods='(2.,10.)'

disentanglement_lib's study sweep, one vmapped model per value (configs/objectives.py):
λ_od ∈ (1, 2, 5, 10, 20, 50), λ_d = 10 λ_od (--config.lambda_d_factor).
Everything else as configs/default.py (full grid, 100 epochs). Expected runtime on one
H100: to be measured (experiments/compare_objectives.py).
"""

from configs import objectives


def get_config():
    return objectives.get_config("dip_vae_i")
