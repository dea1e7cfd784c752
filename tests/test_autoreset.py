"""Auto-reset gives finished envs a fresh reset; compacted and full paths agree."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.autoreset import autoreset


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
    steps = np.asarray(out.info["loco"].step)
    np.testing.assert_array_equal(steps, np.where(np.asarray(done) > 0, 0, 1))
    keep = np.asarray(done) == 0
    np.testing.assert_array_equal(np.asarray(out.pipeline_state.qpos)[keep],
                                  np.asarray(state.pipeline_state.qpos)[keep])


def test_every_reset_is_fresh(setup):
    state, done, run = setup
    out = run(state, jax.random.PRNGKey(5), 4)
    idx = np.flatnonzero(np.asarray(done))
    qpos = np.asarray(out.pipeline_state.qpos)[idx]
    cmds = np.asarray(out.info["loco"].command)[idx]
    # distinct initial states and commands for each reset env (not a cached first state)
    assert len({tuple(np.round(q[:2], 6)) for q in qpos}) == len(idx)
    assert len({tuple(np.round(c, 6)) for c in cmds}) == len(idx)
    # and a different draw at the next reset
    again = run(state, jax.random.PRNGKey(6), 4)
    assert not np.allclose(np.asarray(again.pipeline_state.qpos)[idx], qpos)


def test_compact_and_full_paths_agree(setup):
    state, _, run = setup
    compact = run(state, jax.random.PRNGKey(9), 3)    # 3 finished envs fit 3 slots
    overflow = run(state, jax.random.PRNGKey(9), 2)   # 3 > 2 slots: the full path runs
    for a, b in zip(jax.tree.leaves(compact), jax.tree.leaves(overflow)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
