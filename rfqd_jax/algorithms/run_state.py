"""The run state: everything numeric a reset-free run holds, one pytree, a leading seed axis in a runner.

A checkpoint saves this tree (and the world's simulator state) and nothing else of the
loop: resuming from it continues exactly as the uninterrupted run would have, because every
random draw of evaluation ``n`` comes from :func:`step_keys` of the run's key and ``n``.
"""

from __future__ import annotations

from dataclasses import replace

import flax.struct
import jax
import jax.numpy as jnp

from rfqd_jax.algorithms.candidates import CandidateBuffer, empty_candidates
from rfqd_jax.algorithms.counters import Counters
from rfqd_jax.config import Config
from rfqd_jax.controller import NUM_PARAMS
from rfqd_jax.model.replay_buffer import ReplayBuffer, init_buffer
from rfqd_jax.model.model_state import ModelState, init_model_state
from rfqd_jax.algorithms.qd_params import empty_repertoire
from rfqd_jax.qd.repertoire import Repertoire
from rfqd_jax.seed_axis import stack_trees
from rfqd_jax.state import STATE_DIM
from rfqd_jax.types import Array, PRNGKey


@flax.struct.dataclass
class RunState:
    """One run's device state (every leaf gets a leading seed axis S in a runner).

    Attributes:
        key: the run's root key; step keys are :func:`step_keys` of it.
        real: the real repertoire (extras: ``disagreement`` (C,), ``local_end_pose`` (C, 3)).
        candidates: the candidate buffer (imagined elites not executed yet).
        model_state: ensemble weights, optimiser and normalisers.
        buffer: replay buffer of every executed behaviour.
        start_state_sum: (46,) sum of observed gait-start states (imagination starts from the mean).
        start_state_count: () how many were summed.
        last_collided: () the last executed behaviour touched an obstacle: the robot's body is
            in the unsafe set, so RF-QD recovers next.
        recovery_collided: () that behaviour was a recovery move and collided: with
            ``selection.escape_contact`` RF-QD takes a random gait next instead.
        counters: the run's counters (:class:`~rfqd_jax.algorithms.counters.Counters`).
    """

    key: PRNGKey
    real: Repertoire
    candidates: CandidateBuffer
    model_state: ModelState
    buffer: ReplayBuffer
    start_state_sum: Array
    start_state_count: Array
    last_collided: Array
    recovery_collided: Array
    counters: Counters

    @property
    def start_state(self) -> Array:
        """(46,) mean gait-start state seen so far."""
        return self.start_state_sum / jnp.maximum(self.start_state_count, 1)


def init_run_state(config: Config) -> RunState:
    """Empty archive, buffers and counters and a freshly initialised model for ``config`` (its ``seed``)."""
    key, init_key = jax.random.split(jax.random.key(config.seed))
    extras = {"disagreement": jnp.zeros(()), "local_end_pose": jnp.zeros((3,))}
    real = empty_repertoire(config, extras, NUM_PARAMS)
    return RunState(
        key=key,
        real=real,
        candidates=empty_candidates(config.imagination.candidate_capacity, config.model.ensemble_size, NUM_PARAMS),
        model_state=init_model_state(init_key, config.model),
        buffer=init_buffer(config.model.replay_capacity, config.model.model_step),
        start_state_sum=jnp.zeros((STATE_DIM,), jnp.float32),
        start_state_count=jnp.zeros((), jnp.int32),
        last_collided=jnp.zeros((), bool),
        recovery_collided=jnp.zeros((), bool),
        counters=Counters.zeros(),
    )


def init_run_states(config: Config, seeds: list[int]) -> RunState:
    """The initial states of ``config`` for each of ``seeds``, stacked on a leading seed axis (S = len(seeds))."""
    return stack_trees([init_run_state(replace(config, seed=s)) for s in seeds])


def step_keys(key: PRNGKey, evaluation: Array) -> PRNGKey:
    """The (4,) keys of one step (choice, refill, retraining, spare): ``split(fold_in(key, evaluation), 4)``."""
    return jax.random.split(jax.random.fold_in(key, evaluation), 4)


@jax.jit
def seed_step_keys(keys: PRNGKey, evaluation: Array) -> tuple[PRNGKey, PRNGKey, PRNGKey, PRNGKey]:
    """The step keys of S runs at one evaluation index (): four (S,) key arrays (choice, refill,
    retraining, spare), :func:`step_keys` of each run's key, in one dispatch (no slicing after it)."""
    per_seed = jax.vmap(step_keys, in_axes=(0, None))(keys, evaluation)
    return per_seed[:, 0], per_seed[:, 1], per_seed[:, 2], per_seed[:, 3]
