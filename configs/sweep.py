"""The paper's sweep: beta in (1, 5, 10) x 5 seeds = 15 models trained at once (vmapped).

    python -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep

Batch 128 per model, 100 epochs of the full grid. Models with the same seed id share
their initial parameters and data order across beta. Runtime on one H100 (target:
training < 10 min, >= 2.5e6 samples/s in total, DESIGN 8): with --config.num_seeds=3
--config.dtype=bfloat16 (9 models, Table 3's run, experiments/results/table3/) the 100
epochs trained in 7 min 30 s at 1.81e6 samples/s in total, and the evaluation without
the metric suite took 36 s. These defaults (15 models, float32) were not timed: the
benchmark's M = 16 rates (experiments/results/train_gpu.md) give ~12.4 min of training
in float32 and ~9.2 min in bfloat16. The metric suite costs ~1 min per model on the
H100 machine's CPUs.
Other grids: --config.betas='(1.,2.,4.,8.,16.)' --config.num_seeds=3.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0, 5.0, 10.0)
    config.num_seeds = 5
    return config
