"""The schema of every setting: one frozen dataclass per config section, with defaults and ranges.

A field's ``metadata`` may carry ``range=(lo, hi)`` (inclusive) and, via ``typing.Literal``,
the allowed choices; :mod:`rfqd_jax.config` loads YAML and overrides into these classes and
checks them. Import them from :mod:`rfqd_jax.config`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal


class ConfigError(ValueError):
    """An invalid configuration: the message names the key and what is allowed."""


def _rng(lo: float | None, hi: float | None, default: Any) -> Any:
    return field(default=default, metadata={"range": (lo, hi)})


@dataclass(frozen=True)
class WorldConfig:
    """How one behaviour is executed and which simulator runs it.

    ``threads``: threads (the caller's included) over which the MuJoCo C world steps the robots of
    a runner's seeds, all of them in one call; 0 (the default) takes one per robot up to the
    process's CPU cores. The results are the same bit for bit at any count; a single robot always
    steps on the calling thread.
    """

    backend: Literal["mujoco", "mjx"] = "mujoco"
    settle_s: float = _rng(0.0, 10.0, 0.5)
    gait_s: float = _rng(0.01, 60.0, 3.0)
    ctrl_dt: float = _rng(1e-4, 0.1, 0.01)
    sim_dt: float = _rng(1e-4, 0.1, 0.005)
    solver_iterations: int = _rng(1, 100, 4)
    ls_iterations: int = _rng(1, 100, 6)
    torso_min_height: float = _rng(0.0, 1.0, 0.03)
    threads: int = _rng(0, 1024, 0)


@dataclass(frozen=True)
class ControllerConfig:
    """The 36-parameter periodic controller (docs/design.md, "The controller")."""

    hip_amplitude: float = _rng(0.0, 1.5708, math.pi / 8)
    pitch_amplitude: float = _rng(0.0, 1.5708, math.pi / 4)
    samples_per_period: int = _rng(2, 10000, 100)
    period_s: float = _rng(0.01, 100.0, 1.0)
    kernel_half_width: int = _rng(0, 1000, 10)
    kernel_sigma: float = _rng(1e-3, 1000.0, 10.0 / 3.0)


@dataclass(frozen=True)
class TaskConfig:
    """Omni-directional task: descriptor bounds are [-bound, bound] per axis."""

    descriptor_bound: float = _rng(0.01, 100.0, 1.5)


@dataclass(frozen=True)
class ArenaConfig:
    """Safe region (circle) or closed room with columns (paper sections 4.2-4.5)."""

    kind: Literal["circle", "room"] = "circle"
    radius: float = _rng(0.1, 100.0, 2.0)
    room_size: float = _rng(0.5, 100.0, 4.0)
    num_columns: int = _rng(0, 100, 0)
    columns: tuple[tuple[float, float], ...] = ()
    column_radius: float = _rng(0.01, 5.0, 0.15)
    column_clearance: float = _rng(0.0, 10.0, 0.4)
    beta: float = _rng(0.0, 10.0, 0.0)
    reset_margin: float = _rng(0.0, 100.0, 0.5)
    wall_height: float = _rng(0.01, 10.0, 0.3)

    def _validate(self, prefix: str) -> None:
        """A room's explicit columns must stand inside its walls."""
        if self.kind != "room":
            return
        half = self.room_size / 2.0
        section = f"{prefix}." if prefix else ""
        for i, (x, y) in enumerate(self.columns):
            if abs(x) > half or abs(y) > half:
                raise ConfigError(
                    f"{section}columns[{i}]: ({x}, {y}) is outside the room; allowed: x and y in "
                    f"[{-half}, {half}] ({section}room_size / 2)"
                )


@dataclass(frozen=True)
class RepertoireConfig:
    """Archive shape: a grid over the descriptor bounds or a CVT of seeded centroids."""

    kind: Literal["grid", "cvt"] = "grid"
    resolution: tuple[int, int] = _rng(1, 100_000, (50, 50))  # the range bounds each cell count
    num_centroids: int = _rng(1, 1_000_000, 2500)
    cvt_samples: int = _rng(1, 10_000_000, 50_000)
    novelty_k: int = _rng(1, 1000, 10)


@dataclass(frozen=True)
class VariationConfig:
    """Iso+LineDD: z = x + N(0, iso_sigma) + N(0, line_sigma) * (y - x), clipped to [0, 1]."""

    iso_sigma: float = _rng(0.0, 10.0, 0.01)
    line_sigma: float = _rng(0.0, 10.0, 0.2)


@dataclass(frozen=True)
class ModelConfig:
    """Probabilistic ensemble dynamics model and its training (docs/design.md, "The dynamics model").

    ``seed_mapping`` is how a runner's seeds run the model's work, training and QD in imagination
    (:mod:`rfqd_jax.seed_axis`): ``map`` (the default) one after the other, each bit for bit as
    alone, imagination only for the seeds whose buffer needs it; ``vmap`` all in one batched
    computation, for accelerator throughput, each within the last bits of its run alone.
    """

    ensemble_size: int = _rng(2, 64, 4)
    hidden_sizes: tuple[int, ...] = _rng(1, 65536, (500, 500))  # the range bounds each layer's width
    model_step: int = _rng(1, 100, 5)
    learning_rate: float = _rng(1e-7, 1.0, 1e-3)
    weight_decay: float = _rng(0.0, 1.0, 1e-5)
    batch_size: int = _rng(1, 100_000, 512)
    holdout_fraction: float = _rng(0.0, 0.9, 0.1)
    patience: int = _rng(1, 1000, 5)
    min_improvement: float = _rng(0.0, 1.0, 0.01)
    max_epochs: int = _rng(1, 100_000, 50)
    steps_per_epoch: int = _rng(1, 100_000, 20)
    replay_capacity: int = _rng(1, 100_000_000, 1_000_000)
    seed_mapping: Literal["map", "vmap"] = "map"

    def _validate(self, prefix: str) -> None:
        """At least one hidden layer (the ranges of the widths are checked with the others)."""
        if not self.hidden_sizes:
            raise ConfigError(f"{prefix + '.' if prefix else ''}hidden_sizes: empty; allowed: a list of one or more layer widths, e.g. [500, 500]")


@dataclass(frozen=True)
class ImaginationConfig:
    """QD in imagination: generations until `num_added` solutions were added, or the cap.

    ``emitter`` picks the optimiser (paper section "Effect of objectives in imagination"):
    ``iso_line_dd`` (the default) draws ``batch_size`` Iso+LineDD offspring per generation;
    the ``cma_*`` emitters are CMA-ME emitters (:mod:`rfqd_jax.qd.cma_me_emitter`) that draw
    ``cma_emitters * cma_population`` samples per generation (``batch_size`` unused) and
    maximise the model disagreement, minimise it, or go along a random direction in
    descriptor space. ``cma_emitters`` defaults to 4 so that 4 x 50 matches the 200
    offspring of the Iso+LineDD default; ``cma_sigma0`` must be in (0, 1]. The emitter is built
    by :func:`rfqd_jax.algorithms.qd_params.imagination_emitter`.
    """

    batch_size: int = _rng(1, 1_000_000, 200)
    num_added: int = _rng(1, 1_000_000, 100)
    max_generations: int = _rng(1, 100_000, 40)
    candidate_capacity: int = _rng(1, 1_000_000, 512)
    emitter: Literal["iso_line_dd", "cma_max_disagreement", "cma_min_disagreement", "cma_random_direction"] = (
        "iso_line_dd"
    )
    cma_sigma0: float = _rng(0.0, 1.0, 0.01)
    cma_population: int = _rng(2, 100_000, 50)
    cma_emitters: int = _rng(1, 1024, 4)

    def _validate(self, prefix: str) -> None:
        """Reject the open end of the ``cma_sigma0`` range, which ``range`` metadata cannot express."""
        if self.cma_sigma0 <= 0.0:
            key = f"{prefix}.cma_sigma0" if prefix else "cma_sigma0"
            raise ConfigError(f"{key}: {self.cma_sigma0!r} is out of range; allowed: (0.0, 1.0]")


@dataclass(frozen=True)
class SelectionConfig:
    """Behaviour selection policy: safety constraint, prioritisation weights, fallback.

    ``priority`` is a key of the config but not a field: a name of
    :data:`rfqd_jax.selection.prioritisations.PRIORITISATIONS` (``novelty``, ``safety``,
    ``safety_low_disagreement``, ...) stands for the three ``*_weight`` keys set to that
    prioritisation's weights, and the config holds the weights. Within one source (a file, or
    the overrides) a weight key given beside a name must be the name's weight, or it is
    refused, naming both; a later source replaces keys as usual (:func:`load_config`).
    ``custom``, or no ``priority``, leaves the weights to the ``*_weight`` keys, whose defaults
    are ``novelty``'s.
    """

    constraint: Literal[
        "none", "minimal", "contextual", "gradient_minimal", "gradient_contextual", "soft"
    ] = "gradient_contextual"
    safety_weight: float = _rng(-100.0, 100.0, 0.0)
    disagreement_weight: float = _rng(-100.0, 100.0, 0.0)
    novelty_weight: float = _rng(-100.0, 100.0, 1.0)
    fallback: Literal["safest", "recovery"] = "safest"
    # when no candidate passes, first refill the buffer by imagination from the current archive
    # and model and select again; ``fallback`` applies only if still none passes (or the step
    # had refilled already). The paper is silent on this case; false is its literal reading
    # (take ``fallback`` at once), which steps outside far more often at Table 1's scale
    refill_on_fallback: bool = True
    # how the constraint, the safety term and the fallback judge a candidate's predicted end
    # position (rfqd_jax.selection.risk): at the ensemble's mean (the paper), at its worst
    # member, or by a lower confidence bound ``kappa`` standard deviations below the mean
    risk: Literal["mean", "worst_member", "lcb"] = "mean"
    kappa: float = _rng(0.0, 100.0, 1.0)
    # after a recovery behaviour that collided, the next unsafe step takes a random gait instead
    # of the recovery policy's choice: the archive's displacements were measured in the open and
    # do not hold for a robot in contact, and recovery moves are never archived, so a pinned robot
    # would repeat the same failing one (false: paper Algorithm 1's recovery alone)
    escape_contact: bool = True

    @staticmethod
    def _shorthands() -> dict[str, tuple[str, tuple[str, ...]]]:
        """The keys that set other keys instead of being stored: name -> (value when absent, allowed values)."""
        # imported here: rfqd_jax.selection imports this module
        from rfqd_jax.selection.prioritisations import CUSTOM, PRIORITISATIONS

        return {"priority": (CUSTOM, (*PRIORITISATIONS, CUSTOM))}

    @staticmethod
    def _expand(data: dict[str, Any], prefix: str) -> dict[str, Any]:
        """``data`` (this section's mapping, of one source) with a ``priority`` name replaced by its three weights.

        Raises:
            ConfigError: an unknown name, or a weight key given beside a name with another value.
        """
        if "priority" not in data:
            return data
        from rfqd_jax.config import _coerce, _not_allowed  # the loader's checks (it imports this module)
        from rfqd_jax.selection.prioritisations import CUSTOM, PRIORITISATIONS

        section = f"{prefix}." if prefix else ""
        out = dict(data)
        name = out.pop("priority")
        if name == CUSTOM:
            return out
        if not isinstance(name, str) or name not in PRIORITISATIONS:
            raise _not_allowed(f"{section}priority", name, (*PRIORITISATIONS, CUSTOM))
        for key, weight in PRIORITISATIONS[name].settings().items():
            if key in out and (given := _coerce(out[key], float, f"{section}{key}")) != weight:
                raise ConfigError(
                    f"{section}{key}: {given!r} contradicts {section}priority={name}, whose {key} is {weight!r}; "
                    f"allowed: {weight!r} beside the name, or the weights without it"
                )
            out[key] = weight
        return out


@dataclass(frozen=True)
class LoopConfig:
    """The reset-free loop and its bookkeeping."""

    algorithm: Literal["rf_qd", "da_qd", "naive_da_qd", "vanilla_qd"] = "rf_qd"
    budget: int = _rng(1, 10_000_000, 10_000)
    random_init: int = _rng(1, 1_000_000, 100)
    retrain_every: int = _rng(1, 1_000_000, 500)
    # without a progress bar (stderr not a terminal, or --no-progress) one line every this many
    # evaluations; 100 gives a 10,000-evaluation run 100 lines
    log_every: int = _rng(1, 1_000_000, 100)
    checkpoint_every: int = _rng(1, 1_000_000, 500)
    keep_checkpoints: int = _rng(1, 1000, 3)
    # a robot that fell (torso below world.torso_min_height or turned over) in this many
    # behaviours in a row is lying down and learns nothing: the emulated human rights it, for
    # every algorithm, counted as a reset and in ``fall_resets`` (0: never; the paper is silent)
    fall_reset_after: int = _rng(0, 1_000_000, 3)
    run_dir: str = "runs/default"


@dataclass(frozen=True)
class ParallelConfig:
    """Devices a run is spread over (:mod:`rfqd_jax.sharding`).

    ``devices``: how many of this process's devices form the 1-D mesh; 1 (the default) keeps
    everything on the default device, 0 takes them all. Batched replications shard their
    seed axis over the mesh (the number of seeds must be a multiple of it); a single run
    shards the candidate batch of its imagined generations. ``distributed``: call
    ``jax.distributed.initialize()`` (multi-host; coordinator from the ``JAX_COORDINATOR_ADDRESS``,
    ``JAX_NUM_PROCESSES`` and ``JAX_PROCESS_ID`` environment variables or cluster auto-detection);
    each process then runs its share of the seeds on its own devices.
    """

    devices: int = _rng(0, 65536, 1)
    distributed: bool = False


@dataclass(frozen=True)
class Config:
    """All settings of one run."""

    seed: int = _rng(0, 2**31 - 1, 0)
    world: WorldConfig = WorldConfig()
    controller: ControllerConfig = ControllerConfig()
    task: TaskConfig = TaskConfig()
    arena: ArenaConfig = ArenaConfig()
    repertoire: RepertoireConfig = RepertoireConfig()
    variation: VariationConfig = VariationConfig()
    model: ModelConfig = ModelConfig()
    imagination: ImaginationConfig = ImaginationConfig()
    selection: SelectionConfig = SelectionConfig()
    loop: LoopConfig = LoopConfig()
    parallel: ParallelConfig = ParallelConfig()
