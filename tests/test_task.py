import math

import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax import task
from rfqd_jax.state import compose_pose


@pytest.mark.parametrize(
    "local,desc,fit",
    [
        ((1.0, 0.0, 0.0), (1.0, 0.0), 0.0),  # straight ahead, facing forward
        ((-0.5, 0.0, 0.0), (-0.5, 0.0), 0.0),  # straight back, still facing forward
        ((0.5, 0.5, math.pi / 2), (0.5, 0.5), 0.0),  # quarter circle to the left
        ((0.5, -0.5, -math.pi / 2), (0.5, -0.5), 0.0),  # quarter circle to the right
        ((0.0, 0.5, math.pi), (0.0, 0.5), 0.0),  # half circle to the left ends facing back
        ((1.0, 0.0, math.pi / 2), (1.0, 0.0), -math.pi / 2),  # straight but turned 90 degrees
        ((0.5, 0.5, 0.0), (0.5, 0.5), -math.pi / 2),
        ((1.0, 0.0, math.pi), (1.0, 0.0), -math.pi),
    ],
)
def test_analytic_cases(local, desc, fit):
    pose = jnp.asarray(local)
    np.testing.assert_allclose(np.asarray(task.descriptor(pose)), desc, atol=1e-6)
    assert float(task.fitness(pose)) == pytest.approx(fit, abs=1e-5)


def test_fitness_range():
    poses = jnp.asarray(np.random.default_rng(0).uniform(-3, 3, size=(1000, 3)))
    f = np.asarray(task.fitness(poses))
    assert f.min() >= -math.pi - 1e-6 and f.max() <= 0.0


def test_translated_rotated_start_gives_same_result():
    local = jnp.asarray([0.4, 0.3, 2 * math.atan2(0.3, 0.4) - 0.2])
    expected_d, expected_f = task.descriptor(local), task.fitness(local)
    for start in ([0.0, 0.0, 0.0], [1.5, -2.0, 0.7], [-3.0, 4.0, -2.9]):
        start = jnp.asarray(start)
        end = compose_pose(start, local)
        d, f, back = task.evaluate(start, end)
        np.testing.assert_allclose(np.asarray(d), np.asarray(expected_d), atol=1e-5)
        assert float(f) == pytest.approx(float(expected_f), abs=1e-5)
        np.testing.assert_allclose(np.asarray(back), np.asarray(local), atol=1e-5)
    assert float(expected_f) == pytest.approx(-0.2, abs=1e-5)
