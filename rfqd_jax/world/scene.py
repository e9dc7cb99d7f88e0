"""Build the simulated scene: the hexapod MJCF plus the arena's walls and columns.

Walls and columns are real geoms with explicit contact pairs against the torso and the
feet, so a collision is a real contact. Each obstacle also carries a contact sensor that reads
the smallest distance of its contacts, so a simulation stepped in C (``mujoco.batch``) reports
a collision per physics step in its sensor data. The same compiled ``mujoco.MjModel`` feeds
both backends (MuJoCo C and MJX).
"""

from __future__ import annotations

from dataclasses import dataclass
from importlib import resources

import mujoco
import numpy as np

from rfqd_jax.config import ArenaConfig, WorldConfig

ROBOT_CONTACT_GEOMS = ("torso",) + tuple(f"foot_{i}" for i in range(6))


def hexapod_xml_path() -> str:
    """Path of the packaged MJCF robot: ``assets/hexapod.xml`` of the repository, which the package
    reaches through ``rfqd_jax/assets`` (a link in a checkout, a copy in a built wheel)."""
    return str(resources.files("rfqd_jax") / "assets" / "hexapod.xml")


@dataclass(frozen=True)
class Scene:
    """A compiled scene and the ids the worlds need.

    Attributes:
        model: the compiled MuJoCo model (timestep and solver from the world config).
        obstacle_geoms: (K,) geom ids of walls and columns (empty in the circle arena).
        torso_body: body id of the torso.
        obstacle_sensors: (K,) indices into ``sensordata`` of the obstacles' contact distances, in
            the order of ``obstacle_geoms``: negative while a contact of that obstacle penetrates.
    """

    model: mujoco.MjModel
    obstacle_geoms: np.ndarray
    torso_body: int
    obstacle_sensors: np.ndarray


_CONTACT_DIST = 1 << int(mujoco.mjtConDataField.mjCONDATA_DIST)
_REDUCE_MINDIST = 1
"""The contact sensor's ``reduce="mindist"``: of the matched contacts, the one of smallest distance."""


def _add_obstacle_pairs(spec: mujoco.MjSpec, name: str) -> None:
    """Contact pairs of the obstacle ``name`` with the robot, and a sensor of their penetration.

    The sensor (MJCF ``<contact geom1=name num="1" reduce="mindist" data="dist"/>``) matches
    every contact of the obstacle, i.e. those of its pairs, and reads the smallest ``dist`` (0
    without a contact): it is negative exactly when some contact of the obstacle penetrates.
    """
    for robot_geom in ROBOT_CONTACT_GEOMS:
        spec.add_pair(name=f"{name}_{robot_geom}", geomname1=name, geomname2=robot_geom)
    spec.add_sensor(
        name=f"{name}_contact", type=mujoco.mjtSensor.mjSENS_CONTACT, objtype=mujoco.mjtObj.mjOBJ_GEOM, objname=name,
        intprm=[_CONTACT_DIST, _REDUCE_MINDIST, 1],
    )


FLOOR_SQUARE_M = 0.25
"""Side of one square of the floor's checker pattern in videos (about the robot's length)."""


def _add_visual_assets(spec: mujoco.MjSpec) -> None:
    """A checker texture on the floor, so that motion shows in a video whose camera follows the robot.

    Textures and materials change only what a renderer draws: the compiled physics is the same.
    """
    spec.add_texture(
        name="floor_checker", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.85], rgb2=[0.6, 0.62, 0.67], mark=mujoco.mjtMark.mjMARK_EDGE, markrgb=[0.3, 0.3, 0.35],
        width=256, height=256,
    )
    material = spec.add_material(name="floor_checker", texuniform=True, texrepeat=[0.5 / FLOOR_SQUARE_M] * 2)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor_checker"
    floor = spec.geom("floor")
    floor.material = "floor_checker"
    floor.rgba = [1.0, 1.0, 1.0, 1.0]


def build_scene(world: WorldConfig, arena: ArenaConfig, columns: np.ndarray | None = None, visual: bool = False) -> Scene:
    """Compile the hexapod plus arena obstacles.

    Args:
        world: timestep and solver iterations.
        arena: arena kind and sizes; the room gets four walls at +-room_size/2.
        columns: (N, 2) column centres in the world frame (room only).
        visual: a checker-textured floor, for rendering (same physics).
    """
    spec = mujoco.MjSpec.from_file(hexapod_xml_path())
    if visual:
        _add_visual_assets(spec)
    spec.option.timestep = world.sim_dt
    spec.option.iterations = world.solver_iterations
    spec.option.ls_iterations = world.ls_iterations
    # MuJoCo resets an unstable simulation to the model's initial pose on its own, which would
    # turn a diverged behaviour into a finite one ending at the origin: off, so the non-finite
    # state stays in the trajectory, where the outcome summary detects it and the world rolls back.
    spec.option.disableflags |= mujoco.mjtDisableBit.mjDSBL_AUTORESET
    names: list[str] = []
    if arena.kind == "room":
        half = arena.room_size / 2.0
        height = arena.wall_height
        walls = {
            "wall_px": ((half, 0.0, 0.0), (-1.0, 0.0, 0.0)),
            "wall_nx": ((-half, 0.0, 0.0), (1.0, 0.0, 0.0)),
            "wall_py": ((0.0, half, 0.0), (0.0, -1.0, 0.0)),
            "wall_ny": ((0.0, -half, 0.0), (0.0, 1.0, 0.0)),
        }
        for name, (pos, normal) in walls.items():
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, np.asarray(normal, np.float64))  # plane normal = local z
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[half, height, 0.05], pos=pos, quat=quat,
                contype=0, conaffinity=0, rgba=[0.7, 0.3, 0.3, 0.3],
            )
            names.append(name)
        for i, (cx, cy) in enumerate(np.zeros((0, 2)) if columns is None else np.asarray(columns)):
            name = f"column_{i}"
            spec.worldbody.add_geom(
                name=name, type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[arena.column_radius, height / 2, 0],
                pos=[float(cx), float(cy), height / 2], contype=0, conaffinity=0, rgba=[0.8, 0.2, 0.2, 1],
            )
            names.append(name)
    for name in names:
        _add_obstacle_pairs(spec, name)
    model = spec.compile()
    ids = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names], dtype=np.int32)
    sensors = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SENSOR, f"{n}_contact") for n in names]
    return Scene(
        model=model, obstacle_geoms=ids, torso_body=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "torso"),
        obstacle_sensors=model.sensor_adr[np.asarray(sensors, np.int32)].astype(np.int32),
    )
