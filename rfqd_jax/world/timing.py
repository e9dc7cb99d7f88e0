"""Step counts of one behaviour, derived once from the world config."""

from __future__ import annotations

from dataclasses import dataclass

from rfqd_jax.config import ConfigError, WorldConfig


@dataclass(frozen=True)
class BehaviourTiming:
    """Integer step counts: control steps of settle and gait, physics substeps per control step."""

    settle_steps: int
    gait_steps: int
    substeps: int

    @classmethod
    def from_config(cls, world: WorldConfig) -> "BehaviourTiming":
        """Validate that the durations are whole multiples of the time steps."""
        substeps = round(world.ctrl_dt / world.sim_dt)
        if substeps < 1 or abs(substeps * world.sim_dt - world.ctrl_dt) > 1e-9:
            raise ConfigError(f"world.ctrl_dt: {world.ctrl_dt} must be a whole multiple of world.sim_dt ({world.sim_dt})")
        steps = {}
        for key in ("settle_s", "gait_s"):
            value = getattr(world, key)
            n = round(value / world.ctrl_dt)
            if abs(n * world.ctrl_dt - value) > 1e-9:
                raise ConfigError(f"world.{key}: {value} must be a whole multiple of world.ctrl_dt ({world.ctrl_dt})")
            steps[key] = n
        return cls(settle_steps=steps["settle_s"], gait_steps=steps["gait_s"], substeps=substeps)
