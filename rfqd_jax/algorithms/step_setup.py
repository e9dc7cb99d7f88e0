"""The static settings of one step of the reset-free loop, from a run's config.

Hashable: the jitted step functions of :mod:`rfqd_jax.algorithms.seed_step` take it as a static
argument, so the algorithm (:mod:`rfqd_jax.algorithms.variants`) decides which options are
traced at all.
"""

from __future__ import annotations

from dataclasses import dataclass

from rfqd_jax.algorithms.imagined_qd import ImaginationSetup
from rfqd_jax.algorithms.qd_params import variation_params
from rfqd_jax.algorithms.resets import ResetRule, above
from rfqd_jax.algorithms.variants import Algorithm, algorithm
from rfqd_jax.config import Config
from rfqd_jax.qd.variation import VariationParams


@dataclass(frozen=True)
class StepSetup:
    """The static settings of a step (hashable: a jit static argument).

    ``beta_above`` is the float32 threshold that decides exactly as the float64 comparison
    ``distance > arena.beta`` (:func:`~rfqd_jax.algorithms.resets.above`).
    """

    algorithm: Algorithm
    reset_rule: ResetRule
    beta_above: float
    reset_margin: float
    escape_contact: bool
    recovery_fallback: bool
    novelty_k: int
    variation: VariationParams
    fall_reset_after: int
    model_step: int
    capacity: int
    seed_mapping: str
    imagination: ImaginationSetup

    @classmethod
    def from_config(cls, config: Config, imagination: ImaginationSetup) -> StepSetup:
        """The step of ``config``'s algorithm and arena."""
        chosen = algorithm(config.loop.algorithm)
        return cls(
            algorithm=chosen,
            reset_rule=chosen.reset_rule(config.arena.kind),
            beta_above=float(above(config.arena.beta)),
            reset_margin=config.arena.reset_margin,
            escape_contact=config.selection.escape_contact,
            recovery_fallback=config.selection.fallback == "recovery",
            novelty_k=config.repertoire.novelty_k,
            variation=variation_params(config.variation),
            fall_reset_after=config.loop.fall_reset_after,
            model_step=config.model.model_step,
            capacity=config.imagination.candidate_capacity,
            seed_mapping=config.model.seed_mapping,
            imagination=imagination,
        )
