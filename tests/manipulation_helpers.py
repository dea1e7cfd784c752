"""Helpers the loco-manipulation task tests share (test_carry, test_push, test_door)."""

import jax
import jax.numpy as jnp


def hand_made(env, state, **changes):
    """The first env's quantities and info of a batched state, with the given quantities
    replaced (a hand-made state for the task's rules)."""
    one = jax.tree.map(lambda x: x[0], state)
    q = env._quantities(one.pipeline_state)
    q.update({k: jnp.asarray(v) for k, v in changes.items()})
    return q, one.info["task"]


def signals_are_declared(env, state):
    """The signals a step computes are exactly the names the reward table is checked
    against (``_signal_names``)."""
    one = jax.tree.map(lambda x: x[0], state)
    q, info = env._quantities(one.pipeline_state), one.info["task"]
    a = jnp.zeros(env.robot.num_joints)
    signals = {**env._locomotion_signals(q, a, a, jnp.bool_(False), jnp.bool_(False)),
               **env._task_signals(q, info, info)}
    assert sorted(signals) == sorted(env._signal_names())


def near_zero_policy(env, path, name):
    """A policy file of a random actor with tiny outputs (the robot holds its default pose)
    for ``env``."""
    from jaxloco.deployment.export import export_policy
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.learning import networks as nn
    from jaxloco.learning.normalizer import Normalizer

    size, out = env.observation_size["state"][0], env.action_size
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (size, 16, out), 0.01),
              "log_std": jnp.zeros(out)}
    return NumpyPolicy.load(export_policy(path, params, Normalizer.create(size), env, name))
