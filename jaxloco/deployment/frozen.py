"""A policy file run inside a JAX graph: the vmapped MJX evaluation, and the frozen walking
policy of a hierarchical task (``jaxloco.tasks.hierarchy``). The function is the numpy
runner's (``NumpyPolicy.act``) op for op, so the two agree to float rounding (tested)."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from jaxloco.deployment.numpy_policy import NumpyPolicy


def jax_policy(policy: NumpyPolicy):
    """Deterministic action of ``policy`` as a JAX function: obs [..., D] -> [..., A]."""
    weights = [(jnp.asarray(w), jnp.asarray(b)) for w, b in policy.weights]
    mean, std, clip = jnp.asarray(policy.obs_mean), jnp.asarray(policy.obs_std), policy.obs_clip

    def act(obs: jax.Array) -> jax.Array:
        x = jnp.clip((obs - mean) / std, -clip, clip)
        for i, (w, b) in enumerate(weights):
            x = x @ w + b
            if i < len(weights) - 1:
                x = jax.nn.elu(x)
        return x

    return act
