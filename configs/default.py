"""Every field of a dvae_jax run, once, with its unit or meaning.

Variants (``vae.py``, ``beta5.py``, ...) import this and change only their own fields.

    python -m dvae_jax.main --config=configs/default.py --workdir=runs/default

Override anything from the command line, e.g. ``--config.betas='(1.,5.,10.)'``.
"""

import ml_collections


def get_config() -> ml_collections.ConfigDict:
    config = ml_collections.ConfigDict()
    config.seed = 0  # base seed: model m's key is fold_in(key(seed), seed_id)

    # --- robot (paper Table 1; Epson T6-B class limits) -----------------------------
    config.robot = robot = ml_collections.ConfigDict()
    robot.link_lengths_m = (0.45, 0.45)
    robot.theta1_limit_deg = 132.0  # theta1 in [-132, 132] deg
    robot.theta2_limit_deg = 150.0
    robot.d3_range_m = (0.0, 0.20)
    robot.theta4_limit_deg = 360.0

    # --- dataset (paper Table 2, eq. 5-6) --------------------------------------------
    config.data = data = ml_collections.ConfigDict()
    data.num_points = 64  # T, waypoints per task
    data.shapes = ("circle", "square", "triangle", "star")
    data.scales = (0.5, 0.6, 0.7, 0.8, 0.9, 1.0)
    data.num_orientations = 40  # 0, 9, ..., 351 deg
    data.num_positions = 32  # per axis, linspace(-position_range, position_range)
    data.position_range = 70.0  # canvas units
    data.shape_radius = 25.0  # R0, circumradius at scale 1, canvas units
    data.star_inner_ratio = 0.382  # inner / outer radius of the 5-pointed star
    data.canvas_units_per_m = 500.0  # s_canvas
    data.canvas_offset_m = (0.60, 0.00, -0.10)  # canvas centre in the robot base frame
    data.canvas_half_width = 100.0  # canvas units (the drawable square is +-100)
    data.pen_yaw_deg = 0.0
    data.test_fraction = 0.1  # deterministic held-out test split
    data.split_seed = 0

    # --- model (DESIGN 4): 1-D conv encoder over time, mirrored decoder ----------------
    config.model = model = ml_collections.ConfigDict()
    model.latent_dim = 10  # L
    model.channels = (32, 64, 128, 256)  # stride-2 conv layers
    model.kernel_size = 4
    model.hidden_dim = 256  # dense layer between the convs and (mu, logvar)

    # --- objective and sweep (DESIGN 4-5) -------------------------------------------
    # [trainer section: owned by the trainer; other objectives add their fields here]

    # --- training ---------------------------------------------------------------------
    # [trainer section]

    # --- evaluation (DESIGN 6) ----------------------------------------------------------
    config.eval = ml_collections.ConfigDict()
    # [evaluation section]

    # --- disentanglement metrics -------------------------------------------------------
    config.metrics = ml_collections.ConfigDict()
    # [metrics section]

    # --- MJX replay (DESIGN 7) ----------------------------------------------------------
    config.replay = ml_collections.ConfigDict()
    # [replay section]

    return config
