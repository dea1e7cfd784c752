"""h1_flat: Unitree H1 velocity tracking on flat ground (Isaac Lab's H1 flat/rough rewards)."""

from __future__ import annotations

from brax import envs as brax_envs

from jaxloco.locomotion import EnvConfig, LocomotionEnv

NAME = "h1_flat"


def default_config() -> EnvConfig:
    """The reference H1 task without height scan: REFERENCE.md section 1."""
    return EnvConfig()


class H1Flat(LocomotionEnv):
    """H1 on a ground plane."""

    def __init__(self, config: EnvConfig | None = None, **kwargs):
        super().__init__(config if config is not None else default_config(), **kwargs)


brax_envs.register_environment(NAME, H1Flat)
