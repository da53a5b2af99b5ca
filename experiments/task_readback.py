"""How well the task estimator reads the task back from each model's reconstructions.

    python -m experiments.task_readback --config=configs/quick.py \
        --config.betas='(1.,5.,10.)' --config.num_seeds=3 --workdir=/tmp/beta_quick

For ``--num_tasks`` seeded test tasks and every trained model of ``workdir``: the task
factors estimated (``task_estimator``) from the decoded mean x̂ = decode(μ(x)) against
those estimated from the task's own joints, which equal the true factors to rounding
(tests/test_task_space.py); ``task_space.readback_errors``, the check every evaluation
reports on its task-space tasks as ``task_readback_*``. Per model and factor: the RMS
difference in the units of the task-space traversal metric (shape: the fraction of
tasks read as another shape; scale %, orientation degrees on the circle, position mm),
and that RMS over the factor's grid span (``task_space.factor_spans``). A traversal
step is scored against this span, so a read-back error that is a large fraction of it
shows up in every code's change of that factor; and the fraction of tasks whose
reconstruction is read as the first shape of ``config.data.shapes`` (the circle).
Prints a markdown table (mean ± std over each swept value's seeds).
"""

import jax
import jax.numpy as jnp
import numpy as np
from absl import app, flags
from ml_collections import config_flags

from dvae_jax import checkpoint, data, model_grid, task_estimator, task_space
from dvae_jax import decoding as dec_lib
from dvae_jax import robot as robot_lib

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.", lock_config=True)
_WORKDIR = flags.DEFINE_string("workdir", None, "Trained workdir.")
_NUM_TASKS = flags.DEFINE_integer("num_tasks", 512, "Seeded test tasks read back.")

UNITS = ("shape (misread fraction)", "scale (%)", "orientation (deg)", "pos_x (mm)", "pos_y (mm)")
EXTRA = ("read as the first shape (fraction)",)


def readback_errors(config, workdir: str, num_tasks: int):
    """-> (models table, rms [M, K + 1] in UNITS and then EXTRA, spans [K])."""
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    _, test_idx = data.split_indices(
        int(dataset.joints.shape[0]), config.data.test_fraction, config.data.split_seed
    )
    rows = dec_lib.select_tasks(test_idx, num_tasks, jax.random.key(int(config.eval.seed)))
    x = jnp.asarray(dataset.joints)[jnp.asarray(rows)]
    model, params, table = checkpoint.load_trained(config, workdir)
    encode_fn, decode_fn = dec_lib.model_fns(model)

    def factors(joints):
        est = task_estimator.estimate_from_joints(joints, config.data, robot)
        return task_estimator.physical_factors(est, config.data)

    truth = factors(x)  # [N, K]

    @jax.jit
    def one(params, m):
        p = jax.tree.map(lambda a: a[m], params)  # inside the jit: no per-leaf ops
        read = factors(dec_lib.decode_mean(encode_fn, decode_fn, p, x))
        circle = (read[:, task_space.K_SHAPE] == 0).mean()  # the first of config.data.shapes
        return jnp.append(task_space.readback_errors(read, truth), circle)

    # One model at a time, m traced: one compile for all of them.
    rms = np.stack([np.asarray(one(params, m)) for m in range(len(table))])
    spans = task_space.factor_spans(config.data)
    spans[task_space.K_SHAPE] = 1.0  # the misread fraction is already in [0, 1]
    return table, rms, spans


def markdown(table, rms, spans) -> str:
    lines = [
        "| model group | "
        + " | ".join(UNITS + EXTRA)
        + " | RMS / span: "
        + ", ".join(u.split(" ")[0] for u in UNITS[1:])
        + " |",
        "|---|" + "---:|" * (len(UNITS) + len(EXTRA) + 1),
    ]
    groups: dict[str, list[int]] = {}
    for i, m in enumerate(table):
        name, value = model_grid.sweep_of(m)
        groups.setdefault(f"{name} = {value:g}", []).append(i)
    for label, idx in groups.items():
        r = rms[idx]
        cells = [f"{r[:, k].mean():.3g} ± {r[:, k].std():.2g}" for k in range(r.shape[1])]
        frac = ", ".join(f"{(r[:, k] / spans[k]).mean():.2f}" for k in range(1, len(spans)))
        lines.append(f"| {label} ({len(idx)} models) | " + " | ".join(cells) + f" | {frac} |")
    return "\n".join(lines)


def main(argv):
    del argv
    table, rms, spans = readback_errors(_CONFIG.value, _WORKDIR.value, _NUM_TASKS.value)
    print(markdown(table, rms, spans))


if __name__ == "__main__":
    flags.mark_flags_as_required(["config", "workdir"])
    app.run(main)
