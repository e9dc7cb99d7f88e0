"""A run directory from start to end: settings, checkpoints, the loop, metrics, results, summary.

:func:`run` is what ``python -m rfqd_jax.train`` executes (the CLI, :mod:`rfqd_jax.train`,
parses and checks the command line first); a script may call it with a :class:`~rfqd_jax.config.Config`.
"""

from __future__ import annotations

import signal
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

from rfqd_jax.config import Config, ConfigError

if TYPE_CHECKING:
    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.arenas import Arena
    from rfqd_jax.checkpoint import RunCheckpoints
    from rfqd_jax.progress import Progress
    from rfqd_jax.qd.repertoire import Repertoire


class StopRequest:
    """Inside its ``with`` block, SIGINT/SIGTERM set a flag the loop checks between evaluations.

    The handlers from before are put back on leaving it: a caller's Ctrl-C works again once the
    run has returned, and a pool worker that runs one job after another is not left with a handler
    that swallows the signal meant to stop it.
    """

    signum: int | None = None
    """The signal that asked the run to stop (None: none did)."""

    def __enter__(self) -> "StopRequest":
        self.requested = False
        self.signum = None
        self._previous = {sig: signal.signal(sig, self._handle) for sig in (signal.SIGINT, signal.SIGTERM)}
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: object) -> None:
        self.requested = True
        self.signum = signum

    @property
    def name(self) -> str | None:
        """The stopping signal's name (``SIGINT``), None if none stopped the run."""
        return None if self.signum is None else signal.Signals(self.signum).name


def refuse_existing_run(run_dir: Path, dirs: list[Path]) -> None:
    """Refuse a new run into ``run_dir`` (logging to ``dirs``) if it holds one: a checkpoint or a ``metrics.csv``.

    Cheap (it lists files), so the CLI calls it before the runner is built.

    Raises:
        CheckpointError: ``run_dir`` holds a run.
    """
    from rfqd_jax.checkpoint import CheckpointError, has_checkpoint

    if has_checkpoint(run_dir) or any((d / "metrics.csv").exists() for d in [run_dir, *dirs]):
        raise CheckpointError(f"{run_dir} already holds a run: continue it with --resume {run_dir} or pick another --run-dir")


def finished_message(run_dir: Path, budget: int, seeds: list[int] | None) -> str | None:
    """The line that says the run in ``run_dir`` has spent ``budget``; None if it has not.

    Finished: its newest checkpoint is at ``budget`` and its results (``archive.npz``, every
    seed's for batched replications) are written. Cheap (it lists files), for the CLI to answer
    ``--resume`` of a finished run before building anything.
    """
    from rfqd_jax.checkpoint import committed_steps
    from rfqd_jax.run_log import seed_dir

    steps = committed_steps(run_dir)
    dirs = [run_dir] if seeds is None else [seed_dir(run_dir, s) for s in seeds]
    if not steps or steps[-1] != budget or not all((d / "archive.npz").exists() for d in dirs):
        return None
    return (
        f"{run_dir} is finished: budget reached ({budget}/{budget} evaluations); "
        f"extend it with --resume {run_dir} loop.budget=N (N > {budget})"
    )


def _begin(
    runner: Runner,
    checkpoints: RunCheckpoints,
    run_dir: Path,
    dirs: list[Path],
    resume: bool,
    allow_config_change: bool,
    write_settings: Callable[[], None],
) -> list[list[dict[str, Any]]]:
    """Restore ``runner`` from the newest intact checkpoint in ``run_dir`` (``resume``) or checkpoint evaluation 0.

    ``write_settings`` writes the run's settings files (``config.yaml``, ...): before checkpoint
    0, so that a run killed at any moment can be resumed (a run resumed before its first
    checkpoint was committed starts from evaluation 0 with its saved config), and after a
    restore (a resume may change bookkeeping keys).

    Returns the metric rows each of ``dirs`` (``[run_dir]``, or one per seed) holds up to the
    restored evaluation.

    Raises:
        CheckpointError: a new run into a directory that holds one, or checkpoints none of
            which is intact.
    """
    from rfqd_jax.checkpoint import CheckpointError, NoIntactCheckpoint
    from rfqd_jax.run_log import read_metrics, truncate_metrics

    if not resume:
        refuse_existing_run(run_dir, dirs)
    elif not checkpoints.steps():
        print(f"{run_dir} holds no checkpoint yet (it was stopped while starting): starting it with its config.yaml")
        for d in dirs:
            truncate_metrics(d, 0)
    if not resume or not checkpoints.steps():
        write_settings()
        checkpoints.save(runner)  # evaluation 0: a run killed before its first periodic checkpoint can still be resumed
        return [[] for _ in dirs]
    try:
        restored = checkpoints.restore(runner, allow_config_change)
    except NoIntactCheckpoint as err:
        raise CheckpointError(
            f"{err}; to start the run over from its config.yaml, move {run_dir / 'checkpoints'} aside and --resume {run_dir} again"
        ) from None
    write_settings()
    rows = []
    for d in dirs:
        truncate_metrics(d, restored.evaluation)
        rows.append(read_metrics(d) if (d / "metrics.csv").exists() else [])
    seeds = f" ({len(dirs)} seeds)" if len(dirs) > 1 else ""
    print(f"resuming {run_dir} at evaluation {restored.evaluation}{seeds}")
    return rows


def _execute(
    runner: Runner,
    checkpoints: RunCheckpoints,
    run_dir: Path,
    dirs: list[Path],
    rows: list[list[dict[str, Any]]],
    progress: bool,
    stop: StopRequest,
) -> Progress:
    """Step ``runner`` until its budget is spent or ``stop`` is requested, then checkpoint where it stopped.

    Each step's log rows (one per seed, in the order of ``dirs``) are appended to that directory's ``metrics.csv`` and TensorBoard log (with the model's losses
    at a retraining) and to its list in ``rows``. A checkpoint is saved every
    ``loop.checkpoint_every`` evaluations. ``progress``: a bar, else a line every
    ``loop.log_every`` evaluations. Returns the :class:`~rfqd_jax.progress.Progress` that timed it.
    """
    from rfqd_jax.progress import Progress
    from rfqd_jax.run_log import MetricsLog

    loop = runner.config.loop
    logs: list[MetricsLog] = []  # opened at the first rows: their columns are the rows'
    watch = Progress(loop.budget, runner.evaluation, loop.log_every, bar=progress)
    if rows[0]:
        watch.last_rows = [r[-1] for r in rows]
    try:
        while not runner.done and not stop.requested:
            step_rows = [{k: v for k, v in row.items() if k != "seed"} for row in runner.step()]
            logs = logs or [MetricsLog(d, list(step_rows[0])) for d in dirs]
            reports = runner.last_train_reports
            for log, dir_rows, row, report in zip(logs, rows, step_rows, reports):
                retrained = row["retrains"] > (dir_rows[-1]["retrains"] if dir_rows else 0)
                log.append(row, report if retrained else None)
                dir_rows.append(row)
            if runner.evaluation % loop.checkpoint_every == 0:
                checkpoints.save(runner)
            watch.update(runner.evaluation, step_rows)
    finally:
        watch.close()
        for log in logs:
            log.close()
    if runner.evaluation not in checkpoints.steps():
        checkpoints.save(runner)
    return watch


def _summarise(watch: Progress, evaluation: int, run_dir: Path, seeds: list[int] | None, stop: StopRequest) -> None:
    """Print the end-of-run summary (:func:`~rfqd_jax.progress.summary_lines`) to stdout."""
    from rfqd_jax.progress import summary_lines

    lines = summary_lines(evaluation, watch.budget, watch.last_rows, watch.seconds(), run_dir, seeds, stop.name)
    print("\n".join(lines), flush=True)


def _write_results(config: Config, run_dir: Path, real: Repertoire, arena: Arena, rows: list[dict[str, Any]]) -> None:
    """A finished (or stopped) run's ``archive.npz`` and plots."""
    from rfqd_jax import plots
    from rfqd_jax.run_log import save_archive

    save_archive(real, run_dir / "archive.npz")
    plots.archive_heatmap(real, run_dir / "archive.png", title=config.loop.algorithm)
    plots.trajectory(rows, arena, run_dir / "trajectory.png", title=f"{config.loop.algorithm}, {config.arena.kind}")
    plots.curves(rows, run_dir / "curves.png")


def run(
    config: Config, seeds: list[int] | None = None, progress: bool = True, resume: bool = False,
    allow_config_change: bool = False, stop: StopRequest | None = None,
) -> Path:
    """Execute (or continue) the run of ``config``, or its ``seeds`` in one process; returns the run directory.

    Without ``seeds`` one run of ``config.seed`` writes its files into the run directory. With
    ``seeds`` (S >= 1), seed ``s`` writes the files of a run of ``seed=s`` into ``RUN_DIR/seed<s>/``,
    and the run directory holds the shared ``config.yaml``, ``seeds.yaml`` and the checkpoints of
    all seeds. ``progress``: a progress bar, else a line every ``loop.log_every`` evaluations
    (stderr); a summary goes to stdout at the end either way. ``stop``: the request whose
    ``signum`` tells the caller which signal, if any, stopped the run.

    Raises:
        ConfigError: ``parallel.distributed`` with ``seeds`` (one process writes all seeds' files),
            or a ``parallel.devices`` that does not fit the seeds or the machine.
        CheckpointError: the run directory holds another run, or no intact checkpoint to resume.
    """
    from rfqd_jax.algorithms.runner import Runner
    from rfqd_jax.checkpoint import RunCheckpoints
    from rfqd_jax.run_log import seed_dir, write_config, write_seeds
    from rfqd_jax.seed_axis import take_seed

    if seeds is not None and config.parallel.distributed:
        raise ConfigError(
            "parallel.distributed: train --seeds writes every seed's files and checkpoints from one process; "
            "on several hosts start one train --seeds per host with its own seeds (replications need no "
            "communication) or drive rfqd_jax.algorithms.runner.Runner from a script (README); allowed: false"
        )
    run_dir = Path(config.loop.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    dirs = [run_dir] if seeds is None else [seed_dir(run_dir, s) for s in seeds]
    runner = Runner(config, seeds)
    checkpoints = RunCheckpoints(run_dir, config.loop.keep_checkpoints)

    def write_settings() -> None:  # seeds.yaml first: a run dir with a config.yaml and none would resume as one seed
        if seeds is None:
            write_config(config, run_dir)
            return
        write_seeds(run_dir, seeds)
        write_config(config, run_dir)
        for s, d in zip(seeds, dirs):
            d.mkdir(exist_ok=True)
            write_config(seed_config(config, run_dir, s), d)

    rows = _begin(runner, checkpoints, run_dir, dirs, resume, allow_config_change, write_settings)
    with stop or StopRequest() as stop:  # a signal during the results' writing waits for it too
        watch = _execute(runner, checkpoints, run_dir, dirs, rows, progress, stop)
        for i, (s, d) in enumerate(zip(runner.seeds, dirs)):
            real, arena = take_seed(runner.state.real, i), take_seed(runner.arena, i)
            _write_results(config if seeds is None else seed_config(config, run_dir, s), d, real, arena, rows[i])
    _summarise(watch, runner.evaluation, run_dir, seeds, stop)
    return run_dir


def seed_config(config: Config, run_dir: Path, seed: int) -> Config:
    """The config a run of seed ``seed`` alone into its ``seed_dir`` of ``run_dir`` would have."""
    from rfqd_jax.run_log import seed_dir

    return replace(config, seed=seed, loop=replace(config.loop, run_dir=str(seed_dir(run_dir, seed))))
