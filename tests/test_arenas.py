"""Arena geometry: signed distance, epsilon, its gradient, and column placement, checked by value."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.arenas import (
    build_arena,
    columns,
    epsilon,
    epsilon_gradient,
    inside_safe,
    signed_distance,
    wall_segments,
)
from rfqd_jax.config import ArenaConfig

CIRCLE = build_arena(ArenaConfig(kind="circle", radius=2.0), seed=0)
EMPTY_ROOM = build_arena(ArenaConfig(kind="room", room_size=4.0), seed=0)
# One column of radius 0.2 at (1, 0).
COLUMN_ROOM = build_arena(ArenaConfig(kind="room", room_size=4.0, columns=((1.0, 0.0),), column_radius=0.2), seed=0)


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


@pytest.mark.parametrize(
    "xy, dist",
    [((0.0, 0.0), 2.0), ((1.0, 0.0), 1.0), ((0.0, -1.0), 1.0), ((np.sqrt(2), np.sqrt(2)), 0.0), ((3.0, 0.0), -1.0)],
)
def test_circle_signed_distance_and_epsilon(xy, dist):
    xy = jnp.asarray(xy, jnp.float32)
    assert float(signed_distance(CIRCLE, xy)) == pytest.approx(dist, abs=1e-6)
    assert float(epsilon(CIRCLE, xy, 0.0)) == pytest.approx(dist / 2.0, abs=1e-6)
    assert float(epsilon(CIRCLE, xy, 0.5)) == pytest.approx((dist - 0.5) / 1.5, abs=1e-6)


def test_circle_max_distance_and_inside():
    assert float(CIRCLE.max_distance) == 2.0
    assert float(epsilon(CIRCLE, jnp.zeros(2), 0.3)) == 1.0
    pts = jnp.array([[0.0, 0.0], [1.99, 0.0], [2.0, 0.0], [0.0, -2.5]])
    np.testing.assert_array_equal(np.asarray(inside_safe(CIRCLE, pts)), [True, True, False, False])


def test_circle_gradient_points_to_centre_and_is_finite_at_centre():
    for xy in [(1.0, 0.0), (-0.3, 0.4), (1.2, -1.5), (3.0, 3.0)]:
        g = np.asarray(epsilon_gradient(CIRCLE, jnp.asarray(xy), 0.0))
        np.testing.assert_allclose(_unit(g), -_unit(xy), atol=1e-6)
        assert np.linalg.norm(g) == pytest.approx(0.5, rel=1e-5)  # 1 / max_distance
    np.testing.assert_array_equal(np.asarray(epsilon_gradient(CIRCLE, jnp.zeros(2), 0.0)), [0.0, 0.0])


def test_batched_vmapped_and_jitted_agree():
    pts = jax.random.uniform(jax.random.key(0), (64, 2), minval=-2.5, maxval=2.5)
    direct = signed_distance(COLUMN_ROOM, pts)
    vmapped = jax.vmap(signed_distance, in_axes=(None, 0))(COLUMN_ROOM, pts)
    jitted = jax.jit(jax.vmap(epsilon, in_axes=(None, 0, None)))(COLUMN_ROOM, pts, 0.1)
    np.testing.assert_allclose(direct, vmapped, rtol=1e-6)
    np.testing.assert_allclose(jitted, (direct - 0.1) / (COLUMN_ROOM.max_distance - 0.1), rtol=1e-5, atol=1e-6)
    grads = jax.jit(jax.vmap(epsilon_gradient, in_axes=(None, 0, None)))(COLUMN_ROOM, pts, 0.1)
    assert grads.shape == (64, 2) and bool(jnp.all(jnp.isfinite(grads)))


@pytest.mark.parametrize(
    "xy, dist, grad_dir",
    [
        ((1.9, 0.0), 0.1, (-1.0, 0.0)),  # near the east wall
        ((0.3, -1.8), 0.2, (0.0, 1.0)),  # near the south wall
        ((-1.9, 1.9), 0.1, (1.0, -1.0)),  # north-west corner: both walls equally near
        ((2.5, 0.0), -0.5, (-1.0, 0.0)),  # outside the room
    ],
)
def test_room_walls(xy, dist, grad_dir):
    xy = jnp.asarray(xy, jnp.float32)
    assert float(signed_distance(EMPTY_ROOM, xy)) == pytest.approx(dist, abs=1e-6)
    assert float(epsilon(EMPTY_ROOM, xy, 0.0)) == pytest.approx(dist / 2.0, abs=1e-6)
    assert float(epsilon(EMPTY_ROOM, xy, 0.05)) == pytest.approx((dist - 0.05) / 1.95, abs=1e-6)
    np.testing.assert_allclose(_unit(epsilon_gradient(EMPTY_ROOM, xy, 0.0)), _unit(grad_dir), atol=1e-6)


def test_empty_room_centre():
    assert float(EMPTY_ROOM.max_distance) == 2.0
    assert float(epsilon(EMPTY_ROOM, jnp.zeros(2), 0.2)) == 1.0
    np.testing.assert_array_equal(np.asarray(epsilon_gradient(EMPTY_ROOM, jnp.zeros(2), 0.0)), [0.0, 0.0])


@pytest.mark.parametrize(
    "xy, dist",
    [((1.5, 0.0), 0.3), ((1.0, 0.5), 0.3), ((1.0, 0.1), -0.1), ((0.5, 0.0), 0.3), ((1.3, 0.4), 0.3)],
)
def test_room_column_distance_and_gradient_away_from_column(xy, dist):
    xy = jnp.asarray(xy, jnp.float32)
    assert float(signed_distance(COLUMN_ROOM, xy)) == pytest.approx(dist, abs=1e-6)
    inside = dist > 0
    assert bool(inside_safe(COLUMN_ROOM, xy)) == inside
    g = epsilon_gradient(COLUMN_ROOM, xy, 0.0)
    np.testing.assert_allclose(_unit(g), _unit(np.asarray(xy) - np.array([1.0, 0.0])), atol=1e-5)


def test_room_column_max_distance_from_grid():
    # The largest empty disc touches the west wall, the north (or south) wall and the
    # column: centre (-2 + d, 2 - d) with |centre - (1, 0)| = d + 0.2, i.e.
    # d^2 - 10.4 d + 12.96 = 0.
    d = (10.4 - np.sqrt(10.4**2 - 4 * 12.96)) / 2
    spacing = 4.0 / 1000
    assert d - spacing / np.sqrt(2) <= float(COLUMN_ROOM.max_distance) <= d + 1e-6
    assert float(epsilon(COLUMN_ROOM, jnp.array([-2 + d, 2 - d]), 0.0)) == pytest.approx(1.0, abs=3e-3)


def test_geometry_arrays():
    segs = wall_segments(EMPTY_ROOM)
    assert segs.shape == (4, 2, 2)
    np.testing.assert_allclose(np.abs(segs), 2.0)
    # Each segment lies on one wall: one coordinate constant at +-2.
    assert all(np.isclose(s[0, 0], s[1, 0]) or np.isclose(s[0, 1], s[1, 1]) for s in segs)
    assert wall_segments(CIRCLE).shape == (0, 2, 2)
    np.testing.assert_allclose(columns(COLUMN_ROOM), [[1.0, 0.0]])
    assert columns(EMPTY_ROOM).shape == (0, 2)
    assert COLUMN_ROOM.column_centres.shape == EMPTY_ROOM.column_centres.shape  # shared padded shape


def _gaps(arena, config):
    c = columns(arena)
    r, h = config.column_radius, config.room_size / 2
    to_start = np.linalg.norm(c, axis=-1) - r
    to_walls = h - np.abs(c).max(axis=-1) - r
    pair = np.linalg.norm(c[:, None] - c[None], axis=-1) - 2 * r
    pair = pair[~np.eye(len(c), dtype=bool)]
    return to_start, to_walls, pair


@pytest.mark.parametrize("num_columns, clearance", [(5, 0.6), (15, 0.4)])
def test_random_columns_deterministic_and_clear(num_columns, clearance):
    config = ArenaConfig(kind="room", num_columns=num_columns, column_clearance=clearance)
    a, b, other = build_arena(config, seed=3), build_arena(config, seed=3), build_arena(config, seed=4)
    np.testing.assert_array_equal(columns(a), columns(b))
    assert not np.allclose(columns(a), columns(other))
    assert columns(a).shape == (num_columns, 2)
    for gaps in _gaps(a, config):
        assert gaps.min() >= clearance
    # The start keeps its clearance: epsilon there is positive.
    assert float(signed_distance(a, jnp.zeros(2))) >= clearance
    # The stored max is a grid maximum, close to (and not above) a finer local search.
    pts = jax.random.uniform(jax.random.key(1), (20000, 2), minval=-2.0, maxval=2.0)
    assert float(jnp.max(signed_distance(a, pts))) <= float(a.max_distance) + 3e-3


def test_impossible_column_layout_raises():
    config = ArenaConfig(kind="room", room_size=1.0, num_columns=3, column_radius=0.2, column_clearance=0.3)
    with pytest.raises(ValueError, match="cannot place 3 columns"):
        build_arena(config, seed=0)


def test_invalid_configurations_raise():
    with pytest.raises(ValueError, match="covers the start"):
        build_arena(ArenaConfig(kind="room", columns=((0.1, 0.0),)), seed=0)
    with pytest.raises(ValueError, match="num_columns"):
        build_arena(ArenaConfig(kind="room", columns=((1.0, 1.0),), num_columns=2), seed=0)
    with pytest.raises(ValueError, match="beta"):
        build_arena(ArenaConfig(kind="circle", radius=1.0, beta=1.0), seed=0)


def test_many_columns_grow_capacity():
    centres = tuple((1.5 * np.cos(a), 1.5 * np.sin(a)) for a in np.linspace(0, 2 * np.pi, 20, endpoint=False))
    arena = build_arena(ArenaConfig(kind="room", columns=centres, column_radius=0.1), seed=0)
    assert arena.column_centres.shape == (20, 2) and int(arena.column_mask.sum()) == 20
