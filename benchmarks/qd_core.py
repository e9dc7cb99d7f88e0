"""MAP-Elites generations per second: rfqd_jax.qd vs QDax 0.5.0 vs pyribs 0.12.

One generation = Iso+LineDD emission of B offspring + scoring on a cheap analytic 36-D task +
insertion into a grid archive over [-1.5, 1.5]^2 (+ the archive statistics each library
computes per generation). Each (batch, grid) setting runs in its own subprocess with a
timeout; inside it the three libraries are timed in interleaved repeats (compilation
excluded) and the median is kept, so that load from other processes hits all of them alike.

    PYTHONPATH=. python benchmarks/qd_core.py --out benchmarks/results/qd_core_cpu.json

Requires the ``bench`` extra (qdax==0.5.0, ribs==0.12.0).
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_cpu_enable_concurrency_optimized_scheduler=false"
).strip()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

GENES = 36
ISO_SIGMA, LINE_SIGMA = 0.01, 0.2
BOUND = 1.5
CHUNK = 50  # generations per jitted call for the scanned JAX variants


def task_jax(params: jax.Array) -> tuple[jax.Array, jax.Array]:
    """(B, 36) in [0, 1] -> descriptors (B, 2) in [-1.5, 1.5], fitnesses (B,) in [-pi, 0]."""
    half = params.shape[-1] // 2
    means = jnp.stack([params[:, :half].mean(-1), params[:, half:].mean(-1)], axis=-1)
    fitness = -math.pi * jnp.sum((params - 0.5) ** 2, axis=-1) / (0.25 * params.shape[-1])
    return 2 * BOUND * means - BOUND, fitness


def task_numpy(params: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`task_jax` in numpy."""
    half = params.shape[-1] // 2
    means = np.stack([params[:, :half].mean(-1), params[:, half:].mean(-1)], axis=-1)
    fitness = -math.pi * np.sum((params - 0.5) ** 2, axis=-1) / (0.25 * params.shape[-1])
    return 2 * BOUND * means - BOUND, fitness


def _timed(call: Callable[[], object], gens_per_call: int, min_time: float) -> Callable[[], float]:
    """Calibrate how many calls fill ``min_time``; return a function timing that many (gen/s)."""
    start = time.perf_counter()
    jax.block_until_ready(call())
    calls = max(1, math.ceil(min_time / max(time.perf_counter() - start, 1e-6)))

    def measure() -> float:
        start = time.perf_counter()
        out = None
        for _ in range(calls):
            out = call()
        jax.block_until_ready(out)
        return calls * gens_per_call / (time.perf_counter() - start)

    return measure


def ours(batch: int, side: int, min_time: float) -> dict[str, Callable[[], float]]:
    """rfqd_jax.qd: ``run`` (lax.scan of CHUNK generations) and one ``fused_step`` per call."""
    from rfqd_jax import qd

    def scoring(params: jax.Array) -> tuple[jax.Array, jax.Array, jax.Array, dict]:
        descriptors, fitnesses = task_jax(params)
        return descriptors, fitnesses, jnp.ones(params.shape[0], bool), {}

    init_key, key = jax.random.split(jax.random.key(0))
    repertoire = qd.grid_repertoire((side, side), GENES, -BOUND, BOUND)
    emitter = qd.IsoLineDDEmitter(batch, qd.VariationParams(iso_sigma=ISO_SIGMA, line_sigma=LINE_SIGMA))
    state, _ = qd.init(key, repertoire, jax.random.uniform(init_key, (batch, GENES)), scoring, emitter)
    holder = {"state": state}

    def scanned() -> object:
        holder["state"], log = qd.run(holder["state"], scoring, CHUNK)
        return log

    def stepped() -> object:
        holder["state"], status = qd.fused_step(holder["state"], scoring)
        return status

    jax.block_until_ready(scanned())
    jax.block_until_ready(stepped())
    return {"ours": _timed(scanned, CHUNK, min_time), "ours_step": _timed(stepped, 1, min_time)}


def qdax(batch: int, side: int, min_time: float) -> dict[str, Callable[[], float]]:
    """QDax 0.5.0 MAPElites + MixingEmitter(isoline_variation), scanned over CHUNK generations."""
    import functools

    from qdax.core.containers.mapelites_repertoire import compute_euclidean_centroids
    from qdax.core.emitters.mutation_operators import isoline_variation
    from qdax.core.emitters.standard_emitters import MixingEmitter
    from qdax.core.map_elites import MAPElites
    from qdax.utils.metrics import default_qd_metrics

    def scoring(params: jax.Array, _key: jax.Array) -> tuple[jax.Array, jax.Array, dict]:
        descriptors, fitnesses = task_jax(params)
        return fitnesses, descriptors, {}

    emitter = MixingEmitter(
        mutation_fn=None,
        variation_fn=functools.partial(
            isoline_variation, iso_sigma=ISO_SIGMA, line_sigma=LINE_SIGMA, minval=0.0, maxval=1.0
        ),
        variation_percentage=1.0,
        batch_size=batch,
    )
    algo = MAPElites(scoring, emitter, functools.partial(default_qd_metrics, qd_offset=math.pi))
    centroids = compute_euclidean_centroids((side, side), -BOUND, BOUND)
    init_key, key = jax.random.split(jax.random.key(0))
    repertoire, emitter_state, _ = algo.init(jax.random.uniform(init_key, (batch, GENES)), centroids, key)

    @jax.jit
    def chunk(carry: tuple) -> tuple:
        return jax.lax.scan(algo.scan_update, carry, None, length=CHUNK)

    holder = {"carry": (repertoire, emitter_state, key)}

    def scanned() -> object:
        holder["carry"], metrics = chunk(holder["carry"])
        return metrics

    jax.block_until_ready(scanned())
    return {"qdax": _timed(scanned, CHUNK, min_time)}


def pyribs(batch: int, side: int, min_time: float) -> dict[str, Callable[[], float]]:
    """pyribs 0.12 GridArchive + IsoLineEmitter + Scheduler, ask/tell in numpy (float32)."""
    from ribs.archives import GridArchive
    from ribs.emitters import IsoLineEmitter
    from ribs.schedulers import Scheduler

    archive = GridArchive(
        solution_dim=GENES,
        dims=(side, side),
        ranges=[(-BOUND, BOUND)] * 2,
        qd_score_offset=-math.pi,
        seed=0,
        dtype=np.float32,
    )
    initial = np.random.default_rng(0).uniform(size=(batch, GENES)).astype(np.float32)
    initial_descriptors, initial_fitnesses = task_numpy(initial)
    archive.add(initial, initial_fitnesses, initial_descriptors)
    emitter = IsoLineEmitter(
        archive, x0=np.full(GENES, 0.5), iso_sigma=ISO_SIGMA, line_sigma=LINE_SIGMA,
        bounds=[(0.0, 1.0)] * GENES, batch_size=batch, seed=0,
    )
    scheduler = Scheduler(archive, [emitter])

    def generation() -> None:
        solutions = scheduler.ask()
        descriptors, fitnesses = task_numpy(solutions)
        scheduler.tell(fitnesses, descriptors)

    for _ in range(5):  # warm-up, including numba's first compilations
        generation()
    return {"pyribs": _timed(generation, 1, min_time)}


LIBRARIES = {"ours": ours, "qdax": qdax, "pyribs": pyribs}


def worker(batch: int, side: int, libraries: list[str], repeats: int, min_time: float) -> dict[str, object]:
    """Time the libraries on one setting; interleave repeats; report medians."""
    timers: dict[str, Callable[[], float]] = {}
    for name in libraries:
        timers.update(LIBRARIES[name](batch, side, min_time))
    samples: dict[str, list[float]] = {name: [] for name in timers}
    for _ in range(repeats):
        for name, measure in timers.items():
            samples[name].append(measure())
    medians = {name: statistics.median(values) for name, values in samples.items()}
    return medians | {"samples": samples, "devices": [str(d) for d in jax.devices()]}


def machine_info() -> dict[str, object]:
    """Platform, CPU count, versions and date of this run (devices come from the workers, so
    that this process never initialises, and holds memory on, an accelerator)."""
    import importlib.metadata as md

    versions = {}
    for pkg in ("jax", "jaxlib", "flax", "qdax", "ribs", "numpy"):
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": platform.python_version(),
        "xla_flags": os.environ["XLA_FLAGS"],
        "versions": versions,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batches", type=int, nargs="+", default=[200, 1024, 4096])
    parser.add_argument("--grids", type=int, nargs="+", default=[50, 100], help="cells per axis")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--min-time", type=float, default=1.0, help="seconds per timed repeat")
    parser.add_argument("--timeout", type=float, default=600.0, help="seconds per setting")
    parser.add_argument("--libraries", nargs="+", choices=list(LIBRARIES), default=list(LIBRARIES))
    parser.add_argument("--device", choices=["cpu", "gpu"], default="cpu")
    parser.add_argument("--out", type=str, default=None, help="JSON results path")
    parser.add_argument("--worker", type=int, nargs=2, metavar=("BATCH", "SIDE"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    jax.config.update("jax_platforms", "cpu" if args.device == "cpu" else "cuda,cpu")
    if args.worker:
        print(json.dumps(worker(*args.worker, args.libraries, args.repeats, args.min_time)))
        return

    info = machine_info()
    print(f"jax {jax.__version__}, {info['cpu_count']} CPUs, {info['platform']}")
    rows = []
    columns = [("ours", "ours"), ("ours_step", "ours/step"), ("qdax", "QDax"), ("pyribs", "pyribs"),
               ("ours_over_qdax", "ours/QDax"), ("ours_over_pyribs", "ours/pyribs")]
    print(f"{'batch':>6} {'grid':>8} " + " ".join(f"{title:>11}" for _, title in columns))
    for side in args.grids:
        for batch in args.batches:
            command = [sys.executable, __file__, "--worker", str(batch), str(side), "--repeats", str(args.repeats),
                       "--min-time", str(args.min_time), "--device", args.device, "--libraries", *args.libraries]
            try:
                done = subprocess.run(command, capture_output=True, text=True, timeout=args.timeout, check=True)
                result = json.loads(done.stdout.strip().splitlines()[-1])
            except subprocess.TimeoutExpired:
                result = {"error": f"timeout after {args.timeout} s"}
            except subprocess.CalledProcessError as err:
                last = err.stderr.strip().splitlines()[-1:] or [f"exit {err.returncode}"]
                result = {"error": last[0]}
            if "devices" in result and "devices" not in info:
                info["devices"] = result["devices"]
                print(f"jax.devices() = {result['devices']}")
            row = {"batch": batch, "grid": [side, side], **{k: v for k, v in result.items() if k != "devices"}}
            for other in ("qdax", "pyribs"):
                if "ours" in result and other in result:
                    row[f"ours_over_{other}"] = result["ours"] / result[other]
            if "error" in result:
                print(f"{batch:>6} {f'{side}x{side}':>8} {result['error']}")
            else:
                cells = [f"{row[key]:>11.1f}" if key in row else f"{'-':>11}" for key, _ in columns]
                print(f"{batch:>6} {f'{side}x{side}':>8} " + " ".join(cells))
            rows.append(row)
    if args.out:
        payload = {"machine": info, "generations_per_call": CHUNK, "repeats": args.repeats, "device": args.device,
                   "min_time_s": args.min_time, "unit": "generations/s", "results": rows}
        with open(args.out, "w") as handle:
            json.dump(payload, handle, indent=2)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
