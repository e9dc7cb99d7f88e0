"""Model training over a seed axis: wall time of one epoch for S seeds, ``seed_mapping`` map vs vmap.

Each case trains S models (S in ``--seeds``) on their own synthetic buffers with
:func:`rfqd_jax.model.training.train`, every seed running exactly ``--epochs`` epochs (no early
stop: ``patience`` above the epochs), once to compile and then timed. The table gives the
seconds per epoch (all S seeds, one evaluation of the stopping set included), per seed-epoch,
and how far the ``vmap`` weights lie from the ``map`` ones (largest absolute difference over
every parameter of every seed, relative to the largest parameter). ``map`` is the default:
a seed's weights are bit for bit its weights alone, which the script checks (``bit_equal``:
seed 0 of every S equals seed 0 at S = 1).

Models: ``tiny`` (``tests/helpers.py`` TINY: 4 members of [16, 16], model step 10, 3,000
transitions), ``yaml`` (``rfqd_jax/configs/default.yaml``: [128, 128], model step 5, 15,000
transitions), ``default`` (:class:`~rfqd_jax.config.ModelConfig` defaults: [500, 500], 15,000).

    python benchmarks/training.py --out benchmarks/results/training_cpu.json
    python benchmarks/training.py --seeds 1 2 4 8 --out benchmarks/results/training_gpu_h100.json
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from harness import write_results
from rfqd_jax.config import ModelConfig
from rfqd_jax.model.model_state import init_model_state
from rfqd_jax.model.replay_buffer import init_buffer, input_dim
from rfqd_jax.model.training import train
from rfqd_jax.seed_axis import stack_trees, take_seed

MODELS = {
    "tiny": (ModelConfig(hidden_sizes=(16, 16), model_step=10, replay_capacity=4000), 3000),
    "yaml": (ModelConfig(hidden_sizes=(128, 128), model_step=5, replay_capacity=20000), 15000),
    "default": (ModelConfig(replay_capacity=20000), 15000),
}
"""name -> (model config, transitions per seed's buffer)."""


def _buffer(config: ModelConfig, num: int, seed: int):
    """``num`` transitions of a random linear map plus noise, insertion indices 0..num-1."""
    rng = np.random.default_rng(seed)
    width = input_dim(config.model_step)
    x = rng.normal(size=(num, width)).astype(np.float32)
    y = (x @ rng.normal(size=(width, 49)) / np.sqrt(width) + 0.1 * rng.normal(size=(num, 49))).astype(np.float32)
    buffer = init_buffer(config.replay_capacity, config.model_step)
    return buffer.replace(
        inputs=buffer.inputs.at[:num].set(x),
        targets=buffer.targets.at[:num].set(y),
        valid=buffer.valid.at[:num].set(True),
        insertion_index=buffer.insertion_index.at[:num].set(jnp.arange(num, dtype=jnp.int32)),
        count=jnp.int32(num),
    )


def _case(config: ModelConfig, num: int, seeds: int) -> tuple[dict[str, Any], Any]:
    """Train ``seeds`` models twice (compile, then timed); returns the row and the trained states."""
    args = (
        stack_trees([init_model_state(jax.random.key(s), config) for s in range(seeds)]),
        stack_trees([_buffer(config, num, s) for s in range(seeds)]),
        jnp.stack([jax.random.key(100 + s) for s in range(seeds)]),
    )
    jax.block_until_ready(args)
    start = time.perf_counter()
    jax.block_until_ready(train(*args, config)[0])
    first_s = time.perf_counter() - start
    start = time.perf_counter()
    states, reports = train(*args, config)
    jax.block_until_ready(states)
    seconds = time.perf_counter() - start
    assert all(r.epochs == config.max_epochs for r in reports)
    row = {
        "seeds": seeds,
        "mapping": config.seed_mapping,
        "epochs": config.max_epochs,
        "train_s": seconds,
        "epoch_s": seconds / config.max_epochs,
        "seed_epoch_s": seconds / config.max_epochs / seeds,
        "compile_and_first_s": first_s,
    }
    return row, states


def _largest_gap(a: Any, b: Any) -> float:
    """Largest absolute parameter difference, relative to the largest absolute parameter."""
    gap = max(float(jnp.max(jnp.abs(x - y))) for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)))
    return gap / max(float(jnp.max(jnp.abs(x))) for x in jax.tree.leaves(b.params))


def _same(a: Any, b: Any) -> bool:
    return all(bool(jnp.array_equal(x, y)) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--models", nargs="+", default=list(MODELS), choices=list(MODELS))
    parser.add_argument("--seeds", nargs="+", type=int, default=[1, 2, 4])
    parser.add_argument("--epochs", type=int, default=3, help="epochs every seed runs")
    parser.add_argument("--out", default=None, help="JSON file for the rows")
    args = parser.parse_args()
    rows = []
    for name in args.models:
        base, num = MODELS[name]
        base = replace(base, max_epochs=args.epochs, patience=args.epochs + 1)
        alone = None
        for seeds in args.seeds:
            exact, exact_states = _case(base, num, seeds)
            batched, batched_states = _case(replace(base, seed_mapping="vmap"), num, seeds)
            first = take_seed(exact_states, 0)
            alone = first if alone is None else alone
            extra = {"model": name, "hidden": list(base.hidden_sizes), "transitions": num}
            rows.append({**extra, **exact, "bit_equal": _same(first, alone), "vmap_gap": 0.0})
            rows.append({**extra, **batched, "bit_equal": _same(take_seed(batched_states, 0), alone),
                         "vmap_gap": _largest_gap(batched_states, exact_states)})
            print(rows[-2], rows[-1], sep="\n", flush=True)
    print(f"\n{'model':8} {'S':>3} {'mapping':8} {'s/epoch':>9} {'s/seed-epoch':>13} {'map/vmap':>9} {'bit-equal':>10} {'vmap gap':>9}")
    for exact, batched in zip(rows[::2], rows[1::2]):
        for row in (exact, batched):
            ratio = exact["epoch_s"] / batched["epoch_s"] if row is exact else 1.0
            print(f"{row['model']:8} {row['seeds']:>3} {row['mapping']:8} {row['epoch_s']:>9.3f} {row['seed_epoch_s']:>13.3f} "
                  f"{ratio:>9.2f} {str(row['bit_equal']):>10} {row['vmap_gap']:>9.1e}")
    if args.out:
        write_results(args.out, rows, command="python benchmarks/training.py " + " ".join(
            f"--{k} {' '.join(map(str, v)) if isinstance(v, list) else v}" for k, v in vars(args).items() if v is not None))


if __name__ == "__main__":
    main()
