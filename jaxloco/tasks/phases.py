"""Task phases: a per-env integer that a multi-phase task moves through in the graph.

A task names its phases in order (e.g. approach, grasp, lift, carry, place). Each step it
measures, for every phase, whether that phase's goal is reached; ``advance`` moves an env
one phase on when its current phase's goal is reached. The policy observes ``one_hot`` of
the phase; reward terms count only in the phases they name (``Term.phases``).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def advance(phase: jax.Array, reached: jax.Array, back_to: jax.Array | None = None
            ) -> jax.Array:
    """The next phase. phase: [] int32; reached: [P] bool, reached[k] the goal of phase k
    (the last phase's goal is the task's success and does not move the phase); back_to: []
    int32 phase to fall back to where it is lower than the phase (-1 or None: none)."""
    num = reached.shape[-1]
    step = reached[jnp.clip(phase, 0, num - 1)] & (phase < num - 1)
    new = phase + step.astype(jnp.int32)
    if back_to is not None:
        new = jnp.where((back_to >= 0) & (back_to < new), back_to, new)
    return new.astype(jnp.int32)


def one_hot(phase: jax.Array, num_phases: int) -> jax.Array:
    return jax.nn.one_hot(phase, num_phases, dtype=jnp.float32)
