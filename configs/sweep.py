"""The paper's sweep: beta in (1, 5, 10) x 5 seeds = 15 models trained at once (vmapped).

    python -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep

Batch 128 per model, 100 epochs of the full grid. Models with the same seed id share
their initial parameters and data order across beta. Runtime on one H100 (target:
training < 10 min, >= 2.5e6 samples/s in total, DESIGN 8): with --config.num_seeds=3
--config.dtype=bfloat16 (9 models, Table 3's run) the 100 epochs trained in 7 min 30 s
at 1.81e6 samples/s in total on 2026-12-13 (experiments/results/table3/) and in
7 min 44 s at 1.78e6 on 2026-12-21 (experiments/results/table3_2026-12-21/). These
defaults (15 models, float32) were not timed end to end: the benchmark's M = 16 rates
of 2026-12-21 (1.84e6 samples/s in float32, 2.47e6 in bfloat16;
experiments/results/train_gpu.md) give ~12.0 min of training in float32 and ~9.0 min in
bfloat16. The whole evaluation of 15 models, vmapped on the device, took 117.8 s on the
H100 on a first call (experiments/results/evaluate_gpu.md).
Other grids: --config.betas='(1.,2.,4.,8.,16.)' --config.num_seeds=3.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0, 5.0, 10.0)
    config.num_seeds = 5
    return config
