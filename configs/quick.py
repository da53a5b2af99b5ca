"""A first run for newcomers: trains AND evaluates on a 2-core CPU in under 10 minutes.

    python -m dvae_jax.main --config=configs/quick.py --workdir=runs/quick

The paper's network on a reduced grid (4 shapes x 3 scales x 10 orientations x 16 x 16
positions = 30,720 tasks of 64 waypoints), beta in (1, 10) x 1 seed, 10 epochs.
Measured on the 2-core CPU: see the docstring's last line (updated by hand).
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
    return config
