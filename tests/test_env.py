"""h1_flat env contract: jitted reset/step, shapes, dtypes, finiteness, determinism, vmap."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from env_helpers import light_and_placed
from jaxloco.sim.env import SimInfo
from jaxloco.tasks.velocity import VelocityInfo

N = 3


@pytest.fixture(scope="module")
def rollout(jit_env):
    reset, step = jit_env
    keys = jax.random.split(jax.random.PRNGKey(0), N)
    states = [reset(keys)]
    for t in range(6):
        action = 0.3 * jnp.sin(jnp.arange(19) + t)[None].repeat(N, 0)
        states.append(step(states[-1], action))
    return states


def test_registered_with_brax(flat_env):
    from brax import envs as brax_envs

    assert "h1_flat" in brax_envs._envs
    assert flat_env.action_size == 19
    layout = flat_env.policy_layout
    assert [n for n, _ in layout] == ["base_lin_vel", "base_ang_vel", "projected_gravity",
                                      "command", "joint_pos", "joint_vel", "last_action"]
    assert dict(layout)["joint_pos"] == len(flat_env.robot.joint_names) == 19
    assert dict(flat_env.critic_extra_layout)["feet_vel"] == 3 * flat_env.robot.num_feet == 6
    assert flat_env.observation_size == {
        "state": (sum(n for _, n in layout),),
        "privileged_state": (sum(n for _, n in layout + flat_env.critic_extra_layout),)}


def test_shapes_dtypes_and_finite(rollout, flat_env):
    for s in rollout:
        assert s.obs["state"].shape == (N, 69) and s.obs["state"].dtype == jnp.float32
        assert s.obs["privileged_state"].shape == (N, 84)
        assert s.reward.shape == (N,) and s.done.shape == (N,)
        assert np.all(np.isfinite(s.obs["state"])) and np.all(np.isfinite(s.reward))
        info, sim = s.info["task"], s.info["sim"]
        assert isinstance(info, VelocityInfo) and isinstance(sim, SimInfo)
        assert info.command.shape == (N, 3) and sim.last_action.shape == (N, 19)
        assert sim.step.dtype == jnp.int32
        assert set(s.metrics) == set(flat_env.metric_names())
        assert all(np.all(np.isfinite(v)) for v in s.metrics.values())
    assert np.all(np.asarray(rollout[-1].info["sim"].step) == 6)


def test_policy_observation_layout(rollout):
    s = rollout[0]
    obs = np.asarray(s.obs["privileged_state"][0])  # noise-free
    # at reset: base at rest, upright, joints at the default pose, no previous action
    np.testing.assert_allclose(obs[0:6], 0.0, atol=1e-5)
    np.testing.assert_allclose(obs[6:9], [0, 0, -1], atol=1e-5)
    np.testing.assert_allclose(obs[9:12], s.info["task"].command[0], atol=1e-6)
    np.testing.assert_allclose(obs[12:31], 0.0, atol=1e-6)
    np.testing.assert_allclose(obs[31:69], 0.0, atol=1e-6)
    # feet spawn 5 mm above the ground: not yet in contact, soles a few mm up
    np.testing.assert_array_equal(obs[69:71], 0.0)
    assert np.all((obs[71:73] > 0.0) & (obs[71:73] < 0.01))


def test_same_key_same_trajectory(jit_env):
    reset, step = jit_env
    keys = jax.random.split(jax.random.PRNGKey(7), N)
    a, b = reset(keys), reset(keys)
    act = jnp.full((N, 19), 0.1)
    a, b = step(a, act), step(b, act)
    np.testing.assert_array_equal(a.obs["state"], b.obs["state"])
    np.testing.assert_array_equal(a.reward, b.reward)


def test_different_keys_differ(rollout):
    cmd = np.asarray(rollout[0].info["task"].command)
    assert not np.allclose(cmd[0], cmd[1])
    qpos = rollout[0].pipeline_state.qpos
    assert not np.allclose(qpos[0, :2], qpos[1, :2])


def test_commands_in_range(flat_env, rollout):
    c = flat_env.config.commands
    cmd = np.asarray(rollout[0].info["task"].command)
    assert np.all((cmd[:, 0] >= c.lin_vel_x[0]) & (cmd[:, 0] <= c.lin_vel_x[1]))
    assert np.all(cmd[:, 1] == 0.0)
    assert np.all(np.abs(cmd[:, 2]) <= c.ang_vel_z[1])


def test_pd_torques_clipped_to_effort_limits(flat_env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(1), N))
    s = step(s, jnp.full((N, 19), 50.0))  # huge targets saturate every joint
    np.testing.assert_allclose(np.abs(s.pipeline_state.ctrl[0]),
                               flat_env.robot.array("effort_limit"), rtol=1e-6)


def test_termination_and_truncation_are_separate(flat_env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(2), N))
    # env 0 one step before the time limit; env 1 dropped from 1 m below the ground threshold
    sim = s.info["sim"]
    step_idx = sim.step.at[0].set(flat_env.episode_steps - 1)
    qpos = s.pipeline_state.qpos.at[1, 2].set(0.3)
    s = s.replace(info={**s.info, "sim": sim.replace(step=step_idx)},
                  pipeline_state=s.pipeline_state.replace(qpos=qpos))
    s = step(s, jnp.zeros((N, 19)))
    trunc, term = np.asarray(s.info["truncation"]), np.asarray(s.info["termination"])
    assert trunc[0] == 1.0 and term[0] == 0.0
    assert term[1] == 1.0 and trunc[1] == 0.0
    assert np.all(np.asarray(s.done) == np.maximum(trunc, term))
    # the termination penalty (-200 * dt) is in env 1's reward and only there
    pen = np.asarray(s.metrics["reward/termination_penalty"])
    np.testing.assert_allclose(pen, [0.0, -4.0, 0.0], atol=1e-6)


def test_desynchronize_spreads_the_first_time_out(flat_env, jit_env):
    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(2), N))
    d = jax.jit(jax.vmap(flat_env.desynchronize))(s, jax.random.split(jax.random.PRNGKey(4), N))
    first = np.asarray(d.info["sim"].first_step)
    np.testing.assert_array_equal(first, np.asarray(d.info["sim"].step))
    assert np.all((first >= 0) & (first < flat_env.episode_steps)) and len(set(first)) == N
    # only the step count moved: the physics state is the fresh reset's
    np.testing.assert_array_equal(d.pipeline_state.qpos, s.pipeline_state.qpos)
    # an env started one step before the limit times out after one step
    sim = d.info["sim"]
    late = sim.replace(step=sim.step.at[0].set(flat_env.episode_steps - 1))
    out = step(d.replace(info={**d.info, "sim": late}), jnp.zeros((N, 19)))
    assert np.asarray(out.info["truncation"])[0] == 1.0


def test_non_finite_state_terminates_with_finite_outputs(jit_env):
    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(3), N))
    qvel = s.pipeline_state.qvel.at[2, 8].set(jnp.nan)
    s = s.replace(pipeline_state=s.pipeline_state.replace(qvel=qvel))
    s = step(s, jnp.zeros((N, 19)))
    assert np.asarray(s.info["termination"])[2] == 1.0
    assert np.all(np.isfinite(s.obs["state"])) and np.all(np.isfinite(s.reward))
    assert np.all(np.isfinite(s.obs["privileged_state"]))
    # every metric too: the trainer sums them into episode statistics
    for name, value in s.metrics.items():
        assert np.all(np.isfinite(value)), name
    assert np.asarray(s.metrics["reward/termination_penalty"])[2] == -4.0


def test_reset_placement_observes_like_a_full_forward(rollout, flat_env):
    """Placed resets (``reset``, and a task's auto-resets without light_autoreset) compute
    kinematics, com and contacts only (RobotEnv._place): whatever the observation reads
    must equal what the full mjx.forward gives, here on stepped states
    (feet on the ground, joints moving) so that contacts and body velocities matter."""
    from mujoco import mjx

    s = rollout[-1]
    env = flat_env

    def observe(place, qpos, qvel, info):
        data = place(env.mjx_model, env._data0.replace(qpos=qpos, qvel=qvel))
        return env._observe(data, env._quantities(data), info, sim, sim.last_action,
                            noise_key=None)

    info = jax.tree.map(lambda x: x[0], s.info["task"])
    sim = jax.tree.map(lambda x: x[0], s.info["sim"])
    qpos, qvel = s.pipeline_state.qpos[0], s.pipeline_state.qvel[0]
    light = jax.jit(lambda q, v: observe(env._place, q, v, info))(qpos, qvel)
    full = jax.jit(lambda q, v: observe(mjx.forward, q, v, info))(qpos, qvel)
    start = env.observation_size["state"][0]  # the critic's extras: feet_contact first
    assert np.any(np.asarray(full["privileged_state"])[start:start + 2] == 1.0)  # touching
    for key in ("state", "privileged_state"):
        np.testing.assert_array_equal(np.asarray(light[key]), np.asarray(full[key]))


def test_light_autoreset_observes_like_a_placed_reset():
    """A velocity task's auto-reset reads the new pose's feet and torso from poses.Poses, not
    MJX's kinematics and contacts: its observations, policy and critic, are those of the
    placed reset, feet contacts included (joint noise puts some feet on the ground)."""
    import dataclasses

    from envs import h1_flat
    from jaxloco.sim.env import ResetConfig

    env = h1_flat.TASK.make(dataclasses.replace(h1_flat.default_config(),
                                                reset=ResetConfig(joint_pos_noise=0.1)))
    keys = jax.random.split(jax.random.PRNGKey(3), 16)
    states = jax.jit(jax.vmap(env.reset))(keys)
    light, placed = light_and_placed(env, states, keys)
    start = env.observation_size["state"][0]  # the critic's extras: feet_contact first
    touching = np.asarray(placed.obs["privileged_state"])[:, start:start + 2]
    assert 0 < touching.mean() < 1
    for key in ("state", "privileged_state"):
        np.testing.assert_allclose(light.obs[key], placed.obs[key], atol=1e-5)
    # MJX's kinematics writes the base quaternion back normalised; a light reset leaves it
    # as drawn (unit to float rounding) for the next step's kinematics to normalise
    np.testing.assert_allclose(light.pipeline_state.qpos, placed.pipeline_state.qpos,
                               atol=1e-6)
    # evaluation sets commands on fresh states: a light one reads as the placed one
    command = jnp.tile(jnp.array([0.5, -0.2, 0.3]), (16, 1))
    set_light, set_placed = (jax.jit(jax.vmap(env.with_command))(s, command)
                             for s in (light, placed))
    for key in ("state", "privileged_state"):
        np.testing.assert_allclose(set_light.obs[key], set_placed.obs[key], atol=1e-5)


def test_light_autoreset_refuses_a_task_with_its_own_scene_or_quantities():
    from envs import h1_flat
    from jaxloco.tasks.velocity import VelocityTask

    class WithScene(VelocityTask):
        def _scene_reset(self, rng, data, sim, curriculum):
            return data, None

    with pytest.raises(TypeError, match="WithScene: light_autoreset with its own _scene_reset"):
        WithScene(h1_flat.default_config())


def test_step_returns_the_kinematics_of_the_state_it_reached(flat_env, rollout):
    """Foot sites and body velocities (feet_slide reads them) are of the returned qpos and
    qvel, not of the start of the last physics substep."""
    from mujoco import mjx

    data = jax.tree.map(lambda x: x[0], rollout[-1].pipeline_state)
    fresh = jax.jit(lambda d: mjx.com_vel(flat_env.mjx_model, mjx.com_pos(
        flat_env.mjx_model, mjx.kinematics(flat_env.mjx_model, d))))(data)
    np.testing.assert_allclose(data.site_xpos, fresh.site_xpos, atol=1e-6)
    np.testing.assert_allclose(data.cvel, fresh.cvel, atol=1e-5)
    # and the state did move over the step: stale poses would differ by more than that
    moved = np.abs(np.asarray(rollout[-1].pipeline_state.qvel[0])).max() * flat_env.dt / 4
    assert moved > 1e-3


def test_tracking_reads_the_base_centre_of_mass_velocity(flat_env, rollout):
    """track_lin_vel_xy_exp and lin_vel_error use the pelvis centre-of-mass velocity (Isaac
    Lab's root_lin_vel_w), computed here with native MuJoCo: v_com = v + w x (com - origin)."""
    import mujoco

    s = rollout[-1]
    model, data = flat_env.mj_model, mujoco.MjData(flat_env.mj_model)
    base = flat_env.ids.base_body
    for i in range(N):
        data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        mujoco.mj_kinematics(model, data)
        rot = data.xmat[base].reshape(3, 3)
        v = data.qvel[0:3] + np.cross(rot @ data.qvel[3:6], data.xipos[base] - data.xpos[base])
        yaw = np.arctan2(rot[1, 0], rot[0, 0])
        c, sn = np.cos(yaw), np.sin(yaw)
        v_yaw = np.array([c * v[0] + sn * v[1], -sn * v[0] + c * v[1]])
        cmd = np.asarray(s.info["task"].command[i])
        np.testing.assert_allclose(s.metrics["lin_vel_error"][i], np.linalg.norm(cmd[:2] - v_yaw),
                                   rtol=1e-4, atol=1e-5)
        # weight 1 x dt 0.02, std 0.5
        want = 0.02 * np.exp(-np.sum((cmd[:2] - v_yaw) ** 2) / 0.25)
        np.testing.assert_allclose(s.metrics["reward/track_lin_vel_xy_exp"][i], want, rtol=1e-4)


def test_reward_inputs_are_named_as_the_task_computes_them(flat_env, rollout):
    """The names the reward table is checked against when the env is built are exactly the
    quantities the task hands to the terms."""
    s = jax.tree.map(lambda x: x[0], rollout[-1])
    q = flat_env._quantities(s.pipeline_state)
    z = jnp.zeros(2)
    signals = flat_env._signals(q, s.info["task"], jnp.zeros(19), jnp.zeros(19), z, z,
                                jnp.zeros((), bool))
    assert sorted(signals) == sorted(flat_env._signal_names())


def test_a_reward_table_error_names_the_term():
    import dataclasses

    from envs import h1_flat
    from jaxloco.tasks.rewards import Term
    from jaxloco.tasks.velocity import VelocityTask

    cfg = h1_flat.default_config()
    bad = {**cfg.rewards, "joint_deviation_arms": Term("joint_deviation_l1", -0.2,
                                                       inputs={"mask": "mask/wings"})}
    with pytest.raises(ValueError, match="env.rewards.joint_deviation_arms: joint_deviation_l1 "
                                         "reads \\['mask/wings'\\]"):
        VelocityTask(dataclasses.replace(cfg, rewards=bad))
    nan = {**cfg.rewards, "feet_slide": Term("feet_slide", float("nan"))}
    with pytest.raises(ValueError, match="env.rewards.feet_slide.weight = nan"):
        VelocityTask(dataclasses.replace(cfg, rewards=nan))
