"""g1_open_door: the Unitree G1 walks to a door, turns its lever handle (at 1.0 m) past the
latch, pushes the 0.9 m, 8 kg door open (it opens away from the robot) and walks through the
doorway (``jaxloco.tasks.door``).

The hands are Menagerie's hand capsules (the ``hands`` collider set); the hinge's damping and
spring and the latch are drawn per episode, by stage. Locomotion-quality terms from the G1
velocity table; per-episode randomisation as on g1_carry_box. Whole-body policy by default;
``env.hierarchy.walker=PATH`` (a g1_flat policy.npz) trains only the arms and the walker's
velocity command.
"""

from __future__ import annotations

from envs.g1_carry_box import MANIPULATION_PPO, g1_manipulation
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.door import DoorConfig, DoorTask, door_rewards


def default_config() -> DoorConfig:
    return g1_manipulation(DoorConfig, door_rewards, 20.0)

TASK = register(TaskSpec(
    name="g1_open_door", env_class=DoorTask, config=default_config,
    ppo=MANIPULATION_PPO,
    description="Unitree G1 unlatches a door, pushes it open and walks through (phases)"))
