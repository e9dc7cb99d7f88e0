"""Reset-Free Quality-Diversity in JAX."""

import ctypes.util
import os

# Headless offscreen rendering (rfqd_jax.render) through EGL where the machine has it; MuJoCo
# reads MUJOCO_GL when it is first imported, and fails to import if the named backend is missing.
if "MUJOCO_GL" not in os.environ and ctypes.util.find_library("EGL"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
