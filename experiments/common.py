"""Shared by the experiment scripts: run a grid of (variant, seed) configs, read their metrics."""

from __future__ import annotations

import argparse
import concurrent.futures as futures
import contextlib
import functools
import multiprocessing
import multiprocessing.synchronize
import os
import signal
import sys
import warnings
from collections.abc import Callable, Collection, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

# --jobs N processes share one GPU: each takes memory as it needs it instead of 75% up front
os.environ.setdefault("XLA_PYTHON_CLIENT_PREALLOCATE", "false")

RESULTS = Path(__file__).resolve().parent / "results"
CONFIGS = Path(__file__).resolve().parent / "configs"


def arguments(
    description: str, default_budget: int, extra: Callable[[argparse.ArgumentParser], None] | None = None
) -> argparse.Namespace:
    """Common flags: budget, seeds, parallel jobs, batching, where the runs go, overrides for all runs;
    ``extra`` adds a script's own flags."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--budget", type=int, default=default_budget, help="real evaluations per run")
    parser.add_argument("--seeds", type=int, default=10, help="replications (seeds 0..N-1)")
    parser.add_argument("--jobs", type=int, default=1, help="runs in parallel processes")
    parser.add_argument(
        "--one-process-per-seed", dest="batched", action="store_false",
        help="run each seed in a process of its own (default: each variant's seeds in one process, as "
        "train --seeds; the run files are laid out per seed either way)",
    )
    parser.add_argument("--runs", type=Path, default=Path("runs/experiments"), help="parent of the run directories")
    parser.add_argument("--tag", default="", help="suffix of the result files (e.g. a reduced budget)")
    parser.add_argument(
        "--run-only", type=lambda names: names.split(","), metavar="VARIANT[,VARIANT...]",
        help="run only these variants and write no tables (a sweep split over machines: the tables come "
        "from a later call without it, once every variant's runs are in --runs)",
    )
    parser.add_argument(
        "--by-variant", action="store_true",
        help="queue the runs variant by variant (every seed of one, then the next; with --run-only in its "
        "order) instead of seed by seed: a sweep stopped early has whole variants finished",
    )
    parser.add_argument("--results", type=Path, default=RESULTS, help="where tables and figures go")
    parser.add_argument("overrides", nargs="*", help="KEY=VALUE applied to every run (e.g. a smaller model on a CPU)")
    if extra is not None:
        extra(parser)
    return parser.parse_args()


def add_subset(parser: argparse.ArgumentParser, flag: str, allowed: Collection[str], what: str) -> None:
    """``flag NAME[,NAME...]``: only these of a script's ``allowed`` names (default all), e.g.
    ``--priorities``, in the order given, each once; an unknown one exits 2 naming the allowed ones."""

    def chosen(names: str) -> list[str]:
        picked = list(dict.fromkeys(names.split(",")))  # a name given twice is one row, one legend entry
        unknown = [n for n in picked if n not in allowed]
        if unknown:
            raise argparse.ArgumentTypeError(f"no such {what} {', '.join(unknown)}; allowed: {', '.join(allowed)}")
        return picked

    parser.add_argument(
        flag, type=chosen, default=list(allowed), metavar="NAME[,NAME...]",
        help=f"only these {what}s (a part of the runs and of the figure); default all: {','.join(allowed)}",
    )


def logged(run_dir: Path) -> int:
    """The last evaluation in the run's log (0 for none)."""
    from rfqd_jax.run_log import read_metrics

    rows = read_metrics(run_dir) if (run_dir / "metrics.csv").exists() else []
    return rows[-1]["evaluation"] if rows else 0


def finished(run_dir: Path, budget: int) -> bool:
    """Whether the run in ``run_dir`` has logged all ``budget`` evaluations (a stopped run has not)."""
    return (run_dir / "archive.npz").exists() and logged(run_dir) >= budget


def _run_one(config_path: str, overrides: list[str], run_dir: str) -> str:
    from rfqd_jax.checkpoint import has_checkpoint
    from rfqd_jax.config import load_config
    from rfqd_jax.train import run

    config = load_config(config_path, overrides + [f"loop.run_dir={run_dir}"])
    run(config, progress=False, resume=has_checkpoint(Path(run_dir)))
    return run_dir


def _run_batch(config_path: str, overrides: list[str], variant_dir: str, seeds: list[int]) -> str:
    """The seeds of one variant in one process, into ``variant_dir`` (resumed if started)."""
    from rfqd_jax.checkpoint import has_checkpoint
    from rfqd_jax.config import load_config
    from rfqd_jax.train import run

    config = load_config(config_path, overrides + [f"loop.run_dir={variant_dir}"])
    run(config, seeds, progress=False, resume=has_checkpoint(Path(variant_dir)))
    return variant_dir


def _batch_seeds(variant_dir: Path, seeds: list[int], batched: bool, done: set[int]) -> list[int]:
    """The seeds of ``variant_dir`` to run as one batch; the other unfinished ones run one by one.

    A batch started earlier is continued with its own seeds (whatever ``batched`` says); with
    ``batched`` a new batch takes the unfinished seeds (not in ``done``) that have no single-seed
    run started.
    """
    from rfqd_jax.checkpoint import has_checkpoint
    from rfqd_jax.run_log import read_seeds, seed_dir

    earlier = read_seeds(variant_dir)
    if earlier is not None:
        return earlier if not all(s in done for s in earlier) else []
    if not batched:
        return []
    return [s for s in seeds if s not in done and not has_checkpoint(seed_dir(variant_dir, s))]


_STOPPED: multiprocessing.synchronize.Event | None = None  # in a pool worker: set once the script is stopping


def _note_stop_event(stopped: multiprocessing.synchronize.Event) -> None:
    """Pool worker initializer: keep the pool's stop event for :func:`_unless_stopped`."""
    global _STOPPED
    _STOPPED = stopped


def _unless_stopped(job: Callable[..., str], *args: Any) -> str | None:
    """``job(*args)`` in a pool worker, or nothing once the script is stopping: a job the pool had
    already queued for a worker (cancelling reaches only the ones it had not) starts no run."""
    return None if _STOPPED is not None and _STOPPED.is_set() else job(*args)


@contextlib.contextmanager
def _worker_pool(jobs: int) -> Iterator[Callable[..., futures.Future]]:
    """``submit(job, *args)`` onto ``jobs`` spawned processes that stop with this one: a SIGTERM or
    Ctrl-C to the script ends its runs too instead of leaving them writing run directories. A run
    under way takes the signal as ``train`` does (checkpoint after the evaluation in hand, then
    stop), no queued run starts, and the script exits once they have.
    """

    def terminated(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminated)
    context = multiprocessing.get_context("spawn")
    stopped = context.Event()
    pool = futures.ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_note_stop_event, initargs=(stopped,))
    try:
        yield functools.partial(pool.submit, _unless_stopped)
    except (KeyboardInterrupt, SystemExit):
        stopped.set()
        pool.shutdown(wait=False, cancel_futures=True)
        for worker in multiprocessing.active_children():
            worker.terminate()
        raise
    else:
        pool.shutdown(wait=True)
    finally:
        signal.signal(signal.SIGTERM, previous)


def run_grid(config: Path, variants: dict[str, list[str]], args: argparse.Namespace) -> dict[str, list[Path]]:
    """Run every variant x seed; returns the run directories per variant (seed order), with
    ``--results`` made ready for the tables.

    With ``--run-only`` it runs those variants' seeds and exits (status 0) before any table.

    Seed ``s`` of a variant runs in ``RUNS/CONFIG{tag}/VARIANT/seed<s>/``, in one process with the
    variant's other seeds or, with ``--one-process-per-seed``, alone (the same files either way).
    The pool takes the runs seed by seed (seed 0 of every variant, then seed 1, ...): with a
    cold compilation cache its workers then compile different variants' programs at once, not
    the same ones twice, and a sweep stopped early has run about as many seeds of each variant;
    ``--by-variant`` takes them variant by variant instead (the order of ``--run-only`` where given).
    """
    from rfqd_jax.run_log import read_seeds, seed_dir

    unknown = sorted(set(args.run_only or ()) - set(variants))
    if unknown:
        raise SystemExit(f"error: --run-only {' '.join(unknown)}: no such variant; allowed: {', '.join(variants)}")
    seeds = list(range(args.seeds))
    jobs: dict[tuple[str, tuple[int, ...]], tuple[Any, ...]] = {}
    dirs: dict[str, list[Path]] = {}
    for name, extra in variants.items():
        if args.run_only and name not in args.run_only:
            continue
        variant_dir = args.runs / f"{config.stem}{args.tag}" / name
        overrides = list(args.overrides) + extra + [f"loop.budget={args.budget}"]
        dirs[name] = [seed_dir(variant_dir, s) for s in seeds]
        done = {s for s in seeds if finished(seed_dir(variant_dir, s), args.budget)}
        batch = _batch_seeds(variant_dir, seeds, args.batched, done)
        if batch:
            jobs[(name, tuple(batch))] = (_run_batch, str(config), overrides, str(variant_dir), batch)
        # finished runs are reused, so an interrupted sweep can be continued
        alone = [s for s in seeds if s not in batch and s not in done]
        if args.batched and alone:
            why = "not in the batch begun earlier" if read_seeds(variant_dir) is not None else "single-seed runs begun earlier"
            print(f"{name}: seeds {alone} are {why} in {variant_dir}; running them one by one")
        for seed in alone:
            jobs[(name, (seed,))] = (_run_one, str(config), overrides + [f"seed={seed}"], str(seed_dir(variant_dir, seed)))
    from rfqd_jax.checkpoint import CheckpointError
    from rfqd_jax.config import ConfigError

    failed: list[str] = []
    with _worker_pool(args.jobs) as submit:
        rank = {name: i for i, name in enumerate(args.run_only or variants)}
        if getattr(args, "by_variant", False):
            queue = sorted(jobs, key=lambda job: (rank[job[0]], job[1][0]))
        else:
            queue = sorted(jobs, key=lambda job: job[1][0])  # a stable sort: variants in order within a seed
        submitted = {job: submit(*jobs[job]) for job in queue}
        for (name, job_seeds), fut in submitted.items():
            which = f"{name} seed{'s' if len(job_seeds) > 1 else ''} {', '.join(map(str, job_seeds))}"
            try:
                fut.result()
            except (CheckpointError, ConfigError) as err:  # the runs left are kept as they are
                failed.append(f"error: {which}: {err}")
                continue
            print(f"finished {which}")
    if failed:
        print("\n".join(failed), file=sys.stderr)
        print("(those run directories are kept as they are: pick another --runs or --tag to run them anew)", file=sys.stderr)
        raise SystemExit(2)
    if args.run_only:
        print(f"ran {', '.join(args.run_only)} only; the tables come from a call without --run-only")
        raise SystemExit(0)
    args.results.mkdir(parents=True, exist_ok=True)
    return dirs


def sweep_parser(
    description: str,
    budget_help: str = "read each run up to this evaluation",
    sweep_help: str = "a sweep's run directory (holds <variant>/seed<s>/)",
) -> argparse.ArgumentParser:
    """The arguments of a script that reads a finished sweep: the sweep, ``--budget``, ``--tag``, ``--results``."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("sweep", type=Path, help=sweep_help)
    parser.add_argument("--budget", type=int, required=True, help=budget_help)
    parser.add_argument("--tag", default="", help="suffix of the result files")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the tables go")
    return parser


def window_parser(description: str, near: str) -> argparse.ArgumentParser:
    """:func:`sweep_parser` over a window of evaluations: also ``--after`` and ``--margin`` (``near`` says what it measures)."""
    parser = sweep_parser(description, "the window's last evaluation")
    parser.add_argument("--after", type=int, default=0, help="the window starts after this evaluation")
    parser.add_argument("--margin", type=float, default=0.5, help=f"'near the boundary': {near} at most this far inside it (m)")
    return parser


def sweep_variants(sweep: Path) -> list[str]:
    """The variants of a sweep that have runs (``<sweep>/<variant>/seed<s>/metrics.csv``), sorted; exits if there are none."""
    variants = sorted({p.parent.parent.name for p in sweep.glob("*/seed*/metrics.csv")})
    if not variants:
        raise SystemExit(f"no runs under {sweep} (expected <variant>/seed<s>/metrics.csv)")
    return variants


def metrics(run_dir: Path, budget: int) -> list[dict[str, Any]]:
    """The metrics rows of one run up to evaluation ``budget``.

    A run reused from a sweep with a larger budget has gone further; its first ``budget`` rows
    are what a run of that budget logs (extending a run is exact), so the tables of a smaller
    budget read those, not the run's end.
    """
    from rfqd_jax.run_log import read_metrics

    return [row for row in read_metrics(run_dir) if row["evaluation"] <= budget]


def seed_of(run_dir: Path) -> int:
    """The seed of a ``seed<s>/`` run directory."""
    return int(run_dir.name[4:])


def seed_runs(variant_dir: Path) -> list[Path]:
    """The ``seed<s>/`` run directories of one variant, in order of seed (not its ``seeds.yaml``
    when the seeds ran in one process)."""
    return sorted((p for p in variant_dir.glob("seed*") if p.is_dir() and p.name[4:].isdigit()), key=seed_of)


def metrics_to_budget(run_dir: Path, budget: int) -> list[dict[str, Any]]:
    """:func:`metrics` of a run that has logged all ``budget`` evaluations; exits naming the run if it has fewer."""
    rows = metrics(run_dir, budget)
    if not rows or rows[-1]["evaluation"] < budget:
        raise SystemExit(f"{run_dir} has logged {rows[-1]['evaluation'] if rows else 0} of {budget} evaluations")
    return rows


def run_arena(run_dir: Path) -> Any:
    """The arena of a run, rebuilt from its config (same seed, same columns)."""
    from rfqd_jax import arenas
    from rfqd_jax.config import load_config

    config = load_config(run_dir / "config.yaml")
    return arenas.build_arena(config.arena, config.seed)


def finals(runs: Sequence[Path], keys: Sequence[str], budget: int) -> dict[str, np.ndarray]:
    """(S,) the value of each of ``keys`` in each run at evaluation ``budget``; each run's log read once."""
    last = [metrics(r, budget)[-1] for r in runs]
    return {k: np.array([row[k] for row in last], dtype=float) for k in keys}


def counter_rose(rows: Sequence[dict[str, Any]], key: str) -> np.ndarray:
    """(len(rows),) bool: the logged steps at which the cumulative count ``key`` rose (from 0 before the first row)."""
    return np.diff(np.array([0] + [row[key] for row in rows])) > 0


def fallback_steps(rows: Sequence[dict[str, Any]]) -> np.ndarray:
    """(len(rows),) bool: the logged steps that were fallback selections (the ``fallbacks`` count rose)."""
    return counter_rose(rows, "fallbacks")


def travel(row: dict[str, Any]) -> float:
    """How far the logged behaviour moved the robot (m), start to end in the plane."""
    return float(np.hypot(row["x"] - row["start_x"], row["y"] - row["start_y"]))


def began_near(prev: dict[str, Any] | None, margin: float) -> bool:
    """Whether a behaviour began within ``margin`` m of the boundary: where ``prev``, the one before it, ended, unless that was reset."""
    return prev is not None and not prev["reset"] and prev["end_distance"] <= margin


def exits_after_fallback(run_dir: Path, budget: int) -> int:
    """How many of the run's steps up to ``budget`` that ended outside the safe region were fallback selections."""
    rows = metrics(run_dir, budget)
    outside = np.array([row["end_distance"] <= 0.0 for row in rows])
    return int(np.sum(outside & fallback_steps(rows)))


def curve(runs: Sequence[Path], key: str, budget: int) -> tuple[np.ndarray, np.ndarray]:
    """Evaluations (T,) and values (S, T) of ``key`` over every run, up to evaluation ``budget``."""
    rows = [metrics(r, budget) for r in runs]
    length = min(len(r) for r in rows)
    ev = np.array([row["evaluation"] for row in rows[0][:length]])
    return ev, np.array([[row[key] for row in r[:length]] for r in rows], dtype=float)


def median_band(ax: Any, ev: np.ndarray, values: np.ndarray, label: str | None = None, colour: str | None = None) -> None:
    """Median of ``values`` (S, T) over seeds against ``ev`` (T,), with the inter-quartile range shaded (NaNs ignored)."""
    with warnings.catch_warnings():  # a step where no run has a value (NaN) is drawn as a gap
        warnings.simplefilter("ignore", RuntimeWarning)
        q1, med, q3 = np.nanpercentile(values, [25, 50, 75], axis=0)
    (line,) = ax.plot(ev, med, label=label, color=colour)
    ax.fill_between(ev, q1, q3, color=line.get_color(), alpha=0.25)


def curves_figure(runs: dict[str, list[Path]], keys: Sequence[str], labels: dict[str, str], budget: int, path: Path) -> None:
    """One panel per metric in ``keys`` over evaluations, one median band per variant of ``runs``, saved to ``path``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 4), squeeze=False)
    for name, dirs in runs.items():
        for ax, key in zip(axes[0], keys):
            median_band(ax, *curve(dirs, key, budget), label=labels[name])
            ax.set_xlabel("real evaluations")
            ax.set_ylabel(key)
    axes[0, 0].legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def budget_line(args: argparse.Namespace) -> str:
    """The first line of a result table: budget, seeds and the overrides every run took."""
    return f"Budget {args.budget} evaluations, {args.seeds} seeds; overrides: {' '.join(args.overrides) or 'none'}"


def mean_std(values: np.ndarray, digits: int = 1) -> str:
    """``mean +- std`` as the paper writes it, ``digits`` after the point; ``n/a`` where a value is unknown (NaN)."""
    if np.isnan(values).any():
        return "n/a"
    return f"{values.mean():.{digits}f} ± {values.std():.{digits}f}"


def write_table(args: argparse.Namespace, name: str, lines: list[str]) -> None:
    """The markdown table ``lines`` as ``results/<name><tag>.md``, and on stdout."""
    text = "\n".join(lines)
    (args.results / f"{name}{args.tag}.md").write_text(text + "\n")
    print(text)
