"""What a run prints while it goes and when it ends, for a sequential run and batched replications alike.

With a progress bar (stderr is a terminal) the bar's postfix carries the archive and safety
numbers; without one (a log file, a batch job, ``--no-progress``) one line is printed every
``loop.log_every`` evaluations::

    evaluation 1000/10000  QD-score 812.4  coverage 14.2%  resets 0  steps outside 3  2.31 eval/s  ETA 1:04:56

Every run ends with :func:`summary_lines`: why it ended, the archive and safety numbers, the
wall time and where its files are. Over the S seeds of batched replications QD-score and
coverage are the mean, the safety counters the sum.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

import numpy as np

COUNTERS = ("resets", "steps_outside", "recovery_steps")
"""The safety counters a line and the summary report (summed over seeds)."""

RUN_FILES = ("config.yaml", "metrics.csv", "archive.npz", "archive.png", "trajectory.png", "curves.png", "tensorboard/")
"""What a (seed's) run directory holds once the run has ended."""


def totals(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """One evaluation's rows (one per seed) reduced: ``seeds``, mean ``qd_score`` and ``coverage``, summed :data:`COUNTERS`."""
    out: dict[str, Any] = {"seeds": len(rows)}
    out.update(qd_score=float(np.mean([r["qd_score"] for r in rows])), coverage=float(np.mean([r["coverage"] for r in rows])))
    out.update({key: int(sum(r[key] for r in rows)) for key in COUNTERS})
    return out


def duration(seconds: float) -> str:
    """``seconds`` as ``H:MM:SS`` (``?`` if not finite)."""
    if not math.isfinite(seconds):
        return "?"
    whole = int(round(max(seconds, 0.0)))
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


def progress_line(evaluation: int, budget: int, rows: list[dict[str, Any]], rate: float) -> str:
    """The line logged at ``evaluation`` of ``budget``; ``rate``: evaluations per second so far (ETA from it)."""
    t = totals(rows)
    seeds = f"  ({t['seeds']} seeds: mean QD-score and coverage, summed counts)" if t["seeds"] > 1 else ""
    eta = (budget - evaluation) / rate if rate > 0 else math.inf
    return (
        f"evaluation {evaluation}/{budget}  QD-score {t['qd_score']:.1f}  coverage {100 * t['coverage']:.1f}%  "
        f"resets {t['resets']}  steps outside {t['steps_outside']}  {rate:.2f} eval/s  ETA {duration(eta)}{seeds}"
    )


def bar_postfix(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The progress bar's postfix for one evaluation's rows (one per seed)."""
    t = totals(rows)
    summary: dict[str, Any] = {"seeds": t["seeds"]} if t["seeds"] > 1 else {}
    summary.update(
        cov=f"{100 * t['coverage']:.1f}%", qd=f"{t['qd_score']:.0f}",
        out=t["steps_outside"], resets=t["resets"], rec=t["recovery_steps"],
    )
    return summary


def summary_lines(
    evaluation: int,
    budget: int,
    rows: list[dict[str, Any]],
    seconds: float,
    run_dir: Path,
    seeds: list[int] | None = None,
    stopped_by: str | None = None,
) -> list[str]:
    """The end-of-run summary.

    Args:
        evaluation: evaluations made when the run ended.
        budget: ``loop.budget``.
        rows: the last evaluation's rows (one per seed); empty if the run made none.
        seconds: wall time of this invocation.
        run_dir: the run directory.
        seeds: the seeds of batched replications (None: a sequential run).
        stopped_by: the signal's name (``SIGINT``) if a signal stopped the run before its budget.
    """
    if stopped_by is not None and evaluation < budget:
        head = f"stopped by {stopped_by} at evaluation {evaluation}/{budget} after {duration(seconds)}; continue with --resume {run_dir}"
    else:
        head = f"budget reached: {evaluation}/{budget} evaluations, {duration(seconds)} in this run"
    lines = [head]
    if rows:
        t = totals(rows)
        of = f" (mean of {t['seeds']} seeds; counts summed)" if t["seeds"] > 1 else ""
        lines.append(
            f"QD-score {t['qd_score']:.1f}  coverage {100 * t['coverage']:.1f}%  resets {t['resets']}  "
            f"steps outside {t['steps_outside']}  recovery steps {t['recovery_steps']}{of}"
        )
    files = ", ".join(RUN_FILES)
    if seeds is None:
        lines.append(f"files: {run_dir}/ ({files}, checkpoints/)")
    else:
        lines.append(f"files: {run_dir}/seed<s>/ for seeds {_seed_list(seeds)} ({files}); {run_dir}/checkpoints/, seeds.yaml")
    return lines


def _seed_list(seeds: list[int]) -> str:
    """``0-9`` for consecutive seeds, else ``0,3,7``."""
    if len(seeds) > 2 and seeds == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}-{seeds[-1]}"
    return ",".join(map(str, seeds))


class Progress:
    """Reports a run's evaluations: a tqdm bar (``bar``) or a line every ``log_every`` evaluations to ``stream``.

    The rate and ETA count the evaluations of this invocation only (a resumed run's earlier
    ones are not timed here); the first ones include compilation.
    """

    def __init__(
        self,
        budget: int,
        start: int,
        log_every: int,
        bar: bool,
        stream: IO[str] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        from tqdm import tqdm

        self.budget, self.start, self.log_every = budget, start, log_every
        self.stream = stream if stream is not None else sys.stderr
        self.clock = clock
        self.started = clock()
        self.last_rows: list[dict[str, Any]] = []
        self._bar = tqdm(total=budget, initial=start, unit="eval", dynamic_ncols=True) if bar else None

    def seconds(self) -> float:
        """Wall time since this object was made."""
        return self.clock() - self.started

    def update(self, evaluation: int, rows: list[dict[str, Any]]) -> None:
        """Report that ``evaluation`` was made, with its ``rows`` (one per seed)."""
        self.last_rows = rows
        due = evaluation % self.log_every == 0 or evaluation >= self.budget
        if self._bar is not None:
            self._bar.set_postfix(bar_postfix(rows), refresh=False)  # drawn by the update, at tqdm's own pace
            self._bar.update(1)
        elif due:
            elapsed = self.seconds()
            rate = (evaluation - self.start) / elapsed if elapsed > 0 else 0.0
            print(progress_line(evaluation, self.budget, rows, rate), file=self.stream, flush=True)

    def close(self) -> None:
        """Close the bar (a no-op for lines)."""
        if self._bar is not None:
            self._bar.close()
