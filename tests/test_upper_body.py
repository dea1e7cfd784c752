"""Upper-body targets of the velocity task (``env.upper_body``, the g1_walker env): which
bodies carry the payload, the targets' range, ramp and resampling, that the group's joints
follow them and the others the policy, the payload in the model, and bad settings refused."""

import dataclasses
from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.config import ConfigError, from_dict, to_dict
from jaxloco.evaluation.evaluate import trained_config
from jaxloco.evaluation.sim2sim import NativeRobot
from jaxloco.tasks import get_task
from jaxloco.tasks.velocity import UpperBody, UpperBodyConfig
from manipulation_helpers import near_zero_policy

J = 29


@pytest.fixture(scope="module")
def walker_env():
    return get_task("g1_walker").make()


@pytest.fixture(scope="module")
def walker_run(walker_env):
    """A reset and 3 s of one random policy action (resamples at 2 s), jitted once."""
    reset, step = jax.jit(walker_env.reset), jax.jit(walker_env.step)
    action = jax.random.uniform(jax.random.PRNGKey(1), (J,), minval=-1, maxval=1)
    states = [reset(jax.random.PRNGKey(0))]
    for _ in range(150):
        states.append(step(states[-1], action))
    return states, action


def test_end_links_and_target_ranges(walker_env):
    env, u = walker_env, walker_env._upper
    assert [env.mj_model.body(int(b)).name for b in u["ends"]] == ["left_wrist_yaw_link",
                                                                   "right_wrist_yaw_link"]
    arms = env.robot.group_mask("arms") > 0
    np.testing.assert_array_equal(np.asarray(u["mask"]), arms)
    default, scale = np.asarray(env.robot.default_pose), env.robot.action_scale
    for bound, limit in (("low", env.ids.soft_lower), ("high", env.ids.soft_upper)):
        angle = default + scale * np.asarray(u[bound])
        np.testing.assert_allclose(angle[arms], (default + 0.5 * (limit - default))[arms],
                                   atol=1e-6)
        assert not np.any(np.asarray(u[bound])[~arms])


def test_ramp_and_resample_by_hand(walker_env):
    env = walker_env
    start, goal = jnp.zeros(J), jnp.full(J, 0.4)
    upper = UpperBody(on=jnp.bool_(True), start=start, goal=goal, time=jnp.float32(0.25),
                      payload=jnp.zeros(2))
    np.testing.assert_allclose(env._upper_target(upper), 0.2, atol=1e-6)  # half of 0.5 s
    np.testing.assert_allclose(env._upper_target(upper.replace(time=jnp.float32(0.7))), 0.4)
    later = env._upper_next(upper, jax.random.PRNGKey(0))
    assert float(later.time) == pytest.approx(0.27)
    np.testing.assert_array_equal(later.goal, goal)
    due = env._upper_next(upper.replace(time=jnp.float32(1.99)), jax.random.PRNGKey(0))
    assert float(due.time) == 0.0
    np.testing.assert_allclose(due.start, 0.4)  # the new ramp starts where the last ended
    u = env._upper
    assert np.all((due.goal >= u["low"]) & (due.goal <= u["high"]))
    assert not np.allclose(due.goal, goal)


def test_the_arms_follow_the_targets_and_the_legs_the_policy(walker_env, walker_run):
    env = walker_env
    states, action = walker_run
    arms = np.asarray(env._upper["mask"])
    times = []
    for before, after in zip(states[:-1], states[1:]):
        upper = before.info["task"].upper
        assert bool(upper.on)  # share 1
        applied = np.asarray(after.info["sim"].last_action)
        np.testing.assert_allclose(applied[arms], np.asarray(env._upper_target(upper))[arms],
                                   atol=1e-6)
        np.testing.assert_array_equal(applied[~arms], np.asarray(action)[~arms])
        times.append(float(after.info["task"].upper.time))
    assert times[99] == 0.0 and times[98] > 1.9  # a new target after 2 s (100 steps)
    first = states[0].info["task"].upper
    np.testing.assert_array_equal(first.start, 0.0)  # the first ramp leaves the default pose


def test_payload_is_in_the_model(walker_env, walker_run):
    env = walker_env
    states, _ = walker_run
    info, rand = states[0].info["task"], states[0].info["sim"].rand
    ends = env._upper["ends"]
    payload = np.asarray(info.upper.payload)
    assert payload.shape == (2,) and np.all((payload >= 0) & (payload <= 4.0))
    base = env._model(rand)
    model = env._task_model(base, info)
    np.testing.assert_allclose(model.body_mass[ends], base.body_mass[ends] + payload, rtol=1e-6)
    scale = (np.asarray(base.body_mass[ends]) + payload) / np.asarray(base.body_mass[ends])
    np.testing.assert_allclose(model.body_inertia[ends], base.body_inertia[ends] * scale[:, None],
                               rtol=1e-6)
    others = np.setdiff1d(np.arange(env.mj_model.nbody), ends)
    np.testing.assert_array_equal(model.body_mass[others], base.body_mass[others])
    off = info.replace(upper=info.upper.replace(on=jnp.bool_(False)))
    np.testing.assert_array_equal(env._task_model(base, off).body_mass, base.body_mass)
    state = SimpleNamespace(info={"task": off})
    action = jnp.linspace(-1, 1, J)
    np.testing.assert_array_equal(env._joint_action(state, action), action)


def test_off_by_default_and_bad_settings_refused(walker_env):
    flat = get_task("g1_flat").make()
    assert flat._upper is None
    config = walker_env.config
    for bad, field in (({"share": 1.5}, "share"), ({"reach": 0.0}, "reach"),
                       ({"payload": (2.0, 1.0)}, "payload"), ({"joints": "fins"}, "fins")):
        changed = dataclasses.replace(config, upper_body=dataclasses.replace(
            config.upper_body, **bad))
        with pytest.raises(ValueError, match=field):
            get_task("g1_walker").make(changed)
    assert UpperBodyConfig().share == 0.0


def test_a_deployment_holds_the_groups_joints_at_default(walker_env, tmp_path):
    """With share 1 the group's actions are the env's unused_actions (PPO leaves them out);
    the exported file names those joints and outputs 0 for them, so the native runner (eval
    --backend mujoco, sim-to-sim) holds them at the default pose's targets. With share < 1
    the policy did drive them: none unused."""
    policy = near_zero_policy(walker_env, tmp_path / "p.npz", "g1_walker")
    arms = np.flatnonzero(walker_env.robot.group_mask("arms"))
    np.testing.assert_array_equal(np.flatnonzero(walker_env.unused_actions), arms)
    half = dataclasses.replace(walker_env.config, upper_body=dataclasses.replace(
        walker_env.config.upper_body, share=0.5))
    assert get_task("g1_walker").make(half).unused_actions is None
    saved = policy.meta["upper_body"]
    assert (saved["joints"], saved["share"]) == (arms.tolist(), 1.0)
    assert from_dict(UpperBodyConfig, saved["config"]) == walker_env.config.upper_body
    assert get_task("g1_flat").make().export_meta()["upper_body"] is None
    native = NativeRobot(policy, model=walker_env.mj_model)
    native.reset()
    native.step(np.zeros(3))
    assert not np.any(native.last_action[arms]) and np.any(native.last_action)


def test_the_critic_observes_the_payload_and_the_next_target(walker_env, walker_run):
    """The privileged observation ends with the payload per wrist and the group's current
    target (what the policy has to infer from the joints)."""
    states, _ = walker_run
    arms = np.flatnonzero(walker_env.robot.group_mask("arms"))
    flat = get_task("g1_flat").make()
    assert walker_env.observation_size["privileged_state"][0] == (
        flat.observation_size["privileged_state"][0] + 2 + len(arms))
    for state in (states[0], states[120]):
        upper, critic = state.info["task"].upper, np.asarray(state.obs["privileged_state"])
        np.testing.assert_array_equal(critic[-2 - len(arms):-len(arms)], upper.payload)
        np.testing.assert_array_equal(critic[-len(arms):], np.asarray(upper.goal)[arms])


def test_eval_rebuilds_the_upper_body_targets_a_file_trained_with():
    """eval's config for a policy file is the task's default with the upper-body targets its
    meta records (a walker trained with ``env.upper_body.joints=torso+arms`` evaluates with
    its waist on targets too); a file without the record (before it) gets the default, and a
    record this version cannot read is a one-line ConfigError."""
    task = get_task("g1_walker")
    trained = UpperBodyConfig(share=1.0, joints="torso+arms", reach=0.3, payload=(0.0, 2.0))
    meta = {"env": "g1_walker", "upper_body": {"joints": [], "share": 1.0,
                                               "config": to_dict(trained)}}
    assert trained_config(task, meta, "g1_walker").upper_body == trained
    flat = get_task("g1_flat")  # a file evaluated on another task: that task's own
    assert trained_config(flat, meta, "g1_flat").upper_body == flat.config().upper_body
    old = {"env": "g1_walker", "upper_body": {"joints": [], "share": 1.0}}
    assert trained_config(task, old, "g1_walker").upper_body == task.config().upper_body
    meta["upper_body"]["config"]["spread"] = 1.0
    with pytest.raises(ConfigError, match="upper-body targets.*spread"):
        trained_config(task, meta, "g1_walker")
