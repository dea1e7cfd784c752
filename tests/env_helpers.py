"""Helpers the env tests share."""

import jax
import jax.numpy as jnp


def light_and_placed(env, states, keys):
    """The vmapped ``reset_from`` of ``states`` as auto-resets run it (light) and with the
    pose placed by MJX's kinematics, com and contacts instead, same keys."""
    assert env.light_autoreset
    light = jax.jit(jax.vmap(env.reset_from))(states, keys)
    env.light_autoreset = False
    try:
        placed = jax.jit(jax.vmap(env.reset_from))(states, keys)
    finally:
        env.light_autoreset = True
    # what only a light reset leaves unset: the body poses (mjx.make_data's zeros)
    assert not jnp.any(light.pipeline_state.site_xpos)
    assert jnp.all(jnp.any(placed.pipeline_state.site_xpos, axis=(1, 2)))
    return light, placed
