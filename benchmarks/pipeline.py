"""Time per real evaluation of a whole RF-QD run, split into world, selection, imagination, training.

    python benchmarks/pipeline.py --budget 300 --out benchmarks/results/pipeline_cpu.json model.hidden_sizes=[64,64] model.model_step=10
    python benchmarks/pipeline.py --config experiments/configs/table1.yaml --budget 10000 --out benchmarks/results/pipeline_gpu.json

The run is a normal :class:`rfqd_jax.algorithms.runner.Runner` of one seed; the timers wrap
its world, its refill (QD in imagination), its retraining and its choice (the selection
policy), each timed to completion (``block_until_ready``). The bookkeeping around them is
split too: the step's keys, the robot's pose, the plan (distance to the unsafe set, collision
and "refill?" flags) and the record of the outcome (archive, replay buffer, counters, the
row's values); "rest" is what is left (Python, host reads, the rows). Compilation falls in the
first calls; it is reported apart by also timing a second, warm window of the same run.
"""

from __future__ import annotations

import argparse
import datetime
import json
import platform
import time
from collections import defaultdict

import jax

from rfqd_jax.algorithms import runner as runner_module
from rfqd_jax.algorithms.counters import as_dict
from rfqd_jax.algorithms.runner import Runner
from rfqd_jax.config import load_config


_COMPILES: dict = {"count": 0, "evaluation": 0, "names": []}
"""XLA compilations so far, the evaluation being run, and (evaluation, function) of each one."""


def _count_compiles(event: str, duration: float, **kwargs) -> None:
    if event == "/jax/core/compile/backend_compile_duration":
        _COMPILES["count"] += 1
        _COMPILES["names"].append((_COMPILES["evaluation"], kwargs.get("fun_name", "?")))


def _timed(totals: dict[str, float], name: str, fn, state=None):
    """``fn`` timed to completion of its outputs, or of ``state()`` for methods that update the runner in place."""

    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        out = fn(*args, **kwargs)
        jax.block_until_ready(out if state is None else state())
        totals[name] += time.perf_counter() - start
        return out

    return wrapper


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--config", default=None)
    parser.add_argument("--budget", type=int, default=300)
    parser.add_argument("--warm-from", type=int, default=None, help="evaluation after which the warm window starts (default: half)")
    parser.add_argument("--out", default=None)
    parser.add_argument("--progress-every", type=int, default=1000, help="print elapsed time every N evaluations")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args()
    config = load_config(args.config, list(args.overrides) + [f"loop.budget={args.budget}", "loop.algorithm=rf_qd"])
    jax.monitoring.register_event_duration_secs_listener(_count_compiles)
    runner = Runner(config)
    totals: dict[str, float] = defaultdict(float)
    runner.world.execute = _timed(totals, "world", runner.world.execute)
    runner._refill = _timed(totals, "imagination", runner._refill, lambda: runner.state)
    runner._retrain = _timed(totals, "training", runner._retrain, lambda: runner.state)
    runner_module.seed_choose = _timed(totals, "selection", runner_module.seed_choose)
    runner_module.seed_step_keys = _timed(totals, "keys", runner_module.seed_step_keys)
    runner.world.poses = _timed(totals, "pose", runner.world.poses)
    runner_module.seed_plan = _timed(totals, "inputs", runner_module.seed_plan)
    runner_module.seed_record = _timed(totals, "record", runner_module.seed_record)
    warm_from = args.warm_from if args.warm_from is not None else args.budget // 2
    windows = {}
    start, snapshot = time.perf_counter(), None
    while not runner.done:
        if runner.evaluation == warm_from:
            snapshot = (time.perf_counter(), dict(totals))
            compiles_before_warm = _COMPILES["count"]
        _COMPILES["evaluation"] = runner.evaluation
        runner.step()
        if runner.evaluation % args.progress_every == 0:
            parts = " ".join(f"{k} {v:.1f}" for k, v in sorted(totals.items()))
            print(f"evaluation {runner.evaluation}: {time.perf_counter() - start:.1f} s ({parts})", flush=True)
    end = time.perf_counter()
    windows["whole"] = (end - start, dict(totals), args.budget)
    if snapshot is not None:
        windows["warm"] = (end - snapshot[0], {k: totals[k] - snapshot[1].get(k, 0.0) for k in totals}, args.budget - warm_from)
    columns = ("world", "selection", "imagination", "training", "keys", "pose", "inputs", "record", "rest")
    print(f"{'window':<6} {'evals':>6} {'s/eval':>7}" + "".join(f" {c[:7]:>7}" for c in columns) + "  (ms per evaluation)")
    report = {}
    for name, (wall, parts, evals) in windows.items():
        per = {k: 1e3 * v / evals for k, v in parts.items()}
        per["rest"] = 1e3 * wall / evals - sum(per.values())
        report[name] = {"evaluations": evals, "wall_s": wall, "ms_per_evaluation": per}
        print(f"{name:<6} {evals:>6} {wall / evals:>7.3f}" + "".join(f" {per.get(c, 0):>7.2f}" for c in columns))
    report["counters"] = as_dict(jax.device_get(runner.state.counters), 0)
    report["compilations"] = _COMPILES["count"]
    if snapshot is not None:
        late = _COMPILES["names"][compiles_before_warm:]
        report["compilations_in_warm_window"] = len(late)
        report["warm_window_compilations"] = [{"evaluation": e, "function": name} for e, name in late]
        print(f"XLA compilations: {_COMPILES['count']} in all, {len(late)} in the warm window")
        for e, name in late:
            print(f"  at evaluation {e}: {name}")
    if args.out:
        meta = {"date": datetime.date.today().isoformat(), "machine": platform.platform(), "device": str(jax.devices()[0]),
                "jax": jax.__version__, "overrides": args.overrides, "config": args.config}
        with open(args.out, "w") as fh:
            json.dump({"meta": meta, **report}, fh, indent=2)


if __name__ == "__main__":
    main()
