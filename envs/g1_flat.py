"""g1_flat: Unitree G1 velocity tracking on flat ground, Isaac Lab's G1FlatEnvCfg.

REFERENCE.md section 7: the G1 rough table with the flat overrides (yaw-rate tracking 1.0,
lin_vel_z -0.2, dof_acc -1.0e-7, feet_air_time 0.75, torques -2.0e-6 on hips and knees only)
and lateral commands in [-0.5, 0.5] m/s, on a plane, without height scan, terrain curriculum
or randomisation. Training adds two settings of the stock model that the native gap bench
(bench/sim2sim_gap.py) found the first policy most sensitive to: Menagerie's joint friction
(0.3 N m) and the wrists brushing the hips (the ``wrists_hips`` contact pairs). The policy
trained with them is 5% (linear) and 7% (yaw rate) off its MJX tracking errors in native
MuJoCo, where the first one, trained without them, was 12% and 21% off (RESULTS.md, g1_flat).
"""

from __future__ import annotations

import dataclasses

from envs.g1_rough import G1_TERMINATION, isaac_g1_rewards
from jaxloco.sim.robot import PhysicsConfig
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.rewards import Term
from jaxloco.tasks.velocity import CommandConfig, VelocityConfig, VelocityTask


def flat_rewards() -> dict[str, Term]:
    rewards = isaac_g1_rewards()
    rewards["track_ang_vel_z_exp"] = dataclasses.replace(rewards["track_ang_vel_z_exp"],
                                                         weight=1.0)
    rewards["lin_vel_z_l2"] = Term("lin_vel_z_l2", -0.2)
    rewards["dof_acc_l2"] = dataclasses.replace(rewards["dof_acc_l2"], weight=-1.0e-7)
    rewards["feet_air_time_positive_biped"] = Term("feet_air_time_positive_biped", 0.75,
                                                   {"threshold": 0.4})
    rewards["dof_torques_l2"] = Term("dof_torques_l2", -2.0e-6,
                                     inputs={"mask": "mask/hips_knees"})
    return rewards


def default_config() -> VelocityConfig:
    return VelocityConfig(robot="g1", rewards=flat_rewards(), termination=G1_TERMINATION,
                          commands=CommandConfig(lin_vel_y=(-0.5, 0.5)),
                          physics=PhysicsConfig(joint_frictionloss=0.3,
                                                self_collisions=("wrists_hips",)))


TASK = register(TaskSpec(
    name="g1_flat", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 600},
    description="Unitree G1 velocity tracking on a plane (Isaac Lab G1 flat rewards)"))
