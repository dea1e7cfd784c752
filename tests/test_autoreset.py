"""Auto-reset gives finished envs a fresh reset; the block size does not change the result."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.learning.autoreset import autoreset


@pytest.fixture(scope="module")
def setup(flat_env, jit_env):
    reset, step = jit_env
    n = 6
    state = step(reset(jax.random.split(jax.random.PRNGKey(0), n)), jnp.zeros((n, 19)))
    done = jnp.array([1.0, 0.0, 1.0, 0.0, 0.0, 1.0])
    state = state.replace(done=done)
    v_reset = jax.vmap(flat_env.reset_from)
    run = jax.jit(lambda s, k, c: autoreset(v_reset, s, k, c), static_argnums=2)
    return state, done, run


def test_only_finished_envs_are_reset(setup):
    state, done, run = setup
    out = run(state, jax.random.PRNGKey(5), 4)
    steps = np.asarray(out.info["sim"].step)
    np.testing.assert_array_equal(steps, np.where(np.asarray(done) > 0, 0, 1))
    keep = np.asarray(done) == 0
    np.testing.assert_array_equal(np.asarray(out.pipeline_state.qpos)[keep],
                                  np.asarray(state.pipeline_state.qpos)[keep])


def test_every_reset_is_fresh(setup):
    state, done, run = setup
    out = run(state, jax.random.PRNGKey(5), 4)
    idx = np.flatnonzero(np.asarray(done))
    qpos = np.asarray(out.pipeline_state.qpos)[idx]
    cmds = np.asarray(out.info["task"].command)[idx]
    # distinct initial states and commands for each reset env (not a cached first state)
    assert len({tuple(np.round(q[:2], 6)) for q in qpos}) == len(idx)
    assert len({tuple(np.round(c, 6)) for c in cmds}) == len(idx)
    # and a different draw at the next reset
    again = run(state, jax.random.PRNGKey(6), 4)
    assert not np.allclose(np.asarray(again.pipeline_state.qpos)[idx], qpos)


def test_block_size_does_not_change_the_result(setup):
    state, _, run = setup
    one_block = run(state, jax.random.PRNGKey(9), 3)   # 3 finished envs fit 3 slots
    two_blocks = run(state, jax.random.PRNGKey(9), 2)  # 3 > 2 slots: a second block runs
    every_env = run(state, jax.random.PRNGKey(9), 6)   # a block as large as the batch
    # Same draws, same envs: equal up to the rounding of differently sized vmapped resets.
    for a, b, c in zip(*map(jax.tree.leaves, (one_block, two_blocks, every_env))):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-5)
        np.testing.assert_allclose(np.asarray(a), np.asarray(c), rtol=1e-5, atol=1e-5)


def test_nothing_finished_leaves_the_state_alone(setup):
    state, _, run = setup
    quiet = state.replace(done=jnp.zeros_like(state.done))
    out = run(quiet, jax.random.PRNGKey(9), 2)
    for a, b in zip(jax.tree.leaves(quiet), jax.tree.leaves(out)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
