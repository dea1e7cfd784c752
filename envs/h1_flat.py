"""h1_flat: Unitree H1 velocity tracking on flat ground, with Isaac Lab's H1 reward terms."""

from __future__ import annotations

from brax import envs as brax_envs

from jaxloco.running.experiment import ExperimentConfig
from jaxloco.locomotion import EnvConfig, LocomotionEnv
from jaxloco.learning.ppo import PPOConfig

NAME = "h1_flat"


def default_config() -> EnvConfig:
    """REFERENCE.md section 1 without the height scan (there is no terrain to scan)."""
    return EnvConfig()


def experiment_config() -> ExperimentConfig:
    """Full GPU settings: 8192 envs x 24 steps, rsl_rl PPO defaults."""
    return ExperimentConfig(env_name=NAME, env=default_config(),
                            ppo=PPOConfig(num_envs=8192, num_iterations=600))


class H1Flat(LocomotionEnv):
    """H1 on a ground plane."""

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        super().__init__(config if config is not None else default_config(), **kwargs)


def make(config: EnvConfig | None = None, **kwargs) -> H1Flat:
    return H1Flat(config, **kwargs)


brax_envs.register_environment(NAME, H1Flat)
