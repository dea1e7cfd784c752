"""Hierarchical mode: a frozen walking policy drives the legs from the task policy's velocity
command. The walker's observation is bit-equal to the velocity task's own on the same state,
the legs' actions bit-equal to running the walker alone, the arms the task's; a step applies
that composition; the exported file embeds the walker and its numpy runner composes the same
joint action; a held start's start action leaves the walker's joints alone; bad walker files
are refused with one line."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.deployment.export import export_policy
from jaxloco.deployment.frozen import jax_policy
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
from jaxloco.learning import networks as nn
from jaxloco.learning.normalizer import Normalizer
from jaxloco.tasks import get_task
from jaxloco.tasks.hierarchy import HierarchyConfig, Walker
from jaxloco.tasks.manipulation import with_hierarchy_of
from jaxloco.tasks.velocity import VelocityInfo

J = 29


def _export(path, env, name, out, seed=0):
    size = env.observation_size["state"][0]
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(seed), (size, 16, out), 0.5),
              "log_std": jnp.zeros(out)}
    norm = Normalizer.create(size).update(
        jax.random.normal(jax.random.PRNGKey(seed + 1), (64, size)))
    return export_policy(path, params, norm, env, name)


@pytest.fixture(scope="module")
def walk_env():
    task = get_task("g1_flat")
    return task.make(dataclasses.replace(task.config(), noise=dataclasses.replace(
        task.config().noise, enabled=False)))


@pytest.fixture(scope="module")
def walker_file(tmp_path_factory, walk_env):
    return _export(tmp_path_factory.mktemp("w") / "walker.npz", walk_env, "g1_flat", J)


@pytest.fixture(scope="module")
def hier_env(walker_file):
    task = get_task("g1_carry_box")
    config = task.config()
    return task.make(dataclasses.replace(config, hierarchy=HierarchyConfig(
        walker=str(walker_file), command_scale=(1.0, 0.5, 1.0))))


@pytest.fixture(scope="module")
def carry_nominal():
    """The end-to-end carry env's nominal action."""
    return get_task("g1_carry_box").make().nominal_action


@pytest.fixture(scope="module")
def hier_step(hier_env):
    """One reset and two steps of a random task action (the compiled step is shared)."""
    reset, step = jax.jit(hier_env.reset), jax.jit(hier_env.step)
    s0 = reset(jax.random.PRNGKey(0))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (2, hier_env.action_size),
                                 minval=-1, maxval=1)
    s1 = step(s0, actions[0])
    return [s0, s1, step(s1, actions[1])], actions


def test_action_size_and_groups(hier_env):
    arms = np.flatnonzero(hier_env.robot.group_mask("arms"))
    assert hier_env.action_size == 3 + len(arms) == 17
    np.testing.assert_array_equal(hier_env.walker.task_index, arms)


def test_held_start_action_covers_the_task_joints_only(hier_env):
    """A held start's start action in hierarchical mode: the hold action on the arms (the
    task's joints), zeros on the joints the walker drives (the waist's support included)."""
    robot = hier_env.robot
    hold = hier_env.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                                robot.num_joints)
    arms = robot.group_mask("arms") > 0
    assert np.any(hold[~arms] != 0.0)  # the waist's support, which the walker replaces
    start = np.asarray(hier_env._start_action({"held": jnp.bool_(True)}))
    np.testing.assert_array_equal(start[arms], hold[arms])
    assert not np.any(start[~arms])
    assert not np.any(np.asarray(hier_env._start_action({"held": jnp.bool_(False)})))


def test_nominal_action_is_a_standing_command_and_the_hold(hier_env, carry_nominal):
    """Where a fresh task policy's mean starts (ppo.init_at_nominal): a zero command (the
    walker stands) and the arms' hold action, as a held start begins; end to end, the whole
    hold action (the waist's support included)."""
    nominal = hier_env.nominal_action
    assert nominal.shape == (hier_env.action_size,) and not np.any(nominal[:3])
    start = np.asarray(hier_env._start_action({"held": jnp.bool_(True)}))
    np.testing.assert_array_equal(nominal[3:], start[hier_env.walker.task_index])
    robot = hier_env.robot
    hold = hier_env.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                                robot.num_joints)
    np.testing.assert_array_equal(carry_nominal, hold)
    assert np.any(nominal[3:]) and np.any(hold[robot.group_mask("torso") > 0])


def test_task_joints_may_be_a_union_of_groups(hier_env, walker_file):
    """hierarchy.task_joints=torso+arms gives the task policy the waist too (the walker
    would bend it); an unknown group is named."""
    robot, cfg = hier_env.robot, hier_env.config
    both = robot.group_mask("torso+arms")
    np.testing.assert_array_equal(both, np.maximum(robot.group_mask("torso"),
                                                   robot.group_mask("arms")))
    walker = Walker.load(walker_file, robot, HierarchyConfig(walker=str(walker_file),
                                                             task_joints="torso+arms"),
                         cfg.ctrl_dt, cfg.physics.timestep)
    assert walker.action_size == 3 + 3 + 14
    np.testing.assert_array_equal(walker.task_index, np.flatnonzero(both))
    with pytest.raises(ValueError, match="task_joints: robot g1 has no joint group 'hands'"):
        Walker.load(walker_file, robot, HierarchyConfig(walker=str(walker_file),
                                                        task_joints="arms+hands"),
                    cfg.ctrl_dt, cfg.physics.timestep)


def test_walker_observation_is_the_velocity_tasks(hier_env, walk_env, hier_step):
    """On the hierarchical env's state, the walker's observation equals what g1_flat's
    _observe builds for that state and command, bit for bit; the legs' actions equal the
    walker policy run alone on it, bit for bit; the arms' are the task action's."""
    states, actions = hier_step
    walker = jax_policy(NumpyPolicy.load(hier_env.config.hierarchy.walker))
    for s, a in zip(states[1:], actions):
        data, sim = s.pipeline_state, s.info["sim"]
        q = hier_env._quantities(data)
        command = jnp.clip(jnp.array([1.0, 0.5, 1.0]) * a[:3], jnp.array([0.0, -0.5, -1.0]),
                           jnp.array([1.0, 0.5, 1.0]))
        info = VelocityInfo(command=command, heading=jnp.zeros(()), standing=jnp.zeros((), bool),
                            command_time_left=jnp.ones(()), feet_air_time=jnp.zeros(2),
                            feet_contact_time=jnp.zeros(2), command_range_x=jnp.zeros(2),
                            track_sum=jnp.zeros(()))
        alone = walk_env._observe(data, q, info, sim, sim.last_action, None)["state"]
        joint = hier_env._joint_action(s, a)
        legs = np.flatnonzero(1 - hier_env.robot.group_mask("arms"))
        np.testing.assert_array_equal(np.asarray(joint)[legs], np.asarray(walker(alone))[legs])
        np.testing.assert_array_equal(np.asarray(joint)[hier_env.walker.task_index],
                                      np.asarray(a[3:]))


def test_step_applies_the_composed_action(hier_env, hier_step):
    states, actions = hier_step
    for before, after, a in zip(states[:-1], states[1:], actions):
        # (inside the jitted step XLA fuses the walker's network with the rest: 1e-8 apart)
        np.testing.assert_allclose(np.asarray(after.info["sim"].last_action),
                                   np.asarray(hier_env._joint_action(before, a)), atol=1e-6)
    assert np.all(np.isfinite(np.asarray(states[-1].pipeline_state.qpos)))
    # the task's observation carries the full joint action as its last action
    assert hier_env.observation_size["state"][0] == 118


def test_exported_file_embeds_the_walker_and_composes_in_numpy(tmp_path, hier_env, hier_step,
                                                               walker_file):
    path = _export(tmp_path / "task.npz", hier_env, "g1_carry_box", hier_env.action_size, 5)
    policy = NumpyPolicy.load(path)
    assert policy.walker is not None and policy.meta["hierarchy"]["task_joints"] == "arms"
    alone = NumpyPolicy.load(walker_file)
    for a, b in zip(policy.walker.weights, alone.weights):
        np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(policy.walker.obs_var, alone.obs_var)
    # the numpy composition on the same state gives the env's joint action (to fp rounding)
    (_, s, _), actions = hier_step
    data, sim = s.pipeline_state, s.info["sim"]
    q = hier_env._quantities(data)
    parts = {"base_lin_vel": q["base_lin_vel"], "base_ang_vel": q["base_ang_vel"],
             "projected_gravity": q["projected_gravity"],
             "joint_pos": q["joint_pos"] + sim.rand.joint_offset - hier_env.default_pose,
             "joint_vel": q["joint_vel"], "last_action": sim.last_action}
    a = np.asarray(actions[1])
    np.testing.assert_allclose(policy.compose(a, {k: np.asarray(v) for k, v in parts.items()}),
                               np.asarray(hier_env._joint_action(s, jnp.asarray(a))),
                               atol=1e-5)
    # eval rebuilds the env in the file's mode, reading the walker from the file itself
    config = with_hierarchy_of(get_task("g1_carry_box").config(), policy, path)
    walker = Walker.load(config.hierarchy.walker, hier_env.robot, config.hierarchy, 0.02, 0.005)
    assert walker.action_size == 17 and config.hierarchy.command_scale == (1.0, 0.5, 1.0)
    # the native evaluator's walker observation (native_episodes._walker_parts) of the same
    # state, composed by the numpy runner, is the env's joint action (no encoder offsets
    # natively: compared against the parts without them)
    import mujoco

    from jaxloco.evaluation.native_episodes import _walker_parts
    from jaxloco.evaluation.sim2sim import NativeRobot

    native = NativeRobot(policy, model=hier_env.mj_model)
    native.data.qpos[:] = np.asarray(data.qpos)
    native.data.qvel[:] = np.asarray(data.qvel)
    native.last_action[:] = np.asarray(sim.last_action)
    mujoco.mj_forward(native.model, native.data)
    got = _walker_parts(policy, native.data, native)
    for k in ("base_lin_vel", "base_ang_vel", "projected_gravity", "joint_vel", "last_action"):
        np.testing.assert_allclose(got[k], np.asarray(parts[k]), atol=1e-5)
    np.testing.assert_allclose(got["joint_pos"], np.asarray(q["joint_pos"] - hier_env.default_pose),
                               atol=1e-5)


def test_bad_walkers_are_refused(tmp_path, hier_env, walker_file):
    robot, cfg = hier_env.robot, HierarchyConfig()
    # a task policy that is not a walker
    bare = get_task("g1_carry_box").make()
    carry_file = _export(tmp_path / "carry.npz", bare, "g1_carry_box", J)
    with pytest.raises(PolicyFileError, match="must be a velocity task's policy"):
        Walker.load(carry_file, robot, cfg, 0.02, 0.005)
    # an end-to-end file is evaluated end to end
    config = bare.config
    assert with_hierarchy_of(config, NumpyPolicy.load(carry_file), carry_file) == config
    # a walker of another robot
    h1 = get_task("h1_flat").make()
    with pytest.raises(PolicyFileError, match="trained on robot 'h1'"):
        Walker.load(_export(tmp_path / "h1.npz", h1, "h1_flat", 19), robot, cfg, 0.02, 0.005)
    # a walker exported before command ranges were recorded
    with np.load(walker_file) as f:
        arrays = {k: f[k] for k in f.files}
    meta = json.loads(str(arrays["meta"]))
    del meta["command_ranges"]
    arrays["meta"] = np.asarray(json.dumps(meta))
    np.savez(tmp_path / "old.npz", **arrays)
    with pytest.raises(PolicyFileError, match="has no command_ranges"):
        Walker.load(tmp_path / "old.npz", robot, cfg, 0.02, 0.005)
    with pytest.raises(PolicyFileError, match="control period of 0.02 s"):
        Walker.load(walker_file, robot, cfg, 0.04, 0.005)
    with pytest.raises(PolicyFileError, match="no policy file"):
        Walker.load(tmp_path / "missing.npz", robot, cfg, 0.02, 0.005)
