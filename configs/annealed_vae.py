r"""AnnealedVAE (Burgess et al. 2018): rec + γ·|KL − C(t)|, C(t) = min(c_max, c_max·t/threshold).

    python -m dvae_jax.main --config=configs/annealed_vae.py --workdir=runs/annealed
    python -m dvae_jax.main --config=configs/annealed_vae.py --workdir=runs/annealed \
        --config.c_maxes='(10.,50.)'

disentanglement_lib's study sweep, one vmapped model per value (configs/objectives.py):
C_max ∈ (5, 10, 25, 50, 75, 100) nats, γ = 1000, C reaches C_max after 100,000 steps
(--config.annealed_gamma, --config.iteration_threshold; 14.5 epochs of the full grid).
Everything else as configs/default.py (full grid, 100 epochs). Expected runtime on one
H100: to be measured (experiments/compare_objectives.py).
"""

from configs import objectives


def get_config():
    return objectives.get_config("annealed_vae")
