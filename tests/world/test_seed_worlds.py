"""S robots on the MuJoCo C backend in one rollout call: each robot as if alone, bit for bit.

The reference is MuJoCo stepped here from Python, one physics step at a time, with a collision
read from MuJoCo's contact list (a penetrating contact of an obstacle geom), independent of the
scene's contact sensors that the rollout reads.
"""

import os

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from rfqd_jax import arenas
from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig, load_config
from rfqd_jax.controller import target_trajectory
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.mujoco_world import MujocoSeedWorlds, MujocoWorld, thread_count
from rfqd_jax.world.outcome import summarise_jit
from rfqd_jax.world.scene import Scene, build_scene
from rfqd_jax.world.seed_worlds import WorldList, make_seed_worlds
from rfqd_jax.world.timing import BehaviourTiming
from tests.helpers import PINNED_ROOM, tripod_params
from tests.world.test_world import UNSTABLE

_STATE = mujoco.mjtState.mjSTATE_INTEGRATION
_targets = jax.jit(target_trajectory, static_argnums=(1, 2))  # jitted, as the worlds' (eager ops round otherwise)


class _Reference:
    """One robot stepped from Python on its own ``MjData``: the meaning of a behaviour."""

    def __init__(self, scene: Scene, world: WorldConfig) -> None:
        self.scene, self.world = scene, world
        self.timing = BehaviourTiming.from_config(world)
        self.data = mujoco.MjData(scene.model)
        mujoco.mj_forward(scene.model, self.data)

    def execute(self, params: np.ndarray) -> BehaviourResult:
        m, d, timing = self.scene.model, self.data, self.timing
        actions = np.asarray(_targets(jnp.asarray(params), timing.gait_steps, self.world.ctrl_dt), np.float64)
        hit = False

        def control_step(ctrl: np.ndarray) -> bool:
            d.ctrl[:] = ctrl
            touched = False
            for _ in range(timing.substeps):
                mujoco.mj_step(m, d)
                involved = np.isin(d.contact.geom[: d.ncon], self.scene.obstacle_geoms).any(axis=1)
                touched |= bool(np.any(involved & (d.contact.dist[: d.ncon] < 0)))
            return touched

        for _ in range(timing.settle_steps):
            hit |= control_step(np.zeros(m.nu))
        frames = [(d.qpos.copy(), d.qvel.copy())]
        for ctrl in actions:
            hit |= control_step(ctrl)
            frames.append((d.qpos.copy(), d.qvel.copy()))
        qpos, qvel = (np.asarray([f[i] for f in frames], np.float32) for i in (0, 1))
        return summarise_jit(jnp.asarray(qpos), jnp.asarray(qvel), jnp.asarray(actions, jnp.float32), jnp.asarray(hit),
                             torso_min_height=self.world.torso_min_height)

    def state(self) -> np.ndarray:
        row = np.empty(mujoco.mj_stateSize(self.scene.model, _STATE))
        mujoco.mj_getState(self.scene.model, self.data, row, _STATE)
        return row


def _assert_same(result: BehaviourResult, expected: BehaviourResult, seed: int | None = None) -> None:
    """Every field of ``result`` (row ``seed`` of it, if given) equals ``expected``'s bit for bit."""
    row = result if seed is None else jax.tree_util.tree_map(lambda x: x[seed], result)
    for got, want in zip(jax.tree_util.tree_leaves(row), jax.tree_util.tree_leaves(expected)):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


def _scenes(overrides: list[str], seeds: list[int]) -> tuple[list[Scene], WorldConfig]:
    config = load_config(None, overrides)
    return [build_scene(config.world, config.arena, arenas.columns(arenas.build_arena(config.arena, s))) for s in seeds], config.world


@pytest.mark.parametrize("arena", ["circle", "room"])
def test_s_robots_in_one_call_are_each_robot_alone_bit_for_bit(arena: str):
    """Three seeds' robots (in the room: the pinned room's seeded columns, which seed 0's robot
    runs into) in one call on two threads give every robot's results and state of it stepped
    alone, behaviour after behaviour; so does each robot's one-robot MujocoWorld."""
    scenes, world = _scenes([] if arena == "circle" else PINNED_ROOM, [0, 1, 2])
    together = MujocoSeedWorlds(scenes, world, ControllerConfig(), threads=2)
    alone = [MujocoWorld(s, world, ControllerConfig()) for s in scenes]
    references = [_Reference(s, world) for s in scenes]
    rng = np.random.default_rng(4)
    collided = []
    for step in range(3):
        params = rng.uniform(size=(3, 36)).astype(np.float32)
        params[2] = tripod_params()
        result = together.execute(params)
        assert result.descriptor.shape == (3, 2) and result.trajectory.states.shape == (3, 301, 46)
        for s in range(3):
            expected = references[s].execute(params[s])
            _assert_same(result, expected, s)
            _assert_same(alone[s].execute(params[s]), expected)
            np.testing.assert_array_equal(together.get_state()["mujoco_state"][s], references[s].state())
            np.testing.assert_array_equal(alone[s].get_state()["mujoco_state"], references[s].state())
        np.testing.assert_array_equal(np.asarray(together.poses()), np.stack([np.asarray(w.pose) for w in alone]))
        collided.append(np.asarray(result.collided))
    if arena == "room":
        assert np.any(collided) and not np.all(collided)  # some behaviours run into columns, others walk free


def test_a_diverging_robot_among_three_is_flagged_and_rolled_back_alone():
    """Robot 1's scene has :data:`UNSTABLE`'s coarse physics, so its gaits diverge; robot 2 gets a
    NaN genotype in the second behaviour. Each is flagged and put back where it stood, state
    and all, two behaviours in a row; robot 0 walks on as alone."""
    world = WorldConfig()
    stable = build_scene(world, ArenaConfig())
    worlds = MujocoSeedWorlds([stable, build_scene(UNSTABLE, ArenaConfig()), stable], world, ControllerConfig(), threads=2)
    reference = _Reference(stable, world)
    rng = np.random.default_rng(1)
    for step in range(2):
        params = rng.uniform(size=(3, 36)).astype(np.float32)
        if step == 1:
            params[2, 5] = np.nan
        before = worlds.get_state()["mujoco_state"]
        result = worlds.execute(params)
        after = worlds.get_state()["mujoco_state"]
        diverged = [False, True, step == 1]
        assert np.asarray(result.nan).tolist() == diverged
        assert np.asarray(result.valid)[1:].tolist() == [False, not diverged[2]]
        for s in (1, 2) if step == 1 else (1,):
            np.testing.assert_array_equal(after[s], before[s])
            assert np.isnan(np.asarray(result.end_pose[s])).all() and np.isnan(np.asarray(result.trajectory.states[s])).all()
        _assert_same(result, reference.execute(params[0]), 0)
        np.testing.assert_array_equal(after[0], reference.state())


def test_reset_mask_and_state_round_trip():
    """A reset puts back only the chosen robots; a saved (S, size) state continues every robot bit
    for bit; a state of another S is refused; a closed world refuses to step."""
    scenes, world = _scenes(PINNED_ROOM, [0, 1, 2])
    worlds = MujocoSeedWorlds(scenes, world, ControllerConfig())
    fresh = worlds.get_state()["mujoco_state"]
    params = np.stack([tripod_params()] * 3)
    walked = worlds.execute(params)
    moved = worlds.get_state()["mujoco_state"]
    worlds.reset(np.array([True, False, True]))
    now = worlds.get_state()["mujoco_state"]
    np.testing.assert_array_equal(now[[0, 2]], fresh[[0, 2]])
    np.testing.assert_array_equal(now[1], moved[1])
    np.testing.assert_array_equal(np.asarray(worlds.poses())[1], np.asarray(walked.end_pose)[1])
    assert now.shape == (3, mujoco.mj_stateSize(scenes[0].model, _STATE))
    saved = worlds.get_state()
    first = worlds.execute(params[::-1])
    worlds.execute(params)
    worlds.set_state(saved)
    _assert_same(worlds.execute(params[::-1]), first)
    with pytest.raises(ValueError, match="shape"):
        worlds.set_state({"mujoco_state": saved["mujoco_state"][:2]})
    with worlds:
        pass
    with pytest.raises(RuntimeError, match="closed"):
        worlds.execute(params)


def test_a_list_of_worlds_is_s_robots_with_the_states_of_the_c_worlds():
    """:class:`WorldList` over one-robot worlds (as a real robot would plug in) executes, resets and
    saves as the C seed worlds of the same scenes, bit for bit."""
    scenes, world = _scenes([], [0, 1])
    listed = WorldList([MujocoWorld(s, world, ControllerConfig()) for s in scenes])
    together = make_seed_worlds(load_config(None, []), [arenas.build_arena(ArenaConfig(), s) for s in (0, 1)])
    assert isinstance(together, MujocoSeedWorlds) and together.threads == thread_count(0, 2)
    params = np.random.default_rng(2).uniform(size=(2, 36)).astype(np.float32)
    for worlds in (listed, together):
        worlds.execute(params)
        worlds.reset(np.array([False, True]))
    _assert_same(listed.execute(params[::-1]), together.execute(params[::-1]))
    np.testing.assert_array_equal(np.asarray(listed.poses()), np.asarray(together.poses()))
    saved = listed.get_state()
    np.testing.assert_array_equal(saved["mujoco_state"], together.get_state()["mujoco_state"])
    listed.execute(params)
    listed.set_state(saved)
    np.testing.assert_array_equal(listed.get_state()["mujoco_state"], saved["mujoco_state"])


def test_thread_count():
    """0 is one thread per robot up to the cores; a positive count is taken as it is."""
    cores = len(os.sched_getaffinity(0))
    assert thread_count(0, 1) == 1 and thread_count(0, 10_000) == cores and thread_count(3, 1) == 3
