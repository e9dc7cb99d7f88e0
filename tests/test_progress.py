"""The console lines of a run without a progress bar, and its end-of-run summary."""

import io
from pathlib import Path

from rfqd_jax.progress import Progress, duration, progress_line, summary_lines


def _row(qd: float, coverage: float, resets: int, outside: int, recovery: int) -> dict:
    return {"qd_score": qd, "coverage": coverage, "resets": resets, "steps_outside": outside, "recovery_steps": recovery}


class _Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_a_line_every_n_evaluations_with_rate_and_eta():
    clock, stream = _Clock(), io.StringIO()
    watch = Progress(budget=10, start=2, log_every=4, bar=False, stream=stream, clock=clock)
    for evaluation in range(3, 11):
        clock.now += 2.0  # two seconds an evaluation
        watch.update(evaluation, [_row(12.345, 0.0123, 1, 2, 3)])
    lines = stream.getvalue().splitlines()
    assert lines == [
        "evaluation 4/10  QD-score 12.3  coverage 1.2%  resets 1  steps outside 2  0.50 eval/s  ETA 0:00:12",
        "evaluation 8/10  QD-score 12.3  coverage 1.2%  resets 1  steps outside 2  0.50 eval/s  ETA 0:00:04",
        "evaluation 10/10  QD-score 12.3  coverage 1.2%  resets 1  steps outside 2  0.50 eval/s  ETA 0:00:00",
    ]
    assert watch.seconds() == 16.0 and watch.last_rows[0]["qd_score"] == 12.345


def test_seeds_are_averaged_and_their_counts_summed():
    rows = [_row(10.0, 0.1, 1, 0, 4), _row(20.0, 0.3, 2, 5, 6)]
    assert progress_line(50, 100, rows, 0.0) == (
        "evaluation 50/100  QD-score 15.0  coverage 20.0%  resets 3  steps outside 5  0.00 eval/s  ETA ?"
        "  (2 seeds: mean QD-score and coverage, summed counts)"
    )
    lines = summary_lines(100, 100, rows, 3725.0, Path("runs/x"), seeds=[0, 1])
    assert lines == [
        "budget reached: 100/100 evaluations, 1:02:05 in this run",
        "QD-score 15.0  coverage 20.0%  resets 3  steps outside 5  recovery steps 10 (mean of 2 seeds; counts summed)",
        "files: runs/x/seed<s>/ for seeds 0,1 (config.yaml, metrics.csv, archive.npz, archive.png, trajectory.png, "
        "curves.png, tensorboard/); runs/x/checkpoints/, seeds.yaml",
    ]
    assert summary_lines(1, 1, rows, 0, Path("r"), seeds=list(range(3, 13)))[2].startswith("files: r/seed<s>/ for seeds 3-12 (")


def test_a_stopped_run_says_how_to_continue():
    lines = summary_lines(40, 100, [_row(1.0, 0.01, 0, 0, 0)], 61.0, Path("runs/x"), stopped_by="SIGINT")
    assert lines[0] == "stopped by SIGINT at evaluation 40/100 after 0:01:01; continue with --resume runs/x"
    assert lines[2] == (
        "files: runs/x/ (config.yaml, metrics.csv, archive.npz, archive.png, trajectory.png, curves.png, tensorboard/, checkpoints/)"
    )
    assert summary_lines(0, 100, [], 1.0, Path("r"), stopped_by="SIGTERM")[1].startswith("files:")  # no evaluation yet


def test_durations():
    assert [duration(s) for s in (0, 59.6, 3600, 36000 + 61, float("inf"))] == ["0:00:00", "0:01:00", "1:00:00", "10:01:01", "?"]
