"""Golden regression: reset + a fixed action sequence on h1_flat, every reward term compared
with stored numbers.

The rollout is long enough for every term of the table to be non-zero somewhere: env 0's
ankles are driven past their soft limits (dof_pos_limits), and env 1 starts pitching
backwards at 8 rad/s, tips past the 1 rad limit and terminates (termination_penalty); the
test checks that every term is non-zero somewhere.

A change that moves these numbers on purpose regenerates them with

    JAXLOCO_REGEN_GOLDEN=1 .venv/bin/python -m pytest tests/test_golden.py

and the diff of tests/golden/ goes into the same commit, with the reason.

The check starts every step from the stored state (qpos, qvel and the solver's warm start,
tests/golden/h1_flat_states.npz), so float rounding cannot compound along the rollout. It
did before: under the suite's XLA flags, on a CPU other than the one that wrote the numbers,
env 0 left the stored trajectory at step 13 (1e-7 apart at step 12, 4% of a term's range by
step 14; one Newton iteration makes the solve a knife edge). Each step's own physics, the
terminations and every reward term are still compared.
Tolerance: rtol 2e-3, atol 2e-6 (float32 MJX on CPU; XLA versions reorder sums).
"""

import json
import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

GOLDEN = Path(__file__).parent / "golden" / "h1_flat.json"
STATES = GOLDEN.with_name("h1_flat_states.npz")  # each step's starting state
PINNED = ("qpos", "qvel", "qacc_warmstart")
STEPS = 24
RTOL, ATOL = 2e-3, 2e-6


def _actions(env):
    # A smooth, fixed, non-trivial action pattern: every joint moves; the ankles four times
    # as far, which takes them past their soft limits.
    t = np.arange(STEPS)[:, None]
    j = np.arange(env.action_size)[None, :]
    scale = 1.0 + 3.0 * env.robot.group_mask("ankles")
    return (0.4 * scale * np.sin(0.7 * t + 0.5 * j)).astype(np.float32)


def _run(flat_env, jit_env, states=None):
    """The rollout's reward rows and the state each step received (from the reset, then from
    the step before); with ``states`` (as returned here), each step starts from the given one
    instead."""
    reset, step = jit_env
    state = reset(jax.random.split(jax.random.PRNGKey(42), 2))
    qvel = state.pipeline_state.qvel.at[1, 4].set(-8.0)  # env 1 pitches backwards
    state = state.replace(pipeline_state=state.pipeline_state.replace(qvel=qvel))
    rows, starts = [], {k: [] for k in PINNED}
    for t, a in enumerate(_actions(flat_env)):
        for k in PINNED:
            starts[k].append(np.asarray(getattr(state.pipeline_state, k)))
        if states is not None:
            pinned = {k: jnp.asarray(states[k][t]) for k in PINNED}
            state = state.replace(pipeline_state=state.pipeline_state.replace(**pinned))
        state = step(state, jnp.asarray(np.stack([a, -a])))
        row = {k: np.asarray(v).tolist() for k, v in state.metrics.items()
               if k.startswith("reward/")}
        row["total"] = np.asarray(state.reward).tolist()
        rows.append(row)
    return rows, {k: np.stack(v) for k, v in starts.items()}


def test_golden_reward_terms(flat_env, jit_env):
    if os.environ.get("JAXLOCO_REGEN_GOLDEN"):  # the free rollout writes both files
        rows, starts = _run(flat_env, jit_env)
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps({"steps": rows}, indent=1))
        np.savez(STATES, **starts)
    with np.load(STATES) as stored:
        rows, starts = _run(flat_env, jit_env, dict(stored))
        # the reset's state, then each step's physics from the stored state before it
        for k in ("qpos", "qvel"):
            np.testing.assert_allclose(starts[k], stored[k], rtol=RTOL, atol=ATOL, err_msg=k)
    expected = json.loads(GOLDEN.read_text())["steps"]
    assert len(rows) == len(expected)
    for t, (got, want) in enumerate(zip(rows, expected)):
        assert set(got) == set(want), f"step {t}: reward terms changed"
        for key in want:
            np.testing.assert_allclose(got[key], want[key], rtol=RTOL, atol=ATOL,
                                       err_msg=f"step {t}, {key}")
    # every term of the table is exercised somewhere in the rollout
    for key in expected[0]:
        assert any(np.any(np.asarray(row[key]) != 0.0) for row in expected), key
    # the sum of the weighted terms is the total reward
    for row in rows:
        parts = np.sum([row[k] for k in row if k != "total"], axis=0)
        np.testing.assert_allclose(parts, row["total"], rtol=1e-5, atol=1e-6)
