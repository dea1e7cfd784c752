"""h1_rough: Unitree H1 on procedural terrain with curricula and per-episode randomisation.

The reference rough-terrain task (REFERENCE.md sections 1-3): Isaac Lab's H1 rough rewards,
a 187-point height scan in the policy observation (256-D), the terrain-level curriculum, and
domain randomisation redrawn at every reset (which Isaac Lab's H1 config mostly leaves off;
switch any entry off with env.randomization.<name>_enabled=false).
"""

from __future__ import annotations

from jaxloco.sim.robot import PhysicsConfig
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.velocity import HeightScanConfig, VelocityConfig, VelocityTask


def default_config() -> VelocityConfig:
    return VelocityConfig(
        robot="h1",
        # The knee spheres and the upper shins collide with the terrain besides the feet: their
        # contacts decide a climb of native 0.23 m box stairs, which the feet-only policy
        # fails in 9 of 10 episodes (RESULTS.md, "h1_rough with leg collisions"). Other sets
        # and their CPU cost: docs/environments.md, "Leg collisions";
        # env.physics.colliders=() is the feet alone.
        physics=PhysicsConfig(ground_friction=0.5, joint_frictionloss=0.1,
                              colliders=("knees", "upper_shins")),
        terrain_enabled=True, height_scan=HeightScanConfig(enabled=True),
        randomization_enabled=True)


TASK = register(TaskSpec(
    name="h1_rough", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 3000},
    description="Unitree H1 on the terrain grid: curricula, randomisation, height scan"))
