"""metrics.csv: a run continued over a log of an earlier version keeps that log's columns."""

import csv
from pathlib import Path

import pytest

from rfqd_jax.config import load_config
from rfqd_jax.run_log import read_metrics, truncate_metrics
from rfqd_jax.train import run
from tests.helpers import TINY

NEW_COLUMN = "fallback_refills"  # a counter added after runs had been logged without it


def _drop_column(path: Path, column: str) -> None:
    """Rewrite the CSV at ``path`` without ``column``, as a version that did not log it wrote it."""
    with path.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    fields = [f for f in rows[0] if f != column]
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)


@pytest.mark.parametrize("seeds", [None, [0, 1]], ids=["sequential", "batched"])
def test_a_run_resumed_over_an_older_log_goes_on_in_its_columns(tmp_path: Path, seeds: list[int] | None, capsys):
    """The resumed rows line up with the old header, value for value as an uninterrupted run's."""

    def go(name: str, budget: int, resume: bool = False) -> list[Path]:
        config = load_config(overrides=TINY + ["loop.algorithm=vanilla_qd", f"loop.budget={budget}", f"loop.run_dir={tmp_path / name}"])
        if seeds is None:
            return [run(config, progress=False, resume=resume)]
        run_dir = run(config, seeds, progress=False, resume=resume)
        return [run_dir / f"seed{s}" for s in seeds]

    reference = go("reference", 10)
    old = go("old", 6)
    for d in old:
        _drop_column(d / "metrics.csv", NEW_COLUMN)
    resumed = go("old", 10, resume=True)
    assert f"predates the columns {NEW_COLUMN}" in capsys.readouterr().err
    for d, ref in zip(resumed, reference):
        rows, expected = read_metrics(d), read_metrics(ref)
        assert NEW_COLUMN in expected[0] and len(rows) == 10
        assert rows == [{k: v for k, v in row.items() if k != NEW_COLUMN} for row in expected]


def test_tensorboard_holds_a_retraining_and_the_imagination_at_their_evaluations(tmp_path: Path):
    """Values written through MetricsLog come back from the event file, at their evaluation."""
    from rfqd_jax.model.training import TrainReport
    from rfqd_jax.run_log import SCALARS, MetricsLog, read_scalars

    report = TrainReport(
        epochs=3, best_epoch=2, num_train=90, num_holdout=10, stopping_set="holdout", initial_loss=4.0, best_loss=1.5,
        holdout_mse=(4.0, 2.0, 1.5, 1.75), holdout_nll=(9.0, 5.0, 3.25, 3.5), train_nll=(6.0, 4.5, 4.0), seconds=0.25,
    )
    base = {key: 1 for key in SCALARS} | {"refills": 2, "imagined_generations": 7, "empty_imagination": 0, "candidates": 5}
    log = MetricsLog(tmp_path, ["evaluation", *base, "passing_candidates"])
    log.append({"evaluation": 1, **base, "passing_candidates": None})
    log.append({"evaluation": 2, **base, "candidates": 4, "passing_candidates": 3}, report)
    log.close()
    scalars = read_scalars(tmp_path / "tensorboard")
    assert scalars["model/holdout_mse"] == [(2, 1.5)] and scalars["model/initial_holdout_mse"] == [(2, 4.0)]
    assert scalars["model/holdout_nll"] == [(2, 3.25)]  # at the kept epoch
    assert scalars["model/train_nll"] == [(2, 4.0)]  # the last epoch's
    assert scalars["model/epochs"] == [(2, 3.0)] and scalars["model/best_epoch"] == [(2, 2.0)]
    assert scalars["model/train_transitions"] == [(2, 90.0)] and scalars["model/holdout_transitions"] == [(2, 10.0)]
    assert scalars["imagination/candidates"] == [(1, 5.0), (2, 4.0)]
    assert scalars["imagination/imagined_generations"] == [(1, 7.0), (2, 7.0)]
    assert scalars["imagination/passing_candidates"] == [(2, 3.0)]  # none where the policy did not choose
    assert scalars["qd_score"] == [(1, 1.0), (2, 1.0)]


def test_truncating_the_log_keeps_the_bytes_of_the_rows_kept(tmp_path: Path):
    """CRLF rows stay CRLF; a row or a header cut short by a kill is dropped."""
    from rfqd_jax.run_log import truncate_metrics

    log = tmp_path / "metrics.csv"
    rows = [b"evaluation,mode\r\n"] + [f"{n},random\r\n".encode() for n in range(1, 6)]
    log.write_bytes(b"".join(rows) + b"6,rand")
    truncate_metrics(tmp_path, 4)
    assert log.read_bytes() == b"".join(rows[:5])
    truncate_metrics(tmp_path, 40)
    assert log.read_bytes() == b"".join(rows[:5])
    log.write_bytes(b"evaluation,mo")
    truncate_metrics(tmp_path, 4)
    assert log.read_bytes() == b""
