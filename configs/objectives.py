"""disentanglement_lib's objectives with its study's sweeps, one config per objective.

An objective is part of the compiled step, so the models of one run share it; what a run
sweeps (one vmapped model axis, as beta) is that objective's hyperparameter. Pick one:

    python -m dvae_jax.main --config=configs/objectives.py:factor_vae --workdir=runs/fvae
    python -m dvae_jax.main --config=configs/factor_vae.py --workdir=runs/fvae   # the same

| objective | swept field (study values) | fixed fields |
|---|---|---|
| beta_vae | betas (1, 2, 4, 6, 8, 16) | |
| beta_tcvae | betas (1, 2, 4, 6, 8, 10) | |
| factor_vae | gammas (10, 20, 30, 40, 50, 100) | discriminator.* (6 x 1000; Adam 1e-4, 0.5, 0.9) |
| dip_vae_i | lambda_ods (1, 2, 5, 10, 20, 50) | lambda_d_factor = 10 |
| dip_vae_ii | lambda_ods (1, 2, 5, 10, 20, 50) | lambda_d_factor = 1 |
| annealed_vae | c_maxes (5, 10, 25, 50, 75, 100) | annealed_gamma 1000, iteration_threshold 1e5 |

Everything else is configs/default.py's (the paper's network and full grid, batch 128,
100 epochs = 691,200 steps, Adam 1e-3): 6 models x 1 seed per run; add seeds with
``--config.num_seeds=5``, pick values with e.g. ``--config.gammas='(20.,40.)'``.
The study's values were tuned for dSprites' Bernoulli loss; here the reconstruction term
is the Gaussian NLL at rec_sigma = 0.01, which is larger, so each weight acts as a
smaller one would there (notes/objectives.md). Expected runtime on one H100: to be
measured (experiments/compare_objectives.py times every objective).
"""

from configs import default

STUDY = {
    "beta_vae": {"betas": (1.0, 2.0, 4.0, 6.0, 8.0, 16.0)},
    "beta_tcvae": {"betas": (1.0, 2.0, 4.0, 6.0, 8.0, 10.0)},
    "factor_vae": {"gammas": (10.0, 20.0, 30.0, 40.0, 50.0, 100.0)},
    "dip_vae_i": {"lambda_ods": (1.0, 2.0, 5.0, 10.0, 20.0, 50.0), "lambda_d_factor": 10.0},
    "dip_vae_ii": {"lambda_ods": (1.0, 2.0, 5.0, 10.0, 20.0, 50.0), "lambda_d_factor": 1.0},
    "annealed_vae": {
        "c_maxes": (5.0, 10.0, 25.0, 50.0, 75.0, 100.0),
        "annealed_gamma": 1000.0,
        "iteration_threshold": 100000,
    },
}


def get_config(objective: str = "beta_vae"):
    if objective not in STUDY:
        raise ValueError(f"objective {objective!r} not in {tuple(STUDY)}")
    config = default.get_config()
    config.objective = objective
    for name, value in STUDY[objective].items():
        config[name] = value
    return config
