"""The compiled scene: the packaged model is the repository's assets/hexapod.xml; the visual scene's
checker floor, drawn, with the physics unchanged."""

from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np

from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.controller import target_trajectory
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene, hexapod_xml_path
from tests.helpers import tripod_params

ROOT = Path(__file__).resolve().parents[2]


def test_the_packaged_model_is_the_repository_asset():
    """rfqd_jax/assets reaches assets/ of the checkout, and the model there compiles: 18 actuators, 6 feet."""
    packaged = Path(hexapod_xml_path())
    assert packaged.resolve() == (ROOT / "assets" / "hexapod.xml").resolve()
    model = mujoco.MjModel.from_xml_path(str(packaged))
    assert model.nu == 18
    geoms = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)}
    assert {f"foot_{i}" for i in range(6)} <= geoms and "foot_6" not in geoms


def _far_floor_std(model: mujoco.MjModel) -> float:
    """Pixel spread of the top quarter of a frame from the videos' camera: floor far behind the robot."""
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    camera = mujoco.MjvCamera()
    camera.type, camera.trackbodyid = mujoco.mjtCamera.mjCAMERA_TRACKING, 1
    camera.distance, camera.elevation, camera.azimuth = 1.2, -30.0, 135.0
    renderer = mujoco.Renderer(model, 120, 160)
    try:
        renderer.update_scene(data, camera)
        return float(renderer.render()[:30].std())
    finally:
        renderer.close()


def test_the_visual_scene_has_a_checker_floor_and_the_same_physics():
    world, arena = WorldConfig(), ArenaConfig()
    scenes = build_scene(world, arena), build_scene(world, arena, visual=True)
    plain, visual = (s.model for s in scenes)
    floor = mujoco.mj_name2id(visual, mujoco.mjtObj.mjOBJ_GEOM, "floor")
    assert plain.ntex == 0 and plain.geom_matid[floor] == -1
    texture = visual.mat_texid[visual.geom_matid[floor], mujoco.mjtTextureRole.mjTEXROLE_RGB]
    assert texture >= 0 and bool(visual.mat_texuniform[visual.geom_matid[floor]])
    pixels = visual.tex_data.reshape(visual.tex_height[texture] * visual.tex_width[texture], -1)
    colours, counts = np.unique(pixels, axis=0, return_counts=True)
    light, dark = colours[np.argsort(-counts)[:2]]
    assert counts.max() / len(pixels) > 0.45 and abs(int(light.sum()) - int(dark.sum())) > 100  # two checker colours, half each
    assert _far_floor_std(plain) < 1.0 < 10.0 < _far_floor_std(visual)  # a uniform floor; the drawn checker
    results = [MujocoWorld(s, world, ControllerConfig()).execute(jnp.asarray(tripod_params())) for s in scenes]
    np.testing.assert_array_equal(np.asarray(results[0].trajectory.states), np.asarray(results[1].trajectory.states))


def _penetrating_contact(data: mujoco.MjData, obstacles: np.ndarray) -> bool:
    """Whether a contact of MuJoCo's contact list between an obstacle geom and anything penetrates."""
    contacts = data.contact
    involved = np.isin(contacts.geom[: data.ncon], obstacles).any(axis=1)
    return bool(np.any(involved & (contacts.dist[: data.ncon] < 0)))


def test_obstacle_sensors_read_every_penetrating_obstacle_contact_step_by_step():
    """Per physics step of a tripod walking into a column and along a wall, the obstacles' sensors
    are below 0 exactly when a contact of the contact list with an obstacle penetrates, and each
    reads its obstacle's smallest contact distance (0 without a contact)."""
    world, arena = WorldConfig(), ArenaConfig(kind="room", room_size=1.2)
    scene = build_scene(world, arena, np.array([[0.45, 0.0]]))
    m, d = scene.model, mujoco.MjData(scene.model)
    assert scene.obstacle_sensors.size == scene.obstacle_geoms.size == 5  # four walls, one column
    mujoco.mj_forward(m, d)
    targets = np.asarray(target_trajectory(jnp.asarray(tripod_params()), 300, world.ctrl_dt), np.float64)
    hits = []
    for ctrl in targets.repeat(2, axis=0):
        d.ctrl[:] = ctrl
        mujoco.mj_step(m, d)
        sensed = d.sensordata[scene.obstacle_sensors]
        hits.append(bool(np.any(sensed < 0)))
        assert hits[-1] == _penetrating_contact(d, scene.obstacle_geoms)
        for geom, value in zip(scene.obstacle_geoms, sensed):
            dists = [c.dist for c in d.contact[: d.ncon] if geom in c.geom]
            assert value == (min(dists) if dists else 0.0)
    assert 0 < sum(hits) < len(hits)  # it touches for a while, not all the time
