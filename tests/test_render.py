"""Videos: mp4 through ffmpeg where one is found, else GIF; every filmed control step a frame."""

import jax.numpy as jnp
import numpy as np
import pytest
from PIL import Image

from rfqd_jax import render
from rfqd_jax.config import ArenaConfig, ControllerConfig, WorldConfig
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene
from tests.helpers import tripod_params

EVERY = 35
FRAMES = (50 + 300) // EVERY  # settle + gait control steps of the default world, every 35th: 10


def _world() -> MujocoWorld:
    return MujocoWorld(build_scene(WorldConfig(), ArenaConfig(), visual=True), WorldConfig(), ControllerConfig())


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio-ffmpeg's reader starts ffmpeg
def test_an_mp4_holds_the_rendered_frames_in_real_time(tmp_path):
    imageio_ffmpeg = pytest.importorskip("imageio_ffmpeg")
    if render.ffmpeg_executable() is None:
        pytest.skip("no ffmpeg")
    assert render.video_suffix() == ".mp4"
    world = _world()
    expected = render.render_frames(world, jnp.asarray(tripod_params()), every=EVERY)
    world.reset()
    assert render.render_behaviour(world, jnp.asarray(tripod_params()), tmp_path / "walk.mp4", every=EVERY) == FRAMES
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / "walk.mp4"))
    assert (frames, seconds) == (FRAMES, pytest.approx(FRAMES * EVERY * 0.01))  # 10 frames at 1 / 0.35 s: 3.5 s
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "walk.mp4"))
    meta = next(reader)
    assert tuple(meta["size"]) == (320, 240)
    decoded = [np.frombuffer(f, np.uint8).reshape(240, 320, 3) for f in reader]
    errors = [np.abs(d.astype(int) - e.astype(int)).mean() for d, e in zip(decoded, expected, strict=True)]
    assert max(errors) < 4.0  # H.264 is lossy, but these are the rendered frames in order
    assert np.abs(expected[0].astype(int) - expected[-1].astype(int)).mean() > 4 * max(errors)


def test_without_ffmpeg_the_video_is_a_gif(tmp_path, monkeypatch):
    monkeypatch.setattr(render, "ffmpeg_executable", lambda: None)
    assert render.video_suffix() == ".gif"
    world = _world()
    assert render.render_behaviour(world, jnp.asarray(tripod_params()), tmp_path / "walk.gif", every=EVERY) == FRAMES
    gif = Image.open(tmp_path / "walk.gif")
    assert gif.n_frames == FRAMES and gif.info["duration"] == EVERY * 10  # ms: real time
    with pytest.raises(RuntimeError, match="writing mp4 needs ffmpeg"):
        render.write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "walk.mp4", fps=25)
    with pytest.raises(ValueError, match="allowed .mp4, .gif"):
        render.write_video([np.zeros((4, 4, 3), np.uint8)], tmp_path / "walk.avi", fps=25)
