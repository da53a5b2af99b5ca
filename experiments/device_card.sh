# The card and versions of a device run, sourced by the experiments' device scripts
# (table3_device.sh, weak_study.sh, weak_device.sh).
#   device_card   prints the GPU (name, driver, memory) and the versions of the stack
device_card() {
  nvidia-smi --query-gpu=name,driver_version,memory.total --format=csv,noheader || true
  python3 -c "import sys, jax, flax, optax, orbax.checkpoint as o, mujoco, numpy, chex
print('python', sys.version.split()[0], 'jax', jax.__version__, 'flax', flax.__version__,
      'optax', optax.__version__, 'orbax', o.__version__, 'mujoco', mujoco.__version__,
      'numpy', numpy.__version__, 'chex', chex.__version__)"
}
