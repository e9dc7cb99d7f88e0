"""The layout of a repertoire as plain parameters, and the empty repertoire it describes.

:class:`RepertoireSpec` is the QD core's own small parameter type for an archive's layout (a
grid or a CVT), so that callers outside the application's config build repertoires too;
:func:`repertoire_from_spec` builds the empty :class:`~rfqd_jax.qd.repertoire.Repertoire` over a
symmetric descriptor box.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import jax

from rfqd_jax.qd.repertoire import Repertoire, cvt_repertoire, grid_repertoire


@dataclass(frozen=True)
class RepertoireSpec:
    """The layout of an archive: a grid of ``resolution`` cells or a CVT of ``num_centroids``.

    Attributes:
        kind: ``"grid"`` or ``"cvt"``.
        resolution: cells per descriptor axis of a grid; its length is D for both kinds.
        num_centroids: C of a CVT.
        cvt_samples: uniform samples k-means places a CVT's centroids by.
    """

    kind: Literal["grid", "cvt"] = "grid"
    resolution: tuple[int, ...] = (50, 50)
    num_centroids: int = 2500
    cvt_samples: int = 50_000


def repertoire_from_spec(
    spec: RepertoireSpec,
    genotype_dim: int,
    descriptor_bound: float = 1.5,
    seed: int = 0,
    extras: Mapping[str, jax.typing.ArrayLike] | None = None,
) -> Repertoire:
    """An empty repertoire over ``[-descriptor_bound, descriptor_bound]^D``, D = len(spec.resolution).

    Args:
        spec: the layout (any object with :class:`RepertoireSpec`'s four fields).
        genotype_dim: G.
        descriptor_bound: half-width of the descriptor box.
        seed: CVT sample seed (unused by a grid).
        extras: as in :func:`grid_repertoire`.
    """
    dim = len(spec.resolution)
    lower, upper = (-descriptor_bound,) * dim, (descriptor_bound,) * dim
    if spec.kind == "grid":
        return grid_repertoire(spec.resolution, genotype_dim, lower, upper, extras)
    return cvt_repertoire(spec.num_centroids, spec.cvt_samples, genotype_dim, lower, upper, seed, extras)
