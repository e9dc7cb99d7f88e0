"""Names for the array kinds passed around the package (documentation only)."""

from __future__ import annotations

import jax

Array = jax.Array
PRNGKey = jax.Array
Params = jax.Array  # controller genotypes (..., 36), each entry in [0, 1]
Descriptor = jax.Array  # (..., 2) final displacement in the start frame (m)
Fitness = jax.Array  # (...,) in [-pi, 0]
