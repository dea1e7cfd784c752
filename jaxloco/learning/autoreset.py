"""Auto-reset inside the graph that gives every finished episode a *fresh* reset.

Brax and Playground swap a cached first state into finished envs. Here each finished env gets
``env.reset`` with a new key: a new initial state, command and random draws. Resetting all
B envs every step would cost a physics forward per env per step, so only the finished ones
are reset: their indices are compacted into a fixed-size block of ``capacity`` slots
(``jnp.nonzero(..., size=capacity)``), that block is reset and scattered back, and a
``lax.while_loop`` repeats this until no finished env is left. A step where nothing finished
costs no reset at all; one where more than ``capacity`` envs finish (early training, when many
fall together) takes several blocks. The graph holds a single copy of the reset (a second,
full-batch copy made the training step about a third slower to compile), and the result is
the same function of (state, done, rng) for any capacity (up to the rounding of
differently sized vmapped resets).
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
    capacity: envs reset per block (at most B).
    rng: one key; env i draws its reset from ``fold_in(rng, offset + i)``, whichever block
    it falls in (offset: index of the first env in the global batch, when it is split over
    devices).
    """
    done = state.done > 0
    batch = done.shape[0]
    capacity = max(1, min(capacity, batch))
    keys = jax.vmap(lambda i: jax.random.fold_in(rng, i))(offset + jnp.arange(batch))

    def block(carry):
        current, pending = carry
        idx = jnp.nonzero(pending, size=capacity, fill_value=batch)[0]
        safe = jnp.minimum(idx, batch - 1)  # padding slots reset env B-1 and are dropped
        fresh = reset_fn(jax.tree.map(lambda x: x[safe], current), keys[safe])
        current = jax.tree.map(lambda s, f: s.at[idx].set(f, mode="drop"), current, fresh)
        return current, pending.at[idx].set(False, mode="drop")

    state, _ = jax.lax.while_loop(lambda c: jnp.any(c[1]), block, (state, done))
    return state
