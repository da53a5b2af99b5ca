"""The paper's beta = 10.0 model: batch 128, 100 epochs of the full grid (983,040 tasks).

    python -m dvae_jax.main --config=configs/beta10.py --workdir=runs/beta10

Expected runtime on one H100: not yet measured end to end. From the benchmark's step
rate (3,472 steps/s for one float32 model, experiments/results/train_gpu.md) training
should take about 3.3 min (691,200 steps) plus compilation; the evaluation is unmeasured.
Several seeds at once: add --config.num_seeds=5.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (10.0,)
    return config
