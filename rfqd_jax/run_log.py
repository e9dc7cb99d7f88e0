"""A run directory's logs: the resolved config, a metrics CSV and TensorBoard scalars.

Batched replications (``train --seeds``) share one directory: ``seeds.yaml`` lists the seeds,
``config.yaml`` and ``checkpoints/`` are the batch's, and seed ``s`` writes the files of a
sequential run to :func:`seed_dir` ``(run_dir, s)``.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from tensorboardX import SummaryWriter

from rfqd_jax.atomic import write_atomic
from rfqd_jax.config import Config, config_to_dict
from rfqd_jax.model.training import TrainReport
from rfqd_jax.qd.repertoire import Repertoire

SCALARS = ("qd_score", "coverage", "num_filled", "steps_outside", "resets", "recovery_steps", "collisions", "fallbacks", "falls")
"""Row columns logged to TensorBoard at every evaluation under their own names."""

IMAGINATION_SCALARS = ("refills", "imagined_generations", "empty_imagination", "candidates", "passing_candidates")
"""Row columns logged as ``imagination/<column>`` (``passing_candidates`` only where the policy selected)."""


def write_config(config: Config, run_dir: Path) -> None:
    """``config.yaml``: every setting of the run, defaults included (written atomically)."""
    write_atomic(run_dir / "config.yaml", yaml.safe_dump(config_to_dict(config), sort_keys=False))


def seed_dir(run_dir: Path, seed: int) -> Path:
    """Where seed ``seed`` of batched replications in ``run_dir`` writes its run files."""
    return Path(run_dir) / f"seed{seed}"


def write_seeds(run_dir: Path, seeds: list[int]) -> None:
    """``seeds.yaml``: marks ``run_dir`` as batched replications of ``seeds``."""
    write_atomic(Path(run_dir) / "seeds.yaml", yaml.safe_dump({"seeds": list(seeds)}))


def read_seeds(run_dir: Path) -> list[int] | None:
    """The seeds of batched replications in ``run_dir``; None if it holds no batched run.

    Raises:
        ValueError: ``seeds.yaml`` exists but is not a list of seeds.
    """
    path = Path(run_dir) / "seeds.yaml"
    if not path.exists():
        return None
    try:
        return [int(s) for s in yaml.safe_load(path.read_text())["seeds"]]
    except (yaml.YAMLError, KeyError, TypeError, ValueError) as err:
        raise ValueError(f"{path} is damaged ({type(err).__name__})") from err


class MetricsLog:
    """Appends one row per evaluation to ``metrics.csv`` and scalars to TensorBoard.

    TensorBoard receives, at the row's evaluation, the archive and safety columns
    (:data:`SCALARS`), the imagination's (:data:`IMAGINATION_SCALARS`, as ``imagination/...``)
    and, at an evaluation that retrained the model, its losses (:func:`training_scalars`, as
    ``model/...``).

    Every line ends with CRLF (the CSV standard's, and the :mod:`csv` module's default), also in
    a continued file. A continued run keeps the columns of the file it continues: a column that a later version
    logs and the run's earlier rows lack is left out of it (warned once), so that the rows stay
    aligned with the header; a column the file has and a row lacks stays empty.
    """

    def __init__(self, run_dir: Path, fields: list[str]) -> None:
        self._path = run_dir / "metrics.csv"
        header = _header(self._path)
        if header:
            dropped = [f for f in fields if f not in header]
            if dropped:
                print(f"{self._path} predates the columns {', '.join(dropped)}: this run goes on without them", file=sys.stderr)
            fields = header
        self._file = self._path.open("a", newline="")
        self._writer = csv.DictWriter(self._file, fieldnames=fields, extrasaction="ignore", lineterminator="\r\n")
        if not header:
            self._writer.writeheader()
        self._tb = SummaryWriter(str(run_dir / "tensorboard"))

    def append(self, row: dict[str, Any], train_report: TrainReport | None = None) -> None:
        """Write one row (flushed, so a killed run loses nothing already logged); ``train_report``:
        the retraining this evaluation ran, if it ran one.

        Raises:
            OSError: the write failed (disk full, ...), named with this log's path.
        """
        try:
            self._writer.writerow(row)
            self._file.flush()
        except OSError as err:
            raise OSError(err.errno, err.strerror, str(self._path)) from err
        step = row["evaluation"]
        for key in SCALARS:
            self._tb.add_scalar(key, row[key], step)
        for key in IMAGINATION_SCALARS:
            if row.get(key) is not None:
                self._tb.add_scalar(f"imagination/{key}", row[key], step)
        if train_report is not None:
            for key, value in training_scalars(train_report).items():
                self._tb.add_scalar(f"model/{key}", value, step)

    def close(self) -> None:
        """Flush and close both sinks."""
        self._file.close()
        self._tb.close()


def training_scalars(report: TrainReport) -> dict[str, float]:
    """One retraining's numbers for TensorBoard.

    ``train_nll``: mean training NLL of the last epoch; ``holdout_mse`` / ``holdout_nll``: the
    stopping set's MSE and NLL at the kept (best) epoch; ``initial_holdout_mse``: before
    training; ``epochs``, ``best_epoch``, ``train_transitions``, ``holdout_transitions``,
    ``seconds``. The stopping set is the hold-out set, or the training set when the hold-out
    set is empty (``report.stopping_set``).
    """
    out = {
        "holdout_mse": float(report.best_loss),
        "initial_holdout_mse": float(report.initial_loss),
        "epochs": float(report.epochs),
        "best_epoch": float(report.best_epoch),
        "train_transitions": float(report.num_train),
        "holdout_transitions": float(report.num_holdout),
        "seconds": float(report.seconds),
    }
    if report.holdout_nll:
        out["holdout_nll"] = float(report.holdout_nll[min(report.best_epoch, len(report.holdout_nll) - 1)])
    if report.train_nll:
        out["train_nll"] = float(report.train_nll[-1])
    return out


def read_scalars(tensorboard_dir: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar in the TensorBoard event files of ``tensorboard_dir``: tag -> [(step, value)] in file order.

    Reads the TFRecord framing (length, its CRC, the event, its CRC) without checking the CRCs.
    """
    from tensorboardX.proto.event_pb2 import Event

    out: dict[str, list[tuple[int, float]]] = {}
    for path in sorted(Path(tensorboard_dir).glob("events.out.tfevents.*")):
        data = path.read_bytes()
        at = 0
        while at + 12 <= len(data):
            length = int.from_bytes(data[at : at + 8], "little")
            event = Event.FromString(data[at + 12 : at + 12 + length])
            at += 12 + length + 4
            for value in event.summary.value:
                out.setdefault(value.tag, []).append((int(event.step), float(value.simple_value)))
    return out


def read_metrics(run_dir: Path) -> list[dict[str, Any]]:
    """Rows of ``metrics.csv`` with numbers and booleans parsed back."""
    def parse(value: str) -> Any:
        if value in ("True", "False"):
            return value == "True"
        for kind in (int, float):
            try:
                return kind(value)
            except ValueError:
                pass
        return value

    with (run_dir / "metrics.csv").open() as fh:
        return [{k: parse(v) for k, v in row.items()} for row in csv.DictReader(fh)]


def _header(path: Path) -> list[str]:
    """The column names of the CSV at ``path``; empty if it does not exist or holds nothing yet."""
    if not path.exists():
        return []
    with path.open(newline="") as fh:
        return next(csv.reader(fh), [])


def truncate_metrics(run_dir: Path, evaluation: int) -> None:
    """Drop rows logged after ``evaluation`` (they will be logged again by the resumed run).

    The kept rows keep their bytes (line endings included: :class:`MetricsLog` ends every
    line with the CSV standard's CRLF), so a resumed run's file is the uninterrupted run's byte
    for byte. A last line cut short by a kill (no line ending) is dropped, as is a header cut
    short (the file is then emptied and the resumed run writes the header again).
    """
    path = run_dir / "metrics.csv"
    if not path.exists():
        return
    lines = path.read_bytes().splitlines(keepends=True)
    complete = [ln for ln in lines if ln.endswith(b"\n")]
    kept = complete[:1] + [ln for ln in complete[1:] if int(ln.split(b",", 1)[0]) <= evaluation]
    write_atomic(path, b"".join(kept))


def save_archive(repertoire: Repertoire, path: Path) -> None:
    """The archive as ``.npz``: genotypes, fitnesses (-inf empty), descriptors, centroids, extras."""
    arrays = {
        "genotypes": np.asarray(repertoire.genotypes),
        "fitnesses": np.asarray(repertoire.fitnesses),
        "descriptors": np.asarray(repertoire.descriptors),
        "centroids": np.asarray(repertoire.centroids),
    }
    arrays.update({f"extras_{k}": np.asarray(v) for k, v in repertoire.extras.items()})
    np.savez(path, **arrays)
