"""A run of a few seconds for the tests: 32 tasks of 16 waypoints, a 2-layer model.

    python -m dvae_jax.main --config=configs/tiny.py --workdir=/tmp/dvae_tiny

24 train tasks / batch 8 = 3 steps per epoch; chunks of 2 steps, so chunks cross epoch
boundaries and a 3-epoch run ends on a partial chunk (both paths are tested).

Measured 2026-12-18 on the shared 2-core CPU (jax 0.10.2, load 0.6-1.3): 43-47 s in all,
startup and training ~14 s; the evaluation (every stage, on small samples) 29-32 s in a
first run, ~10 s of it the MJX replay's trace and compile for the executed ISO, and
18.5-20 s in the next run, once JAX's compilation cache (``config.compilation_cache_dir``)
holds its programs (experiments/results/evaluate_cpu.md).
"""

from configs import default


def get_config():
    config = default.get_config()
    config.data.num_points = 16
    config.data.shapes = ("circle", "square")
    config.data.scales = (0.5, 1.0)
    config.data.num_orientations = 2
    config.data.num_positions = 2
    config.data.test_fraction = 0.25
    config.model.latent_dim = 4
    config.model.channels = (8, 16)
    config.model.hidden_dim = 32
    config.betas = (1.0, 5.0, 10.0)
    config.learning_rate = 3e-3
    config.batch_size = 8
    config.num_epochs = 3
    config.steps_per_chunk = 2
    config.checkpoint_every_chunks = 1
    config.mig_every_epochs = 1
    config.mig_num_samples = 32  # all tasks
    # A smoke evaluation: every stage runs, on small samples. The metric suite on 500 /
    # 250 points (the grid has 32 tasks), the executed ISO on 2 tasks x 100 decodings,
    # Figures 7-9 and the task-space figure for model 0 only.
    config.eval.metric_num_train = 500
    config.eval.metric_num_test = 250
    config.eval.iso_executed_tasks = 2
    config.eval.figure_models = (0,)
    return config
