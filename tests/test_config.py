"""Dotted overrides: parsing by declared type, and errors that name the field."""

import pytest

from jaxloco import config as cfglib
from jaxloco import experiment


def test_override_types():
    cfg = experiment.default_config("h1_flat")
    cfg = cfglib.override(cfg, ["ppo.num_envs=128", "ppo.learning_rate=3e-4",
                                "env.noise.enabled=false", "ppo.actor_hidden=(64, 32)",
                                "env.commands.lin_vel_x=(-0.5,1.5)", "ppo.schedule=fixed"])
    assert cfg.ppo.num_envs == 128 and cfg.ppo.learning_rate == 3e-4
    assert cfg.env.noise.enabled is False
    assert cfg.ppo.actor_hidden == (64, 32)
    assert cfg.env.commands.lin_vel_x == (-0.5, 1.5)
    assert cfg.ppo.schedule == "fixed"


@pytest.mark.parametrize("bad, message", [
    ("ppo.num_envz=3", "unknown config field 'ppo.num_envz'"),
    ("ppo.num_envs=lots", "bad value 'lots' for ppo.num_envs"),
    ("ppo=3", "is a section"),
    ("ppo.num_envs", "not of the form name=value"),
    ("env.commands.lin_vel_x=(1,2,3)", "expected 2 values"),
    ("env.noise.enabled=maybe", "bad value"),
])
def test_bad_overrides_are_named(bad, message):
    with pytest.raises(cfglib.ConfigError, match=message.replace("(", r"\(")):
        cfglib.override(experiment.default_config("h1_flat"), [bad])


def test_round_trip():
    cfg = cfglib.override(experiment.default_config("h1_flat"), ["ppo.actor_hidden=(8,8)"])
    assert cfglib.from_dict(experiment.ExperimentConfig, cfglib.to_dict(cfg)) == cfg


def test_unknown_env():
    import envs

    with pytest.raises(KeyError, match="unknown env 'h1_moon'"):
        envs.get_task("h1_moon")


def test_evaluation_grid_follows_the_task_commands():
    import dataclasses

    from jaxloco.evaluate import DEFAULT_GRID, grid_for
    from jaxloco.locomotion import CommandConfig

    assert grid_for(CommandConfig()) == DEFAULT_GRID  # H1: forward 0..1, no lateral
    wide = dataclasses.replace(CommandConfig(), lin_vel_x=(-1.0, 2.0), lin_vel_y=(-0.5, 0.5),
                               ang_vel_z=(-0.3, 1.0))
    assert grid_for(wide) == {"lin_vel_x": (-1.0, 0.0, 1.0, 2.0), "lin_vel_y": (-0.5, 0.0, 0.5),
                              "ang_vel_z": (-0.3, 0.0, 0.5)}
