"""The paper's sweep: beta in (1, 5, 10) x 5 seeds = 15 models trained at once (vmapped).

    python -m dvae_jax.main --config=configs/sweep.py --workdir=runs/sweep

Batch 128 per model, 100 epochs of the full grid. Models with the same seed id share
their initial parameters and data order across beta. Measured end to end (training
from the run's own log, then the whole evaluation) on one H200 on 2026-12-22, in two
device calls joined by a resume (experiments/results/train_gpu.md, evaluate_gpu.md):
these defaults (15 models, float32) trained in 11 min 36 s (1.91e6 samples/s in total),
about 12.8 min in all; with --config.dtype=bfloat16 in 9 min 22 s (2.36e6 samples/s)
with a 57.4 s first-call evaluation, about 10.6 min in all. On the H100 (DESIGN 8:
training < 10 min): with --config.num_seeds=3 --config.dtype=bfloat16 (9 models,
Table 3's run) the 100 epochs trained in 7 min 30 s at 1.81e6 samples/s on 2026-12-13
(experiments/results/table3/) and in 7 min 44 s at 1.78e6 on 2026-12-21
(experiments/results/table3_2026-12-21/). Those runs used the chunk layout before
2026-12-22; the default layout since (on an accelerator, the chunk gather with unroll 2)
trained this sweep for 10 epochs at 1.87e6 samples/s against 1.79e6 on the H100 in
float32 (1.04x; the M = 16 benchmark: 1.11x in bfloat16, 2.74e6 samples/s); the 100
epochs in float32, run there later that day in the new layout (two device calls joined
by a resume, a checkpoint every 20 chunks), trained in 13 min 15 s (1.67e6 samples/s
over the run), about 15 min in all with its ~78 s first-call evaluation; the whole
evaluation of 15 trained models took 57.0-61.8 s on a first call there.
Other grids: --config.betas='(1.,2.,4.,8.,16.)' --config.num_seeds=3.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.betas = (1.0, 5.0, 10.0)
    config.num_seeds = 5
    return config
