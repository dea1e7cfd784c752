"""g1_rough: Unitree G1 (Menagerie's 29 joints) on the terrain grid, Isaac Lab's G1 rough task.

REFERENCE.md section 7: Isaac Lab's G1 reward table (yaw-rate tracking 2.0, feet_slide -0.1,
torques on the legs, accelerations of hips and knees only, arm and waist deviations -0.1), its
commands and torso-contact termination, on the same terrain generator, terrain curriculum,
187-point height scan and per-episode randomisation as h1_rough (with the G1's own mass
range). jaxloco/robots/g1.py says where the robot differs from Isaac Lab's 37-joint G1.
"""

from __future__ import annotations

from jaxloco.sim.randomization import RandomizationConfig
from jaxloco.sim.robot import PhysicsConfig
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.rewards import Term
from jaxloco.tasks.velocity import (HeightScanConfig, TerminationConfig, VelocityConfig,
                                    VelocityTask, isaac_humanoid_rewards)

# The G1 stands with its pelvis at about 0.78 m (H1: 0.98 m): the base-height termination
# scales with it, 0.55 m x 0.78 / 0.98.
G1_TERMINATION = TerminationConfig(min_base_height=0.44)


def isaac_g1_rewards() -> dict[str, Term]:
    """Isaac Lab's G1 rough velocity reward table on Menagerie's joint groups: the humanoid
    (H1) table with the entries where the G1 differs (the table keeps its order)."""
    rewards = isaac_humanoid_rewards()
    rewards.update({
        "track_ang_vel_z_exp": Term("track_ang_vel_z_exp", 2.0, {"std": 0.5}),
        "dof_acc_l2": Term("dof_acc_l2", -1.25e-7, inputs={"mask": "mask/hips_knees"}),
        "dof_torques_l2": Term("dof_torques_l2", -1.5e-7, inputs={"mask": "mask/legs"}),
        "feet_slide": Term("feet_slide", -0.1),
        "joint_deviation_hip": Term("joint_deviation_l1", -0.1,
                                    inputs={"mask": "mask/hip_yaw_roll"}),
        "joint_deviation_arms": Term("joint_deviation_l1", -0.1, inputs={"mask": "mask/arms"}),
    })
    return rewards


def default_config() -> VelocityConfig:
    return VelocityConfig(
        robot="g1",
        # Only the feet collide with the terrain (h1_rough adds its knees and upper shins);
        # env.physics.colliders=shins or shins,thighs adds leg capsules (docs/environments.md,
        # "Leg collisions"). Joint friction 0.2 N m x U(0.5, 2) spans Menagerie's 0.3, and the
        # wrists collide with the hips: the two stock-model settings the first g1_flat
        # policy's native gap was most sensitive to (g1_flat, not randomised, trains at the
        # stock 0.3). Ground friction 0.5 is the low end of the randomised foot friction, so
        # that the foot's draw decides.
        physics=PhysicsConfig(ground_friction=0.5, joint_frictionloss=0.2,
                              self_collisions=("wrists_hips",)),
        rewards=isaac_g1_rewards(), termination=G1_TERMINATION,
        terrain_enabled=True, height_scan=HeightScanConfig(enabled=True),
        randomization_enabled=True,
        # About 10% of the robot's mass either way, as h1_rough's +-5 kg on the H1's 51 kg.
        randomization=RandomizationConfig(added_base_mass=(-3.0, 3.0)))


TASK = register(TaskSpec(
    name="g1_rough", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 3000},
    description="Unitree G1 on the terrain grid: curricula, randomisation, height scan"))
