"""g1_open_door: the door's hinge, lever and latch by hand-made states (in MuJoCo, and the
latch in MJX through the env's per-episode model), the new reward terms by hand, the layout
a reset draws, the latch, phase, success and failure rules on hand-made states, a
zero-action rollout, and native-MuJoCo episodes running the task's rules."""

import copy
import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jaxloco.tasks import get_task
from manipulation_helpers import hand_made, near_zero_policy, signals_are_declared
from jaxloco.tasks import rewards as R
from jaxloco.tasks.door import PUSH, REACH, THROUGH, TURN, DoorTask

N = 2


@pytest.fixture(scope="module")
def door_env():
    return get_task("g1_open_door").make()


@pytest.fixture(scope="module")
def door_rollout(door_env):
    reset, step = jax.jit(jax.vmap(door_env.reset)), jax.jit(jax.vmap(door_env.step))
    states = [reset(jax.random.split(jax.random.PRNGKey(5), N))]
    for _ in range(10):
        states.append(step(states[-1], jnp.zeros((N, door_env.action_size))))
    return states


def _push(m, d, body, force, point, steps):
    for _ in range(steps):
        d.qfrc_applied[:] = 0
        mujoco.mj_applyFT(m, d, np.asarray(force, float), np.zeros(3), np.asarray(point, float),
                          body, d.qfrc_applied)
        mujoco.mj_step(m, d)
    d.qfrc_applied[:] = 0


def test_hinge_lever_and_latch_in_mujoco(door_env):
    env = door_env
    m = copy.deepcopy(env.mj_model)
    d = mujoco.MjData(m)
    leaf = m.body("door_leaf").id
    lever = m.body("door_handle").id
    edge = [0.05, -0.4, 1.0]       # the leaf's latch edge, on the robot's side
    opened = {}
    for latched in (True, False):
        mujoco.mj_resetData(m, d)
        d.qpos[2] = 5.0            # the robot out of the way
        # what _task_model writes: the hinge pinned at 0 while latched
        m.jnt_range[env._leaf_joint, 1] = 0.0 if latched else env.config.layout.door.open_max
        _push(m, d, leaf, [20.0, 0, 0], edge, 300)
        opened[latched] = d.qpos[env._leaf_q]
    # a 20 N push through the doorway opens the free door (away from the robot), not the
    # latched one
    assert opened[True] < 0.02 and opened[False] > 1.0
    # the lever, pushed down at its middle with 20 N, passes the latch angle; released, its
    # spring brings it back to its stop
    mujoco.mj_resetData(m, d)
    d.qpos[2] = 5.0
    mujoco.mj_forward(m, d)
    middle = d.geom_xpos[m.geom("door_handle").id].copy()
    _push(m, d, lever, [0, 0, -20.0], middle, 100)
    assert d.qpos[env._lever_q] > env.config.layout.latch_angle
    _push(m, d, lever, [0, 0, 0.0], middle, 300)
    assert d.qpos[env._lever_q] < 0.05
    # the leaf and lever touch the hands, not the floor; the walls touch neither
    pairs = lambda a, b: bool((m.geom_contype[a] & m.geom_conaffinity[b])  # noqa: E731
                              | (m.geom_contype[b] & m.geom_conaffinity[a]))
    hands = [m.geom(n).id for n in env.robot.colliders["hands"]]
    floor = m.geom("floor").id
    for g in ("door_leaf", "door_handle"):
        assert all(pairs(m.geom(g).id, h) for h in hands) and not pairs(m.geom(g).id, floor)
    assert not any(pairs(m.geom("door_wall_l").id, h) for h in hands)


def test_latch_holds_in_mjx(door_env, door_rollout):
    """The env's per-episode model (``_task_model``) pins the hinge while the info says
    latched: 100 MJX steps of a 20 N push leave a latched door closed and open a free one."""
    env = door_env
    info = jax.tree.map(lambda x: x[0], door_rollout[0].info["task"])
    data = jax.tree.map(lambda x: x[0], door_rollout[0].pipeline_state)
    data = data.replace(qpos=data.qpos.at[2].set(5.0))   # the robot out of the way
    force = jnp.zeros((env.mj_model.nbody, 6)).at[env._leaf_body, 0].set(20.0)
    # 20 N at the leaf's centre of mass, about 0.45 m from the hinge
    data = data.replace(xfrc_applied=force)

    @jax.jit
    @jax.vmap
    def push(latched):
        model = env._task_model(env.mjx_model, info.replace(latched=latched,
                                                            damping=jnp.float32(1.0)))
        out, _ = jax.lax.scan(lambda d, _: (mjx.step(model, d), None), data, None, length=100)
        return out.qpos[env._leaf_q]

    angles = np.asarray(push(jnp.array([True, False])))
    assert angles[0] < 0.02 and angles[1] > 0.3


def test_door_reward_terms_by_hand():
    hands = jnp.array([[0.0, 0.0, 1.0], [0.3, 0.0, 1.0]])
    point = jnp.array([0.3, 0.1, 1.0])
    # the nearer hand is 0.1 m away: exp(-0.01 / 0.04)
    assert float(R.nearest_hand_to_point_exp(hands, point, std=0.2)) == pytest.approx(
        math.exp(-0.25))
    assert float(R.joint_opening_clipped(jnp.float32(0.3), jnp.float32(0.6))) == 0.5
    assert float(R.joint_opening_clipped(jnp.float32(1.5), jnp.float32(1.2))) == 1.0
    assert float(R.joint_opening_clipped(jnp.float32(-0.1), jnp.float32(1.2))) == 0.0


def test_reset_layout(door_env, door_rollout):
    s = door_rollout[0]
    info, qpos = s.info["task"], np.asarray(s.pipeline_state.qpos)
    for i in range(N):
        # stage 0: the doorway 0.9 m straight ahead, 0.2 m to the robot's left (the robot
        # before the lever), facing it; no latch; the door closed
        np.testing.assert_allclose(qpos[i, :2], [-0.9, -0.2], atol=1e-5)
        np.testing.assert_allclose(qpos[i, 3:7], [1, 0, 0, 0], atol=1e-6)
        assert not bool(info.latched[i]) and qpos[i, door_env._leaf_q] == 0.0
        start = sum(n for name, n in door_env.policy_layout if name not in (
            "door_frame", "door_heading", "door_angle", "handle_angle", "phase",
            "hands_contact"))
        np.testing.assert_allclose(s.obs["state"][i, start:start + 5],
                                   [0.9, 0.2, -qpos[i, 2], 1.0, 0.0], atol=1e-4)
    assert s.obs["state"].shape == (N, 113) and s.obs["privileged_state"].shape == (N, 120)


def test_zero_action_rollout(door_env, door_rollout):
    last = door_rollout[-1]
    assert all(bool(jnp.all(jnp.isfinite(x.obs["state"]))) for x in door_rollout)
    assert not np.any(np.asarray(last.done))
    # the door stays shut and the lever up (its spring holds it against gravity)
    np.testing.assert_allclose(last.pipeline_state.qpos[:, door_env._leaf_q], 0.0, atol=1e-3)
    assert np.all(np.asarray(last.pipeline_state.qpos[:, door_env._lever_q]) < 0.02)
    assert "reward/open" in last.metrics and "episode_into_wall@w" in last.metrics
    signals_are_declared(door_env, last)


def test_latch_phases_success_and_failures_on_hand_made_states(door_env, door_rollout):
    env, s = door_env, door_rollout[-1]
    q, info = hand_made(env, s)
    on = info.replace(latch_on=jnp.bool_(True), latched=jnp.bool_(True))
    lat = lambda **c: bool(env._latched(hand_made(env, s, **c)[0], on))  # noqa: E731
    assert lat(handle_angle=np.float32(0.5))                     # closed, lever above the latch
    assert not lat(handle_angle=np.float32(0.7))                 # lever past the latch angle
    assert not lat(door_angle=np.float32(0.05))                  # the door already ajar
    assert not bool(env._latched(q, on.replace(latch_on=jnp.bool_(False))))

    def phase(qq, p, i=on):
        return int(env.next_phase(qq, i.replace(phase=jnp.int32(p)))[0])
    qa, _ = hand_made(env, s, hands_contact=np.array([False, True]))
    assert phase(qa, REACH) == TURN                              # one hand on the lever
    assert phase(q, TURN) == TURN                                # still latched
    qb, _ = hand_made(env, s, handle_angle=np.float32(0.7))
    assert phase(qb, TURN) == PUSH
    qc, _ = hand_made(env, s, door_angle=np.float32(1.3))
    assert phase(qc, PUSH) == THROUGH
    # success: the base 0.6 m beyond the door's plane, in the last phase
    qd, _ = hand_made(env, s, base_pos=np.array([0.6, 0.0, 0.75], np.float32))
    assert bool(env.next_phase(qd, on.replace(phase=jnp.int32(THROUGH)))[1])
    assert bool(env._terminated(qd, on.replace(phase=jnp.int32(THROUGH))))
    assert not bool(env.next_phase(qd, on.replace(phase=jnp.int32(PUSH)))[1])
    # into a wall beside the doorway; into the closed leaf; neither in the doorway's middle
    qe, _ = hand_made(env, s, base_pos=np.array([0.0, 0.8, 0.75], np.float32))
    assert bool(env.failures(qe, on)["into_wall"]) and bool(env._terminated(qe, on))
    qf, _ = hand_made(env, s, base_pos=np.array([0.05, -0.1, 0.75], np.float32))
    assert bool(env.failures(qf, on)["into_door"])
    assert not any(bool(v) for v in env.failures(q, info).values())
    # the latch is written into the model: pinned while latched
    pinned = env._task_model(env.mjx_model, on)
    free = env._task_model(env.mjx_model, on.replace(latched=jnp.bool_(False)))
    assert float(pinned.jnt_range[env._leaf_joint, 1]) == 0.0
    assert float(free.jnt_range[env._leaf_joint, 1]) == pytest.approx(1.9)
    assert float(free.dof_damping[env._leaf_dof]) == pytest.approx(float(on.damping))


def test_native_episodes_run_the_tasks_rules(tmp_path):
    from jaxloco.evaluation.native_episodes import evaluate_native_episodes

    from jaxloco.evaluation.native_episodes import (_Indexing, _object_rows, _task_model_rows,
                                                    _write_rows, stage_draw,
                                                    native_task_model)

    task = get_task("g1_open_door")
    env = task.make(dataclasses.replace(task.config(), episode_length_s=0.3))
    # the native scene: the free door opens fully under a hinge torque (its leaf clears the
    # walls), and the task model's latch, written into it, pins the hinge
    model = native_task_model(env)
    rows = _object_rows(env, _Indexing(env, model))
    # the evaluator's own jitted draw (run op by op, this reset took 90 s on the 2-core CPU)
    info = stage_draw(env)[1](jax.random.PRNGKey(0)).info["task"]
    values = _task_model_rows(env, rows)
    for latched, lo, hi in ((False, 1.2, 2.0), (True, -0.01, 0.02)):
        _write_rows(model, rows, values(info.replace(latched=jnp.bool_(latched))))
        d = mujoco.MjData(model)
        d.qpos[2] = 5.0
        leaf = model.joint("door_leaf")
        for _ in range(500):
            d.qfrc_applied[leaf.dofadr[0]] = 15.0
            mujoco.mj_step(model, d)
        assert lo < d.qpos[leaf.qposadr[0]] < hi, (latched, d.qpos[leaf.qposadr[0]])
    policy = near_zero_policy(env, tmp_path / "p.npz", "g1_open_door")
    report, scene = evaluate_native_episodes(policy, env, 2, seed=1, record=1)
    overall = report["overall"]
    assert overall["episodes"] == 2 and overall["timeout_rate"] == 1.0
    assert overall["reached"]["turn"] == 0.0   # 1-2.5 m away, nobody touched the lever
    assert report["failures"] == list(DoorTask.FAILURES)
    assert report["qpos"][0].shape == (15, scene().nq)
