"""g1_push_cart: the Unitree G1 walks to a cart, takes its push bar in both hands, pushes it
to a goal 5-10 m away and parks it on the goal's heading (``jaxloco.tasks.push``).

The cart is 0.8 x 0.56 m on four 8 cm wheels (two fixed, two casters), 15 kg nominal and
U(8, 30) kg at the full stage, its bar 0.9 m high (the G1's hands hang at about 0.75 m with
the elbows bent, so the bar is at reach). The hands are Menagerie's hand capsules (the
``hands`` collider set). Locomotion-quality terms from the G1 velocity table; per-episode
randomisation as on g1_carry_box. Whole-body policy by default; ``env.hierarchy.walker=PATH``
(a g1_flat policy.npz) trains only the arms and the walker's velocity command.
"""

from __future__ import annotations

from envs.g1_carry_box import MANIPULATION_PPO, g1_manipulation
from jaxloco.tasks import TaskSpec, register
from jaxloco.tasks.push import PushConfig, PushTask, push_rewards


def default_config() -> PushConfig:
    return g1_manipulation(PushConfig, push_rewards, 30.0)

TASK = register(TaskSpec(
    name="g1_push_cart", env_class=PushTask, config=default_config,
    ppo=MANIPULATION_PPO,
    description="Unitree G1 pushes a cart to a goal and parks it (phases, stage curriculum)"))
