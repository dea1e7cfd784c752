"""Plain MLPs as lists of {"w", "b"} arrays, so that export to numpy is a copy, not a rewrite.

Activation ELU between hidden layers, linear output (rsl_rl's actor and critic).
"""

from __future__ import annotations

from typing import Sequence

import jax
import jax.numpy as jnp

Params = list[dict[str, jax.Array]]


def mlp_init(rng: jax.Array, sizes: Sequence[int], last_scale: float = 1.0) -> Params:
    """Orthogonal-free, fan-in uniform init (PyTorch's nn.Linear default, as in rsl_rl).

    sizes: [in, hidden..., out]. The last layer's weights are scaled by ``last_scale``.
    """
    layers = []
    keys = jax.random.split(rng, len(sizes) - 1)
    for i, (k, n_in, n_out) in enumerate(zip(keys, sizes[:-1], sizes[1:])):
        k_w, k_b = jax.random.split(k)
        bound = 1.0 / jnp.sqrt(n_in)
        w = jax.random.uniform(k_w, (n_in, n_out), minval=-bound, maxval=bound)
        b = jax.random.uniform(k_b, (n_out,), minval=-bound, maxval=bound)
        if i == len(sizes) - 2:
            w = w * last_scale
        layers.append({"w": w, "b": b})
    return layers


def mlp_apply(params: Params, x: jax.Array) -> jax.Array:
    """x: [..., in] -> [..., out]."""
    for layer in params[:-1]:
        x = jax.nn.elu(x @ layer["w"] + layer["b"])
    return x @ params[-1]["w"] + params[-1]["b"]


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, x: jax.Array) -> jax.Array:
    """Log density of a diagonal Gaussian, summed over the last axis. [..., A] -> [...]."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gaussian_entropy(log_std: jax.Array) -> jax.Array:
    """Entropy of a diagonal Gaussian with state-independent std. [A] -> []."""
    return jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e))


def gaussian_kl(mean_p: jax.Array, log_std_p: jax.Array, mean_q: jax.Array,
                log_std_q: jax.Array) -> jax.Array:
    """KL(p || q) of diagonal Gaussians, summed over the last axis. [..., A] -> [...]."""
    var_p, var_q = jnp.exp(2 * log_std_p), jnp.exp(2 * log_std_q)
    return jnp.sum(log_std_q - log_std_p + (var_p + (mean_p - mean_q) ** 2) / (2 * var_q) - 0.5,
                   axis=-1)
