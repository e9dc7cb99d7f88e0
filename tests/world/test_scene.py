"""The compiled scene: the visual scene's checker floor, drawn, with the physics unchanged."""

import jax.numpy as jnp
import mujoco
import numpy as np

from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene
from tests.helpers import tripod_params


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
