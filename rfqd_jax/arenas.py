"""Safe regions in the world frame and the paper's safety measure epsilon (eq. 2).

The robot starts at the world origin. An :class:`Arena` is either

* ``"circle"``: the safe region is the disc of radius ``r`` around the start (a flat
  floor, no physical boundary), or
* ``"room"``: a closed square room of side ``2 * h`` centred on the start, walls on
  ``x = +-h`` and ``y = +-h``,

and in both kinds a set of vertical column obstacles (discs of one radius in the
plane). The unsafe set Omega is everything outside the boundary plus the columns.

:func:`signed_distance` is the distance to Omega, positive in the safe region and
negative inside Omega, composed with ``min`` from the boundary and every column so that
``jax.grad`` gives its gradient for any layout. Columns live in a fixed-size padded
array with a mask, so arenas with 0, 5, 10 or 15 columns share shapes (and compiled
code) up to :data:`DEFAULT_COLUMN_CAPACITY` columns.

Room walls are treated as half-planes: inside the room this is the exact distance to
the wall segments; outside (unreachable for a robot in a closed room) it is minus the
Chebyshev distance to the square, still negative and still increasing towards the room.
"""

from __future__ import annotations

import flax.struct
import jax
import jax.numpy as jnp
import numpy as np

from rfqd_jax.config import ArenaConfig, ConfigError
from rfqd_jax.types import Array

DEFAULT_COLUMN_CAPACITY = 16
"""Padded column slots of every arena (more are allocated when a layout needs them)."""

DEFAULT_GRID_POINTS = 1001
"""Grid points per axis for the numerical maximum of the signed distance."""

_PLACEMENT_RESTARTS = 200
_PLACEMENT_SAMPLES = 2048


@flax.struct.dataclass
class Arena:
    """Geometry of the safe region (world frame, start pose at the origin).

    Attributes:
        kind: ``"circle"`` or ``"room"`` (static: it selects code, not values).
        half_extent: () circle radius, or half the side of the room (m).
        column_centres: (K, 2) column centres; padded slots hold zeros.
        column_mask: (K,) which column slots hold a column.
        column_radius: () radius of every column (m).
        max_distance: () maximum of :func:`signed_distance` over the arena, the
            denominator of epsilon (before the offset beta).
    """

    kind: str = flax.struct.field(pytree_node=False)
    half_extent: Array
    column_centres: Array
    column_mask: Array
    column_radius: Array
    max_distance: Array


def _safe_norm(v: Array) -> Array:
    """Euclidean norm over the last axis whose gradient at 0 is 0 (not NaN)."""
    sq = jnp.sum(v * v, axis=-1)
    positive = sq > 0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, sq, 1.0)), 0.0)


def _boundary_distance(kind: str, half_extent: Array, xy: Array) -> Array:
    """Signed distance (...,) from points (..., 2) to the outer boundary of the arena."""
    if kind == "circle":
        return half_extent - _safe_norm(xy)
    walls = jnp.stack(
        [half_extent - xy[..., 0], half_extent + xy[..., 0], half_extent - xy[..., 1], half_extent + xy[..., 1]],
        axis=-1,
    )
    return jnp.min(walls, axis=-1)


def signed_distance(arena: Arena, xy: Array) -> Array:
    """Signed distance from points to the unsafe set Omega.

    Args:
        arena: the arena.
        xy: (..., 2) world positions.

    Returns:
        (...,) distance, positive in the safe region, negative inside Omega. Where
        several pieces of Omega are equally near, ``jax.grad`` averages their
        gradients (zero at the circle's centre and the empty room's centre).
    """
    xy = jnp.asarray(xy)
    boundary = _boundary_distance(arena.kind, arena.half_extent, xy)
    to_columns = _safe_norm(xy[..., None, :] - arena.column_centres) - arena.column_radius
    to_columns = jnp.where(arena.column_mask, to_columns, jnp.inf)
    return jnp.min(jnp.concatenate([boundary[..., None], to_columns], axis=-1), axis=-1)


def epsilon(arena: Arena, xy: Array, beta: Array | float) -> Array:
    """Exploration parameter of paper eq. 2: ``(dist - beta) / (max dist - beta)``.

    Args:
        arena: the arena; ``beta < arena.max_distance`` is required.
        xy: (..., 2) world positions.
        beta: () offset that tightens the margin to Omega (m).

    Returns:
        (...,) epsilon: 1 at the safest point, 0 at distance ``beta`` from Omega,
        negative closer than that. The safe region itself does not depend on beta.
    """
    return (signed_distance(arena, xy) - beta) / (arena.max_distance - beta)


def epsilon_gradient(arena: Arena, xy: Array, beta: Array | float) -> Array:
    """Gradient (2,) of :func:`epsilon` at one position ``xy`` (2,), by ``jax.grad``."""
    return jax.grad(epsilon, argnums=1)(arena, jnp.asarray(xy, jnp.result_type(float)), beta)


def inside_safe(arena: Arena, xy: Array) -> Array:
    """Whether points (..., 2) lie in the safe region, ``signed_distance > 0`` (beta-free)."""
    return signed_distance(arena, xy) > 0


def wall_segments(arena: Arena) -> np.ndarray:
    """Room walls as (W, 2, 2) segment end points, counter-clockwise; (0, 2, 2) for a circle."""
    if arena.kind == "circle":
        return np.zeros((0, 2, 2))
    h = float(arena.half_extent)
    corners = np.array([[h, -h], [h, h], [-h, h], [-h, -h]])
    return np.stack([corners, np.roll(corners, -1, axis=0)], axis=1)


def columns(arena: Arena) -> np.ndarray:
    """Centres (n, 2) of the arena's columns (padding removed); radius is ``arena.column_radius``."""
    return np.asarray(arena.column_centres)[np.asarray(arena.column_mask)]


def _place_columns(config: ArenaConfig, half_extent: float, seed: int) -> np.ndarray:
    """Seeded rejection sampling of ``config.num_columns`` centres (n, 2).

    Every clearance is a free gap between surfaces: column surface to the start point,
    to another column's surface, and to the boundary are all at least
    ``config.column_clearance``. Columns are placed one at a time from batches of
    uniform samples; a layout that gets stuck restarts, and after
    ``_PLACEMENT_RESTARTS`` restarts a ``ValueError`` says what did not fit.
    """
    rng = np.random.default_rng(seed)
    r, gap, n = config.column_radius, config.column_clearance, config.num_columns
    best = 0
    for _ in range(_PLACEMENT_RESTARTS):
        placed: list[np.ndarray] = []
        while len(placed) < n:
            samples = rng.uniform(-half_extent, half_extent, size=(_PLACEMENT_SAMPLES, 2))
            ok = np.asarray(_boundary_distance(config.kind, half_extent, samples)) - r >= gap
            ok &= np.linalg.norm(samples, axis=-1) - r >= gap
            if placed:
                apart = np.linalg.norm(samples[:, None, :] - np.stack(placed)[None], axis=-1) - 2 * r
                ok &= np.all(apart >= gap, axis=-1)
            if not ok.any():
                break
            placed.append(samples[np.argmax(ok)])
        if len(placed) == n:
            return np.stack(placed)
        best = max(best, len(placed))
    raise ConfigError(
        f"arena: cannot place {n} columns of radius {r} with clearance {gap} in a {config.kind} of "
        f"half-extent {half_extent} (at most {best} fitted after {_PLACEMENT_RESTARTS} seeded restarts); "
        "lower arena.num_columns, arena.column_radius or arena.column_clearance"
    )


def _grid_max_distance(arena: Arena, grid_points: int) -> float:
    """Maximum of the signed distance over a ``grid_points`` x ``grid_points`` grid.

    The grid spans the bounding square ``[-half_extent, half_extent]^2`` (spacing
    ``2 * half_extent / (grid_points - 1)``, 4 mm for the 4 m room by default); the
    signed distance is 1-Lipschitz, so the result is below the true maximum by at most
    spacing / sqrt(2).
    """
    axis = jnp.linspace(-arena.half_extent, arena.half_extent, grid_points)
    rows = jnp.stack(jnp.meshgrid(axis, axis, indexing="ij"), axis=-1)
    return float(jnp.max(_row_max_distance(arena, rows)))


@jax.jit
def _row_max_distance(arena: Arena, rows: Array) -> Array:
    """Maximum signed distance (R,) along each row of points (R, P, 2), one row at a time."""
    return jax.lax.map(lambda row: jnp.max(signed_distance(arena, row)), rows)


def build_arena(
    config: ArenaConfig,
    seed: int,
    column_capacity: int = DEFAULT_COLUMN_CAPACITY,
    grid_points: int = DEFAULT_GRID_POINTS,
) -> Arena:
    """Build the arena of ``config``; host-side, call outside ``jit``.

    Columns are ``config.columns`` when given (then ``num_columns`` must be 0 or their
    count), else ``config.num_columns`` seeded random ones (deterministic for ``seed``).
    ``max_distance`` is exact without columns (the centre: ``radius`` or
    ``room_size / 2``); with columns it is the maximum over a ``grid_points`` squared
    grid spanning the arena's bounding square: spacing ``2 * half_extent /
    (grid_points - 1)`` (4 mm for the 4 m room by default), at most spacing / sqrt(2)
    below the true maximum because the signed distance is 1-Lipschitz (so epsilon may
    exceed 1 by that much over ``max_distance - beta`` near the safest point).

    Args:
        config: arena settings.
        seed: seed of the random column layout.
        column_capacity: padded column slots (raised to the column count if smaller).
        grid_points: grid points per axis for the numerical ``max_distance``.

    Raises:
        ConfigError: inconsistent columns, a column covering the start, a layout that does
            not fit, or ``config.beta`` not below ``max_distance`` (settings only the built
            arena can check: the CLI reports them as it does any config error).
    """
    half_extent = config.radius if config.kind == "circle" else config.room_size / 2
    if config.columns:
        if config.num_columns not in (0, len(config.columns)):
            raise ConfigError(
                f"arena.num_columns: {config.num_columns} disagrees with the {len(config.columns)} "
                "explicit arena.columns; set it to 0 or to their count"
            )
        centres = np.asarray(config.columns, dtype=np.float64).reshape(-1, 2)
        covering = np.linalg.norm(centres, axis=-1) <= config.column_radius
        if covering.any():
            raise ConfigError(f"arena.columns: column {int(np.argmax(covering))} covers the start pose (origin)")
    elif config.num_columns > 0:
        centres = _place_columns(config, half_extent, seed)
    else:
        centres = np.zeros((0, 2))
    count = len(centres)
    capacity = max(column_capacity, count)
    padded = np.zeros((capacity, 2), dtype=np.float32)
    padded[:count] = centres
    arena = Arena(
        kind=config.kind,
        half_extent=jnp.float32(half_extent),
        column_centres=jnp.asarray(padded),
        column_mask=jnp.arange(capacity) < count,
        column_radius=jnp.float32(config.column_radius),
        max_distance=jnp.float32(half_extent),
    )
    if count:
        arena = arena.replace(max_distance=jnp.float32(_grid_max_distance(arena, grid_points)))
    if not config.beta < float(arena.max_distance):
        raise ConfigError(
            f"arena.beta: {config.beta} must be below the largest distance to the unsafe set "
            f"({float(arena.max_distance):.4f} m) or epsilon is undefined"
        )
    return arena
