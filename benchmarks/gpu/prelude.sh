# Sourced on the GPU machine (Python 3.12 image with jax, flax, optax, chex, orbax): installs the
# wheels copied along in .whl/ (mujoco, mujoco-mjx, ...) and, where present, .whl_qd/ (qdax and its deps,
# only the QDax comparison needs them) into /tmp/site.
wheels=$(ls .whl/*.whl .whl_qd/*.whl 2>/dev/null)
python3 -m pip install -q --no-index --no-deps --no-compile --no-cache-dir --upgrade --target /tmp/site $wheels 2>&1 | tail -2
export PYTHONPATH=/tmp/site:$PWD MUJOCO_GL=disable PYTHONUNBUFFERED=1
nvidia-smi -L; nvidia-smi --query-gpu=clocks.sm,clocks.max.sm --format=csv
python3 -c "import jax, flax, optax, mujoco; print(jax.__version__, flax.__version__, optax.__version__, mujoco.__version__, jax.devices())"
