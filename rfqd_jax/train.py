"""``python -m rfqd_jax.train [--config FILE] [KEY=VALUE ...]``: run RF-QD or a baseline.

Without ``--config`` the packaged quickstart config (a short RF-QD run on the CPU) is used.
The run directory (``loop.run_dir`` or ``--run-dir``) receives ``config.yaml``,
``metrics.csv`` (one row per real evaluation), ``tensorboard/``, ``checkpoints/`` (every
``loop.checkpoint_every`` evaluations and on SIGINT/SIGTERM, last ``loop.keep_checkpoints``
kept), ``archive.npz`` and the plots ``archive.png``, ``trajectory.png`` and ``curves.png``.
``--resume RUN_DIR`` continues a run from its newest intact checkpoint, exactly as the
uninterrupted run would have gone on. An invalid config prints one line naming the key and
what is allowed, and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from importlib import resources
from pathlib import Path

from rfqd_jax.config import Config, ConfigError, load_config

EXIT_CONFIG_ERROR = 2


def default_config_path() -> str:
    """The packaged quickstart config."""
    return str(resources.files("rfqd_jax") / "configs" / "default.yaml")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="python -m rfqd_jax.train", description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=None, help="YAML config (default: the packaged quickstart)")
    parser.add_argument("--run-dir", default=None, help="overrides loop.run_dir")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    parser.add_argument("--allow-config-change", action="store_true", help="resume even if the config differs")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    parser.add_argument("overrides", nargs="*", help="KEY=VALUE settings, e.g. loop.budget=200 arena.kind=room")
    return parser.parse_args(argv)


def resolve_config(args: argparse.Namespace) -> Config:
    """The validated config of the command line (a resumed run's own config.yaml by default)."""
    overrides = list(args.overrides)
    if args.resume is not None:
        overrides.append(f"loop.run_dir={args.resume}")
        return load_config(args.config or Path(args.resume) / "config.yaml", overrides)
    if args.run_dir is not None:
        overrides.append(f"loop.run_dir={args.run_dir}")
    return load_config(args.config or default_config_path(), overrides)


class _StopRequest:
    """Turns SIGINT/SIGTERM into a flag the loop checks between evaluations."""

    def __init__(self) -> None:
        self.requested = False
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, self._handle)

    def _handle(self, signum: int, frame: object) -> None:
        self.requested = True


def run(config: Config, progress: bool = True, resume: bool = False, allow_config_change: bool = False) -> Path:
    """Execute (or continue) the run of ``config``; returns its run directory."""
    from tqdm import tqdm

    from rfqd_jax import plots
    from rfqd_jax.algorithms.loop import Runner
    from rfqd_jax.checkpoint import CheckpointError, RunCheckpoints
    from rfqd_jax.run_log import MetricsLog, read_metrics, save_archive, truncate_metrics, write_config

    run_dir = Path(config.loop.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    runner = Runner(config)
    checkpoints = RunCheckpoints(run_dir, config.loop.keep_checkpoints)
    rows: list[dict] = []
    if not resume and (checkpoints.steps() or (run_dir / "metrics.csv").exists()):
        raise CheckpointError(f"{run_dir} already holds a run: continue it with --resume {run_dir} or pick another --run-dir")
    if resume:
        restored = checkpoints.restore(runner, allow_config_change)
        truncate_metrics(run_dir, restored.evaluation)
        rows = read_metrics(run_dir) if (run_dir / "metrics.csv").exists() else []
        print(f"resuming {run_dir} at evaluation {restored.evaluation}")
    write_config(config, run_dir)
    log: MetricsLog | None = MetricsLog(run_dir, list(rows[0])) if rows else None
    stop = _StopRequest()
    bar = tqdm(total=config.loop.budget, initial=runner.counters.evaluations, unit="eval", disable=not progress, dynamic_ncols=True)
    try:
        while not runner.done and not stop.requested:
            row = runner.step()
            if log is None:
                log = MetricsLog(run_dir, list(row))
            log.append(row)
            rows.append(row)
            bar.update(1)
            if row["evaluation"] % config.loop.checkpoint_every == 0:
                checkpoints.save(runner)
            if row["evaluation"] % config.loop.log_every == 0 or runner.done:
                bar.set_postfix(
                    cov=f"{100 * row['coverage']:.1f}%", qd=f"{row['qd_score']:.0f}",
                    out=row["steps_outside"], resets=row["resets"], rec=row["recovery_steps"],
                )
    finally:
        bar.close()
        if log is not None:
            log.close()
    if runner.counters.evaluations not in checkpoints.steps():
        checkpoints.save(runner)
    if stop.requested:
        print(f"stopped at evaluation {runner.counters.evaluations}; continue with --resume {run_dir}")
    save_archive(runner.arrays.real, run_dir / "archive.npz")
    plots.archive_heatmap(runner.arrays.real, run_dir / "archive.png", title=config.loop.algorithm)
    plots.trajectory(rows, runner.arena, run_dir / "trajectory.png", title=f"{config.loop.algorithm}, {config.arena.kind}")
    plots.curves(rows, run_dir / "curves.png")
    return run_dir


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    args = parse_args(argv)
    try:
        config = resolve_config(args)
        from rfqd_jax.world.timing import BehaviourTiming

        BehaviourTiming.from_config(config.world)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    from rfqd_jax.checkpoint import CheckpointError

    progress = not args.no_progress and (sys.stderr.isatty() or os.environ.get("RFQD_PROGRESS") == "1")
    try:
        run_dir = run(config, progress, resume=args.resume is not None, allow_config_change=args.allow_config_change)
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
