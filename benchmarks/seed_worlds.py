"""S seeds' C worlds: one evaluation step for S robots in one rollout call, against S robots
stepped one after the other and against the floor.

Per scene (the circle; the pinned room with 15 seeded columns, contact sensors read per physics
step) and per S = 1, 2, 4, ... up to this process's cores, the median wall time of:

- ``one_call``: ``MujocoSeedWorlds(S scenes).execute(params (S, 36))``, the runner's world step
  (gait targets, one ``mujoco.batch`` rollout on min(S, cores) threads, outcome summary, rollback check);
- ``sequential``: S one-robot ``MujocoWorld`` executing their rows in turn (as the worlds were stepped before);
- ``floor``: ``mujoco.rollout.rollout`` of ONE robot's behaviour with the same controls: the bare
  physics of one behaviour, no Python around it, the time S robots on S cores can approach;
- ``floor_parallel``: the S robots' behaviours as bare physics in one ``mujoco.rollout.Rollout`` call
  on the same threads: what the machine's cores give S parallel simulations at the time (on a shared
  machine other jobs take cores, and this rises above ``floor``).

Every timed call starts from the same saved state (restored outside the timing), the cases take
turns within each repeat so that a change of machine load touches all of them. Prints a table,
writes JSON.

    python benchmarks/seed_worlds.py --repeats 20 --out benchmarks/results/seed_worlds_cpu.json
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import mujoco
import numpy as np
from harness import write_results
from mujoco import rollout

from rfqd_jax import arenas
from rfqd_jax.config import load_config
from rfqd_jax.world.mujoco_world import MujocoSeedWorlds, MujocoWorld, thread_count
from rfqd_jax.world.scene import build_scene
from rfqd_jax.world.timing import BehaviourTiming

PINNED_ROOM = [
    "arena.kind=room", "arena.room_size=4.0", "arena.num_columns=15", "arena.column_radius=0.15",
    "arena.column_clearance=0.4", "arena.beta=0.3",
]
"""The rooms experiment's arena (``tests/helpers.py``): 15 seeded columns per seed."""

SCENES = {"circle": [], "room": PINNED_ROOM}


def _robot_counts(cores: int) -> list[int]:
    counts, s = [], 1
    while s <= cores:
        counts.append(s)
        s *= 2
    return counts if counts[-1] == cores else counts + [cores]


def _measure(scene_name: str, robots: int, repeats: int) -> dict:
    config = load_config(None, SCENES[scene_name])
    scenes = [build_scene(config.world, config.arena, arenas.columns(arenas.build_arena(config.arena, s))) for s in range(robots)]
    together = MujocoSeedWorlds(scenes, config.world, config.controller)
    alone = [MujocoWorld(s, config.world, config.controller) for s in scenes]
    params = np.random.default_rng(0).uniform(size=(robots, 36)).astype(np.float32)
    start, starts = together.get_state(), [w.get_state() for w in alone]
    # the floor: robot 0's behaviour as bare physics, controls made by the world's own gait targets
    timing = BehaviourTiming.from_config(config.world)
    model, data = scenes[0].model, mujoco.MjData(scenes[0].model)
    actions = np.asarray(together._targets(params[:1]), np.float64)
    ctrl = together._controls(actions)
    full = np.empty((1, mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_FULLPHYSICS)))
    mujoco.mj_setState(model, data, start["mujoco_state"][0], mujoco.mjtState.mjSTATE_INTEGRATION)
    mujoco.mj_getState(model, data, full[0], mujoco.mjtState.mjSTATE_FULLPHYSICS)
    warm = data.qacc_warmstart.copy()[None]
    pool = rollout.Rollout(nthread=together.threads if robots > 1 else 0)
    all_ctrl = together._controls(np.asarray(together._targets(params), np.float64))
    pool_data = [mujoco.MjData(m) for m in [s.model for s in scenes][: max(1, together.threads)]]
    all_full = np.repeat(full, robots, axis=0)
    all_warm = np.repeat(warm, robots, axis=0)
    assert ctrl.shape[1] == (timing.settle_steps + timing.gait_steps) * timing.substeps

    def one_call() -> None:
        together.execute(params)

    def sequential() -> None:
        for world, row in zip(alone, params):
            world.execute(row)

    def floor() -> None:
        rollout.rollout(model, data, full, ctrl, initial_warmstart=warm)

    def floor_parallel() -> None:
        pool.rollout([s.model for s in scenes], pool_data, all_full, all_ctrl, initial_warmstart=all_warm)

    def restore() -> None:
        together.set_state(start)
        for world, saved in zip(alone, starts):
            world.set_state(saved)

    cases = {"one_call": one_call, "sequential": sequential, "floor": floor, "floor_parallel": floor_parallel}
    times: dict[str, list[float]] = {name: [] for name in cases}
    for name, fn in cases.items():  # warm-up: compilations of the jitted helpers
        restore()
        fn()
    for _ in range(repeats):
        for name, fn in cases.items():
            restore()
            t = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - t)
    pool.close()
    ms = {name: 1e3 * statistics.median(ts) for name, ts in times.items()}
    return {
        "scene": scene_name, "robots": robots, "threads": together.threads, "repeats": repeats,
        "one_call_ms": ms["one_call"], "sequential_ms": ms["sequential"], "floor_ms": ms["floor"],
        "floor_parallel_ms": ms["floor_parallel"], "one_call_over_floor_parallel": ms["one_call"] / ms["floor_parallel"],
        "one_call_over_floor": ms["one_call"] / ms["floor"], "sequential_over_one_call": ms["sequential"] / ms["one_call"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, nargs="+", default=None, help="values of S (default 1, 2, 4, ... up to the cores)")
    parser.add_argument("--scenes", nargs="+", choices=sorted(SCENES), default=["circle", "room"])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--out", default=None, help="JSON output path")
    args = parser.parse_args()
    cores = thread_count(0, 1 << 20)
    rows = [_measure(scene, s, args.repeats) for scene in args.scenes for s in args.robots or _robot_counts(cores)]
    ones = {r["scene"]: r["one_call_ms"] for r in rows if r["robots"] == 1}
    print(f"{'scene':<7} {'S':>3} {'threads':>7} {'one call ms':>12} {'/ S=1':>6} {'sequential ms':>14} {'floor ms':>9} "
          f"{'S floors ms':>12} {'call/floor':>10}")
    for r in rows:
        r["one_call_over_one_robot"] = r["one_call_ms"] / ones[r["scene"]] if r["scene"] in ones else None
        ratio = f"{r['one_call_over_one_robot']:.2f}" if r["one_call_over_one_robot"] else "-"
        print(f"{r['scene']:<7} {r['robots']:>3} {r['threads']:>7} {r['one_call_ms']:>12.2f} {ratio:>6} "
              f"{r['sequential_ms']:>14.2f} {r['floor_ms']:>9.2f} {r['floor_parallel_ms']:>12.2f} {r['one_call_over_floor']:>10.2f}")
    if args.out:
        write_results(args.out, rows, cores=cores, mujoco=mujoco.__version__, load_average=os.getloadavg())


if __name__ == "__main__":
    main()
