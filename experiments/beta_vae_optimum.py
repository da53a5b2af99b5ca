"""One exported model's βVAE score three ways: scikit-learn's default fit (the host
suite), a tightly converged scikit-learn fit, and the device suite's solver.

The host suite fits ``LogisticRegression()`` with scikit-learn's defaults, whose lbfgs
stops after 100 iterations or at a gradient of 1e-4; the device suite solves the same
convex problem to its optimum. Where the two scores differ, this shows which side the
optimum is on. All three read the same points: the evaluation's βVAE key and the grid
codes of the model (which give the host's encoded features, `report_host.json`).

    JAX_PLATFORMS=cpu PYTHONPATH=$PWD python experiments/beta_vae_optimum.py \
        --config=configs/sweep.py --config.num_seeds=3 --config.dtype=bfloat16 \
        --params_dir=DIR --model=7
"""

import importlib

import jax
import jax.numpy as jnp
import numpy as np
import sklearn.linear_model
from absl import app, flags
from ml_collections import config_flags

from dvae_jax import data, evaluate, export, factor_grid, models
from dvae_jax import decoding as dec_lib
from dvae_jax import robot as robot_lib
from dvae_jax.metrics import DEFAULTS, utils
from dvae_jax.metrics.device import codes as codes_lib
from dvae_jax.metrics.device import sampling
from dvae_jax.metrics.device import suite as device_suite

host_beta_vae = importlib.import_module("dvae_jax.metrics.beta_vae")

_CONFIG = config_flags.DEFINE_config_file("config", None, "Config file.", lock_config=True)
_PARAMS_DIR = flags.DEFINE_list("params_dir", None, "Folder(s) of the exported npz files.")
_MODEL = flags.DEFINE_integer("model", 0, "Model index along the joined model axis.")


def main(argv):
    del argv
    config = _CONFIG.value
    robot = robot_lib.Scara.from_config(config.robot)
    dataset = data.build_dataset(config.data, robot)
    params, table = export.load_runs(_PARAMS_DIR.value, "params_beta*.npz")
    m = _MODEL.value
    one = jax.tree.map(lambda a: a[m : m + 1], params)
    encode_fn, _ = dec_lib.model_fns(models.from_config(config))
    sizes = tuple(int(n) for n in factor_grid.factor_sizes(config.data))
    overrides = evaluate.metric_overrides(config.eval)
    s = {**DEFAULTS, **overrides}
    # the suite's key as evaluate.py folds it, then compute_all's key of the metric and
    # beta_vae's own split
    dis_key = jax.random.fold_in(jax.random.key(config.eval.seed), 3)
    k_train, k_eval, k_model = jax.random.split(sampling.metric_key(dis_key, "beta_vae"), 3)
    codes = np.asarray(codes_lib.grid_codes(encode_fn, one, dataset.joints, 8192))[0]
    represent = utils.grid_representation(codes, sizes)
    train_x, train_y = host_beta_vae.beta_vae_features(represent, sizes, k_train, s["num_train"])
    eval_x, eval_y = host_beta_vae.beta_vae_features(represent, sizes, k_eval, s["num_test"])
    seed = int(utils.randint(k_model, (), 2**31 - 1))
    train, evaluation = host_beta_vae.beta_vae_from_features(train_x, train_y, eval_x, eval_y, seed)
    tight = sklearn.linear_model.LogisticRegression(tol=1e-12, max_iter=100_000)
    tight.fit(train_x, train_y)
    device = device_suite.compute_all_device(
        jnp.asarray(codes)[None], sizes, dis_key, metrics=("beta_vae",), **overrides
    )[0]
    print(f"model {m}: {table[m]}")
    print(f"scikit-learn defaults (the host suite): eval {evaluation:.4f}, train {train:.4f}")
    print(
        f"scikit-learn tight (tol 1e-12, {int(tight.n_iter_[0])} iterations): "
        f"eval {tight.score(eval_x, eval_y):.4f}, train {tight.score(train_x, train_y):.4f}"
    )
    print(f"device suite: eval {device['beta_vae']:.4f}, train {device['beta_vae_train']:.4f}")


if __name__ == "__main__":
    flags.mark_flags_as_required(["config", "params_dir"])
    app.run(main)
