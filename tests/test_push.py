"""g1_push_cart: the cart's joints and rolling by hand-made states in MuJoCo, the new reward
terms by hand, the layout a reset draws, the phase rules, success and failures on hand-made
states, a zero-action rollout, and the native-MuJoCo episode evaluation running the task's
own rules."""

import copy
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxloco.tasks import get_task
from manipulation_helpers import hand_made, near_zero_policy, signals_are_declared
from jaxloco.tasks import rewards as R
from jaxloco.tasks.push import GRASP, PARK, PUSH, PushTask

N = 2


@pytest.fixture(scope="module")
def push_env():
    return get_task("g1_push_cart").make()


@pytest.fixture(scope="module")
def push_rollout(push_env):
    reset, step = jax.jit(jax.vmap(push_env.reset)), jax.jit(jax.vmap(push_env.step))
    states = [reset(jax.random.split(jax.random.PRNGKey(4), N))]
    for _ in range(20):  # 0.4 s of zero actions
        states.append(step(states[-1], jnp.zeros((N, push_env.action_size))))
    return states


# ----------------------------------------------------------------- the cart itself


def _cart_alone(push_env, rolling=1.0):
    """A copy of the training model in native MuJoCo, the robot lifted out of the way (it
    collides only with the ground), the wheels' damping scaled by ``rolling``."""
    m = copy.deepcopy(push_env.mj_model)
    d = mujoco.MjData(m)
    d.qpos[2] = 5.0
    m.dof_damping[push_env._wheel_dofs] *= rolling
    return m, d


def test_cart_joints_roll_and_steer(push_env):
    m = push_env.mj_model
    kinds = [m.jnt_type[m.joint(f"cart_wheel{i}").id] for i in range(4)]
    assert kinds == [mujoco.mjtJoint.mjJNT_HINGE] * 2 + [mujoco.mjtJoint.mjJNT_BALL] * 2
    np.testing.assert_allclose(m.jnt_axis[m.joint("cart_wheel0").id], [0, 1, 0])
    # only the wheels and the platform touch the floor; only the bar touches the hands
    pairs = lambda a, b: bool((m.geom_contype[a] & m.geom_conaffinity[b])
                              | (m.geom_contype[b] & m.geom_conaffinity[a]))
    floor, bar = m.geom("floor").id, m.geom("cart_handle").id
    hands = [m.geom(n).id for n in push_env.robot.colliders["hands"]]
    assert all(pairs(m.geom(f"cart_wheel{i}").id, floor) for i in range(4))
    assert pairs(m.geom("cart").id, floor) and not pairs(bar, floor)
    assert all(pairs(bar, h) for h in hands)
    assert not any(pairs(m.geom(f"cart_wheel{i}").id, h) for i in range(4) for h in hands)
    assert m.body_subtreemass[m.body("cart").id] == pytest.approx(19.0, abs=1e-4)  # mean of 8-30

    speeds = {}
    for rolling in (0.5, 2.0):
        m, d = _cart_alone(push_env, rolling)
        a, body = push_env.cart.qpos_adr, push_env.cart.body
        d.qpos[a:a + 3] = [0, 0, 0]
        mujoco.mj_forward(m, d)
        for i in range(300):   # 40 N forward for 1 s, then 0.5 s rolling free
            d.xfrc_applied[body, :3] = [40, 0, 0] if i < 200 else [0, 0, 0]
            mujoco.mj_step(m, d)
        # it rolls straight ahead and stays upright, its wheels on the floor
        assert d.qpos[a] > 0.5 and abs(d.qpos[a + 1]) < 1e-3
        assert d.xmat[body][8] > 0.999 and abs(d.qpos[a + 2]) < 2e-3
        speeds[rolling] = d.qvel[push_env.cart.qvel_adr]
    # more rolling resistance, slower
    assert speeds[2.0] < speeds[0.5]
    # pushed sideways at the fixed rear axle, it barely moves (the wheels do not slide)
    m, d = _cart_alone(push_env)
    mujoco.mj_forward(m, d)
    rear = d.xpos[m.body("cart_wheel0").id].copy()
    for _ in range(100):
        d.xfrc_applied[:] = 0
        mujoco.mj_applyFT(m, d, np.array([0, 30.0, 0]), np.zeros(3), rear, push_env.cart.body,
                          d.qfrc_applied)
        mujoco.mj_step(m, d)
        d.qfrc_applied[:] = 0
    assert abs(d.qpos[push_env.cart.qpos_adr + 1]) < 0.05


# ----------------------------------------------------------------- pure functions


def test_push_reward_terms_by_hand():
    # moving at (0.6, 0.8) m/s, the target straight along x: 0.6 m/s towards it
    v, p, t = jnp.array([0.6, 0.8, 0.0]), jnp.zeros(2), jnp.array([3.0, 0.0])
    assert float(R.object_progress_clipped(v, p, t, max_speed=1.0)) == pytest.approx(0.6)
    assert float(R.object_progress_clipped(v, p, t, max_speed=0.5)) == pytest.approx(0.5)
    assert float(R.object_progress_clipped(-v, p, t)) == pytest.approx(-0.6)
    assert float(R.object_progress_clipped(v, p, jnp.array([0.05, 0.0]))) == 0.0
    assert float(R.yaw_alignment_cos(jnp.float32(0.3), jnp.float32(0.3 + math.pi / 3))) == \
        pytest.approx(0.5)
    assert float(R.object_acc_l2(jnp.array([1.0, 2.0, 2.0]))) == pytest.approx(9.0)


# ----------------------------------------------------------------- the env


def test_reset_layout(push_env, push_rollout):
    s = push_rollout[0]
    info, qpos = s.info["task"], np.asarray(s.pipeline_state.qpos)
    a = push_env.cart.qpos_adr
    for i in range(N):
        base, cart = qpos[i, :3], qpos[i, a:a + 3]
        yaw = math.atan2(2 * (qpos[i, 3] * qpos[i, 6] + qpos[i, 4] * qpos[i, 5]),
                         1 - 2 * (qpos[i, 5] ** 2 + qpos[i, 6] ** 2))
        heading = np.array([math.cos(yaw), math.sin(yaw)])
        # stage 0: the bar 0.6 m straight ahead, the cart facing away (x = -0.4 in its frame)
        bar = cart[:2] - 0.4 * heading
        assert (bar - base[:2]) @ heading == pytest.approx(0.6, abs=1e-4)
        assert cart[2] == pytest.approx(0.0, abs=1e-6)
        # the goal 1.5-2 m further straight ahead, on the cart's heading
        goal = np.asarray(info.goal[i, :2])
        assert 1.5 - 1e-4 <= np.linalg.norm(goal - cart[:2]) <= 2.0 + 1e-4
        assert (goal - cart[:2]) @ heading == pytest.approx(np.linalg.norm(goal - cart[:2]),
                                                            abs=1e-4)
        assert math.cos(float(info.goal_yaw[i]) - yaw) == pytest.approx(1.0, abs=1e-5)
        assert 10.0 <= float(info.cart_mass[i]) <= 15.0
        # the observed goal, in the base frame, by hand (the base is upright at reset)
        start = sum(n for name, n in push_env.policy_layout if name not in (
            "goal", "goal_heading", "phase", "hands_contact"))
        c, s_ = math.cos(yaw), math.sin(yaw)
        local = np.array([[c, s_], [-s_, c]]) @ (goal - base[:2])
        np.testing.assert_allclose(np.asarray(s.obs["state"][i, start:start + 2]), local,
                                   atol=2e-4)
    assert s.obs["state"].shape == (N, 119) and s.obs["privileged_state"].shape == (N, 129)


def test_zero_action_rollout(push_env, push_rollout):
    last = push_rollout[-1]
    assert all(bool(jnp.all(jnp.isfinite(x.obs["state"]))) for x in push_rollout)
    assert not np.any(np.asarray(last.done))
    info = last.info["task"]
    model = push_env._task_model(push_env.mjx_model, jax.tree.map(lambda x: x[0], info))
    total = float(model.body_mass[push_env.cart.body]) + 4 * 0.5
    assert total == pytest.approx(float(info.cart_mass[0]), abs=1e-4)
    # the cart stands still where it was put; 0.6 m from the bar, the approach is over
    a = push_env.cart.qpos_adr
    np.testing.assert_allclose(last.pipeline_state.qpos[:, a:a + 3],
                               push_rollout[0].pipeline_state.qpos[:, a:a + 3], atol=2e-3)
    np.testing.assert_array_equal(np.asarray(info.phase), GRASP)
    assert "reward/progress" in last.metrics and "episode_lost_cart@w" in last.metrics
    signals_are_declared(push_env, last)


def test_phases_success_and_failures_on_hand_made_states(push_env, push_rollout):
    s = push_rollout[-1]
    q, info = hand_made(push_env, s)
    goal, goal_yaw = np.asarray(info.goal), float(info.goal_yaw)
    # both hands on the bar in the grasp phase: on to push
    qa, _ = hand_made(push_env, s, hands_contact=[True, True])
    assert int(push_env.next_phase(qa, info.replace(phase=jnp.int32(GRASP)))[0]) == PUSH
    # pushing, both hands off the bar: back to grasp
    qb, _ = hand_made(push_env, s, hands_contact=[False, False])
    assert int(push_env.next_phase(qb, info.replace(phase=jnp.int32(PUSH)))[0]) == GRASP
    # parked on the goal (0.3 m off, 0.2 rad off), 90% of the grip steps: success
    parked = dict(cart_pos=goal + [0.3, 0, 0], cart_yaw=goal_yaw + 0.2, hands_contact=[True, True])
    gripped = info.replace(phase=jnp.int32(PARK), max_phase=jnp.int32(PARK),
                           grip_steps=jnp.float32(90), push_steps=jnp.float32(100))
    qc, _ = hand_made(push_env, s, **parked)
    assert bool(push_env.next_phase(qc, gripped)[1]) and bool(push_env._terminated(qc, gripped))
    # ... not with 70% of the grip steps, nor 0.4 rad off the heading, nor 0.6 m off
    assert not bool(push_env._parked(qc, gripped.replace(grip_steps=jnp.float32(70))))
    qd, _ = hand_made(push_env, s, **{**parked, "cart_yaw": goal_yaw + 0.4})
    assert not bool(push_env._parked(qd, gripped))
    qe, _ = hand_made(push_env, s, **{**parked, "cart_pos": goal + [0.6, 0, 0]})
    assert not bool(push_env._parked(qe, gripped))
    # failures: the bar 2 m from the base after the grasp; the cart on its side; the base
    # inside the cart's footprint
    base = np.asarray(q["base_pos"])
    qf, _ = hand_made(push_env, s, handle_pos=base + [2.0, 0, 0])
    assert bool(push_env.failures(qf, gripped)["lost_cart"])
    assert not bool(push_env.failures(qf, info.replace(max_phase=jnp.int32(GRASP)))["lost_cart"])
    side = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])
    qg, _ = hand_made(push_env, s, cart_rot=side)
    assert bool(push_env.failures(qg, info)["tipped"])
    qh, _ = hand_made(push_env, s, cart_pos=base, cart_yaw=0.0)
    assert bool(push_env.failures(qh, info)["into_cart"]) and bool(push_env._terminated(qh, info))
    assert not any(bool(v) for v in push_env.failures(q, info).values())
    # the grip share counts from the grasp on
    counted = push_env._count_grip(qa, info.replace(max_phase=jnp.int32(PUSH)))
    assert float(counted.push_steps) == float(info.push_steps) + 1
    assert float(counted.grip_steps) == float(info.grip_steps) + 1
    assert float(push_env._count_grip(qa, info.replace(max_phase=jnp.int32(GRASP))).push_steps) \
        == float(info.push_steps)


def test_native_episodes_run_the_tasks_rules(tmp_path, push_env):
    """Two short native episodes of a near-zero policy: the layout is the MJX reset's, the
    task's rules run on the native state (the robot stands 0.6 m from the bar: the approach
    phase is reached), and the report has the task's failures."""
    import dataclasses

    from jaxloco.evaluation.native_episodes import evaluate_native_episodes

    task = get_task("g1_push_cart")
    env = task.make(dataclasses.replace(task.config(), episode_length_s=0.3))
    policy = near_zero_policy(env, tmp_path / "p.npz", "g1_push_cart")
    report, scene = evaluate_native_episodes(policy, env, 2, seed=1, record=2)
    overall = report["overall"]
    assert overall["episodes"] == 2 and overall["timeout_rate"] == 1.0
    # the approach ends where the native state has the base within 0.7 m of the bar (the
    # last stage draws the bar 0.6-1.2 m ahead): the task's rule, on the native layout
    a = env.cart.qpos_adr
    near = []
    for traj in report["qpos"]:
        qpos = traj[0]
        w, z = qpos[a + 3], qpos[a + 6]
        yaw = 2 * math.atan2(z, w)
        bar = qpos[a:a + 2] - 0.4 * np.array([math.cos(yaw), math.sin(yaw)])
        near.append(np.linalg.norm(bar - qpos[:2]) < 0.7)
    assert overall["reached"]["grasp"] == pytest.approx(np.mean(near))
    assert overall["reached"]["push"] == 0.0
    assert set(report["failures"]) == set(PushTask.FAILURES) and report["bin"] == "cart kg"
    assert report["qpos"][0].shape == (15, scene().nq)
