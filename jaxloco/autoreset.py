"""Auto-reset inside the graph that gives every finished episode a *fresh* reset.

Brax and Playground swap a cached first state into finished envs. Here each finished env gets
``env.reset`` with a new key: a new initial state, command and random draws. Resetting all
B envs every step would cost a physics forward per env per step, so the common case resets
only the finished ones: their indices are compacted into a fixed-size block of ``capacity``
slots (``jnp.nonzero(..., size=capacity)``), only those are reset, and the results are
scattered back. When more than ``capacity`` envs finish at once (early training, when many
fall together) a ``lax.cond`` takes the exact full-batch path instead. Either way the result
is the same function of (state, done, rng).
"""

from __future__ import annotations

from typing import Callable

import jax
import jax.numpy as jnp
from brax.envs.base import State


def autoreset(reset_fn: Callable[[State, jax.Array], State], state: State, rng: jax.Array,
              capacity: int, offset: jax.Array | int = 0) -> State:
    """Replace finished envs (state.done > 0) of a batched state by fresh resets.

    reset_fn: vmapped ``(old_state, key) -> new_state`` (``env.reset_from``, which may carry
    curricula over from the finished episode, or ``env.reset`` ignoring the old state).
    state: batched over [B].
    rng: one key; env i draws its reset from ``fold_in(rng, offset + i)``, whichever path
    runs (offset: index of the first env in the global batch, when it is split over devices).
    """
    done = state.done > 0
    batch = done.shape[0]
    keys = jax.vmap(lambda i: jax.random.fold_in(rng, i))(offset + jnp.arange(batch))

    def full(_):
        fresh = reset_fn(state, keys)
        pick = lambda s, f: jnp.where(done.reshape((-1,) + (1,) * (s.ndim - 1)), f, s)
        return jax.tree.map(pick, state, fresh)

    if capacity >= batch:
        return full(None)

    def compact(_):
        idx = jnp.nonzero(done, size=capacity, fill_value=batch)[0]
        safe = jnp.minimum(idx, batch - 1)
        fresh = reset_fn(jax.tree.map(lambda x: x[safe], state), keys[safe])
        return jax.tree.map(lambda s, f: s.at[idx].set(f, mode="drop"), state, fresh)

    return jax.lax.cond(jnp.sum(done) > capacity, full, compact, None)
