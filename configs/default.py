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
    config.objective = "beta_vae"  # a name of objectives.REGISTRY
    # The model axis M is (swept values) x seed ids, value-major: model m =
    # (values[m // num_seeds], seed id m % num_seeds). Models with the same seed id share
    # init and data order. Each objective sweeps one field (its registry entry's
    # ``field``); the others are the same for every model.
    config.num_seeds = 1  # seed ids 0 .. num_seeds-1
    # Gaussian decoder noise in normalised joint units: 0.01 of theta1 ~ 14 mm at the pen.
    # It sets what beta means: rec = sum (x - x_hat)^2 / (2 sigma^2) (objectives.py).
    config.rec_sigma = 0.01
    # Each objective's own fields, one block per objective (objectives.REGISTRY lists
    # them: ``field`` is swept, ``fields`` fixed; study sweeps in configs/objectives.py).
    # beta_vae, beta_tcvae: swept betas.
    config.betas = (1.0,)
    # factor_vae: swept gammas (weight of the discriminator's TC estimate); its
    # discriminator z [L] -> 2 logits, float32, trained by its own Adam.
    config.gammas = (10.0,)
    config.discriminator = disc = ml_collections.ConfigDict()
    disc.num_layers = 6  # dense layers, leaky ReLU (slope 0.2)
    disc.hidden_dim = 1000
    disc.learning_rate = 1e-4
    disc.b1 = 0.5
    disc.b2 = 0.9
    # dip_vae_i, dip_vae_ii: swept lambda_ods (weight of the off-diagonal covariance).
    config.lambda_ods = (1.0,)
    config.lambda_d_factor = 10.0  # lambda_d = factor * lambda_od (10 for I, 1 for II)
    # annealed_vae: swept c_maxes (final KL capacity C, nats).
    config.c_maxes = (25.0,)
    config.annealed_gamma = 1000.0  # weight of |KL - C(t)|
    config.iteration_threshold = 100000  # steps until C(t) reaches c_max
    # ada_gvae, ada_ml_vae (weak supervision, docs/weak.md): swept betas, on pairs of
    # train tasks that differ in pair_k factors; batch_size counts pairs (2B tasks a step).
    config.pair_k = 1  # factors changed per pair, 1..K; -1: uniform in 1..K-1 per pair
    config.pair_law = "exact"  # "exact": changed factors take another class | "dlib"
    config.pair_tries = 16  # candidates per pair to land x2 in the train split
    # Which dims a pair shares: "adaptive" (the paper's rule, no labels) | "count" |
    # "aligned" (oracles told the changed factors; weak.py).
    config.weak_selection = "adaptive"

    # --- training ---------------------------------------------------------------------
    # [trainer section]
    model.conv_impl = "matmul"  # "matmul": patches + einsum | "lax": lax.conv as nn.Conv
    # Compute dtype of the hidden layers, "float32" | "bfloat16"; parameters and the output
    # layers (mu, logvar, x_hat) stay float32.
    config.dtype = "float32"
    # Adam at a constant rate: nothing depends on num_epochs, so a finished run can be
    # extended and equals a run made longer from the start.
    config.learning_rate = 1e-3
    config.batch_size = 128  # per model; each epoch drops its last incomplete batch
    config.num_epochs = 100
    config.steps_per_chunk = 500  # K steps per jitted lax.scan call; results do not depend on it
    # The chunk's layout, speed only (a model is the same to float rounding; another layout
    # is another XLA program; tests/test_train_layout.py): lax.scan's unroll factor, and
    # where each step's batch is gathered: "step" (inside the scan), "chunk" (all K
    # batches before it; single-task objectives only) or "auto" = chunk on an accelerator
    # for the single-task objectives, else step (the pair objectives draw their pairs per
    # step; sharding = "batch" is not measured with it); scan_unroll 0 = 2 with the chunk
    # gather, 1 with the step gather (train.chunk_layout). The chunk gather with unroll 2
    # against the step gather with unroll 1: 1.11x at M = 16 in bfloat16 and 1.04x in
    # float32 on the H100, with configs/sweep.py's 10-epoch loss curve within its seed
    # noise; on this 2-core CPU 0.98-1.08x in two runs, within its noise
    # (experiments/results/train_gpu.md, train_cpu.md).
    config.scan_unroll = 0
    config.batch_gather = "auto"
    config.log_every_chunks = 1  # a log line and one metrics.jsonl row per model
    config.checkpoint_every_chunks = 100  # and always at the end of the run
    config.keep = 3  # checkpoints kept in workdir/checkpoints
    # A loss above divergence_factor x the model's running level (median |loss| of its
    # last 10 logged rows) stops the run like a NaN (watch.check_finite); inf = never.
    config.divergence_factor = 1e4
    config.mig_every_epochs = 10  # MIG of the encoder mean while training; 0 = never
    config.mig_num_samples = 10000  # fixed random subset of the full grid
    # Devices (dvae_jax/sharding.py): "models" splits the model axis M over all devices
    # (M a multiple of the device count, else fewer devices, with a warning); "batch"
    # replicates the parameters and splits each step's batch (one big model; batch_size a
    # multiple of the device count); "none" uses one device.
    config.sharding = "models"
    # Several hosts: jax.distributed.initialize() before anything else. Empty / 0 / -1
    # leave a field to JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID or to
    # JAX's cluster auto-detection (SLURM, Open MPI, Kubernetes).
    config.distributed = False
    config.coordinator_address = ""  # "host:port" of process 0
    config.num_processes = 0
    config.process_id = -1
    # JAX's persistent compilation cache (``python -m dvae_jax.main`` only; modes.py): every
    # compiled program is kept here and loaded by later runs on this machine instead of
    # compiled again (a few MB per config; delete the folder to clear it); "" = off (JAX's
    # own JAX_COMPILATION_CACHE_DIR then applies). configs/tiny.py's evaluation: 29-32 s
    # in a first run, 15-20 s in the next (experiments/results/evaluate_cpu.md).
    config.compilation_cache_dir = "~/.cache/dvae_jax/jax"

    # --- evaluation (DESIGN 6) ----------------------------------------------------------
    config.eval = ml_collections.ConfigDict()
    # [evaluation section]
    ev = config.eval
    ev.seed = 0  # evaluation key: test-task subset, decoding noise (same for every model)
    ev.num_test_tasks = 1000  # ISO 9283 tasks, a seeded subset of the test split; 0 = all
    ev.num_rec_tasks = 0  # reconstruction-metric tasks from the test split; 0 = all
    ev.num_decodings = 100  # n decodings per task, z ~ q(z|x) (ISO 9283 executions)
    ev.decode_batch = 8192  # decoder rows per model per jitted chunk; bounds memory
    ev.disentanglement = True  # run the metrics suite (MIG, DCI, ...) on the full grid
    # Sample sizes passed to metrics.compute_all; 0 keeps the suite's default
    # (dvae_jax/metrics/suite.py DEFAULTS, the one source of the metric settings:
    # disentanglement_lib's 10,000 train / 5,000 test points).
    ev.metric_num_train = 0
    ev.metric_num_test = 0
    # Where the suite runs (dvae_jax/eval_metrics.py): "host" = per model, NumPy and
    # scikit-learn (the reference); "device" = all models at once in JAX from the codes
    # of the whole grid; "auto" = device, except DCI on the host trees on a CPU.
    ev.metrics_backend = "auto"
    # The device suite's SAP and explicitness: all factors as one solver padded to the
    # largest class count (one program to compile instead of one per factor; the same
    # scores, more work per call). None = padded on an accelerator (an H200's first call of
    # the 15-model suite, with the threads below: 0.38x) and per factor on a CPU (there it
    # shortens the compile and doubles the run); True / False force it
    # (experiments/results/evaluate_gpu.md, evaluate_cpu.md).
    ev.device_padded_classifiers = ml_collections.config_dict.placeholder(bool)
    # Device metrics called at once on threads, so that their compiles overlap (the same
    # scores): n >= 1, or 0 = one per metric on an accelerator and 1 on a CPU.
    ev.device_suite_workers = 0
    ev.task_space_tasks = 64  # test tasks of the task-space traversal metric; 0 = off
    ev.ring_traversal_steps = 16  # angles once round the orientation ring (task space)
    ev.replay = False  # MJX-replay the decoded mean paths of the ISO tasks (replay/)
    # ISO 9283 also with attained = the MJX-executed pen tip (replay.models.iso_executed):
    # iso_executed_tasks ISO tasks x num_decodings decodings replayed per model.
    ev.iso_executed = True
    ev.iso_executed_tasks = 10
    ev.figures = True  # write Figures 5-9 to workdir/figures/
    # Models (indices) that get Figures 7-9 and the task-space figure; () = the first
    # seed of each swept value.
    ev.figure_models = ()
    ev.figure_tasks_per_shape = 3  # Fig. 7 test tasks drawn per shape
    ev.traversal_range = (-2.5, 2.5)  # Fig. 8: each code swept over this interval
    ev.traversal_steps = 9  # Fig. 8 columns
    # Fig. 8 reference task as a fraction of each factor's axis (0 first class, 1 last,
    # 0.5 middle; factor_grid.reference_classes): the star at the largest scale, 0 deg,
    # at the canvas centre on any grid ((3, 5, 0, 16, 16) on the full one).
    ev.traversal_factors = (1.0, 1.0, 0.0, 0.5, 0.5)
    # nats: a code whose mean KL over the ISO test tasks is below is inactive (report's
    # "active codes", Fig. 8's grey rows, the replay's by_code). 0.25 lies in the gap of
    # the runs so far: codes at 0.10-0.17 nats (quick.py, beta 10, fading) are out, codes
    # at 0.44 nats (table3_sigma, beta 5, all three seeds) are in.
    ev.inactive_kl = 0.25
    # Redo the evaluation even if report.json says it was computed from this checkpoint
    # and these evaluation settings (modes.py); a code change needs it.
    ev.force = False

    # --- MJX replay (DESIGN 7) ----------------------------------------------------------
    config.replay = replay = ml_collections.ConfigDict()
    # [replay section]
    replay.model_path = "assets/scara.xml"  # MJCF, relative to the repository root
    replay.num_tasks = 0  # dataset tasks to replay; 0 = all, K = K spread over the factors
    replay.chunk_size = 8192  # tasks per jitted call (65536 on a GPU); bounds memory
    replay.substeps = 10  # K physics steps per waypoint segment
    replay.timestep = 0.002  # s per physics step: a segment lasts substeps * timestep
    # Position-servo gains per joint (theta1, theta2, d3, theta4), N m/rad or N/m, and
    # N m s/rad or N s/m; they replace the values in the MJCF (kept equal by a test).
    replay.kp = (12000.0, 4000.0, 16000.0, 70.0)
    replay.kv = (320.0, 100.0, 400.0, 2.0)
    replay.velocity_lead = True  # add ((kv + damping)/kp) * qdot_ref to the command
    # A segment whose joint speed exceeds this is flagged discontinuous (rad/s, m/s):
    # 2-7x the dataset's peak joint speeds (0.8, 1.5, 0, 0.9), below a T6-class arm's.
    replay.max_joint_speed = (3.0, 3.0, 0.5, 6.0)
    replay.figure_tasks_per_shape = 3  # tasks per shape in figures/replay_paths.png
    # Given a trained workdir (workdir/checkpoints), --mode=replay also replays per model:
    replay.num_decoded_tasks = 1000  # decoded means of test tasks (the ISO tasks); 0 = all
    replay.traversals = True  # Fig. 8's traversals, from its reference task as every shape
    replay.render_gifs = False  # also figures/replay_<shape>.gif; needs MUJOCO_GL=egl|osmesa
    replay.render_fps = 25.0  # frames/s of a rendered replay GIF (subsampled from the physics)
    replay.render_size = (480, 360)  # width, height in pixels

    return config
