"""Loco-manipulation machinery and g1_carry_box: the stage curriculum's rule, phase
transitions, the new reward terms and phase gating by hand, the episode summary by hand, the
scene a reset draws (a start with the box in hand included, and held starts along the carry),
the object observation in the base frame by hand, the holding pose against the box's faces,
phase goals, success (the resting rule) and drops on hand-made states, held starts left out of
the stage rule and begun with the hold action
(its support offsets checked by inverse dynamics), a fall or a walk into a table with the box
lifted paying the drop's penalty, and a short rollout."""

import copy
import dataclasses
import math

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxloco.sim import objects as obj
from jaxloco.tasks import curriculum, get_task, holding, phases
from manipulation_helpers import hand_made, near_zero_policy, signals_are_declared
from jaxloco.tasks import rewards as R
from jaxloco.tasks.carry import CARRY, GRASP, LIFT, PLACE, CarryTask
from jaxloco.tasks.manipulation import Span
from jaxloco.tasks.rewards import Term

N = 3


def _yaw(quat):
    """The yaw of a (w, x, y, z) quaternion, by hand."""
    w, x, y, z = quat
    return math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


# ----------------------------------------------------------------- pure functions


def test_stage_curriculum_rule():
    stage = lambda s, r, ok: [float(x) for x in curriculum.stage(
        jnp.int32(s), jnp.float32(r), jnp.bool_(ok), 5, 0.25, 0.6, 0.15)]
    # rate 0.5 -> 0.625 after a success: above 0.6, up one stage, rate reset to 0.375
    assert stage(1, 0.5, True) == [2, 0.375]
    # rate 0.5 -> 0.375 after a failure: no move
    assert stage(1, 0.5, False) == [1, 0.375]
    # rate 0.18 -> 0.135 after a failure: below 0.15, down one stage
    assert stage(3, 0.18, False) == [2, 0.375]
    # never past the last stage or below the first; the rate then keeps running
    assert stage(4, 0.9, True) == [4, pytest.approx(0.925)]
    assert stage(0, 0.0, False) == [0, 0.0]
    np.testing.assert_allclose(curriculum.lerp_range((1.0, 2.0), (1.0, 8.0), 0.5), [1.0, 5.0])


def test_episode_summary_by_hand():
    """Four episodes: 0 succeeds in 3 s (held start, 0.9 along the carry), 1 is dropped and
    fell (counted once, as dropped: the first failure named), 2 falls, 3 times out (held
    start, 0.1 along). Bins by mass: [1, 4) holds 0 and 1, [4, 8] holds 2 and 3 (the last
    edge is in); the held starts by thirds of the carry."""
    from jaxloco.evaluation.manipulation import format_table, summarize

    out = {"steps": np.array([150.0, 50.0, 20.0, 500.0]),
           "terminated": np.array([1.0, 1.0, 1.0, 0.0]),
           "succeeded": np.array([1.0, 0.0, 0.0, 0.0]), "max_phase": np.array([4, 3, 0, 3]),
           "success_time": np.array([3.0, -1.0, -1.0, -1.0]),
           "bin": np.array([1.0, 3.0, 4.0, 8.0]), "held": np.array([1.0, 0.0, 0.0, 1.0]),
           "progress": np.array([0.9, -1.0, -1.0, 0.1]),
           "failed/dropped": np.array([0.0, 1.0, 0.0, 0.0]),
           "failed/fell": np.array([0.0, 1.0, 1.0, 0.0])}
    r = summarize(out, 0.02, ("approach", "grasp", "lift", "carry", "place"),
                  ("dropped", "fell"), ("box kg", (1.0, 4.0, 8.0)))
    o = r["overall"]
    assert o["episodes"] == 4 and o["success_rate"] == 0.25 and o["time_to_success_s"] == 3.0
    assert o["dropped_rate"] == 0.25 and o["fell_rate"] == 0.25 and o["timeout_rate"] == 0.25
    assert o["episode_length_s"] == pytest.approx(720 * 0.02 / 4)
    assert o["reached"] == {"approach": 1.0, "grasp": 0.75, "lift": 0.75, "carry": 0.75,
                            "place": 0.25}
    low, high = r["per_bin"]
    assert (low["episodes"], low["success_rate"], low["dropped_rate"]) == (2, 0.5, 0.5)
    assert (high["episodes"], high["fell_rate"], high["timeout_rate"]) == (2, 0.5, 0.5)
    assert r["held_start"]["episodes"] == 2 and r["held_start"]["success_rate"] == 0.5
    assert r["table_start"]["episodes"] == 2 and r["table_start"]["success_rate"] == 0.0
    far, middle, near = r["held_by_progress"]
    assert (far["episodes"], far["success_rate"], far["timeout_rate"]) == (1, 0.0, 1.0)
    assert middle == {"range": [1 / 3, 2 / 3], "episodes": 0}
    assert (near["range"], near["episodes"], near["success_rate"]) == ([2 / 3, 1.0], 1, 1.0)
    table = format_table(r)
    assert "held 0.00-0.33 |        1     0.0%" in table
    assert "held 0.67-1.00 |        1   100.0%" in table
    # no held starts (the last stage): no split
    assert "held_start" not in summarize({**out, "held": np.zeros(4)}, 0.02, ("a",) * 5,
                                         ("dropped", "fell"), ("box kg", (1.0, 8.0)))


def test_phase_advance():
    reached = lambda *flags: jnp.array(flags)
    adv = lambda p, r, back=None: int(phases.advance(jnp.int32(p), r, back))
    r = reached(True, False, True, False, True)
    assert adv(0, r) == 1      # approach reached -> grasp
    assert adv(1, r) == 1      # grasp not reached: stays
    assert adv(2, r) == 3      # one phase per step
    assert adv(4, r) == 4      # the last phase's goal is success: no phase after it
    assert adv(2, r, jnp.int32(1)) == 1   # fall back (a hand let go while lifting)
    assert adv(2, r, jnp.int32(-1)) == 3  # -1: no fall-back
    np.testing.assert_array_equal(phases.one_hot(jnp.int32(2), 5), [0, 0, 1, 0, 0])


def test_new_reward_terms_by_hand():
    p, t = jnp.array([1.0, 2.0, 0.5]), jnp.array([1.3, 1.6, 0.5])
    assert float(R.point_to_target_exp(p, t, std=0.5)) == pytest.approx(math.exp(-0.25 / 0.25))
    hands = jnp.array([[0.0, 0.2, 1.0], [0.0, -0.2, 1.0]])
    grips = jnp.array([[0.0, 0.2, 1.0], [0.0, 0.0, 1.0]])
    assert float(R.hands_to_grips_exp(hands, grips, std=0.2)) == pytest.approx(
        (1 + math.exp(-1.0)) / 2)
    # facing 90 degrees away from the target: cos = 0; at the target: 1
    assert float(R.heading_to_target_cos(jnp.float32(math.pi / 2), jnp.zeros(2),
                                         jnp.array([2.0, 0.0]))) == pytest.approx(0, abs=1e-6)
    assert float(R.heading_to_target_cos(jnp.float32(1.0), jnp.zeros(2),
                                         jnp.array([0.05, 0.0]))) == 1.0
    assert float(R.both_hands_contact(jnp.array([True, True]))) == 1.0
    assert float(R.both_hands_contact(jnp.array([True, False]))) == 0.0
    assert float(R.object_lift_clipped(jnp.float32(0.05), lift_height=0.1)) == 0.5
    assert float(R.object_lift_clipped(jnp.float32(-0.2))) == 0.0
    assert float(R.object_lift_clipped(jnp.float32(0.3))) == 1.0
    assert float(R.object_speed_l2(jnp.array([0.1, 0.2, 0.2]))) == pytest.approx(0.09)
    assert float(R.task_success(jnp.bool_(True))) == 1.0
    assert float(R.object_dropped(jnp.bool_(False))) == 0.0


def test_phase_gating():
    table = {"always": Term("task_success", 10.0),
             "lift_only": Term("object_dropped", -2.0, phases=(2, 3))}
    values = {"always": jnp.ones(3), "lift_only": jnp.ones(3)}
    total, weighted = R.aggregate(table, values, 0.5, phase=jnp.array([0, 2, 3]))
    np.testing.assert_allclose(weighted["lift_only"], [0.0, -1.0, -1.0])
    np.testing.assert_allclose(total, [5.0, 4.0, 4.0])
    with pytest.raises(ValueError, match="no phase was given"):
        R.aggregate(table, values, 0.5)
    with pytest.raises(ValueError, match="lift_only.phases \\(2, 3\\): this task has no phases"):
        R.check_table(table)
    with pytest.raises(ValueError, match="phases 0..1"):
        R.check_table(table, num_phases=2)
    R.check_table(table, num_phases=5)


# ----------------------------------------------------------------- the env


@pytest.fixture(scope="module")
def carry_env():
    return get_task("g1_carry_box").make()


@pytest.fixture(scope="module")
def carry_jit(carry_env):
    return jax.jit(jax.vmap(carry_env.reset)), jax.jit(jax.vmap(carry_env.step))


@pytest.fixture(scope="module")
def carry_rollout(carry_env, carry_jit):
    """0.5 s from three stage-0 resets (seed 3: two with the box on the table, the third with
    it in hand) of zero actions, but for the held start's arms, which press the box (the
    holding pose's action)."""
    reset, step = carry_jit
    states = [reset(jax.random.split(jax.random.PRNGKey(3), N))]
    held = np.asarray(states[0].info["task"].held)
    assert held.tolist() == [False, False, True]
    robot = carry_env.robot
    hold = carry_env.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                                 robot.num_joints)
    actions = jnp.asarray(np.where(held[:, None], hold, 0.0), jnp.float32)
    for _ in range(25):
        states.append(step(states[-1], actions))
    return states


def test_needs_hand_colliders():
    task = get_task("g1_carry_box")
    config = task.config()
    bare = dataclasses.replace(config, physics=dataclasses.replace(config.physics, colliders=()))
    with pytest.raises(ValueError, match="colliders to include hands"):
        task.make(bare)


def test_scene_model(carry_env):
    m = carry_env.mj_model
    box, table = m.geom(CarryTask.BOX), m.geom(CarryTask.TABLE)
    assert box.type[0] == mujoco.mjtGeom.mjGEOM_BOX
    np.testing.assert_allclose(box.size, [0.15, 0.15, 0.1])
    # who touches whom: box-ground, box-hands and box-table collide; table-robot does not
    hands = [m.geom(n) for n in carry_env.robot.colliders["hands"]]
    floor = m.geom("floor")
    pairs = lambda a, b: bool((a.contype & b.conaffinity) | (b.contype & a.conaffinity))
    assert pairs(box, floor) and pairs(box, table) and all(pairs(box, h) for h in hands)
    assert not any(pairs(table, h) for h in hands)
    assert m.body(CarryTask.TABLE).mocapid[0] >= 0


def test_reset_layout_and_object_observation(carry_env, carry_rollout):
    s = carry_rollout[0]
    info, qpos = s.info["task"], np.asarray(s.pipeline_state.qpos)
    a = carry_env.box.qpos_adr
    hold = carry_env.hold
    for i in range(N):
        base, box = qpos[i, :3], qpos[i, a:a + 3]
        yaw = _yaw(qpos[i, 3:7])
        heading = np.array([math.cos(yaw), math.sin(yaw)])
        np.testing.assert_allclose(info.table[i, 2], 0.8, atol=1e-6)
        # where the box lies on the 0.8 m pick table: 0.1 m before its centre, along the
        # table's yaw (the robot's at reset, but for a held start's turn)
        table_yaw = float(info.table_yaw[i])
        ahead = np.array([math.cos(table_yaw), math.sin(table_yaw)])
        spot = np.asarray(info.table[i, :2]) - 0.1 * ahead
        if not info.held[i]:
            # stage 0: the box 0.5 m straight ahead, lying on the table, the approach phase
            assert (box[:2] - base[:2]) @ heading == pytest.approx(0.5, abs=1e-4)
            assert box[2] == pytest.approx(0.9, abs=1e-5)
            np.testing.assert_allclose(box[:2], spot, atol=1e-5)
            assert int(info.phase[i]) == 0 and float(info.progress[i]) == -1.0
        else:
            # held: the arms in the holding pose, the box where it puts the box (in the base
            # frame), both hands touching it, the carry phase
            np.testing.assert_allclose(
                qpos[i, carry_env.ids.qpos_adr[hold.joints]], hold.angles, atol=1e-6)
            np.testing.assert_allclose(box[:2], base[:2] + hold.box_offset[0] * heading,
                                       atol=1e-5)
            assert box[2] - base[2] == pytest.approx(hold.box_offset[2], abs=1e-5)
            assert int(info.phase[i]) == CARRY and int(info.max_phase[i]) == CARRY
            assert list(np.asarray(s.obs["state"][i, -2:])) == [1.0, 1.0]
            # somewhere along the carry (``held_progress``; f = 0.23 at this seed): the heading
            # turned by f of the way from the pick table's yaw to the target table's, the
            # base f of the way from the carry's start (a step back from the pick table,
            # the held box's front face 5 cm short of its near edge, 0.3 m before its
            # centre) to the carry's end (the box over the target)
            target_yaw = float(info.target_yaw[i])
            wrap = lambda angle: (angle + math.pi) % (2 * math.pi) - math.pi
            f = wrap(yaw - table_yaw) / wrap(target_yaw - table_yaw)
            assert 0.0 < f < 1.0  # this seed's held start is between the two
            assert float(info.progress[i]) == pytest.approx(f, abs=1e-5)  # and says so
            toward = np.array([math.cos(target_yaw), math.sin(target_yaw)])
            reach = hold.box_offset[0]
            start = np.asarray(info.table[i, :2]) - (0.3 + 0.05 + 0.15 + reach) * ahead
            end = np.asarray(info.target[i, :2]) - reach * toward
            np.testing.assert_allclose(base[:2], start + f * (end - start), atol=1e-4)
            one = jax.tree.map(lambda x: x[i], s)
            assert not bool(carry_env._in_table(carry_env._quantities(one.pipeline_state),
                                                one.info["task"]))
        # the observed box position is the box in the base frame, by hand
        w, x, y, z = qpos[i, 3:7]
        box = qpos[i, a:a + 3]
        rot = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])
        start = sum(n for name, n in carry_env.policy_layout[:6])
        obs = np.asarray(s.obs["state"][i])
        np.testing.assert_allclose(obs[start:start + 3], rot.T @ (box - base), atol=1e-5)
        # and the box's orientation relative to the base: aligned with it at reset
        np.testing.assert_allclose(obs[start + 3:start + 9], [1, 0, 0, 0, 1, 0], atol=1e-5)
        # the target is 1.0-1.4 m from the box's spot on the table, beside the table, clear
        # of a table start's robot
        box = np.concatenate([spot, [0.9]])
        d = np.linalg.norm(np.asarray(info.target[i, :2]) - box[:2])
        assert 1.0 - 1e-4 <= d <= 1.4 + 1e-4
        if not info.held[i]:
            assert np.linalg.norm(np.asarray(info.target[i, :2]) - base[:2]) > 0.5
        # the target table faces the box: the box is to rest 0.1 m before its centre (5 cm
        # in from its near edge), as on the pick table, and its fixture stands there
        toward = (np.asarray(info.target[i, :2]) - box[:2]) / d
        target_yaw = float(info.target_yaw[i])
        np.testing.assert_allclose([math.cos(target_yaw), math.sin(target_yaw)], toward,
                                   atol=1e-5)
        np.testing.assert_allclose(np.asarray(info.target_table[i]) - info.target[i, :2],
                                   0.1 * toward, atol=1e-5)
        mocap = np.asarray(s.pipeline_state.mocap_pos[i, :, :2])
        np.testing.assert_allclose(mocap[carry_env._table_mocap], info.table[i, :2], atol=1e-5)
        np.testing.assert_allclose(mocap[carry_env._target_mocap], info.target_table[i],
                                   atol=1e-5)
    assert s.obs["state"].shape == (N, 118) and s.obs["privileged_state"].shape == (N, 130)


def test_zero_action_rollout(carry_env, carry_rollout):
    last = carry_rollout[-1]
    assert all(bool(jnp.all(jnp.isfinite(s.obs["state"]))) for s in carry_rollout)
    assert not np.any(np.asarray(last.done))
    info = last.info["task"]
    # the box lies still on the table (not dropped) or is still in both hands, pressed
    # between them and held up (within 0.15 m of where it started, here 0.08 m: without the
    # support offsets it sank 0.21 m in 0.5 s), and its mass is the drawn one
    a = carry_env.box.qpos_adr
    np.testing.assert_allclose(last.pipeline_state.qpos[:2, a + 2], 0.9, atol=2e-3)
    start = float(carry_rollout[0].pipeline_state.qpos[2, a + 2])
    assert float(last.pipeline_state.qpos[2, a + 2]) > start - 0.15
    assert list(np.asarray(last.obs["state"][2, -2:])) == [1.0, 1.0]
    assert not np.any(np.asarray(info.dropped))
    assert np.all((np.asarray(info.box_mass) >= 1.0) & (np.asarray(info.box_mass) <= 2.0))
    model = carry_env._task_model(carry_env.mjx_model, jax.tree.map(lambda x: x[0], info))
    assert float(model.body_mass[carry_env.box.body]) == pytest.approx(float(info.box_mass[0]))
    # standing 0.5 m from the box: the approach phase is over; carrying since the start
    np.testing.assert_array_equal(np.asarray(info.phase), [GRASP, GRASP, CARRY])
    assert "reward/approach" in last.metrics and "stage" in last.metrics
    np.testing.assert_array_equal(last.metrics["held_start"], [0.0, 0.0, 1.0])
    signals_are_declared(carry_env, last)


def test_held_starts_do_not_move_the_stage(carry_env, carry_rollout):
    """A success moves the running rate (0.25 of it: alpha) after a table start and leaves
    it, and the stage, as they were after a held start; the ending episode's success counts
    in episode_success_from_table only after a table start."""
    s = carry_rollout[-1]
    for i, held in ((0, False), (2, True)):
        one = jax.tree.map(lambda x: x[i], s)
        info = one.info["task"].replace(succeeded=jnp.bool_(True), success_rate=jnp.float32(0.2))
        one = one.replace(info={**one.info, "task": info})
        cur = carry_env.next_curriculum(one, jax.random.PRNGKey(0))
        assert int(cur["stage"]) == 0
        assert float(cur["success_rate"]) == pytest.approx(0.2 if held else 0.4)
        q = carry_env._quantities(one.pipeline_state)
        m = carry_env._task_metrics(q, info, jnp.float32(1.0))
        assert float(m["episode_success_from_table@w"]) == (0.0 if held else 1.0)
        assert float(m["episode_max_phase_from_table@w"]) == (0.0 if held else 1.0)
        # the held start began 0.23 along the carry: in the first third ("far")
        assert float(m["episode_success_held_far@w"]) == (1.0 if held else 0.0)
        assert float(m["episode_success_held_near@w"]) == 0.0
        assert float(m["episode_success_held_far"]) == 1.0


def test_held_starts_along_the_carry():
    """Held starts at ``held_progress`` 0.7 on tables 0.8-0.95 m high (the held box's bottom
    is 0.90 m up): where the box would not clear both tops by 1 cm the start is the carry's
    start (f = 0); where the base at f = 0.7 would come within 0.15 m of a table's footprint
    it is the carry's end (f = 1: the box over the target, facing the target table, and the
    place phase's goal is next); else f = 0.7. Each case by hand, each seen at this seed."""
    task = get_task("g1_carry_box")
    config = task.config()
    lay = dataclasses.replace(config.layout, held_share=Span((1.0, 1.0), (1.0, 1.0)),
                              held_progress=Span((0.7, 0.7), (0.7, 0.7)),
                              table_height=Span((0.8, 0.95), (0.8, 0.95)))
    env = task.make(dataclasses.replace(config, layout=lay))
    n = 16
    s = jax.jit(jax.vmap(lambda k: env.reset_at_stage(k, 0)))(
        jax.random.split(jax.random.PRNGKey(0), n))
    info, qpos = s.info["task"], np.asarray(s.pipeline_state.qpos)
    reach, lift = env.hold.box_offset[0], env.hold.box_offset[2]
    unit = lambda angle: np.array([math.cos(angle), math.sin(angle)])

    def near(point, centre, yaw):  # within 0.15 m of a 0.6 x 0.8 m footprint
        local = np.array([[math.cos(yaw), math.sin(yaw)], [-math.sin(yaw), math.cos(yaw)]]
                         ) @ (point - centre)
        return abs(local[0]) < 0.3 + 0.15 and abs(local[1]) < 0.4 + 0.15

    seen = set()
    for i in range(n):
        base, box = qpos[i, :2], qpos[i, env.box.qpos_adr:env.box.qpos_adr + 2]
        table_yaw, target_yaw = float(info.table_yaw[i]), float(info.target_yaw[i])
        table, target = np.asarray(info.table[i]), np.asarray(info.target[i])
        start = table[:2] - (0.3 + 0.05 + 0.15 + reach) * unit(table_yaw)
        end = target[:2] - reach * unit(target_yaw)
        bottom = float(qpos[i, 2]) + lift - 0.1
        if bottom <= max(table[2], float(info.target_top[i])) + 0.01:
            f = 0.0
        else:
            point = start + 0.7 * (end - start)
            on_table = float(info.target_top[i]) > 0.0  # a floor target can be walked on
            f = 1.0 if (near(point, table[:2], table_yaw) or on_table and near(
                point, np.asarray(info.target_table[i]), target_yaw)) else 0.7
        seen.add(f)
        np.testing.assert_allclose(base, start + f * (end - start), atol=1e-4)
        yaw = _yaw(qpos[i, 3:7])
        turn = (target_yaw - table_yaw + math.pi) % (2 * math.pi) - math.pi
        np.testing.assert_allclose(unit(yaw), unit(table_yaw + f * turn), atol=1e-5)
        np.testing.assert_allclose(box, base + reach * unit(yaw), atol=1e-5)
        one = jax.tree.map(lambda x: x[i], s)
        q = env._quantities(one.pipeline_state)
        assert not bool(env._in_table(q, one.info["task"]))
        if f == 1.0:
            # the box over the target: the carry phase's goal is met, the place phase next
            np.testing.assert_allclose(box, target[:2], atol=1e-5)
            phase, success = env.next_phase(q, one.info["task"])
            assert int(phase) == PLACE and not bool(success)
    assert seen == {0.0, 0.7, 1.0}


def test_held_starts_begin_with_the_hold_action(carry_env, carry_rollout):
    """A held start's action history (what an action delay applies first) and observed last
    action are the hold action (support offsets included); a table start's are zeros."""
    s = carry_rollout[0]
    robot = carry_env.robot
    hold = carry_env.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                                 robot.num_joints)
    assert np.abs(hold).max() > 0.1
    sim = s.info["sim"]
    names = [name for name, _ in carry_env.policy_layout]
    start = sum(n for _, n in carry_env.policy_layout[:names.index("last_action")])
    last = slice(start, start + robot.num_joints)
    for i, held in enumerate(np.asarray(s.info["task"].held)):
        want = hold if held else np.zeros(robot.num_joints)
        np.testing.assert_allclose(sim.last_action[i], want, atol=1e-6)
        np.testing.assert_allclose(sim.action_history[i], np.broadcast_to(
            want, sim.action_history.shape[1:]), atol=1e-6)
        np.testing.assert_allclose(s.obs["state"][i, last], want, atol=1e-6)


def test_ending_with_the_box_lifted_costs_the_drop(carry_env, carry_rollout):
    """The drop term's signal: the box newly on the floor, or a fall or a walk into a table
    while it is carried (the carry and place phases, before success); before the lift they
    are a fall and a walk into a table only."""
    s = carry_rollout[-1]
    q, info = hand_made(carry_env, s)
    fallen, _ = hand_made(carry_env, s, base_height=jnp.float32(0.2))
    walked_in, _ = hand_made(carry_env, s, base_pos=np.asarray(info.table))
    assert bool(carry_env._fell(fallen, info)) and not bool(carry_env._fell(q, info))
    assert bool(carry_env._in_table(walked_in, info)) and not bool(carry_env._in_table(q, info))
    lost = lambda q, now, before: bool(carry_env._task_signals(q, now, before)["dropped"])
    for phase, want in ((GRASP, False), (LIFT, False), (CARRY, True), (PLACE, True)):
        now = info.replace(phase=jnp.int32(phase))
        assert lost(fallen, now, now) == want and lost(walked_in, now, now) == want
        assert not lost(q, now, now)
    carrying = info.replace(phase=jnp.int32(CARRY))
    assert not lost(fallen, carrying.replace(succeeded=jnp.bool_(True)), carrying)
    on_floor = carrying.replace(dropped=jnp.bool_(True))
    assert lost(q, on_floor, carrying) and not lost(fallen, on_floor, on_floor)


def test_phase_goals_success_and_drop_on_hand_made_states(carry_env, carry_rollout):
    s = carry_rollout[-1]
    q, info = hand_made(carry_env, s)
    box = np.asarray(q["box_pos"])
    # both hands on the box: grasp's goal; raised 6 cm too: lift's
    q1, _ = hand_made(carry_env, s, hands_contact=[True, True])
    reached = carry_env._reached(q1, info)
    assert bool(reached[GRASP]) and not bool(reached[LIFT])
    q2, _ = hand_made(carry_env, s, hands_contact=[True, True], box_pos=box + [0, 0, 0.06])
    assert bool(carry_env._reached(q2, info)[LIFT])
    target = np.asarray(info.target)
    # 0.2 m from the target: carry's goal, but not placed
    q3, _ = hand_made(carry_env, s, box_pos=target + [0.2, 0, 0.0])
    reached = carry_env._reached(q3, info)
    assert bool(reached[CARRY]) and not bool(reached[PLACE])
    # resting on the target, still: placed (success in the place phase, which ends the episode)
    q4, _ = hand_made(carry_env, s, box_pos=target + [0.05, 0, 0.01],
                       box_lin_vel=np.zeros(3))
    assert bool(carry_env._reached(q4, info)[PLACE])
    assert bool(carry_env._terminated(q4, info.replace(phase=jnp.int32(PLACE))))
    assert not bool(carry_env._terminated(q4, info.replace(phase=jnp.int32(CARRY))))
    # not resting: held level 2 cm above the target's top (over the 1.5 cm tolerance), or
    # tipped onto a corner on the top, by 20 degrees (past the 15 of rest_tilt) or by 12 (the
    # centre 2.9 cm too high: a box tipped in the hands, not one lying on a face); lying
    # level, tilted 5 degrees, or on its side, it rests
    top = float(info.target_top)
    still = {"box_lin_vel": np.zeros(3)}
    hover, _ = hand_made(carry_env, s, box_pos=target + [0.05, 0, 0.02], box_rot=np.eye(3),
                         **still)
    assert not bool(carry_env._placed(hover, info))

    def tipped(degrees):  # about x, the lowest corner on the top
        c, sn = math.cos(math.radians(degrees)), math.sin(math.radians(degrees))
        q, _ = hand_made(carry_env, s, box_pos=target[:2].tolist() + [top + 0.15 * sn + 0.1 * c],
                         box_rot=np.array([[1.0, 0, 0], [0, c, -sn], [0, sn, c]]), **still)
        assert float(carry_env._box_bottom(q)) == pytest.approx(top, abs=1e-6)
        return bool(carry_env._placed(q, info))

    assert not tipped(20) and not tipped(12) and tipped(5) and tipped(0)
    on_side, _ = hand_made(carry_env, s, box_pos=target[:2].tolist() + [top + 0.15],
                           box_rot=np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]]), **still)
    assert bool(carry_env._placed(on_side, info))
    # on the floor away from the target: dropped, and the episode ends
    q5, _ = hand_made(carry_env, s, box_pos=np.array([box[0], box[1], 0.1]))
    assert bool(carry_env._dropped(q5, info)) and bool(carry_env._terminated(q5, info))
    # a floor target: set down on its patch, 0.2 m off its centre, the box is neither placed
    # nor dropped; on the floor 1 m away it is dropped, also when it lies on its side (centre
    # 0.15 m up: the lowest corner is what counts)
    floor = info.replace(target=jnp.asarray([target[0], target[1], 0.1]), target_top=jnp.float32(0))
    on_patch = np.array([target[0], target[1], 0.1]) + np.asarray(
        [0.2 * math.cos(float(info.target_yaw)), 0.2 * math.sin(float(info.target_yaw)), 0.0])
    q7, _ = hand_made(carry_env, s, box_pos=on_patch, box_lin_vel=np.zeros(3))
    assert not bool(carry_env._dropped(q7, floor)) and not bool(carry_env._placed(q7, floor))
    side = np.array([[1.0, 0, 0], [0, 0, -1.0], [0, 1.0, 0]])  # 90 degrees about x
    away = np.array([target[0] + 1.0, target[1] + 1.0, 0.15])
    q8, _ = hand_made(carry_env, s, box_pos=away, box_rot=side)
    assert bool(carry_env._dropped(q8, floor))
    # the base inside the pick table's footprint ends it too
    q6, _ = hand_made(carry_env, s, base_pos=np.asarray(info.table))
    assert bool(carry_env._in_table(q6, info)) and bool(carry_env._terminated(q6, info))
    assert not bool(carry_env._terminated(q, info))


def test_holding_pose_by_hand(carry_env):
    """The solved holding pose, put on the model by hand: each hand capsule's axis lies on
    its face's plane (0.15 m + the capsule's radius - 2 mm out from the box centre; the left
    hand on the left face), at the centre's height, centred front to back on the face; the
    pressing pose puts them 6 cm further in. A box out of the arms' reach is a clear error."""
    m, hold, ids = carry_env.mj_model, carry_env.hold, carry_env.ids
    d = mujoco.MjData(m)
    hands = carry_env._hands

    def ends(angles):
        q = np.array(carry_env.robot.default_pose)
        q[hold.joints] = angles
        d.qpos[:] = m.qpos0
        d.qpos[:7] = (0, 0, carry_env.spawn_height, 1, 0, 0, 0)
        d.qpos[ids.qpos_adr] = q
        mujoco.mj_kinematics(m, d)
        axes = [d.geom_xmat[g].reshape(3, 3)[:, 2] * m.geom_size[g, 1] for g in hands]
        return np.array([[d.geom_xpos[g] - a, d.geom_xpos[g] + a] for g, a in zip(hands, axes)])

    r = float(m.geom_size[hands[0], 0])
    centre = hold.box_offset + np.array([0.0, 0.0, carry_env.spawn_height])
    assert carry_env._hand_sign.tolist() == [1.0, -1.0]
    for angles, inset, tol in ((hold.angles, 0.002, 1e-3), (hold.press, 0.06, 3e-3)):
        e = ends(angles)
        for k, sign in enumerate((1.0, -1.0)):
            np.testing.assert_allclose(e[k, :, 1], sign * (0.15 + r - inset), atol=tol)
            np.testing.assert_allclose(e[k, :, 2], centre[2], atol=tol)
            assert abs(e[k, :, 0].mean() - centre[0]) < tol
    assert 0.25 <= hold.box_offset[0] <= 0.45 and hold.error < 1e-3
    lay = carry_env.config.layout
    args = (m, ids.qpos_adr, hold.joints, np.asarray(carry_env.robot.default_pose),
            ids.soft_lower, ids.soft_upper, carry_env.spawn_height, hands)
    with pytest.raises(ValueError, match="cannot hold a box"):
        holding.holding_pose(*args, carry_env._hand_sign, lay.box_half_size, 1.0, lay.hold_reach)
    with pytest.raises(ValueError, match="one left and one right hand"):
        holding.holding_pose(*args, np.ones(2), lay.box_half_size, 0.22, lay.hold_reach)
    with pytest.raises(ValueError, match="needs lo < hi"):
        holding.holding_pose(*args, carry_env._hand_sign, lay.box_half_size, 0.22, (0.4, 0.4))


def test_support_holds_the_pose_against_gravity_and_the_box(carry_env):
    """The support offsets times Kp are the joint torques that keep the holding pose at rest
    with stage 0's mean box (1.5 kg) in the hands, by inverse dynamics: mj_inverse at zero
    acceleration (constraints off) with the box's weight as forces at the hand shapes'
    centres (mj_applyFT), on the arms and the waist; no other joint gets any."""
    m = copy.deepcopy(carry_env.mj_model)
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONSTRAINT
    hold, robot, ids = carry_env.hold, carry_env.robot, carry_env.ids
    d = mujoco.MjData(m)
    q = np.array(robot.default_pose, np.float64)
    q[hold.joints] = hold.angles
    d.qpos[:3] = (0.0, 0.0, carry_env.spawn_height)
    d.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    d.qpos[ids.qpos_adr] = q
    mujoco.mj_forward(m, d)
    d.qacc[:] = 0.0
    mujoco.mj_inverse(m, d)
    external = np.zeros(m.nv)
    for g in carry_env._hands:
        mujoco.mj_applyFT(m, d, np.array([0.0, 0.0, -1.5 * 9.81 / 2]), np.zeros(3),
                          d.geom_xpos[g].copy(), int(m.geom_bodyid[g]), external)
    torque = (d.qfrc_inverse - external)[ids.qvel_adr]
    upper = (robot.group_mask("arms") + robot.group_mask("torso")) > 0
    kp = np.asarray(robot.array("kp"))
    np.testing.assert_allclose(hold.support[upper] * kp[upper], torque[upper], atol=2e-3)
    assert not np.any(hold.support[~upper])
    # the shoulders' pitch targets are raised by about 0.2 rad (the arms sagged that far)
    pitch = [robot.joint_names.index(f"{side}_shoulder_pitch_joint") for side in ("left", "right")]
    assert np.all((hold.support[pitch] < -0.15) & (hold.support[pitch] > -0.3))


def test_object_helpers():
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # yaw 90 degrees
    np.testing.assert_allclose(obj.in_frame(jnp.array([1.0, 2.0, 0.5]), jnp.array([1.0, 1.0, 0.0]),
                                            jnp.asarray(rot)), [1.0, 0.0, 0.5], atol=1e-6)
    np.testing.assert_allclose(obj.rot6(jnp.asarray(rot)), [0, 1, 0, -1, 0, 0])
    np.testing.assert_allclose(obj.fixture_mocap_pos(jnp.array([1.0, 2.0]), jnp.float32(0.8)),
                               [1.0, 2.0, 0.8 - obj.FIXTURE_DEPTH / 2])


def test_native_episodes_run_the_tasks_rules(tmp_path):
    """Two short native episodes of a near-zero policy on the stock G1 with the box and the
    tables: the box lies on its table as the MJX reset put it (no drop), and the robot, 1-2 m
    from it at the last stage, has not reached it."""
    from jaxloco.evaluation.native_episodes import evaluate_native_episodes

    task = get_task("g1_carry_box")
    env = task.make(dataclasses.replace(task.config(), episode_length_s=0.3))
    policy = near_zero_policy(env, tmp_path / "p.npz", "g1_carry_box")
    report, scene = evaluate_native_episodes(policy, env, 2, seed=2, record=2)
    overall = report["overall"]
    assert overall["episodes"] == 2 and overall["timeout_rate"] == 1.0
    assert overall["dropped_rate"] == 0.0 and overall["reached"]["grasp"] == 0.0
    a = env.box.qpos_adr
    for traj in report["qpos"]:   # the box still on a table top of the last stage (0.7-0.9 m)
        assert 0.8 - 1e-3 <= traj[-1][a + 2] <= 1.0 + 1e-3
    assert report["bin"] == "box kg" and len(report["per_bin"]) == 4
