"""A first run for newcomers: trains AND evaluates on a 2-core CPU in under 10 minutes.

    python -m dvae_jax.main --config=configs/quick.py --workdir=runs/quick

The paper's network on a reduced grid (4 shapes x 3 scales x 10 orientations x 16 x 16
positions = 30,720 tasks of 64 waypoints), beta in (1, 10) x 1 seed, 10 epochs, and an
evaluation on smaller metric samples.

Measured 2026-12-18 on the shared 2-core CPU (jax 0.10.2, load average 0.0-1.4): 2 min
47 s in all, training with startup 1 min 35 s, evaluation 71 s
(experiments/results/evaluate_cpu.md); earlier, at load 3.0-6.8 from other jobs and
before issue 16's evaluation changes, 7 min 47 s (experiments/results/quick_cpu/).
Expected result: training MSE ~5e-5 (beta 1) and ~6e-5 (beta 10) in normalised joint
units, KL ~35 and ~14 nats.
"""

from configs import default


def get_config():
    config = default.get_config()
    config.data.scales = (0.5, 0.75, 1.0)
    config.data.num_orientations = 10
    config.data.num_positions = 16
    config.betas = (1.0, 10.0)
    config.num_epochs = 10
    config.steps_per_chunk = 108  # half an epoch: two log lines per epoch
    config.checkpoint_every_chunks = 10
    config.mig_every_epochs = 2
    config.mig_num_samples = 5000
    # Evaluation sized for the CPU: the metric suite (DCI's boosted trees above all) on
    # 2,000 / 1,000 points instead of disentanglement_lib's 10,000 / 5,000.
    config.eval.num_test_tasks = 300
    config.eval.metric_num_train = 2000
    config.eval.metric_num_test = 1000
    return config
