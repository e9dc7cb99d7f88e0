"""The scene's robot model is the repository's top-level assets/hexapod.xml."""

from pathlib import Path

import mujoco

from rfqd_jax.world.scene import hexapod_xml_path

ROOT = Path(__file__).resolve().parents[2]


def test_the_packaged_model_is_the_repository_asset():
    """rfqd_jax/assets reaches assets/ of the checkout, and the model there compiles: 18 actuators, 6 feet."""
    packaged = Path(hexapod_xml_path())
    assert packaged.resolve() == (ROOT / "assets" / "hexapod.xml").resolve()
    model = mujoco.MjModel.from_xml_path(str(packaged))
    assert model.nu == 18
    geoms = {mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, i) for i in range(model.ngeom)}
    assert {f"foot_{i}" for i in range(6)} <= geoms and "foot_6" not in geoms
