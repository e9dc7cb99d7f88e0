"""Why does the CMA ellipsoid test stall on a GPU? f after 900 generations under four variants.

`tests/qd/test_cma_es.py::test_rotated_ellipsoid_converges_and_learns_the_inverse_hessian`
reaches f ~ 2e-11 on the CPU but 2.6e-8 on an H100, with its objective at full
float32. Rounding the emitter's matmul inputs to TF32 on the CPU does NOT reproduce the stall
(1.9e-11), so this separates the remaining suspects on the GPU: all matmuls at "highest", the
eigendecomposition on the host CPU (float64), and the whole run on the host CPU.
Run from the repository root: ``python benchmarks/gpu/cma_ellipsoid.py``.

Answer (one H100, 2026-12-13): matmuls at "highest" 2.9e-11 / 1.8e-11 (seeds 0 / 1), host eigh
2.5e-8 / 3.6e-8, whole run on the host 1.1e-11, as in the test 2.6e-8 / 2.7e-8. So the emitter's
own matmuls in TF32 were the cause; they now run at full float32 (``cma_es._matmul``), and
"as in the test" should read like the "highest" row.
"""

import contextlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, "tests/qd")
sys.path.insert(0, ".")
import test_cma_es as t  # noqa: E402  (the test's own minimiser and constants)

from rfqd_jax.qd import cma_es  # noqa: E402

ORIGINAL_EIGEN = cma_es._eigen


def _host_eigh(cov: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``_eigen`` with the decomposition in float64 numpy on the host."""

    def eigh(c: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        values, vectors = np.linalg.eigh(np.asarray(c, np.float64))
        return vectors.astype(np.float32), np.sqrt(np.maximum(values, 0.0)).astype(np.float32)

    shapes = (jax.ShapeDtypeStruct(cov.shape, jnp.float32), jax.ShapeDtypeStruct(cov.shape[:1], jnp.float32))
    return jax.pure_callback(eigh, shapes, cov, vmap_method="sequential")


def final_f() -> np.ndarray:
    """(2,) f of the test's rotated ellipsoid at the mean after 900 generations, seeds 0 and 1."""
    ellipsoid, _ = t.rotated_ellipsoid()
    return np.asarray(ellipsoid(t.minimise(ellipsoid, 900, 2).mean))


def main() -> None:
    cpu = jax.local_devices(backend="cpu")[0]
    variants = {
        "as in the test": contextlib.nullcontext,
        "matmul precision highest": lambda: jax.default_matmul_precision("highest"),
        "eigh on the host (float64)": contextlib.nullcontext,
        "whole run on the host CPU": lambda: jax.default_device(cpu),
    }
    print(f"| variant ({jax.devices()[0].device_kind}) | f seed 0 | f seed 1 |\n| :--- | ---: | ---: |")
    for name, context in variants.items():
        cma_es._eigen = _host_eigh if name.startswith("eigh") else ORIGINAL_EIGEN
        jax.clear_caches()
        with context():
            f = final_f()
        print(f"| {name} | {f[0]:.2e} | {f[1]:.2e} |")


if __name__ == "__main__":
    main()
