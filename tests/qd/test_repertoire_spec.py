"""RepertoireSpec: the empty repertoire of each layout, by value."""

from __future__ import annotations

import jax.numpy as jnp

from rfqd_jax.qd import RepertoireSpec, num_filled, repertoire_from_spec


def test_repertoire_from_spec_builds_both_kinds() -> None:
    grid = repertoire_from_spec(RepertoireSpec(), genotype_dim=36)
    assert grid.kind == "grid" and grid.genotypes.shape == (2500, 36) and grid.lower == (-1.5, -1.5)
    spec = RepertoireSpec(kind="cvt", num_centroids=30, cvt_samples=600)
    cvt = repertoire_from_spec(spec, 36, descriptor_bound=2.0)
    assert cvt.kind == "cvt" and cvt.centroids.shape == (30, 2) and cvt.upper == (2.0, 2.0)
    assert bool(jnp.all(jnp.abs(cvt.centroids) <= 2.0))
    assert int(num_filled(grid)) == 0
