"""Render behaviours to videos with MuJoCo's offscreen renderer: mp4 where ffmpeg is found, else GIF.

mp4 (H.264) needs an ffmpeg executable: the one the ``imageio-ffmpeg`` package ships (the
``video`` extra), or ``ffmpeg`` on the PATH; without either, videos are animated GIFs.

Headless: ``rfqd_jax`` sets ``MUJOCO_GL=egl`` unless it is set already; import rfqd_jax
before mujoco (or set the variable yourself, e.g. ``osmesa``) for that to take effect. Render
in a world built from ``build_scene(..., visual=True)`` for a checker floor that shows motion.
"""

from __future__ import annotations

import shutil
import subprocess
import warnings
from pathlib import Path

import jax.numpy as jnp
import mujoco
import numpy as np
from PIL import Image

from rfqd_jax.types import Params
from rfqd_jax.world.mujoco_world import MujocoWorld


def ffmpeg_executable() -> str | None:
    """The ffmpeg that writes mp4: ``imageio-ffmpeg``'s if that package is installed, else one on the PATH."""
    try:
        import imageio_ffmpeg

        return imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError):  # not installed, or it found no executable
        return shutil.which("ffmpeg")


def video_suffix() -> str:
    """``.mp4`` where an ffmpeg is found (:func:`ffmpeg_executable`), else ``.gif``."""
    return ".mp4" if ffmpeg_executable() else ".gif"


def render_frames(
    world: MujocoWorld, params: Params, every: int = 4, size: tuple[int, int] = (240, 320)
) -> list[np.ndarray]:
    """Execute ``params`` (36,) in ``world`` and return every ``every``-th control step's image (H, W, 3) uint8.

    Settle and gait are both filmed; the camera tracks the torso from behind and above.
    ``size`` is (height, width) in pixels.
    """
    model = world.model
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

    try:
        world.execute(jnp.asarray(params), observer=observe)
    finally:
        renderer.close()
    return frames


def write_video(frames: list[np.ndarray], path: str | Path, fps: float) -> None:
    """Save ``frames`` (each (H, W, 3) uint8) at ``fps`` frames per second; the suffix of ``path`` picks the format.

    ``.mp4``: H.264 through :func:`ffmpeg_executable` (an odd height or width is padded by one
    pixel, as the codec needs even sizes); ``.gif``: an animated GIF that loops.

    Raises:
        ValueError: another suffix, or no frames.
        RuntimeError: ``.mp4`` without an ffmpeg, or ffmpeg failed (its message included).
    """
    path = Path(path)
    if not frames:
        raise ValueError("no frames to write")
    if path.suffix == ".gif":
        images = [Image.fromarray(f) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=int(round(1000 / fps)), loop=0)
        return
    if path.suffix != ".mp4":
        raise ValueError(f"video format {path.suffix!r}: allowed .mp4, .gif")
    exe = ffmpeg_executable()
    if exe is None:
        raise RuntimeError("writing mp4 needs ffmpeg: install the imageio-ffmpeg package or put ffmpeg on the PATH")
    height, width = frames[0].shape[:2]
    command = [
        exe, "-y", "-loglevel", "error", "-f", "rawvideo", "-pix_fmt", "rgb24", "-s", f"{width}x{height}",
        "-r", f"{fps:g}", "-i", "-", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2", "-c:v", "libx264",
        "-pix_fmt", "yuv420p", "-crf", "20", "-movflags", "+faststart", str(path),
    ]
    raw = b"".join(np.ascontiguousarray(f, np.uint8).tobytes() for f in frames)
    with warnings.catch_warnings():  # JAX warns of any fork; this child only executes ffmpeg
        warnings.filterwarnings("ignore", message="os.fork", category=RuntimeWarning)
        done = subprocess.run(command, input=raw, capture_output=True)
    if done.returncode != 0:
        raise RuntimeError(f"ffmpeg could not write {path}: {done.stderr.decode(errors='replace').strip()[-300:]}")


def render_behaviour(
    world: MujocoWorld, params: Params, path: str | Path, every: int = 4, size: tuple[int, int] = (240, 320)
) -> int:
    """Execute ``params`` (36,) in ``world`` and save every ``every``-th control step to the video ``path``
    (``.mp4`` or ``.gif``, :func:`write_video`), played in real time. Returns the number of frames written."""
    frames = render_frames(world, params, every, size)
    write_video(frames, path, fps=1.0 / (every * world.ctrl_dt))
    return len(frames)
