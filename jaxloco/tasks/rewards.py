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


def check_table(table: Mapping[str, Term], quantities: set[str] | None = None) -> None:
    """Refuse a table with an unknown function, a parameter or input its function does not
    take, a non-finite weight, or (given the task's quantity names) an input it lacks."""
    for name, term in table.items():
        where = f"env.rewards.{name}"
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


def aggregate(table: Mapping[str, Term], values: Mapping[str, jnp.ndarray], dt: float
              ) -> tuple[jnp.ndarray, dict[str, jnp.ndarray]]:
    """Total reward and the weighted per-term contributions (both already times dt), from
    ``evaluate``'s values. Terms whose weight is 0 are left out of both."""
    weighted = {k: values[k] * term.weight * dt for k, term in table.items()
                if term.weight != 0.0}
    total = sum(weighted.values()) if weighted else jnp.zeros(())
    return total, weighted
