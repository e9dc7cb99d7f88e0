# Run HERE, not on the GPU machine: downloads the wheels the GPU image (Python 3.12) lacks into the
# gitignored .whl/ (mujoco, mujoco-mjx and what the package and tests import beside the image's
# jax, flax, optax, chex, orbax) and, with `qd` as argument, .whl_qd/ (qdax and its deps, for
# benchmarks/qd_core.py only). A fresh checkout has neither; copy them to the GPU machine with the checkout.
set -euo pipefail
platforms="--platform manylinux_2_28_x86_64 --platform manylinux_2_27_x86_64 --platform manylinux_2_17_x86_64 --platform manylinux2014_x86_64 --platform manylinux1_x86_64"
fetch() {
  python3 -m pip download -q --no-deps --only-binary=:all: --python-version 3.12 --implementation cp $platforms -d "$@" 2>&1 | grep -v "^WARNING: Location" || true
}
fetch .whl mujoco==4.0.1 mujoco-core==4.0.1 mujoco-studio==4.0.1 mujoco-mjx==3.17.0 trimesh glfw pyopengl \
  hypothesis sortedcontainers pyyaml tqdm tensorboardx
if [ "${1:-}" = qd ]; then
  fetch .whl_qd qdax==0.5.0 scikit-learn joblib threadpoolctl narwhals
fi
du -sh .whl ${1:+.whl_qd}
