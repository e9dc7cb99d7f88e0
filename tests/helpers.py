"""What the tests share: genotypes with known behaviour, a count of JAX traces and compilations."""

import collections
import contextlib
import math
from collections.abc import Callable, Iterator

import jax
import numpy as np

from rfqd_jax.world.mujoco_world import MujocoSeedWorlds, MujocoWorld
from rfqd_jax.world.seed_worlds import MjxSeedWorlds

TINY = [
    "model.hidden_sizes=[16, 16]",
    "model.model_step=10",
    "model.max_epochs=4",
    "model.replay_capacity=4000",
    "imagination.batch_size=32",
    "imagination.num_added=8",
    "imagination.max_generations=4",
    "imagination.candidate_capacity=16",
    "loop.random_init=8",
    "loop.retrain_every=6",
]
"""The small config of the runner tests (checkpoints, CLI, replications, sharding, experiment scripts):
one list, so that their programs compile once into the persistent cache and every later process loads them."""

SMALL_CIRCLE = ["arena.radius=0.4", "arena.reset_margin=0.15"]
"""A small circle arena for :data:`TINY` runs: robots leave it, so RF-QD recovers and the baselines are reset."""

PINNED_ROOM = [
    "arena.kind=room", "arena.room_size=4.0", "arena.num_columns=15", "arena.column_radius=0.15",
    "arena.column_clearance=0.4", "arena.beta=0.3",
]
"""The rooms experiment's 15 columns: seed 0's layout pins its robot after two random gaits, and
from then on every recovery move collides (experiments/RESULTS.md, rooms at 1,000 evaluations)."""

def assert_row_matches(row: dict, expected: dict, tolerances: dict[str, dict[str, float]], where: tuple) -> None:
    """Every field of the logged ``row`` equals ``expected``'s, except those in ``tolerances``
    (field -> :func:`math.isclose` keyword arguments: the model's outputs); ``where`` names the row.
    NaN equals NaN (an empty field stored as NaN, or a diverged behaviour's pose, logged the same)."""
    for key, value in expected.items():
        if _both_nan(row[key], value):
            continue
        if key in tolerances and value is not None and row[key] is not None:  # an empty field must stay empty
            assert math.isclose(row[key], value, **tolerances[key]), (*where, key, row[key], value)
        else:
            assert row[key] == value, (*where, key, row[key], value)


def _both_nan(a: object, b: object) -> bool:
    return isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b)


_COMPILES = {"count": 0}
_EVENTS = ("/jax/core/compile/jaxpr_trace_duration", "/jax/core/compile/backend_compile_duration")
_BACKEND_COMPILES: collections.Counter[str] = collections.Counter()


def _count_compiles(event: str, duration: float, **kwargs: object) -> None:
    if event in _EVENTS:
        _COMPILES["count"] += 1
    if event == _EVENTS[1]:
        _BACKEND_COMPILES[str(kwargs.get("fun_name", ""))] += 1


jax.monitoring.register_event_duration_secs_listener(_count_compiles)


def compile_count() -> int:
    """jaxpr traces and XLA compilations (persistent-cache hits included) of this process so far:
    equal before and after a stretch of code means nothing was traced or compiled in it. Both
    are counted: a function traced once still compiles again for arguments placed differently."""
    return _COMPILES["count"]


def compilations(fun: Callable[..., object]) -> int:
    """XLA compilations (persistent-cache hits included) of the jitted ``fun`` in this process so
    far, found by its name: the public counterpart of a jitted function's private cache size.
    Another jitted function of the same name compiled in the same stretch counts too. Asked
    before ``fun`` ever compiled (or of a name jit does not report), it fails rather than say 0."""
    name = f"jit({getattr(fun, '__name__', fun)})"
    assert _BACKEND_COMPILES[name] > 0, f"{name} has not compiled in this process: call it first"
    return _BACKEND_COMPILES[name]


@contextlib.contextmanager
def count_compiles() -> Iterator[Callable[[], int]]:
    """:func:`compile_count` inside the block: yields a function returning the traces and compilations so far."""
    start = compile_count()
    yield lambda: compile_count() - start


def tripod_params(pitch_shift: float = 0.25, amplitude: float = 1.0) -> np.ndarray:
    """A tripod gait (legs 0, 2, 4 against 1, 3, 5) that walks forward for shift 0.25, backward for 0.75.

    Left legs (3, 4, 5) get their hip signal half a period apart from the right legs, so the
    hip swings of both sides push the body the same way instead of turning it.
    """
    params = np.zeros(36, np.float32)
    for leg in range(6):
        tripod = 0.0 if leg % 2 == 0 else 0.5
        side = 0.5 if leg >= 3 else 0.0
        params[6 * leg : 6 * leg + 3] = (amplitude, (tripod + side) % 1.0, 0.5)
        params[6 * leg + 3 : 6 * leg + 6] = (amplitude, (tripod + pitch_shift) % 1.0, 0.5)
    return params


def still_params() -> np.ndarray:
    """Zero amplitudes: the robot holds its neutral stance."""
    return np.zeros(36, np.float32)


_ON_ITS_BACK = (0.2, 0.0, 1.0, 0.0, 0.0)
"""Torso height (m) and orientation quaternion, half a turn about the x axis: qpos[2:7]."""


def upend(world: MujocoWorld | MujocoSeedWorlds, seed: int = 0) -> None:
    """Turn the C world's robot (robot ``seed`` of S) onto its back, torso 0.2 m up: it lands there
    and every gait then falls again, moving it millimetres (as the robot of experiments/falls.py
    that fell for good). Written into the saved state: its qpos follows the time."""
    state = world.get_state()
    rows = state["mujoco_state"].reshape(-1, state["mujoco_state"].shape[-1])
    rows[seed, 3:8] = _ON_ITS_BACK
    world.set_state(state)


def upend_mjx(worlds: MjxSeedWorlds, seed: int) -> None:
    """:func:`upend` for one seed of an MJX batch (the next step's forward pass places the bodies)."""
    qpos = worlds.data.qpos.at[seed, 2:7].set(np.asarray(_ON_ITS_BACK, np.float32))
    worlds.data = worlds.data.replace(qpos=qpos)


RELIABILITY_RUN = TINY + ["arena.radius=0.4", "loop.budget=40", "loop.checkpoint_every=5"]
"""The run the reliability tests kill, damage and starve: :data:`TINY` in a 0.4 m circle, 40
evaluations, a checkpoint every 5 (the last three kept: 30, 35, 40)."""
