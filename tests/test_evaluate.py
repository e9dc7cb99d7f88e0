"""Re-executing a run's archive from resets reports true QD metrics beside the archive's."""

import json

import numpy as np
import pytest
from PIL import Image

from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.seed_axis import take_seed
from rfqd_jax.config import load_config
from rfqd_jax.evaluate import evaluate_run, main
from rfqd_jax.render import video_suffix
from rfqd_jax.run_log import save_archive, write_config
from tests.helpers import TINY


def _finished_run(tmp_path):
    config = load_config(overrides=TINY + ["loop.algorithm=vanilla_qd", f"loop.run_dir={tmp_path}"])
    runner = Runner(config)
    for _ in range(12):
        runner.step()
    write_config(config, tmp_path)
    save_archive(take_seed(runner.state.real, 0), tmp_path / "archive.npz")
    return runner


def test_c_backend_reproduces_an_archive_made_from_resets(tmp_path):
    runner = _finished_run(tmp_path)
    report = evaluate_run(tmp_path, ["mujoco"])
    filled = int(np.isfinite(np.asarray(take_seed(runner.state.real, 0).fitnesses)).sum())
    assert report["elites"] == filled > 0
    assert report["mujoco"]["valid"] == filled
    # reset-free start states differ from the reset pose, so descriptors move a little
    assert report["mujoco"]["descriptor_shift_median"] < 0.1
    assert 0 < report["mujoco"]["coverage"] <= report["archive"]["coverage"] + 1e-9
    assert report["archive"]["qd_score"] > 0


def test_cli_writes_the_report_and_rejects_an_empty_dir(tmp_path):
    _finished_run(tmp_path)
    assert main([str(tmp_path), "--backend", "mujoco"]) == 0
    assert json.loads((tmp_path / "evaluation.json").read_text())["mujoco"]["coverage"] > 0
    assert main([str(tmp_path / "missing")]) == 2


def _video_frames(path) -> list[np.ndarray]:
    """The frames (H, W, 3) of an mp4 or GIF video."""
    if path.suffix == ".gif":
        gif = Image.open(path)
        frames = []
        for i in range(gif.n_frames):
            gif.seek(i)
            frames.append(np.asarray(gif.convert("RGB")))
        return frames
    import imageio_ffmpeg

    reader = imageio_ffmpeg.read_frames(str(path))
    width, height = next(reader)["size"]
    return [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # imageio-ffmpeg's reader starts ffmpeg
def test_video_of_the_fittest_elites(tmp_path, capsys):
    """mp4 where an ffmpeg is found (the dev install has one), else GIF; the format is printed."""
    _finished_run(tmp_path)
    assert main([str(tmp_path), "--backend", "mujoco", "--video", "2"]) == 0
    suffix = video_suffix()
    videos = sorted((tmp_path / "videos").glob(f"*{suffix}"))
    assert len(videos) == 2 and sorted(json.loads((tmp_path / "evaluation.json").read_text())["videos"]) == [str(v) for v in videos]
    out = capsys.readouterr().out
    assert f"videos: 2 {'mp4' if suffix == '.mp4' else 'GIF'}" in out
    written = [line.removeprefix("wrote ") for line in out.splitlines() if line.startswith("wrote ")]
    assert sorted(written) == sorted([str(tmp_path / "evaluation.json"), *map(str, videos)])
    frames = _video_frames(videos[0])
    assert len(frames) == (50 + 300) // 4 + 1  # settle + gait control steps, every 4th
    first, last = frames[0].astype(int), frames[-1].astype(int)
    assert first.std() > 5 and np.abs(first - last).mean() > 5  # a real scene, and it moves over the floor


def test_each_backend_keeps_its_own_entry_of_the_same_archive(tmp_path, capsys):
    """A call with one backend replaces that backend's entry and keeps the others' (of the same archive)."""
    _finished_run(tmp_path)
    assert main([str(tmp_path), "--backend", "mujoco"]) == 0
    path = tmp_path / "evaluation.json"
    assert f"wrote {path}" in capsys.readouterr().out.splitlines()
    first = json.loads(path.read_text())
    other = {"qd_score": 1.0, "coverage": 0.5, "valid": 3}  # the entry an earlier call with MJX left
    path.write_text(json.dumps({**first, "mjx": other, "mujoco": {"qd_score": -1.0}}))
    assert main([str(tmp_path), "--backend", "mujoco"]) == 0
    merged = json.loads(path.read_text())
    assert merged["mjx"] == other and merged["mujoco"] == first["mujoco"]
    assert merged["archive_sha256"] == first["archive_sha256"] and merged["elites"] == first["elites"]
    # another archive (the run went on): the earlier entries no longer describe it and are dropped
    path.write_text(json.dumps({**merged, "archive_sha256": "0" * 64}))
    assert main([str(tmp_path), "--backend", "mujoco"]) == 0
    assert "mjx" not in json.loads(path.read_text())


def test_help_explains_the_printed_columns(capsys):
    import pytest

    with pytest.raises(SystemExit) as exit_:
        main(["--help"])
    assert exit_.value.code == 0
    out = " ".join(capsys.readouterr().out.split())
    for column in ("archive the run's own archive", "mjx/mujoco the same elites re-executed from the reset pose",
                   "QD-score sum over filled cells", "coverage filled cells / all cells", "desc shift median / largest distance (m)"):
        assert column in out
