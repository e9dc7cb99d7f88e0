"""``python -m rfqd_jax.train [--config FILE] [KEY=VALUE ...]``: run RF-QD or a baseline.

Without ``--config`` the packaged quickstart config (a short RF-QD run on the CPU) is used.
The run directory (``loop.run_dir`` or ``--run-dir``) receives ``config.yaml``,
``metrics.csv`` (one row per real evaluation), ``tensorboard/``, ``archive.npz`` and the
plots ``archive.png``, ``trajectory.png`` and ``curves.png``. An invalid config prints one
line naming the key and what is allowed, and exits with status 2.
"""

from __future__ import annotations

import argparse
import os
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
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs only)")
    parser.add_argument("overrides", nargs="*", help="KEY=VALUE settings, e.g. loop.budget=200 arena.kind=room")
    return parser.parse_args(argv)


def resolve_config(args: argparse.Namespace) -> Config:
    """The validated config of the command line."""
    overrides = list(args.overrides)
    if args.run_dir is not None:
        overrides.append(f"loop.run_dir={args.run_dir}")
    return load_config(args.config or default_config_path(), overrides)


def run(config: Config, progress: bool = True) -> Path:
    """Execute the whole run of ``config``; returns its run directory."""
    from tqdm import tqdm

    from rfqd_jax import plots
    from rfqd_jax.algorithms.loop import Runner
    from rfqd_jax.run_log import MetricsLog, save_archive, write_config

    run_dir = Path(config.loop.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_config(config, run_dir)
    runner = Runner(config)
    rows: list[dict] = []
    log: MetricsLog | None = None
    bar = tqdm(total=config.loop.budget, unit="eval", disable=not progress, dynamic_ncols=True)
    try:
        while not runner.done:
            row = runner.step()
            if log is None:
                log = MetricsLog(run_dir, list(row))
            log.append(row)
            rows.append(row)
            bar.update(1)
            if row["evaluation"] % config.loop.log_every == 0 or runner.done:
                bar.set_postfix(
                    cov=f"{100 * row['coverage']:.1f}%", qd=f"{row['qd_score']:.0f}",
                    out=row["steps_outside"], resets=row["resets"], rec=row["recovery_steps"],
                )
    finally:
        bar.close()
        if log is not None:
            log.close()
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
    run_dir = run(config, progress=not args.no_progress and sys.stderr.isatty() or os.environ.get("RFQD_PROGRESS") == "1")
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
