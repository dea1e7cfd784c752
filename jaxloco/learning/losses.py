"""GAE and the clipped PPO loss, as pure functions with shapes in the docstrings."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(reward: jax.Array, value: jax.Array, next_value: jax.Array, termination: jax.Array,
        done: jax.Array, gamma: float, lam: float) -> tuple[jax.Array, jax.Array]:
    """Generalised advantage estimation over a [T, B] rollout.

    next_value[t] is V of the true next observation s_{t+1}, taken *before* any auto-reset,
    so a time-limit truncation bootstraps from the state the episode really reached:

        delta_t = r_t + gamma * (1 - term_t) * V(s_{t+1}) - V(s_t)
        A_t     = delta_t + gamma * lam * (1 - done_t) * A_{t+1}

    where done_t = termination or truncation cuts the recursion at episode ends.
    Returns (advantages [T, B], returns [T, B] = advantages + value).
    """
    delta = reward + gamma * (1.0 - termination) * next_value - value

    def back(carry, xs):
        d, cut = xs
        adv = d + gamma * lam * (1.0 - cut) * carry
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(value[0]), (delta, done), reverse=True)
    return adv, adv + value


def ppo_loss(new_log_prob: jax.Array, old_log_prob: jax.Array, advantage: jax.Array,
             new_value: jax.Array, old_value: jax.Array, returns: jax.Array, entropy: jax.Array,
             clip: float, value_coef: float, entropy_coef: float,
             clip_value: bool | jax.Array = True) -> tuple[jax.Array, dict[str, jax.Array]]:
    """rsl_rl's PPO objective on a minibatch; all arrays [N] except entropy [].

        ratio = exp(logp_new - logp_old)
        L_pi  = mean(max(-A ratio, -A clip(ratio, 1 - eps, 1 + eps)))
        L_v   = mean(max((V - R)^2, (V_old + clip(V - V_old, -eps, eps) - R)^2))
        L     = L_pi + c_v L_v - c_e H

    clip_value: a bool, or a traced one choosing between the clipped value loss and the plain
    squared error (a critic warm-up).
    """
    ratio = jnp.exp(new_log_prob - old_log_prob)
    surrogate = jnp.maximum(-advantage * ratio, -advantage * jnp.clip(ratio, 1 - clip, 1 + clip))
    policy_loss = jnp.mean(surrogate)
    error = jnp.square(new_value - returns)
    if clip_value is False:
        value_loss = jnp.mean(error)
    else:
        clipped = old_value + jnp.clip(new_value - old_value, -clip, clip)
        value_loss = jnp.mean(jnp.maximum(error, jnp.square(clipped - returns)))
        if clip_value is not True:
            value_loss = jnp.where(clip_value, value_loss, jnp.mean(error))
    loss = policy_loss + value_coef * value_loss - entropy_coef * entropy
    stats = {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": entropy,
             "clip_fraction": jnp.mean((jnp.abs(ratio - 1.0) > clip).astype(jnp.float32))}
    return loss, stats


def adaptive_lr(lr: jax.Array, kl: jax.Array, desired_kl: float, lr_min: float = 1e-5,
                lr_max: float = 1e-2) -> jax.Array:
    """rsl_rl's adaptive schedule: lr / 1.5 when KL > 2 kl*, lr * 1.5 when KL < kl* / 2."""
    lr = jnp.where(kl > 2.0 * desired_kl, jnp.maximum(lr / 1.5, lr_min), lr)
    return jnp.where((kl < desired_kl / 2.0) & (kl > 0.0), jnp.minimum(lr * 1.5, lr_max), lr)
