"""g1_walker: a G1 walking policy to put under the hierarchical manipulation tasks
(``env.hierarchy.walker``): g1_flat's rewards and commands, on those tasks' physics (hand
capsules colliding, joint friction 0.1) and randomisation (g1_rough's, with their gentler
pushes), with the arms not the policy's: in every episode they follow random targets (within
half of each joint's soft range about the default pose, a new one every 2 s, ramped over
0.5 s) and each wrist carries U(0, 4) kg, up to an 8 kg box between the hands.

The g1_flat walker was trained with its arms its own and nothing in its hands; under a task
policy that holds a box in front of it, it bends the waist to its limit within 0.2 s and the
box slides out within a second (``bench/hold_check.py --walker``, docs/environments.md).
HOMIE and AMO train their lower-body policies for loco-manipulation under random upper-body
poses the same way. The arm deviation term is dropped: the arms are not the policy's to keep
near default.
"""

from __future__ import annotations

import dataclasses

from envs.g1_carry_box import g1_manipulation
from envs.g1_flat import default_config as flat_config
from envs.g1_flat import flat_rewards
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.rewards import Term
from jaxloco.tasks.velocity import UpperBodyConfig, VelocityConfig, VelocityTask


def walker_rewards() -> dict[str, Term]:
    rewards = flat_rewards()
    del rewards["joint_deviation_arms"]
    return rewards


def default_config() -> VelocityConfig:
    # the physics and randomisation of the tasks it is to walk under
    manipulation = g1_manipulation(VelocityConfig, lambda table: table, 20.0)
    return dataclasses.replace(
        flat_config(), rewards=walker_rewards(), physics=manipulation.physics,
        randomization_enabled=True, randomization=manipulation.randomization,
        upper_body=UpperBodyConfig(share=1.0, reach=0.5, payload=(0.0, 4.0)))


TASK = register(TaskSpec(
    name="g1_walker", env_class=VelocityTask, config=default_config,
    ppo={"num_envs": 8192, "num_iterations": 1000},
    description="Unitree G1 walking with random arm targets and wrist payloads (a walker "
                "for the hierarchical manipulation tasks)"))
