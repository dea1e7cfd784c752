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
    assert experiment.config_from_dict(cfglib.to_dict(cfg)) == cfg


def test_reward_table_overrides():
    cfg = experiment.default_config("h1_flat")
    cfg = cfglib.override(cfg, ["env.rewards.feet_slide=-0.1",
                                "env.rewards.feet_air_time_positive_biped.params.threshold=0.5",
                                "env.rewards.joint_deviation_arms.inputs.mask=mask/legs"])
    rewards = cfg.env.rewards
    assert rewards["feet_slide"].weight == -0.1
    assert rewards["feet_air_time_positive_biped"].params == {"threshold": 0.5}
    assert rewards["joint_deviation_arms"].inputs == {"mask": "mask/legs"}
    assert experiment.config_from_dict(cfglib.to_dict(cfg)) == cfg  # what a resume reads
    for bad, message in [("env.rewards.feet_slid=-0.1", "unknown config entry"),
                         ("env.rewards.feet_slide.params.std=1", "unknown config entry"),
                         ("env.rewards.feet_slide.weight=heavy", "bad value")]:
        with pytest.raises(cfglib.ConfigError, match=message):
            cfglib.override(cfg, [bad])


def test_h1_flat_follows_isaac_labs_flat_overrides():
    """H1FlatEnvCfg: feet_air_time_positive_biped weight 1.0, clamp 0.6 s (the rough task
    keeps 0.25 and 0.4); everything else of the table is the rough one."""
    flat = experiment.default_config("h1_flat").env.rewards
    rough = experiment.default_config("h1_rough").env.rewards
    air = flat["feet_air_time_positive_biped"]
    assert (air.weight, air.params) == (1.0, {"threshold": 0.6})
    air = rough["feet_air_time_positive_biped"]
    assert (air.weight, air.params) == (0.25, {"threshold": 0.4})
    assert {k: v for k, v in flat.items() if k != "feet_air_time_positive_biped"} == \
        {k: v for k, v in rough.items() if k != "feet_air_time_positive_biped"}


def test_unknown_env():
    from jaxloco.tasks import get_task

    with pytest.raises(KeyError, match="unknown env 'h1_moon'"):
        get_task("h1_moon")


def test_evaluation_grid_follows_the_task_commands():
    import dataclasses

    from jaxloco.evaluation.evaluate import DEFAULT_GRID, grid_for
    from jaxloco.tasks.velocity import CommandConfig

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


@pytest.mark.parametrize("bad, message", [
    ("ppo.num_envs=0", "ppo.num_envs = 0 is not allowed; it must be an integer >= 1"),
    ("ppo.num_minibatches=5", "ppo.num_minibatches = 5 is not allowed; it must be a divisor of "
     "num_envs * unroll_length = 196608"),
    ("ppo.schedule=cosine", "ppo.schedule = 'cosine' is not allowed; it must be 'adaptive' or "
     "'fixed'"),
    ("ppo.gamma=1.5", "ppo.gamma = 1.5 is not allowed; it must be a number in [0, 1]"),
    ("ppo.learning_rate=-1", "ppo.learning_rate = -1.0 is not allowed; it must be a number > 0"),
    ("ppo.matmul_precision=tf32", "ppo.matmul_precision = 'tf32' is not allowed; it must be "
     "one of '', 'default'"),
    ("ppo.actor_hidden=(64,0)", "ppo.actor_hidden = (64, 0) is not allowed; it must be layer "
     "widths >= 1"),
    ("run.keep_checkpoints=0", "run.keep_checkpoints = 0 is not allowed; it must be an integer "
     ">= 1"),
    ("run.max_minutes=-1", "run.max_minutes = -1.0 is not allowed"),
    ("run.devices=-1", "run.devices = -1 is not allowed"),
    ("ppo.clip=nan", "ppo.clip = nan is not allowed; it must be a finite number"),
    ("env.rewards.feet_slide=nan", "env.rewards.feet_slide.weight = nan is not allowed; it must "
     "be a finite number"),
    ("env.commands.lin_vel_x=(0,inf)", "env.commands.lin_vel_x = (0.0, inf) is not allowed; it "
     "must be finite numbers"),
])
def test_values_are_validated_where_parsed(bad, message):
    import re

    with pytest.raises(cfglib.FieldError, match=re.escape(message)):
        cfglib.override(experiment.default_config("h1_flat"), [bad])


def test_validation_sees_all_assignments_together():
    """A batch and its minibatches are checked after every assignment, in any order."""
    cfg = cfglib.override(experiment.default_config("h1_flat"),
                          ["ppo.num_minibatches=3", "ppo.num_envs=6", "ppo.unroll_length=1"])
    assert (cfg.ppo.num_minibatches, cfg.ppo.num_envs) == (3, 6)


def test_config_files_are_validated():
    data = cfglib.to_dict(experiment.default_config("h1_flat"))
    data["ppo"]["learning_rate"] = -1.0
    with pytest.raises(cfglib.FieldError, match=r"ppo.learning_rate = -1.0 is not allowed"):
        experiment.config_from_dict(data)
    data = cfglib.to_dict(experiment.default_config("h1_flat"))
    data["env"]["rewards"]["feet_slide"]["weight"] = float("inf")
    with pytest.raises(cfglib.FieldError, match=r"env.rewards.feet_slide.weight = inf"):
        experiment.config_from_dict(data)
