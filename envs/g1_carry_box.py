"""g1_carry_box: the Unitree G1 walks to a table, takes a box in both hands, carries it to a
target 2-5 m away (a second table or the floor) and puts it down (``jaxloco.tasks.carry``).

The box is 0.3 x 0.3 x 0.2 m, U(1, 8) kg, on a 0.7-0.9 m table 1-2 m ahead at the full
stage; each env starts at stage 0 (a light box within reach, a target beside the table; half
of those episodes start with the box in hand) and moves up by its running success rate in
the episodes that start with the box on the table. The G1 grasps with Menagerie's hand
capsules (``g1.xml`` has no fingers): the ``hands`` collider set is on. The
locomotion-quality terms are the G1 velocity table's. Per-episode randomisation as on
g1_rough, with gentler pushes (a robot holding a box). Whole-body policy, all 29 joints;
the critic sees the box's velocity, mass and friction.
"""

from __future__ import annotations

from types import MappingProxyType

from envs.g1_rough import G1_TERMINATION, isaac_g1_rewards
from jaxloco.sim.randomization import RandomizationConfig
from jaxloco.sim.robot import PhysicsConfig
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.carry import CarryConfig, CarryTask, carry_rewards


def g1_manipulation(config_class, rewards, episode_length_s: float):
    """A G1 manipulation task's config: hand capsules colliding, the G1 terminations, the
    locomotion-quality rows of the G1 velocity table in ``rewards(table)`` (torques on the
    legs, hip/knee accelerations, feet_slide and hip deviation -0.1), per-episode
    randomisation as on g1_rough with gentler pushes (a robot holding an object)."""
    return config_class(
        robot="g1",
        physics=PhysicsConfig(colliders=("hands",), joint_frictionloss=0.1),
        termination=G1_TERMINATION,
        rewards=rewards(isaac_g1_rewards()),
        episode_length_s=episode_length_s,
        randomization_enabled=True,
        randomization=RandomizationConfig(added_base_mass=(-3.0, 3.0),
                                          push_velocity=(0.2, 0.5)))


# PPO for the G1 manipulation tasks: a third of the locomotion tasks' entropy bonus. With
# 0.01, the first g1_carry_box run's (and the hierarchical g1_push_cart run's) action std rose
# from 1.0 to 1.5 (2.1) over training, 0.75 rad of noise on every joint target, while it fell
# to 0.7 on g1_rough. Isaac Lab's Franka lift uses 0.006, its Allegro in-hand cube 0.002.
# No std above its start (max_std 1.0): in hierarchical mode the commands are clipped to the
# walker's ranges, and with 0.003 the hierarchical g1_carry_box run's three command stds still
# rose to 40-150 in 930 iterations (bang-bang random commands; a few table starts reached the
# grasp phase, none succeeded), its arms' to 1.3-2.1; the end-to-end run's reached 1.8 on arm
# joints.
MANIPULATION_PPO = MappingProxyType({"num_envs": 8192, "num_iterations": 6000,
                                     "entropy_coef": 0.003, "max_std": 1.0})


def default_config() -> CarryConfig:
    return g1_manipulation(CarryConfig, carry_rewards, 30.0)


TASK = register(TaskSpec(
    name="g1_carry_box", env_class=CarryTask, config=default_config,
    ppo=MANIPULATION_PPO,
    description="Unitree G1 carries a box from a table to a target (phases, stage curriculum)"))
