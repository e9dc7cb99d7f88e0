"""Behaviour selection (paper section 3): safety constraints, prioritisation (the paper's by name), the jitted policy, recovery."""

from rfqd_jax.selection.constraints import CONSTRAINTS, get_constraint
from rfqd_jax.selection.policy import CandidateView, Selection, SelectionParams, remove, select
from rfqd_jax.selection.prioritisations import PRIORITISATIONS, Prioritisation
from rfqd_jax.selection.priorities import PriorityWeights, min_max, score
from rfqd_jax.selection.recovery import Recovery, recover

__all__ = [
    "CONSTRAINTS",
    "CandidateView",
    "PRIORITISATIONS",
    "Prioritisation",
    "PriorityWeights",
    "Recovery",
    "Selection",
    "SelectionParams",
    "get_constraint",
    "min_max",
    "recover",
    "remove",
    "score",
    "select",
]
