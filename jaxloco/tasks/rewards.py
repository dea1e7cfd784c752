"""Reward terms as small pure functions of explicit arrays, and the one aggregator.

Every function returns a per-env value of shape ``[...]`` (the leading batch shape of its
inputs) and is named quantity_kernel after Isaac Lab's ``velocity/mdp/rewards.py``.
Penalties are returned non-negative; the sign lives in the weight.

A task declares its reward table once, in its config: term name -> ``Term(fn, weight,
params, inputs)``. ``fn`` names a function of this module; its array arguments are read by
name from the quantities the task computes each step (``inputs`` renames an argument where
the quantity has another name, e.g. a joint group's mask), and ``params`` gives its other
arguments (a kernel width, a clamp). ``aggregate`` is the one place where weights and the
control period ``dt`` are applied:

    reward_t = sum_k weight_k * term_k(s_t) * dt

(Isaac Lab's convention, so the -200 termination penalty costs -200 * 0.02 = -4 per event.)
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import sys
from typing import Callable, ClassVar, Mapping

import jax.numpy as jnp


@dataclasses.dataclass(frozen=True)
class Term:
    """One row of a reward table: weight * fn(quantities..., **params) * dt per step.

    ``env.rewards.NAME=W`` on the command line sets the weight (0 turns the term off);
    ``env.rewards.NAME.params.P=V`` a parameter."""

    fn: str
    """Name of a reward function of ``jaxloco.tasks.rewards``."""
    weight: float = 0.0
    params: dict[str, float] = dataclasses.field(default_factory=dict)
    """Keyword arguments of ``fn`` that are numbers, not quantities."""
    inputs: dict[str, str] = dataclasses.field(default_factory=dict)
    """Argument of ``fn`` -> name of the task quantity passed for it, where they differ."""
    phases: tuple[int, ...] = ()
    """A multi-phase task's phases (indices) in which the term counts; () counts it in
    every phase. Outside them its value is 0 (``aggregate``)."""

    SHORTHAND: ClassVar[str] = "weight"

    def function(self) -> Callable[..., jnp.ndarray]:
        fn = getattr(sys.modules[__name__], self.fn, None)
        if (not inspect.isfunction(fn) or fn.__module__ != __name__ or self.fn.startswith("_")
                or self.fn in _NOT_TERMS):
            raise ValueError(f"{self.fn!r} is not a reward function of jaxloco.tasks.rewards")
        return fn

    def arguments(self) -> list[str]:
        """The quantities this term reads, under the task's names."""
        args = inspect.signature(self.function()).parameters
        return [self.inputs.get(a, a) for a in args if a not in self.params]


def check_table(table: Mapping[str, Term], quantities: set[str] | None = None,
                num_phases: int = 0) -> None:
    """Refuse a table with an unknown function, a parameter or input its function does not
    take, a non-finite weight, (given the task's quantity names) an input it lacks, or phases
    the task does not have (num_phases: 0 for a single-phase task)."""
    for name, term in table.items():
        where = f"env.rewards.{name}"
        bad = [p for p in term.phases if isinstance(p, bool) or not isinstance(p, int)
               or not 0 <= p < num_phases]
        if bad:
            raise ValueError(f"{where}.phases {tuple(term.phases)}: this task has "
                             + (f"phases 0..{num_phases - 1}" if num_phases else "no phases"))
        if (isinstance(term.weight, bool) or not isinstance(term.weight, (int, float))
                or not math.isfinite(term.weight)):
            raise ValueError(f"{where}.weight = {term.weight!r} is not a finite number")
        try:
            args = inspect.signature(term.function()).parameters
        except ValueError as err:
            raise ValueError(f"{where}.fn: {err}") from None
        for key in [*term.params, *term.inputs]:
            if key not in args:
                raise ValueError(f"{where}: {term.fn} has no argument {key!r} (it takes "
                                 f"{', '.join(args)})")
        for key, value in term.params.items():
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{where}.params.{key} = {value!r} is not a finite number")
        if quantities is not None and term.weight != 0.0:
            missing = [a for a in term.arguments() if a not in quantities]
            if missing:
                raise ValueError(f"{where}: {term.fn} reads {missing}, which this task does "
                                 f"not compute (it has {', '.join(sorted(quantities))})")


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


def dof_acc_l2(joint_acc: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """sum(qdd^2) over masked joints. [..., J]."""
    return jnp.sum(jnp.square(joint_acc) * mask, axis=-1)


def dof_torques_l2(torque: jnp.ndarray, mask: jnp.ndarray) -> jnp.ndarray:
    """sum(tau^2) over masked joints. [..., J]."""
    return jnp.sum(jnp.square(torque) * mask, axis=-1)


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


# ----------------------------------------------------------------- loco-manipulation terms
# Positions are world-frame [..., 3] (or [..., 2] for xy) arrays; a task gates each term to
# its phases with Term.phases.


def point_to_target_exp(point: jnp.ndarray, target: jnp.ndarray, std: float = 0.5
                        ) -> jnp.ndarray:
    """exp(-|point - target|^2 / std^2): a point (the base, the object) near its target."""
    return jnp.exp(-jnp.sum(jnp.square(point - target), axis=-1) / std**2)


def hands_to_grips_exp(hands_pos: jnp.ndarray, grips_pos: jnp.ndarray, std: float = 0.2
                       ) -> jnp.ndarray:
    """Mean over hands of exp(-|hand - its grip point|^2 / std^2). [..., H, 3] each."""
    return jnp.mean(jnp.exp(-jnp.sum(jnp.square(hands_pos - grips_pos), axis=-1) / std**2),
                    axis=-1)


def heading_to_target_cos(yaw: jnp.ndarray, base_xy: jnp.ndarray, target_xy: jnp.ndarray
                          ) -> jnp.ndarray:
    """cos of the angle between the base's heading and the direction to the target (1:
    facing it). Within 0.1 m of the target the direction is undefined and the term is 1."""
    delta = target_xy - base_xy
    dist = jnp.linalg.norm(delta, axis=-1)
    bearing = jnp.arctan2(delta[..., 1], delta[..., 0])
    return jnp.where(dist > 0.1, jnp.cos(bearing - yaw), 1.0)


def both_hands_contact(hands_contact: jnp.ndarray) -> jnp.ndarray:
    """1 while every hand touches the object. [..., H] bool."""
    return jnp.all(hands_contact, axis=-1).astype(jnp.float32)


def object_lift_clipped(object_height_gain: jnp.ndarray, lift_height: float = 0.1
                        ) -> jnp.ndarray:
    """clip(height the object gained since the episode began / lift_height, 0, 1). [...]."""
    return jnp.clip(object_height_gain / lift_height, 0.0, 1.0)


def object_speed_l2(object_lin_vel: jnp.ndarray) -> jnp.ndarray:
    """|v_object|^2: jerky handling. [..., 3]."""
    return jnp.sum(jnp.square(object_lin_vel), axis=-1)


def object_progress_clipped(object_lin_vel: jnp.ndarray, object_xy: jnp.ndarray,
                            target_xy: jnp.ndarray, max_speed: float = 1.0) -> jnp.ndarray:
    """The object's speed towards its target, clip(v_xy . (t - p) / |t - p|, -max, max), m/s
    (0 within 0.1 m of the target, where the direction is undefined). [..., 3], [..., 2]."""
    delta = target_xy - object_xy
    dist = jnp.linalg.norm(delta, axis=-1)
    toward = jnp.sum(object_lin_vel[..., :2] * delta, axis=-1) / jnp.maximum(dist, 1e-6)
    return jnp.where(dist > 0.1, jnp.clip(toward, -max_speed, max_speed), 0.0)


def yaw_alignment_cos(object_yaw: jnp.ndarray, target_yaw: jnp.ndarray) -> jnp.ndarray:
    """cos(object yaw - target yaw): 1 when the object faces the target heading. [...]."""
    return jnp.cos(object_yaw - target_yaw)


def object_acc_l2(object_lin_acc: jnp.ndarray) -> jnp.ndarray:
    """|a_object|^2: jerky pushing. [..., 3]."""
    return jnp.sum(jnp.square(object_lin_acc), axis=-1)


def nearest_hand_to_point_exp(hands_pos: jnp.ndarray, point: jnp.ndarray, std: float = 0.2
                              ) -> jnp.ndarray:
    """exp(-min over hands |hand - point|^2 / std^2): one hand (either) at a point such as a
    door's lever. [..., H, 3], [..., 3]."""
    d2 = jnp.sum(jnp.square(hands_pos - point[..., None, :]), axis=-1)
    return jnp.exp(-jnp.min(d2, axis=-1) / std**2)


def joint_opening_clipped(angle: jnp.ndarray, target: jnp.ndarray) -> jnp.ndarray:
    """clip(angle / target, 0, 1): how far a joint of the scene (a lever, a door's hinge) has
    turned towards the angle the task needs. [...]."""
    return jnp.clip(angle / target, 0.0, 1.0)


def task_success(success: jnp.ndarray) -> jnp.ndarray:
    """1 on the step the task succeeds (its completion bonus), else 0. [...]."""
    return success.astype(jnp.float32)


def object_dropped(dropped: jnp.ndarray) -> jnp.ndarray:
    """1 on the step the object is dropped, else 0. [...]."""
    return dropped.astype(jnp.float32)


_NOT_TERMS = {"aggregate", "check_table", "evaluate"}


def evaluate(table: Mapping[str, Term], quantities: Mapping[str, jnp.ndarray]
             ) -> dict[str, jnp.ndarray]:
    """Unweighted value of every term of non-zero weight, read from the task's quantities."""
    values = {}
    for name, term in table.items():
        if term.weight == 0.0:
            continue
        fn = term.function()
        args = inspect.signature(fn).parameters
        kwargs = {a: quantities[term.inputs.get(a, a)] for a in args if a not in term.params}
        values[name] = fn(**kwargs, **term.params)
    return values


def aggregate(table: Mapping[str, Term], values: Mapping[str, jnp.ndarray], dt: float,
              phase: jnp.ndarray | None = None) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
    """Total reward and the weighted per-term contributions (both already times dt), from
    ``evaluate``'s values. Terms whose weight is 0 are left out of both. phase: a multi-phase
    task's current phase ([...] int), which gates the terms that name their ``phases``."""
    def gate(term: Term) -> jnp.ndarray | float:
        if not term.phases:
            return 1.0
        if phase is None:
            raise ValueError(f"{term.fn} counts in phases {term.phases}, and no phase was given")
        return jnp.isin(phase, jnp.asarray(term.phases)).astype(jnp.float32)

    weighted = {k: values[k] * gate(term) * term.weight * dt for k, term in table.items()
                if term.weight != 0.0}
    total = sum(weighted.values()) if weighted else jnp.zeros(())
    return total, weighted
