"""h1_rough: Unitree H1 on procedural terrain with curricula and per-episode randomisation.

The reference rough-terrain task (REFERENCE.md sections 1-3): Isaac Lab's H1 rough rewards,
a 187-point height scan in the policy observation (256-D), the terrain-level curriculum, and
domain randomisation redrawn at every reset (which Isaac Lab's H1 config mostly leaves off;
switch any entry off with env.randomization.<name>_enabled=false).
"""

from __future__ import annotations

import dataclasses

from brax import envs as brax_envs

from jaxloco.running.experiment import ExperimentConfig
from jaxloco.locomotion import EnvConfig, HeightScanConfig, LocomotionEnv
from jaxloco.learning.ppo import PPOConfig
from jaxloco.robots import h1

NAME = "h1_rough"


def default_config() -> EnvConfig:
    physics = dataclasses.replace(h1.PhysicsConfig(), ground_friction=0.5,
                                  joint_frictionloss=0.1)
    return EnvConfig(physics=physics, terrain_enabled=True,
                     height_scan=HeightScanConfig(enabled=True), randomization_enabled=True)


def experiment_config() -> ExperimentConfig:
    return ExperimentConfig(env_name=NAME, env=default_config(),
                            ppo=PPOConfig(num_envs=8192, num_iterations=3000))


class H1Rough(LocomotionEnv):
    """H1 on the generated height field."""

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        super().__init__(config if config is not None else default_config(), **kwargs)


def make(config: EnvConfig | None = None, **kwargs) -> H1Rough:
    return H1Rough(config, **kwargs)


brax_envs.register_environment(NAME, H1Rough)
