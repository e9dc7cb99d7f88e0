"""Recovery: the archive entry projected to bring the robot back inside wins."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from rfqd_jax.arenas import build_arena
from rfqd_jax.config import ArenaConfig
from rfqd_jax.selection.recovery import recover

CIRCLE = build_arena(ArenaConfig(kind="circle", radius=2.0), seed=0)
ROOM = build_arena(ArenaConfig(kind="room", columns=((1.0, 0.0),), column_radius=0.2), seed=0)

# Archive entries (start frame): forward, backward, left, turn on the spot, far backward.
ENTRIES = jnp.array(
    [[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0], [0.0, 0.5, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]], jnp.float32
)


def test_outside_facing_away_the_backward_entry_wins():
    filled = jnp.array([True, True, True, True, False])  # the far-backward slot is empty
    r = recover(jnp.array([2.3, 0.0, 0.0]), ENTRIES, filled, CIRCLE)
    assert int(r.index) == 1
    np.testing.assert_allclose(r.end_pose, [1.8, 0.0, 0.0], atol=1e-6)
    assert float(r.end_distance) == pytest.approx(0.2, abs=1e-6)
    assert float(r.improvement) == pytest.approx(0.5, abs=1e-6)


def test_outside_facing_the_centre_the_forward_entry_wins():
    filled = jnp.array([True, True, True, True, False])
    r = recover(jnp.array([0.0, -2.3, np.pi / 2]), ENTRIES, filled, CIRCLE)
    assert int(r.index) == 0
    np.testing.assert_allclose(r.end_pose[:2], [0.0, -1.8], atol=1e-6)


def test_filled_entries_only_and_biggest_improvement():
    filled = jnp.ones(5, bool)
    assert int(recover(jnp.array([2.3, 0.0, 0.0]), ENTRIES, filled, CIRCLE).index) == 4
    # Nothing helps: only the forward entry is stored, and it walks farther out.
    only_forward = jnp.array([True, False, False, False, False])
    r = recover(jnp.array([2.3, 0.0, 0.0]), ENTRIES, only_forward, CIRCLE)
    assert int(r.index) == 0 and float(r.improvement) < 0


def test_room_recovery_backs_out_of_a_column():
    # Robot at (0.85, 0) facing +x, 5 cm inside the column's disc: backing off wins.
    r = recover(jnp.array([0.85, 0.0, 0.0]), ENTRIES, jnp.array([True, True, True, True, False]), ROOM)
    assert int(r.index) == 1
    assert float(r.end_distance) == pytest.approx(0.45, abs=1e-6)  # (0.35, 0): 0.65 - 0.2 to the column
