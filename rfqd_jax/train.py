"""``python -m rfqd_jax.train [--config FILE] [KEY=VALUE ...]``: run RF-QD or a baseline.

Without ``--config`` the packaged quickstart config (a short RF-QD run on the CPU) is used.
The run directory (``loop.run_dir`` or ``--run-dir``) receives ``config.yaml``,
``metrics.csv`` (one row per real evaluation), ``tensorboard/`` (the archive and safety
numbers per evaluation, the imagination's refills, imagined generations and candidates passing
the safety constraint, and the model's training and hold-out losses at every retraining),
``checkpoints/`` (at evaluation 0, every ``loop.checkpoint_every`` evaluations and on
SIGINT/SIGTERM, last ``loop.keep_checkpoints`` kept), ``archive.npz`` and the plots
``archive.png``, ``trajectory.png`` and ``curves.png``. ``--resume RUN_DIR`` continues a run from
its newest intact checkpoint, exactly as the uninterrupted run would have gone on; ``--resume
RUN_DIR loop.budget=N`` extends a finished run to N evaluations (the ``loop`` bookkeeping keys
may change on resume, any other setting needs ``--allow-config-change``, and one that resizes the
run state is refused even with it); ``--resume`` of a finished run says so and exits 0. A new run
into a directory that holds one is refused before anything is built. An invalid config prints
one line naming the key and what is allowed (the closest key for an unknown one), and exits
with status 2. ``--print-config`` prints the resolved config (schema defaults, ``--config``,
overrides) as YAML and exits; ``--help`` lists every config section and key.

Console: with stderr a terminal a progress bar; otherwise (or with ``--no-progress``) one line
every ``loop.log_every`` evaluations (evaluation/budget, QD-score, coverage, resets, steps
outside, evaluations/s, ETA) on stderr. Every run ends with a summary on stdout (budget reached
or stopped, QD-score, coverage, resets, steps outside, recovery steps, wall time, where the
files are). Exit status: 0 done, 2 a config or run-directory error, 130 stopped by SIGINT
(Ctrl-C), 143 stopped by SIGTERM; a stopped run has checkpointed and written its results.

``--seeds SPEC`` (e.g. ``0-9`` or ``0,3,7``) runs those seeds in one process (one
:class:`~rfqd_jax.algorithms.runner.Runner` steps all of them together): seed ``s`` writes the
files of a run of ``seed=s`` alone to ``RUN_DIR/seed<s>/``; ``RUN_DIR`` holds the
shared ``config.yaml``, ``seeds.yaml`` and one ``checkpoints/`` for all seeds.
``--resume RUN_DIR`` continues such a run too (its seeds are read from ``seeds.yaml``).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
from collections import Counter
from importlib import resources
from pathlib import Path

import yaml

from rfqd_jax.config import Config, ConfigError, load_config
from rfqd_jax.run import StopRequest, finished_message, refuse_existing_run, run

EXIT_CONFIG_ERROR = 2
EXIT_WRITE_ERROR = 74
"""A run's file could not be written (disk full, permission denied): ``sysexits.h``'s EX_IOERR."""
MAX_SEED = 2**31 - 1
MAX_BATCH = 1024
"""The most seeds one ``--seeds`` batch may hold (a guard against typos such as ``0-100000``)."""


def default_config_path() -> str:
    """The packaged quickstart config."""
    return str(resources.files("rfqd_jax") / "configs" / "default.yaml")


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m rfqd_jax.train", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=_help_epilog(),
    )
    parser.add_argument("--config", default=None, help="YAML config (default: the packaged quickstart)")
    parser.add_argument("--run-dir", default=None, help="overrides loop.run_dir")
    parser.add_argument("--resume", default=None, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    parser.add_argument("--allow-config-change", action="store_true", help="resume even if the config differs")
    parser.add_argument(
        "--no-progress", action="store_true",
        help="no progress bar: a line every loop.log_every evaluations instead (also when stderr is not a terminal)",
    )
    parser.add_argument(
        "--print-config", action="store_true",
        help="print the resolved config (defaults, --config, overrides; a resumed run's own) as YAML and exit",
    )
    parser.add_argument(
        "--seeds", default=None, metavar="SPEC",
        help="batched replications: run these seeds in one process, e.g. 0-9 or 0,3,7 (comma-separated "
        "seeds and FIRST-LAST ranges); seed s writes RUN_DIR/seed<s>/; the config's seed is ignored",
    )
    parser.add_argument("overrides", nargs="*", help="KEY=VALUE settings, e.g. loop.budget=200 arena.kind=room")
    return parser.parse_intermixed_args(argv)  # KEY=VALUE settings before and after the flags


def _help_epilog() -> str:
    """``--help``'s list of config sections and keys (with the schema's defaults), and the exit statuses."""
    import textwrap

    from rfqd_jax.config_help import describe_schema

    head = (
        "config keys, set with KEY=VALUE (e.g. loop.budget=2000); the schema's defaults are shown (the "
        "packaged quickstart sets some others), --print-config shows the values a run would use:"
    )
    status = (
        "exit status: 0 the run reached its budget (or was already finished), 2 a config or run-directory "
        "error, 130 stopped by SIGINT (Ctrl-C), 143 stopped by SIGTERM; a stopped run has checkpointed "
        "(--resume RUN_DIR continues it)"
    )
    return f"{textwrap.fill(head, 100)}\n{describe_schema()}\n\n{textwrap.fill(status, 100)}"


def parse_seeds(spec: str) -> list[int]:
    """The seeds of a ``--seeds`` SPEC, in the order given.

    Raises:
        ValueError: not comma-separated seeds and FIRST-LAST ranges of at most :data:`MAX_BATCH`
            distinct seeds in [0, :data:`MAX_SEED`].
    """
    seeds: list[int] = []
    for piece in spec.split(","):
        first, sep, last = piece.strip().partition("-")
        try:
            lo, hi = int(first), int(last if sep else first)
        except ValueError:
            raise ValueError(f"--seeds: {piece.strip()!r} is not a seed or a FIRST-LAST range (e.g. 0-9 or 0,3,7)") from None
        if not 0 <= lo <= hi <= MAX_SEED:
            raise ValueError(f"--seeds: {piece.strip()!r} is out of range; seeds are in [0, {MAX_SEED}], FIRST <= LAST")
        if len(seeds) + hi - lo + 1 > MAX_BATCH:
            raise ValueError(f"--seeds: more than {MAX_BATCH} seeds in one batch")
        seeds.extend(range(lo, hi + 1))
    repeated = sorted(s for s, n in Counter(seeds).items() if n > 1)
    if repeated:
        raise ValueError(f"--seeds: seed {repeated[0]} is given twice")
    return seeds


def batch_seeds(args: argparse.Namespace) -> list[int] | None:
    """The seeds of a batched run (``--seeds``, or those of the run to resume); None for one seed.

    Raises:
        ValueError: a bad ``--seeds``, or one that contradicts the run to resume.
    """
    from rfqd_jax.run_log import read_seeds

    seeds = parse_seeds(args.seeds) if args.seeds is not None else None
    if args.resume is None:
        return seeds
    stored = read_seeds(Path(args.resume))
    if stored is None and seeds is not None:
        raise ValueError(f"--seeds: {args.resume} does not hold batched replications; resume it without --seeds")
    if stored is not None and seeds not in (None, stored):
        raise ValueError(f"--seeds: {args.resume} holds seeds {stored}; resume it without --seeds")
    return stored


def resolve_config(args: argparse.Namespace) -> Config:
    """The validated config of the command line (a resumed run's own config.yaml by default)."""
    overrides = list(args.overrides)
    if args.resume is not None:
        overrides.append(f"loop.run_dir={args.resume}")
        return load_config(args.config or saved_config_path(Path(args.resume)), overrides)
    if args.run_dir is not None:
        overrides.append(f"loop.run_dir={args.run_dir}")
    return load_config(args.config or default_config_path(), overrides)


def saved_config_path(run_dir: Path) -> Path:
    """The ``config.yaml`` of the run in ``run_dir`` (what ``--resume`` continues).

    Raises:
        ConfigError: ``run_dir`` is not a directory, or holds no ``config.yaml`` (a run writes
            it before anything else, so the run never began: the message says how to start it).
    """
    if not run_dir.is_dir():
        raise ConfigError(f"--resume {run_dir}: " + ("not a directory" if run_dir.exists() else "no such run directory"))
    path = run_dir / "config.yaml"
    if not path.exists():
        raise ConfigError(
            f"--resume {run_dir}: it holds no config.yaml (not a run, or one stopped before it began); "
            f"start it with --run-dir {run_dir} and its settings"
        )
    redo = "restore it, or resume with --config FILE holding the run's settings"
    try:
        text = path.read_bytes()
    except OSError as err:
        raise ConfigError(f"{path}: cannot be read ({err.strerror})") from None
    if not text.strip():
        raise ConfigError(f"{path} is empty: the run's settings are lost; {redo}")
    try:
        data = yaml.safe_load(text.decode("utf-8"))
    except UnicodeDecodeError:
        reason: str | None = "not UTF-8 text"
    except yaml.YAMLError:
        reason = "not valid YAML"
    else:
        reason = None if isinstance(data, dict) else "not a mapping of sections"
    if reason is not None:
        raise ConfigError(f"{path} is damaged ({reason}); {redo}")
    return path


def check_run_dir(config: Config) -> None:
    """Raise :class:`ConfigError` if ``config.loop.run_dir`` exists and is not a directory."""
    run_dir = Path(config.loop.run_dir)
    if run_dir.exists() and not run_dir.is_dir():
        raise ConfigError(f"loop.run_dir: {run_dir} is a file, not a directory; pick another --run-dir")


EXIT_SIGNAL = 128
"""A run stopped by a signal exits with this plus the signal's number (130 for SIGINT, 143 for SIGTERM)."""


def write_failure(err: OSError, run_dir: Path) -> str:
    """One line for a run stopped by a failed write: what failed, what is intact, how to go on."""
    from rfqd_jax.atomic import describe_write_failure
    from rfqd_jax.checkpoint import committed_steps

    steps = committed_steps(run_dir)
    kept = f"checkpoint {steps[-1]} and those before it are intact" if steps else "no checkpoint had been committed"
    how = f"--resume {run_dir}" if (run_dir / "config.yaml").is_file() else "the same command"
    return f"{describe_write_failure(err, run_dir)}; nothing committed is lost ({kept}); free space or fix the permissions, then continue with {how}"


def main(argv: list[str] | None = None) -> int:
    """CLI entry point; returns the exit status."""
    args = parse_args(argv)
    try:
        return _main(args)
    except KeyboardInterrupt:  # Ctrl-C while the run was being set up, before its loop handles it
        print("interrupted before the run started: nothing to checkpoint", file=sys.stderr)
        return EXIT_SIGNAL + signal.SIGINT


def _main(args: argparse.Namespace) -> int:
    """:func:`main` after the arguments are parsed."""
    try:
        seeds = batch_seeds(args)
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    try:
        config = resolve_config(args)
        from rfqd_jax.world.timing import BehaviourTiming

        BehaviourTiming.from_config(config.world)
        check_run_dir(config)
    except ConfigError as err:
        print(f"config error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    if args.print_config:
        import yaml

        from rfqd_jax.config import config_to_dict

        print(yaml.safe_dump(config_to_dict(config), sort_keys=False), end="")
        return 0
    from rfqd_jax.checkpoint import CheckpointError
    from rfqd_jax.run_log import seed_dir

    run_dir = Path(config.loop.run_dir)
    resume, allow = args.resume is not None, args.allow_config_change
    if resume:
        finished = finished_message(run_dir, config.loop.budget, seeds)
        if finished is not None:
            print(finished)
            return 0
    else:
        try:
            refuse_existing_run(run_dir, [run_dir] if seeds is None else [seed_dir(run_dir, s) for s in seeds])
        except CheckpointError as err:
            print(f"error: {err}", file=sys.stderr)
            return EXIT_CONFIG_ERROR
    progress = not args.no_progress and (sys.stderr.isatty() or os.environ.get("RFQD_PROGRESS") == "1")
    stop = StopRequest()
    try:
        run_dir = run(config, seeds, progress, resume=resume, allow_config_change=allow, stop=stop)
    except ConfigError as err:  # settings only the runner can check (e.g. parallel.devices)
        print(f"config error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    except CheckpointError as err:
        print(f"error: {err}", file=sys.stderr)
        return EXIT_CONFIG_ERROR
    except OSError as err:  # disk full, no permission: checkpoints, logs, results alike
        print(f"error: {write_failure(err, Path(config.loop.run_dir))}", file=sys.stderr)
        return EXIT_WRITE_ERROR
    print(f"run directory: {run_dir}")
    return 0 if stop.signum is None else EXIT_SIGNAL + stop.signum


if __name__ == "__main__":
    sys.exit(main())
