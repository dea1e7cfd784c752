"""Dotted overrides: parsing by declared type, and errors that name the field."""

import pytest

from jaxloco import config as cfglib
from jaxloco.running import experiment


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

    from jaxloco.evaluation.evaluate import DEFAULT_GRID, grid_for
    from jaxloco.locomotion import CommandConfig

    assert grid_for(CommandConfig()) == DEFAULT_GRID  # H1: forward 0..1, no lateral
    wide = dataclasses.replace(CommandConfig(), lin_vel_x=(-1.0, 2.0), lin_vel_y=(-0.5, 0.5),
                               ang_vel_z=(-0.3, 1.0))
    assert grid_for(wide) == {"lin_vel_x": (-1.0, 0.0, 1.0, 2.0), "lin_vel_y": (-0.5, 0.0, 0.5),
                              "ang_vel_z": (-0.3, 0.0, 0.5)}


def _dot_precisions(jaxpr) -> set[str]:
    import re

    return set(re.findall(r"precision=\(?(?:Precision\.)?(\w+)", str(jaxpr)))


def test_matmul_precision_reaches_physics_and_learner_apart():
    """env.physics.matmul_precision pins the env's matmuls, ppo.matmul_precision the
    networks' (forward and backward); bad names are config errors that name the field."""
    import dataclasses

    import jax

    from jaxloco.learning.ppo import make_train

    cfg = cfglib.override(experiment.default_config("h1_flat"),
                          ["ppo.num_envs=2", "ppo.unroll_length=2", "ppo.num_minibatches=1",
                           "ppo.num_epochs=1", "ppo.matmul_precision=tensorfloat32"])
    env = experiment.build_env(cfg)
    trainer = make_train(cfg.ppo, env)
    state = jax.eval_shape(trainer.init, jax.random.PRNGKey(0))
    action = jax.ShapeDtypeStruct((env.action_size,), "float32")
    one = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape[1:], x.dtype), state.env_state)
    assert _dot_precisions(jax.make_jaxpr(env.step)(one, action)) == {"HIGHEST"}
    traj = jax.eval_shape(trainer.rollout, state, jax.random.PRNGKey(1))[3]
    learner = jax.make_jaxpr(trainer.update)(state, traj, jax.random.PRNGKey(2))
    assert _dot_precisions(learner) == {"HIGH"}  # jax's name for tensorfloat32

    with pytest.raises(cfglib.ConfigError, match="ppo.matmul_precision = 'tf32'"):
        make_train(dataclasses.replace(cfg.ppo, matmul_precision="tf32"), env)
    bad = cfglib.override(cfg, ["env.physics.matmul_precision=fp64"])
    with pytest.raises(cfglib.ConfigError, match="env.physics.matmul_precision = 'fp64'"):
        experiment.build_env(bad)
