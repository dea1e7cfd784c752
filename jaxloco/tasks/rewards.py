"""Reward terms of the velocity-tracking task, as small pure functions of explicit arrays.

Every function returns a per-env value of shape ``[...]`` (the leading batch shape of its
inputs) and is named quantity_kernel after Isaac Lab's ``velocity/mdp/rewards.py``.
Penalties are returned non-negative; the sign lives in the weight. ``aggregate`` is the one
place where weights and the control period ``dt`` are applied:

    reward_t = sum_k weight_k * term_k(s_t) * dt

(Isaac Lab's convention, so the -200 termination penalty costs -200 * 0.02 = -4 per event.)
"""

from __future__ import annotations

from typing import Mapping

import jax.numpy as jnp


def track_lin_vel_xy_exp(command_xy: jnp.ndarray, lin_vel_xy: jnp.ndarray,
                         std: float = 0.5) -> jnp.ndarray:
    """exp(-|cmd_xy - v_xy|^2 / std^2); v in the yaw-aligned base frame. Shapes [..., 2]."""
    error = jnp.sum(jnp.square(command_xy - lin_vel_xy), axis=-1)
    return jnp.exp(-error / std**2)


def track_ang_vel_z_exp(command_wz: jnp.ndarray, ang_vel_z: jnp.ndarray,
                        std: float = 0.5) -> jnp.ndarray:
    """exp(-(cmd_wz - w_z)^2 / std^2); w_z the world-frame yaw rate. Shapes [...]."""
    return jnp.exp(-jnp.square(command_wz - ang_vel_z) / std**2)


def ang_vel_xy_l2(ang_vel: jnp.ndarray) -> jnp.ndarray:
    """sum(w_x^2 + w_y^2) of the base angular velocity in the base frame. [..., 3]."""
    return jnp.sum(jnp.square(ang_vel[..., :2]), axis=-1)


def lin_vel_z_l2(lin_vel: jnp.ndarray) -> jnp.ndarray:
    """v_z^2 of the base linear velocity in the base frame. [..., 3]."""
    return jnp.square(lin_vel[..., 2])


def dof_acc_l2(joint_acc: jnp.ndarray) -> jnp.ndarray:
    """sum(qdd^2) over joints. [..., J]."""
    return jnp.sum(jnp.square(joint_acc), axis=-1)


def dof_torques_l2(torque: jnp.ndarray) -> jnp.ndarray:
    """sum(tau^2) over joints. [..., J]."""
    return jnp.sum(jnp.square(torque), axis=-1)


def action_rate_l2(action: jnp.ndarray, last_action: jnp.ndarray) -> jnp.ndarray:
    """sum((a_t - a_{t-1})^2). [..., A]."""
    return jnp.sum(jnp.square(action - last_action), axis=-1)


def feet_air_time_positive_biped(air_time: jnp.ndarray, contact_time: jnp.ndarray,
                                 in_contact: jnp.ndarray, command_xy: jnp.ndarray,
                                 threshold: float = 0.4) -> jnp.ndarray:
    """Reward long single-stance phases of a biped. Feet arrays [..., 2], command [..., 2].

    Each foot's time in its current mode (contact time if in contact, else air time); only
    in single stance (exactly one foot down) the minimum over both feet counts, clamped at
    ``threshold`` seconds, and only when the command asks to move (|cmd_xy| > 0.1).
    """
    in_mode = jnp.where(in_contact, contact_time, air_time)
    single_stance = jnp.sum(in_contact.astype(jnp.int32), axis=-1) == 1
    value = jnp.min(jnp.where(single_stance[..., None], in_mode, 0.0), axis=-1)
    value = jnp.minimum(value, threshold)
    moving = jnp.linalg.norm(command_xy, axis=-1) > 0.1
    return value * moving


def feet_slide(foot_vel_xy: jnp.ndarray, in_contact: jnp.ndarray) -> jnp.ndarray:
    """sum over feet of |v_xy| while the foot is in contact. [..., F, 2], [..., F]."""
    return jnp.sum(jnp.linalg.norm(foot_vel_xy, axis=-1) * in_contact, axis=-1)


def flat_orientation_l2(projected_gravity: jnp.ndarray) -> jnp.ndarray:
    """g_x^2 + g_y^2 of the gravity direction in the base frame. [..., 3]."""
    return jnp.sum(jnp.square(projected_gravity[..., :2]), axis=-1)


def dof_pos_limits(joint_pos: jnp.ndarray, lower: jnp.ndarray, upper: jnp.ndarray,
                   mask: jnp.ndarray) -> jnp.ndarray:
    """Sum over masked joints of how far q lies outside [lower, upper]. [..., J]."""
    below = jnp.maximum(lower - joint_pos, 0.0)
    above = jnp.maximum(joint_pos - upper, 0.0)
    return jnp.sum((below + above) * mask, axis=-1)


def joint_deviation_l1(joint_pos: jnp.ndarray, default_pos: jnp.ndarray,
                       mask: jnp.ndarray) -> jnp.ndarray:
    """sum over masked joints of |q - q_default|. [..., J]."""
    return jnp.sum(jnp.abs(joint_pos - default_pos) * mask, axis=-1)


def termination_penalty(terminated: jnp.ndarray) -> jnp.ndarray:
    """1 on a termination that is not a time-out, else 0. [...]."""
    return terminated.astype(jnp.float32)


def aggregate(terms: Mapping[str, jnp.ndarray], weights: Mapping[str, float],
              dt: float) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
    """Total reward and the weighted per-term contributions (both already times dt).

    Terms whose weight is 0 are left out of the total and of the returned contributions.
    """
    missing = set(weights) - set(terms)
    if missing:
        raise KeyError(f"weights name reward terms that were not computed: {sorted(missing)}")
    weighted = {k: terms[k] * w * dt for k, w in weights.items() if w != 0.0}
    total = sum(weighted.values()) if weighted else jnp.zeros(())
    return total, weighted
