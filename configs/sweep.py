"""The paper's sweep: beta in (1, 5, 10) x 5 seeds = 15 models trained at once (vmapped).

    python -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep

Batch 128 per model, 100 epochs of the full grid. Models with the same seed id share
their initial parameters and data order across beta. Expected runtime on one H100: not
yet measured end to end (target: training < 10 min, >= 2.5e6 samples/s in total,
DESIGN 8). Interpolating the benchmark's step times (experiments/results/train_gpu.md)
to M = 15 gives about 12.6 min of training in float32 and 9.4 min with
--config.dtype=bfloat16, plus compilation; the evaluation is unmeasured.
Other grids: --config.betas='(1.,2.,4.,8.,16.)' --config.num_seeds=3.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0, 5.0, 10.0)
    config.num_seeds = 5
    return config
