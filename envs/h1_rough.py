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
        # Only the feet collide with the terrain: the configuration RESULTS.md's h1_rough
        # results were measured with. env.physics.colliders=knees,shins adds Menagerie's
        # knee spheres and shin capsules (docs/environments.md, "Leg collisions": their CPU cost).
        physics=PhysicsConfig(ground_friction=0.5, joint_frictionloss=0.1),
        terrain_enabled=True, height_scan=HeightScanConfig(enabled=True),
        randomization_enabled=True)


TASK = register(TaskSpec(
    name="h1_rough", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 3000},
    description="Unitree H1 on the terrain grid: curricula, randomisation, height scan"))
