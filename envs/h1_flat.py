"""h1_flat: Unitree H1 velocity tracking on flat ground, Isaac Lab's H1FlatEnvCfg.

REFERENCE.md section 1: the rough reward table with feet_air_time_positive_biped at weight
1.0 and a 0.6 s clamp, on a plane, without height scan, terrain curriculum or randomisation.
"""

from __future__ import annotations

from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.rewards import Term
from jaxloco.tasks.velocity import VelocityConfig, VelocityTask, isaac_humanoid_rewards


def default_config() -> VelocityConfig:
    rewards = isaac_humanoid_rewards()
    rewards["feet_air_time_positive_biped"] = Term("feet_air_time_positive_biped", 1.0,
                                                   {"threshold": 0.6})
    return VelocityConfig(robot="h1", rewards=rewards)


TASK = register(TaskSpec(
    name="h1_flat", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 600},
    description="Unitree H1 velocity tracking on a plane (Isaac Lab H1 flat rewards)"))
