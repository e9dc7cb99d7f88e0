"""A run config as the QD core's parameter types: the one place that reads config for :mod:`rfqd_jax.qd`.

:mod:`rfqd_jax.qd` takes its own frozen dataclasses; this module builds them from the
sections of :class:`~rfqd_jax.config.Config`: Iso+LineDD's standard deviations, the archive's
layout, and the emitter of QD in imagination (``imagination.emitter``).
"""

from __future__ import annotations

from collections.abc import Mapping

import jax

from rfqd_jax.config import Config, ImaginationConfig, RepertoireConfig, VariationConfig
from rfqd_jax.controller import NUM_PARAMS
from rfqd_jax.qd.cma_me_emitter import CMAMEEmitter, DirectionObjective, ExtraObjective, Objective
from rfqd_jax.qd.emitter import Emitter
from rfqd_jax.qd.iso_line_dd_emitter import IsoLineDDEmitter
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.qd.repertoire_spec import RepertoireSpec, repertoire_from_spec
from rfqd_jax.qd.variation import VariationParams

CMA_OBJECTIVES: dict[str, Objective] = {
    "cma_max_disagreement": ExtraObjective("disagreement", maximise=True),
    "cma_min_disagreement": ExtraObjective("disagreement", maximise=False),
    "cma_random_direction": DirectionObjective(),
}
"""What the CMA-ME emitters of ``imagination.emitter`` maximise: the predicted disagreement
(the scores' extra ``disagreement``), its negative, or the move along a random direction."""


def variation_params(config: VariationConfig) -> VariationParams:
    """Iso+LineDD's ``iso_sigma`` and ``line_sigma``."""
    return VariationParams(iso_sigma=config.iso_sigma, line_sigma=config.line_sigma)


def repertoire_spec(config: RepertoireConfig) -> RepertoireSpec:
    """The archive's layout (``novelty_k`` belongs to the selection, not the archive)."""
    return RepertoireSpec(
        kind=config.kind,
        resolution=tuple(config.resolution),
        num_centroids=config.num_centroids,
        cvt_samples=config.cvt_samples,
    )


def empty_repertoire(
    config: Config, extras: Mapping[str, jax.typing.ArrayLike] | None = None, genotype_dim: int = NUM_PARAMS
) -> Repertoire:
    """The run's empty archive: ``config.repertoire``'s layout over ``config.task.descriptor_bound``,
    CVT centroids from ``config.seed``."""
    spec = repertoire_spec(config.repertoire)
    return repertoire_from_spec(spec, genotype_dim, config.task.descriptor_bound, config.seed, extras)


def imagination_emitter(imagination: ImaginationConfig, variation: VariationConfig) -> Emitter:
    """The emitter of ``imagination.emitter``: ``batch_size`` Iso+LineDD offspring, or
    ``cma_emitters`` CMA-ME distributions of ``cma_population`` samples with their objective."""
    if imagination.emitter == "iso_line_dd":
        return IsoLineDDEmitter(batch_size=imagination.batch_size, variation=variation_params(variation))
    if imagination.emitter not in CMA_OBJECTIVES:
        raise ValueError(f"unknown emitter {imagination.emitter!r}")
    return CMAMEEmitter(
        num_emitters=imagination.cma_emitters,
        population=imagination.cma_population,
        sigma0=imagination.cma_sigma0,
        objective=CMA_OBJECTIVES[imagination.emitter],
    )
