"""Reset-Free Quality-Diversity in JAX."""

import os

# Headless offscreen rendering (rfqd_jax.render); MuJoCo reads this when it is first imported.
os.environ.setdefault("MUJOCO_GL", "egl")

__version__ = "0.1.0"
