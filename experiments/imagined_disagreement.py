"""Where the emitters' disagreement objectives get lost: imagination, the candidate buffer, or the choice.

fig:emitter_results expects a min-disagreement emitter to make RF-QD select low-disagreement
behaviours and a max-disagreement one high. Our runs (RESULTS.md) show no such order. This
script takes the state of finished runs (their last checkpoint: real archive, trained model,
start state, robot pose), runs QD in imagination from that one state with every emitter, and
reports the mean predicted disagreement at each stage RF-QD passes a candidate through:

1. the new elites of the imagined archive (cells it changed or filled; their number too);
2. the candidate buffer (of those, the ``imagination.candidate_capacity`` of highest fitness);
3. the first behaviour the run's selection policy would choose from that buffer.

    python experiments/imagined_disagreement.py runs/experiments/emitters_cpu500g100/iso_line_dd-novelty/seed0

Writes ``results/imagined_disagreement{tag}.md`` and ``.csv``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
from pathlib import Path

import jax
import numpy as np

from common import RESULTS
from emitters import EMITTERS

from rfqd_jax.algorithms.candidates import candidates_from_imagination, new_elites, select_and_take
from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, imagined_repertoire
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.seed_axis import take_seed
from rfqd_jax.checkpoint import CheckpointError, RunCheckpoints
from rfqd_jax.config import ConfigError, load_config

COLUMNS = {  # CSV name -> table header
    "new_elites": "new imagined elites",
    "disagreement_new_elites": "their disagreement",
    "disagreement_buffer": "candidate buffer's",
    "disagreement_first_choice": "first choice's",
}


def stage_disagreements(runner: Runner, emitter: str, key: jax.Array) -> tuple[int, float, float, float]:
    """How many new imagined elites, and the mean predicted disagreement of those, of the candidate buffer and of the first choice."""
    config = runner.config
    setup = ImaginationSetup.from_config(dataclasses.replace(config, imagination=dataclasses.replace(config.imagination, emitter=emitter)))
    a = take_seed(runner.state, 0)
    imagined, _, _ = imagined_repertoire(key, a.real, a.model_state, a.start_state, setup)
    new = np.asarray(new_elites(imagined, a.real))
    dis = np.asarray(imagined.extras["disagreement"])
    cand = candidates_from_imagination(imagined, a.real, config.imagination.candidate_capacity)
    if not new.any():  # nothing new imagined: no buffer to choose from
        return 0, float("nan"), float("nan"), float("nan")
    in_buffer = np.asarray(cand.disagreement)[np.asarray(cand.mask)]
    chosen = select_and_take(runner.world.poses()[0], cand, a.real, take_seed(runner.arena, 0), runner.selection, config.repertoire.novelty_k)[3]
    return int(new.sum()), float(dis[new].mean()), float(in_buffer.mean()), float(chosen)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="finished run directories (with checkpoints)")
    parser.add_argument("--repeats", type=int, default=5, help="imagination keys per run and emitter")
    parser.add_argument("--tag", default="", help="suffix of the result files")
    parser.add_argument("--results", type=Path, default=RESULTS, help="where the table goes")
    args = parser.parse_args()
    args.results.mkdir(parents=True, exist_ok=True)
    rows = []
    for run_dir in args.runs:
        try:
            config = load_config(run_dir / "config.yaml")
            runner = Runner(config)
            evaluation = RunCheckpoints(run_dir, config.loop.keep_checkpoints).restore(runner).evaluation
        except (CheckpointError, ConfigError) as err:
            raise SystemExit(f"error: {run_dir}: {err}") from None
        for emitter in EMITTERS:
            for r, key in enumerate(jax.random.split(jax.random.key(config.seed), args.repeats)):
                rows.append([str(run_dir), evaluation, emitter, r, *stage_disagreements(runner, emitter, key)])
    with open(args.results / f"imagined_disagreement{args.tag}.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["run", "evaluation", "emitter", "repeat", *COLUMNS])
        writer.writerows(rows)
    lines = [
        f"Number of new imagined elites, then mean predicted disagreement at each stage; {args.repeats} imagination keys",
        "per run and emitter (mean ± std over keys); runs:",
        "",
        *(f"- `{run}`" for run in args.runs),
        "",
        "| run | emitter | " + " | ".join(COLUMNS.values()) + " |",
        "| --- | --- | " + " | ".join("---" for _ in COLUMNS) + " |",
    ]
    for run_dir in args.runs:
        for emitter in EMITTERS:
            vals = np.array([row[4:] for row in rows if row[0] == str(run_dir) and row[2] == emitter], dtype=float)
            lines.append(f"| {run_dir.parent.name}/{run_dir.name} | {emitter} | " + " | ".join(f"{vals[:, i].mean():.2f} ± {vals[:, i].std():.2f}" for i in range(len(COLUMNS))) + " |")
    text = "\n".join(lines)
    (args.results / f"imagined_disagreement{args.tag}.md").write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
