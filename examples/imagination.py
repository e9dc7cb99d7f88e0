"""From the simulator to imagined behaviours: world -> replay buffer -> ensemble -> imagination.

What it shows: the model-based half of RF-QD with the library's public pieces.

1. :func:`rfqd_jax.world.make_world` builds the MuJoCo (C) world; a few random gaits are
   executed one after the other from wherever the robot stands (no reset).
2. Every gait's control-rate trajectory enters a replay buffer
   (:func:`rfqd_jax.model.add_trajectory`) as transitions of ``model.model_step`` steps.
3. The probabilistic ensemble is trained on it with early stopping (:func:`rfqd_jax.model.train`).
4. A batch of new random gaits is imagined from the mean gait-start state
   (:func:`rfqd_jax.algorithms.imagined_qd.predict`): end pose, descriptor, fitness and the
   members' disagreement for each, without touching the simulator.
5. The imagined candidates are then executed for real, and predicted and real end poses
   (start frame: x forward, y left, yaw) are compared, for the most confident candidate
   (lowest disagreement) and on average against a model that predicts no motion. With a
   few dozen gaits the ensemble has learned the one-step dynamics (its hold-out error falls)
   but its 3 s rollouts are not yet better than "no motion"; the reset-free loop retrains
   it on every behaviour it executes (``loop.retrain_every``), thousands over a run.

Run it (well under a minute on a 2-core CPU)::

    python examples/imagination.py
    python examples/imagination.py --gaits 60 --candidates 32 model.hidden_sizes=[128,128] model.max_epochs=50

Trailing ``KEY=VALUE`` arguments override the run config, as for ``python -m rfqd_jax.train``.
"""

from __future__ import annotations

import argparse

import jax
import numpy as np

from rfqd_jax.algorithms.imagined_qd import ImaginationSetup, predict
from rfqd_jax.config import load_config
from rfqd_jax.model import add_trajectory, init_buffer, init_model_state, train
from rfqd_jax.seed_axis import stack_trees, take_seed
from rfqd_jax.world import make_world

SMALL = ["model.hidden_sizes=[32, 32]", "model.max_epochs=20", "model.model_step=10", "model.replay_capacity=20000"]
"""Model sizes of the example: small enough to train in seconds on a CPU."""


def main(argv: list[str] | None = None) -> dict:
    """Run the pipeline; returns the training report, the predictions and the real outcomes."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--gaits", type=int, default=24, help="random gaits executed to fill the buffer (default 24)")
    parser.add_argument("--candidates", type=int, default=16, help="random gaits imagined, then executed (default 16)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="config overrides, e.g. model.max_epochs=10")
    args = parser.parse_args(argv)
    config = load_config(None, [*SMALL, f"seed={args.seed}", *args.overrides])

    world = make_world(config)
    key_gaits, key_model, key_train, key_candidates = jax.random.split(jax.random.key(config.seed), 4)
    buffer = init_buffer(config.model.replay_capacity, config.model.model_step)
    start_states = []
    for params in jax.random.uniform(key_gaits, (args.gaits, 36)):
        result = world.execute(params)
        buffer = add_trajectory(buffer, result.trajectory, config.model.model_step)
        start_states.append(np.asarray(result.trajectory.states[0]))
    print(f"executed {args.gaits} random gaits: {int(buffer.count)} transitions in the buffer, robot now at "
          f"x={float(world.pose[0]):+.2f} y={float(world.pose[1]):+.2f} m")

    # the trainer takes models on a leading seed axis: this run is the one seed of S = 1
    one = stack_trees([init_model_state(key_model, config.model)]), stack_trees([buffer]), key_train[None]
    model_states, (report,) = train(*one, config.model)
    model_state = take_seed(model_states, 0)
    print(f"trained the {config.model.ensemble_size}-member ensemble for {report.epochs} epochs on "
          f"{report.num_train} transitions: hold-out MSE {report.initial_loss:.3f} -> {report.best_loss:.3f}")

    setup = ImaginationSetup.from_config(config)
    candidates = jax.random.uniform(key_candidates, (args.candidates, 36))
    prediction = jax.device_get(predict(model_state, candidates, np.mean(start_states, axis=0), setup))
    print(f"imagined {args.candidates} gaits: {int(prediction.valid.sum())} valid, disagreement "
          f"{prediction.disagreement.min():.3f} to {prediction.disagreement.max():.3f}")

    real = np.stack([np.asarray(world.execute(params).local_end_pose) for params in candidates])
    chosen = int(np.argmin(np.where(prediction.valid, prediction.disagreement, np.inf)))
    print(f"most confident candidate {chosen}: predicted end pose {np.round(prediction.final_pose[chosen], 3)}, "
          f"real {np.round(real[chosen], 3)} (x, y m, yaw rad)")
    model_error = np.linalg.norm(prediction.final_pose[:, :2] - real[:, :2], axis=-1)
    still_error = np.linalg.norm(real[:, :2], axis=-1)
    print(f"mean end-position error over the {args.candidates} candidates: model {model_error.mean():.3f} m, "
          f"'no motion' {still_error.mean():.3f} m")
    return {
        "report": report,
        "num_transitions": int(buffer.count),
        "predicted_end_pose": prediction.final_pose,
        "disagreement": prediction.disagreement,
        "valid": prediction.valid,
        "real_end_pose": real,
        "chosen": chosen,
        "model_error": float(model_error.mean()),
        "still_error": float(still_error.mean()),
    }


if __name__ == "__main__":
    main()
