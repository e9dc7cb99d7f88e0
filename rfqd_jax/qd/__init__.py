"""Quality-Diversity core: repertoire, emitters (Iso+LineDD, CMA-ME), metrics and MAP-Elites.

It depends on nothing of the application: its settings are its own small frozen dataclasses
(:class:`VariationParams`, :class:`RepertoireSpec`, the emitters), which
:mod:`rfqd_jax.algorithms.qd_params` builds from a run config.
"""

from rfqd_jax.qd.cma_me_emitter import (
    CMAMEEmitter,
    CMAMEState,
    DirectionObjective,
    ExtraObjective,
    FitnessObjective,
    Objective,
)
from rfqd_jax.qd.emitter import Emitter, EmitterState, Scores, ScoringFn
from rfqd_jax.qd.iso_line_dd_emitter import IsoLineDDEmitter, IsoLineDDState
from rfqd_jax.qd.map_elites import (
    GenerationLog,
    MapElitesState,
    ask,
    fused_step,
    init,
    run,
    run_until,
    start,
    step,
    tell,
)
from rfqd_jax.qd.metrics import ArchiveStats, archive_stats
from rfqd_jax.qd.repertoire import (
    AddStatus,
    Extras,
    Repertoire,
    add,
    cell_index,
    cvt_repertoire,
    grid_repertoire,
    is_filled,
    num_filled,
)
from rfqd_jax.qd.repertoire_spec import RepertoireSpec, repertoire_from_spec
from rfqd_jax.qd.centroids import grid_centroids, kmeans_centroids, nearest_centroid
from rfqd_jax.qd.elites import novelty, sample_parents
from rfqd_jax.qd.variation import VariationParams, emit, iso_line_dd

__all__ = [
    "AddStatus",
    "ArchiveStats",
    "CMAMEEmitter",
    "CMAMEState",
    "DirectionObjective",
    "Emitter",
    "EmitterState",
    "ExtraObjective",
    "Extras",
    "FitnessObjective",
    "GenerationLog",
    "IsoLineDDEmitter",
    "IsoLineDDState",
    "MapElitesState",
    "Objective",
    "Repertoire",
    "RepertoireSpec",
    "Scores",
    "ScoringFn",
    "VariationParams",
    "add",
    "archive_stats",
    "ask",
    "cell_index",
    "cvt_repertoire",
    "emit",
    "fused_step",
    "grid_centroids",
    "grid_repertoire",
    "init",
    "is_filled",
    "iso_line_dd",
    "kmeans_centroids",
    "nearest_centroid",
    "novelty",
    "num_filled",
    "repertoire_from_spec",
    "run",
    "run_until",
    "sample_parents",
    "start",
    "step",
    "tell",
]
