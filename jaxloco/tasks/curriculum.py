"""Curricula as pure per-env functions, evaluated at each env's reset inside the graph."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def terrain_level(level: jax.Array, distance: jax.Array, command_xy: jax.Array,
                  episode_length_s: float, tile_size: float, num_levels: int,
                  rng: jax.Array) -> jax.Array:
    """legged_gym's terrain curriculum for one env at its reset. level: [] int32.

    Up one level after walking more than half a tile from the origin; down one level after
    walking less than half of |cmd_xy| * episode length (and not up); an env past the top
    level goes to a uniformly random level.
    """
    up = distance > tile_size / 2
    down = (distance < 0.5 * jnp.linalg.norm(command_xy) * episode_length_s) & ~up
    new = level + up.astype(jnp.int32) - down.astype(jnp.int32)
    random_level = jax.random.randint(rng, (), 0, num_levels)
    return jnp.where(new >= num_levels, random_level, jnp.maximum(new, 0))


def command_range(lin_vel_x: jax.Array, tracking: jax.Array, threshold: float, step: float,
                  limit: float) -> jax.Array:
    """legged_gym's command curriculum, per env: widen [lo, hi] of v_x by ``step`` when the
    episode's mean tracking reward (as a fraction of its maximum) exceeds ``threshold``.

    lin_vel_x: [2] current range; tracking: [] in [0, 1]. The range never passes +-limit.
    """
    widen = tracking > threshold
    lo = jnp.where(widen, jnp.maximum(lin_vel_x[0] - step, -limit), lin_vel_x[0])
    hi = jnp.where(widen, jnp.minimum(lin_vel_x[1] + step, limit), lin_vel_x[1])
    return jnp.stack([jnp.minimum(lo, 0.0), jnp.maximum(hi, 0.0)])


def stage(stage: jax.Array, success_rate: jax.Array, success: jax.Array, num_stages: int,
          alpha: float, advance: float, retreat: float) -> tuple[jax.Array, jax.Array]:
    """A task-difficulty curriculum per env, from a running success rate kept in its state.

    At each reset: rate <- (1 - alpha) rate + alpha success (success of the episode that
    ended, 0 or 1); up one stage when rate > advance, down one when rate < retreat (within
    0..num_stages - 1). A move sets the rate to the middle of [retreat, advance], so that the
    next move needs new evidence at the new stage. Returns (stage [] int32, rate [])."""
    rate = (1.0 - alpha) * success_rate + alpha * success.astype(jnp.float32)
    up = (rate > advance) & (stage < num_stages - 1)
    down = (rate < retreat) & (stage > 0) & ~up
    new = stage + up.astype(jnp.int32) - down.astype(jnp.int32)
    rate = jnp.where(up | down, 0.5 * (advance + retreat), rate)
    return new.astype(jnp.int32), rate


def lerp_range(easy: tuple[float, float], full: tuple[float, float],
               difficulty: jax.Array) -> jax.Array:
    """[2] the range at ``difficulty`` in [0, 1]: each end moved linearly from the easy
    range's to the full range's."""
    easy_, full_ = jnp.asarray(easy, jnp.float32), jnp.asarray(full, jnp.float32)
    return easy_ + (full_ - easy_) * difficulty
