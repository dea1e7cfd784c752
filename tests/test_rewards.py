"""Every reward term against numbers worked out by hand (arithmetic in the comments)."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.tasks import rewards as R


def close(a, b, tol=1e-6):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=tol, atol=tol)


def test_track_lin_vel_xy_exp():
    # cmd (1.0, 0.0), v (0.6, 0.3): err = 0.4^2 + 0.3^2 = 0.25; exp(-0.25 / 0.25) = e^-1
    close(R.track_lin_vel_xy_exp(jnp.array([1.0, 0.0]), jnp.array([0.6, 0.3]), 0.5), math.exp(-1))
    # perfect tracking gives exactly 1
    close(R.track_lin_vel_xy_exp(jnp.array([0.5, 0.2]), jnp.array([0.5, 0.2])), 1.0)
    # batch of 2 with std 1: errs 1 and 4 -> e^-1, e^-4
    out = R.track_lin_vel_xy_exp(jnp.array([[1.0, 0], [0, 0]]), jnp.array([[0.0, 0], [2.0, 0]]),
                                 1.0)
    close(out, [math.exp(-1), math.exp(-4)])


def test_track_ang_vel_z_exp():
    # cmd 0.5, w 0.0: (0.5)^2 / 0.25 = 1 -> e^-1
    close(R.track_ang_vel_z_exp(jnp.array(0.5), jnp.array(0.0), 0.5), math.exp(-1))


def test_ang_vel_xy_l2_ignores_yaw_rate():
    # 0.3^2 + 0.4^2 = 0.25; the z component 9 is not counted
    close(R.ang_vel_xy_l2(jnp.array([0.3, -0.4, 9.0])), 0.25)


def test_lin_vel_z_l2():
    close(R.lin_vel_z_l2(jnp.array([5.0, 5.0, -0.5])), 0.25)


def test_dof_acc_and_torques_l2():
    close(R.dof_acc_l2(jnp.array([10.0, -20.0, 0.0]), jnp.ones(3)), 500.0)   # 100 + 400
    close(R.dof_acc_l2(jnp.array([10.0, -20.0, 0.0]), jnp.array([1.0, 0, 1])), 100.0)
    close(R.dof_torques_l2(jnp.array([3.0, 4.0]), jnp.ones(2)), 25.0)
    close(R.dof_torques_l2(jnp.array([3.0, 4.0]), jnp.array([0.0, 1.0])), 16.0)


def test_action_rate_l2():
    # (1 - 0.5)^2 + (-1 - 1)^2 = 0.25 + 4
    close(R.action_rate_l2(jnp.array([1.0, -1.0]), jnp.array([0.5, 1.0])), 4.25)


@pytest.mark.parametrize("contact, expected, why", [
    # left down for 0.3 s, right in the air for 0.2 s: single stance, min(0.3, 0.2) = 0.2
    ((True, False), 0.2, "single stance: min of the current mode times"),
    # both down: double stance gives nothing
    ((True, True), 0.0, "double stance"),
    # both in the air (flight): nothing
    ((False, False), 0.0, "flight"),
])
def test_feet_air_time_positive_biped_gating(contact, expected, why):
    air = jnp.array([0.0, 0.2]) if contact == (True, False) else jnp.array([0.5, 0.5])
    stance = jnp.array([0.3, 0.0]) if contact == (True, False) else jnp.array([0.5, 0.5])
    if contact == (False, False):
        stance = jnp.zeros(2)
    if contact == (True, True):
        air = jnp.zeros(2)
    out = R.feet_air_time_positive_biped(air, stance, jnp.array(contact), jnp.array([1.0, 0.0]))
    close(out, expected)


def test_feet_air_time_clamp_and_command_gate():
    air, stance = jnp.array([0.0, 0.9]), jnp.array([0.7, 0.0])
    contact = jnp.array([True, False])
    # min(0.7, 0.9) = 0.7, clamped to the 0.4 s threshold
    close(R.feet_air_time_positive_biped(air, stance, contact, jnp.array([0.5, 0.0])), 0.4)
    # |cmd| = 0.1 is not > 0.1: gated off (standing command)
    close(R.feet_air_time_positive_biped(air, stance, contact, jnp.array([0.06, 0.08])), 0.0)
    # |cmd| = 0.13 > 0.1 passes
    close(R.feet_air_time_positive_biped(air, stance, contact, jnp.array([0.05, 0.12])), 0.4)


def test_feet_slide_counts_only_feet_in_contact():
    vel = jnp.array([[3.0, 4.0], [1.0, 0.0]])  # |v| = 5 and 1
    close(R.feet_slide(vel, jnp.array([True, False])), 5.0)
    close(R.feet_slide(vel, jnp.array([True, True])), 6.0)
    close(R.feet_slide(vel, jnp.array([False, False])), 0.0)


def test_flat_orientation_l2():
    # upright: gravity (0, 0, -1) in the base frame -> 0; tilted 30 deg about x:
    # g_b = (0, sin 30, -cos 30) -> 0.25
    close(R.flat_orientation_l2(jnp.array([0.0, 0.0, -1.0])), 0.0)
    close(R.flat_orientation_l2(jnp.array([0.0, 0.5, -math.sqrt(3) / 2])), 0.25)


def test_dof_pos_limits_masked():
    q = jnp.array([-1.0, 0.6, 0.0, 5.0])
    lo, hi = jnp.full(4, -0.8), jnp.full(4, 0.5)
    mask = jnp.array([1.0, 1.0, 1.0, 0.0])
    # 0.2 below + 0.1 above + 0 inside; the out-of-range 4th joint is masked out
    close(R.dof_pos_limits(q, lo, hi, mask), 0.3)


def test_joint_deviation_l1_masked():
    q, q0 = jnp.array([0.1, -0.2, 3.0]), jnp.array([0.0, 0.1, 0.0])
    close(R.joint_deviation_l1(q, q0, jnp.array([1.0, 1.0, 0.0])), 0.4)  # 0.1 + 0.3


def test_termination_penalty():
    close(R.termination_penalty(jnp.array([True, False])), [1.0, 0.0])


def test_aggregate_applies_weights_and_dt_once():
    table = {"a": R.Term("ang_vel_xy_l2", 1.0), "b": R.Term("termination_penalty", -200.0),
             "off": R.Term("feet_slide", 0.0)}
    values = {"a": jnp.array(2.0), "b": jnp.array(0.5)}
    total, weighted = R.aggregate(table, values, dt=0.02)
    # a: 2 * 1 * 0.02 = 0.04; b: 0.5 * -200 * 0.02 = -2; off is dropped
    close(weighted["a"], 0.04)
    close(weighted["b"], -2.0)
    assert "off" not in weighted
    close(total, -1.96)
    # the termination penalty costs -200 * 0.02 = -4 per event (Isaac Lab's convention)
    total, _ = R.aggregate({"t": R.Term("termination_penalty", -200.0)},
                           {"t": jnp.array(1.0)}, 0.02)
    close(total, -4.0)


def test_table_reads_quantities_by_name_with_params_and_renames():
    table = {
        # exp(-|(1, 0) - (0.6, 0.3)|^2 / 0.5^2) = exp(-0.25 / 0.25) = e^-1
        "track": R.Term("track_lin_vel_xy_exp", 1.0, {"std": 0.5}),
        # |q - q0| over the masked joints: |0.3 - 0.1| = 0.2 (joint 1 is masked out)
        "arms": R.Term("joint_deviation_l1", -0.2, inputs={"mask": "mask/arms"}),
        "off": R.Term("feet_slide", 0.0),  # weight 0: never evaluated (its inputs are absent)
    }
    quantities = {"command_xy": jnp.array([1.0, 0.0]), "lin_vel_xy": jnp.array([0.6, 0.3]),
                  "joint_pos": jnp.array([0.3, 5.0]), "default_pos": jnp.array([0.1, 0.0]),
                  "mask/arms": jnp.array([1.0, 0.0])}
    values = R.evaluate(table, quantities)
    assert set(values) == {"track", "arms"}
    close(values["track"], math.exp(-1))
    close(values["arms"], 0.2)
    total, _ = R.aggregate(table, values, 0.02)
    close(total, 0.02 * (math.exp(-1) - 0.2 * 0.2))


def test_check_table_names_what_is_wrong():
    R.check_table({"a": R.Term("feet_slide", -0.25)}, {"foot_vel_xy", "in_contact"})
    with pytest.raises(ValueError, match="env.rewards.a.fn: 'aggregate' is not a reward"):
        R.check_table({"a": R.Term("aggregate", 1.0)})
    with pytest.raises(ValueError, match="env.rewards.a: feet_slide has no argument 'std'"):
        R.check_table({"a": R.Term("feet_slide", 1.0, {"std": 1.0})})
    with pytest.raises(ValueError, match="reads \\['in_contact'\\]"):
        R.check_table({"a": R.Term("feet_slide", -0.25)}, {"foot_vel_xy"})
    with pytest.raises(ValueError, match="env.rewards.a.weight = inf"):
        R.check_table({"a": R.Term("feet_slide", float("inf"))})
