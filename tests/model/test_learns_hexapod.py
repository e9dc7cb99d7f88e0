"""The ensemble learns the simulated hexapod: held-out accuracy and disagreement out of distribution.

Behaviours come from the MuJoCo C world (far faster than MJX for one robot on the CPU), each
from the reset pose, so every gait starts from the same settled stance. The model trains
only on genotypes with every gene in [0, 0.5]; it is tested on 50 unseen genotypes of that
region and on 50 genotypes with every gene in [0.5, 1].

Measured on the 2-core CPU (2026-12-13, seed below): held-out mean final-displacement error
0.47 of the rms displacement spread (0.52 on an H100 with jax 0.11.2; training seed 2 gave
0.65 on the CPU; predicting the training mean gives 0.90, linear or 20-nearest-neighbour
regression on the genotype 0.88-0.92); median disagreement 1.5 in distribution against 5.5
out of it.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.config import ArenaConfig, ControllerConfig, ModelConfig, WorldConfig
from rfqd_jax.model.imagination import imagine
from rfqd_jax.model.model_state import init_model_state
from rfqd_jax.model.replay_buffer import add_trajectories, init_buffer
from rfqd_jax.model.training import train
from rfqd_jax.seed_axis import stack_trees, take_seed
from rfqd_jax.world.base import BehaviourResult
from rfqd_jax.world.mujoco_world import MujocoWorld
from rfqd_jax.world.scene import build_scene

NUM_TRAIN, NUM_TEST = 300, 50
# Sized for the CPU: model step 5 (60 model steps per gait), small hidden layers, larger lr.
CONFIG = ModelConfig(
    model_step=5,
    hidden_sizes=(128, 128),
    batch_size=256,
    learning_rate=3e-3,
    steps_per_epoch=50,
    max_epochs=60,
    replay_capacity=NUM_TRAIN * 300 // 5,
)
SEED = 1
pytestmark = pytest.mark.slow


def collect(world: MujocoWorld, params: np.ndarray) -> BehaviourResult:
    """Execute each genotype from the reset pose; results stacked on a leading axis."""
    results = []
    for p in params:
        world.reset()
        results.append(world.execute(jnp.asarray(p)))
    return jax.tree.map(lambda *x: np.stack(x), *results)


@pytest.fixture(scope="module")
def learned():
    """Collect behaviours, train on the [0, 0.5] ones, imagine the held-out ones of both regions."""
    world_config = WorldConfig()
    world = MujocoWorld(build_scene(world_config, ArenaConfig()), world_config, ControllerConfig())
    rng = np.random.default_rng(0)
    inside_params = rng.uniform(0.0, 0.5, (NUM_TRAIN + NUM_TEST, 36)).astype(np.float32)
    outside_params = rng.uniform(0.5, 1.0, (NUM_TEST, 36)).astype(np.float32)
    inside, outside = collect(world, inside_params), collect(world, outside_params)
    train_traj = jax.tree.map(lambda x: jnp.asarray(x[:NUM_TRAIN]), inside.trajectory)
    buffer = add_trajectories(init_buffer(CONFIG.replay_capacity, CONFIG.model_step), train_traj, CONFIG.model_step)
    one = stack_trees([init_model_state(jax.random.key(SEED), CONFIG)]), stack_trees([buffer]), jax.random.key(SEED + 100)[None]
    states, (report,) = train(*one, CONFIG)
    state = take_seed(states, 0)
    start = jnp.asarray(inside.trajectory.states[:NUM_TRAIN, 0].mean(axis=0))  # the settled stance
    steps = inside.trajectory.actions.shape[1]

    def predict(params):
        return imagine(state, jnp.asarray(params), start, CONFIG, ControllerConfig(), world_config.ctrl_dt, steps)

    return {
        "buffer": buffer,
        "report": report,
        "inside": inside,
        "outside": outside,
        "held_out": predict(inside_params[NUM_TRAIN:]),
        "unseen_region": predict(outside_params),
    }


def test_data_and_training(learned):
    inside, buffer, report = learned["inside"], learned["buffer"], learned["report"]
    assert not bool(np.any(inside.nan)) and not bool(np.any(learned["outside"].nan))
    assert int(buffer.count) == NUM_TRAIN * 300 // CONFIG.model_step and int(buffer.num_rejected) == 0
    assert report.best_loss < 0.1 * report.initial_loss, report


def test_held_out_final_displacement_error_below_spread(learned):
    true = learned["inside"].local_end_pose[NUM_TRAIN:, :2]
    pred = learned["held_out"]
    assert bool(np.all(pred.valid))
    error = np.linalg.norm(np.asarray(pred.final_pose[:, :2]) - true, axis=1)
    spread = np.sqrt(np.mean(np.sum((true - true.mean(axis=0)) ** 2, axis=1)))
    train_mean = learned["inside"].local_end_pose[:NUM_TRAIN, :2].mean(axis=0)
    baseline = np.linalg.norm(true - train_mean, axis=1).mean()
    print(f"held-out error / spread = {error.mean() / spread:.3f}; training-mean predictor {baseline / spread:.3f}")
    assert error.mean() < 0.75 * spread
    assert error.mean() < 0.85 * baseline


def test_disagreement_larger_in_unseen_parameter_region(learned):
    seen = np.asarray(learned["held_out"].disagreement)
    unseen = np.asarray(learned["unseen_region"].disagreement)
    print(f"median disagreement: held-out {np.median(seen):.2f}, unseen region {np.median(unseen):.2f}")
    assert np.median(unseen) > 2.0 * np.median(seen)
    assert np.mean(unseen > np.median(seen)) > 0.9
