"""Reset-Free Quality-Diversity in JAX."""

import ctypes.util
import os

# Headless offscreen rendering (rfqd_jax.render) through EGL where the machine has it; MuJoCo
# reads MUJOCO_GL when it is first imported, and fails to import if the named backend is missing.
if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"

# XLA's concurrency-optimised CPU scheduler deadlocked the vmapped MJX behaviour on a 2-core
# AMD EPYC (MAP-Elites' batch of 64 gaits never returned; with it off, 82 s). The flag touches
# only the CPU backend; XLA reads it when JAX first starts a backend, so a user's own setting of
# it, or a backend started before this import, is left as it is.
_CPU_SCHEDULER = "--xla_cpu_enable_concurrency_optimized_scheduler"
if _CPU_SCHEDULER not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = f"{os.environ.get('XLA_FLAGS', '')} {_CPU_SCHEDULER}=false".strip()

__version__ = "0.1.0"
