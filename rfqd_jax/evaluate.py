"""``python -m rfqd_jax.evaluate RUN_DIR``: re-execute a run's final archive from resets.

Every elite of ``RUN_DIR/archive.npz`` is executed again from the reset pose — batched on
MJX (default) and/or one by one on the MuJoCo C backend — and the re-measured descriptors
and fitnesses are inserted into an empty archive of the same shape. Reported: the archive's
own QD-score and coverage beside the true ones, and how far the descriptors moved. The
numbers are printed and written to ``RUN_DIR/evaluation.json``, one entry per backend: a later
call with another backend adds its entry beside the earlier one (and replaces only its own),
as long as the archive is the one they measured (``archive_sha256``). ``--video N`` also
renders the N fittest elites to ``RUN_DIR/videos/`` (headless EGL; mp4 where ffmpeg is found,
else GIF). Every file written is named on stdout.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from pathlib import Path
from typing import Any

import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import Config, ConfigError, load_config

EXIT_ERROR = 2


def _reexecute(config: Config, genotypes: np.ndarray, backend: str, batch: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Descriptors (N, 2), fitnesses (N,) and validity (N,) of ``genotypes`` (N, 36) from resets."""
    from rfqd_jax import arenas
    from rfqd_jax.world.scene import build_scene

    arena = arenas.build_arena(config.arena, config.seed)
    scene = build_scene(config.world, config.arena, arenas.columns(arena))
    desc, fit, valid = [], [], []
    if backend == "mjx":
        from rfqd_jax.world.mjx_world import MjxBatchWorld

        world = MjxBatchWorld(scene, config.world, config.controller)
        for start in range(0, len(genotypes), batch):
            chunk = genotypes[start : start + batch]
            padded = np.concatenate([chunk, np.repeat(chunk[-1:], batch - len(chunk), axis=0)])  # one compiled shape
            result = world.evaluate_from_reset(jnp.asarray(padded))
            desc.append(np.asarray(result.descriptor)[: len(chunk)])
            fit.append(np.asarray(result.fitness)[: len(chunk)])
            valid.append(np.asarray(result.valid)[: len(chunk)])
    else:
        from rfqd_jax.world.mujoco_world import MujocoWorld

        world = MujocoWorld(scene, config.world, config.controller)
        for params in genotypes:
            world.reset()
            result = world.execute(jnp.asarray(params))
            desc.append(np.asarray(result.descriptor)[None])
            fit.append(np.asarray(result.fitness)[None])
            valid.append(np.asarray(result.valid)[None])
    return np.concatenate(desc), np.concatenate(fit), np.concatenate(valid)


def evaluate_run(run_dir: Path, backends: list[str], batch: int = 256) -> dict[str, Any]:
    """Re-execute the archive of ``run_dir`` on each backend; returns the report."""
    from rfqd_jax.algorithms.qd_params import empty_repertoire
    from rfqd_jax.qd.metrics import archive_stats
    from rfqd_jax.qd.repertoire import add

    config = load_config(run_dir / "config.yaml")
    archive = np.load(run_dir / "archive.npz")
    filled = np.isfinite(archive["fitnesses"])
    genotypes = archive["genotypes"][filled].astype(np.float32)
    empty = empty_repertoire(config, genotype_dim=genotypes.shape[1])
    own = empty.replace(
        genotypes=jnp.asarray(archive["genotypes"]),
        fitnesses=jnp.asarray(archive["fitnesses"]),
        descriptors=jnp.asarray(archive["descriptors"]),
    )
    own_stats = archive_stats(own)
    report: dict[str, Any] = {
        "archive_sha256": archive_digest(run_dir),
        "elites": int(filled.sum()),
        "archive": {"qd_score": float(own_stats.qd_score), "coverage": float(own_stats.coverage)},
    }
    for backend in backends:
        desc, fit, valid = _reexecute(config, genotypes, backend, batch)
        true, _ = add(empty, jnp.asarray(genotypes), jnp.asarray(desc), jnp.asarray(fit), {}, jnp.asarray(valid))
        stats = archive_stats(true)
        moved = np.linalg.norm(desc - archive["descriptors"][filled], axis=-1)
        report[backend] = {
            "qd_score": float(stats.qd_score),
            "coverage": float(stats.coverage),
            "valid": int(valid.sum()),
            "descriptor_shift_median": float(np.median(moved)) if len(moved) else 0.0,
            "descriptor_shift_mean": float(np.mean(moved)) if len(moved) else 0.0,
            "descriptor_shift_max": float(np.max(moved)) if len(moved) else 0.0,
            "fitness_shift_mean": float(np.mean(np.abs(fit - archive["fitnesses"][filled]))) if len(fit) else 0.0,
        }
    return report


def archive_digest(run_dir: Path) -> str:
    """SHA-256 of ``run_dir/archive.npz``: which archive an evaluation measured."""
    return hashlib.sha256((run_dir / "archive.npz").read_bytes()).hexdigest()


def merge_reports(earlier: dict[str, Any] | None, report: dict[str, Any]) -> dict[str, Any]:
    """``report`` with the other backends' entries (and videos) of ``earlier`` kept, if both measured the same archive.

    An ``earlier`` report of another archive (the run was resumed or extended since), or of none
    (written before the digest was recorded), is dropped whole: its numbers no longer describe
    ``archive.npz``.
    """
    if not earlier or earlier.get("archive_sha256") != report["archive_sha256"]:
        return report
    return {**earlier, **report}


EPILOG = """printed columns, one row per archive:
  archive     the run's own archive: QD-score and coverage as logged, each elite measured in
              the reset-free run from wherever the robot stood
  mjx/mujoco  the same elites re-executed from the reset pose on that backend and inserted into
              an empty archive of the same cells: the true QD-score and coverage
  QD-score    sum over filled cells of (fitness + pi), fitnesses lying in [-pi, 0]; as in metrics.csv
  coverage    filled cells / all cells, in percent
  desc shift  median / largest distance (m) between an elite's logged descriptor and its
              re-executed one: how much the reset-free start states moved the behaviours
evaluation.json holds these numbers (and valid counts, mean shifts) per backend, plus the archive's
SHA-256; --video N names its videos (mp4 where ffmpeg is found, else GIF)."""


def render_elites(run_dir: Path, count: int) -> list[str]:
    """Videos of the ``count`` fittest elites, each executed from the reset pose (MuJoCo C) over a
    checker floor: mp4 where an ffmpeg is found, else GIF (:func:`~rfqd_jax.render.video_suffix`)."""
    from rfqd_jax import arenas
    from rfqd_jax.render import render_behaviour, video_suffix
    from rfqd_jax.world.mujoco_world import MujocoWorld
    from rfqd_jax.world.scene import build_scene

    config = load_config(run_dir / "config.yaml")
    archive = np.load(run_dir / "archive.npz")
    order = np.argsort(-np.where(np.isfinite(archive["fitnesses"]), archive["fitnesses"], -np.inf))
    chosen = [int(i) for i in order[:count] if np.isfinite(archive["fitnesses"][i])]
    arena = arenas.build_arena(config.arena, config.seed)
    scene = build_scene(config.world, config.arena, arenas.columns(arena), visual=True)
    world = MujocoWorld(scene, config.world, config.controller)
    out = run_dir / "videos"
    out.mkdir(exist_ok=True)
    suffix = video_suffix()
    paths = []
    for cell in chosen:
        world.reset()
        path = out / f"cell{cell}{suffix}"
        render_behaviour(world, archive["genotypes"][cell], path)
        paths.append(str(path))
    return paths


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m rfqd_jax.evaluate", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=EPILOG,
    )
    parser.add_argument("run_dir", type=Path, help="a run's directory holding archive.npz and config.yaml")
    parser.add_argument(
        "--backend", choices=["mjx", "mujoco", "both"], default="mjx",
        help="simulator(s) re-executing the elites: mjx (batched, default), mujoco (the C library, one by one), both",
    )
    parser.add_argument("--batch", type=int, default=256, help="MJX robots per batch")
    parser.add_argument("--video", type=int, default=0, metavar="N", help="render the N fittest elites to RUN_DIR/videos/ (mp4 where ffmpeg is found, else GIF)")
    args = parser.parse_args(argv)
    if not (args.run_dir / "archive.npz").exists() or not (args.run_dir / "config.yaml").exists():
        print(f"error: {args.run_dir} holds no finished run (archive.npz and config.yaml)", file=sys.stderr)
        return EXIT_ERROR
    backends = ["mjx", "mujoco"] if args.backend == "both" else [args.backend]
    try:
        report = evaluate_run(args.run_dir, backends, args.batch)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return EXIT_ERROR
    if args.video:
        report["videos"] = render_elites(args.run_dir, args.video)
        kind = "mp4" if all(v.endswith(".mp4") for v in report["videos"]) else "GIF (no ffmpeg found for mp4)"
        print(f"videos: {len(report['videos'])} {kind}")
    path = args.run_dir / "evaluation.json"
    try:
        earlier = json.loads(path.read_text()) if path.exists() else None
    except ValueError:
        earlier = None  # a damaged file is rewritten
    path.write_text(json.dumps(merge_reports(earlier, report), indent=2))
    print(f"{'':<10} {'QD-score':>10} {'coverage':>9} {'desc shift (median/max, m)':>28}")
    print(f"{'archive':<10} {report['archive']['qd_score']:>10.1f} {100 * report['archive']['coverage']:>8.2f}%")
    for backend in backends:
        r = report[backend]
        print(
            f"{backend:<10} {r['qd_score']:>10.1f} {100 * r['coverage']:>8.2f}% "
            f"{r['descriptor_shift_median']:>13.3f} / {r['descriptor_shift_max']:.3f}"
        )
    print(f"wrote {path}")
    for video in report.get("videos", []):
        print(f"wrote {video}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
