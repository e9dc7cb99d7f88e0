"""Render behaviours to animated GIFs with MuJoCo's offscreen renderer.

Headless: ``rfqd_jax`` sets ``MUJOCO_GL=egl`` unless it is set already; import rfqd_jax
before mujoco (or set the variable yourself) for that to take effect.
"""

from __future__ import annotations

from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
from PIL import Image

from rfqd_jax.types import Params
from rfqd_jax.world.mujoco_world import MujocoWorld


def render_behaviour(
    world: MujocoWorld, params: Params, path: str | Path, every: int = 4, size: tuple[int, int] = (240, 320)
) -> int:
    """Execute ``params`` (36,) in ``world`` and save every ``every``-th control step as a GIF frame.

    The camera tracks the torso from behind and above. Returns the number of frames written.
    """
    model = world._model
    renderer = mujoco.Renderer(model, *size)
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_TRACKING
    camera.trackbodyid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso")
    camera.distance, camera.elevation, camera.azimuth = 1.2, -30.0, 135.0
    frames: list[np.ndarray] = []
    step = {"n": 0}

    def observe(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        if step["n"] % every == 0:
            renderer.update_scene(d, camera)
            frames.append(renderer.render().copy())
        step["n"] += 1

    world.execute(jnp.asarray(params), observer=observe)
    renderer.close()
    dt_ms = int(round(1000 * every * world._world.ctrl_dt))
    images = [Image.fromarray(f) for f in frames]
    images[0].save(path, save_all=True, append_images=images[1:], duration=dt_ms, loop=0)
    return len(frames)
