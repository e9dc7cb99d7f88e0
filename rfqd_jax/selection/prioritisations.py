"""The paper's prioritisations by name: the weights of the score each one is (``selection.priority``).

The paper ("Prioritization Metrics") ranks the candidates that passed the safety constraint by
novelty, by model disagreement (high or low) or by safety, and combines safety and low
disagreement with equal weights. Each of these is one :class:`Prioritisation`, the three
weights of :func:`rfqd_jax.selection.priorities.score` (whose terms are min-max rescaled, so a
weight of 1 on each of two terms weighs their rankings equally):

===========================  ======  ============  =======  ============================================
name                         safety  disagreement  novelty  where the paper uses it
===========================  ======  ============  =======  ============================================
``novelty``                  0       0             1        Table 1 (RF-QD); fig:policy_comparison and
                                                            fig:emitter_results
``high_disagreement``        0       1             0        fig:policy_comparison, fig:emitter_results
``low_disagreement``         0       -1            0        fig:policy_comparison, fig:emitter_results
``safety``                   1       0             0        fig:policy_comparison
``safety_low_disagreement``  1       -1            0        fig:policy_comparison; the rooms with the
                                                            minimal constraint (fig:environments,
                                                            fig:advanced_qd_scores)
===========================  ======  ============  =======  ============================================

``novelty`` is the default: the weights ``SelectionConfig`` starts from are its weights.
``custom`` (:data:`CUSTOM`) is no prioritisation of the paper: the ``*_weight`` keys decide,
as when ``selection.priority`` is not given. The soft constraint adds its own safety term
where the safety weight is 0 (:func:`rfqd_jax.selection.constraints.safety_weight`), whatever
the prioritisation.
"""

from __future__ import annotations

from typing import NamedTuple


class Prioritisation(NamedTuple):
    """The weights of the three prioritisation terms; positive prefers high values, negative low ones.

    Attributes:
        safety: weight of ``eps(s')``, the exploration parameter at the predicted end position.
        disagreement: weight of the predicted model disagreement (paper eq. 1).
        novelty: weight of the novelty of the predicted descriptor against the real archive.
    """

    safety: float
    disagreement: float
    novelty: float

    def settings(self) -> dict[str, float]:
        """The ``selection`` keys these weights are: ``safety_weight``, ``disagreement_weight``, ``novelty_weight``."""
        return {"safety_weight": self.safety, "disagreement_weight": self.disagreement, "novelty_weight": self.novelty}


PRIORITISATIONS: dict[str, Prioritisation] = {
    "novelty": Prioritisation(safety=0.0, disagreement=0.0, novelty=1.0),
    "high_disagreement": Prioritisation(safety=0.0, disagreement=1.0, novelty=0.0),
    "low_disagreement": Prioritisation(safety=0.0, disagreement=-1.0, novelty=0.0),
    "safety": Prioritisation(safety=1.0, disagreement=0.0, novelty=0.0),
    "safety_low_disagreement": Prioritisation(safety=1.0, disagreement=-1.0, novelty=0.0),
}
"""The paper's prioritisations, by the name ``selection.priority`` takes (the table above)."""

CUSTOM = "custom"
"""The ``selection.priority`` that names none of :data:`PRIORITISATIONS`: the ``*_weight`` keys decide."""

