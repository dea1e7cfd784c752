"""Domain randomisation drawn afresh at every episode reset, per env, inside the graph.

``sample`` draws one env's parameters from the config's ranges (a switched-off entry gives
its neutral value, so nothing varies); ``apply`` writes them into that env's copy of the MJX
model fields, which live in the env's state and are fed to MJX batched with the data.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class RandomizationConfig:
    """Ranges (lo, hi) of each randomised quantity; ``enabled`` switches each off."""

    friction: tuple[float, float] = (0.5, 1.25)
    """Foot sliding friction (legged_gym)."""
    friction_enabled: bool = True
    added_base_mass: tuple[float, float] = (-5.0, 5.0)
    """kg added to the pelvis."""
    added_base_mass_enabled: bool = True
    base_com: float = 0.05
    """Pelvis centre-of-mass shift U(-c, c) per axis, m."""
    base_com_enabled: bool = True
    link_mass_scale: tuple[float, float] = (0.9, 1.1)
    """Every other body's mass x U(lo, hi)."""
    link_mass_scale_enabled: bool = True
    kp_scale: tuple[float, float] = (0.9, 1.1)
    kd_scale: tuple[float, float] = (0.9, 1.1)
    gains_enabled: bool = True
    joint_friction_scale: tuple[float, float] = (0.5, 2.0)
    """Joint friction loss x U(lo, hi); nothing to scale unless physics.joint_frictionloss > 0."""
    joint_damping_scale: tuple[float, float] = (0.8, 1.2)
    armature_scale: tuple[float, float] = (1.0, 1.05)
    joint_dynamics_enabled: bool = True
    joint_offset: float = 0.05
    """Encoder offset U(-o, o) rad added to measured joint positions."""
    joint_offset_enabled: bool = True
    action_delay: int = 1
    """Actions delayed by U{0..N} control steps."""
    action_delay_enabled: bool = True
    push_interval_s: tuple[float, float] = (10.0, 15.0)
    push_velocity: tuple[float, float] = (0.5, 1.0)
    """Pushes set the base xy velocity to a random direction x U(lo, hi) m/s."""
    push_enabled: bool = True


@struct.dataclass
class Randomization:
    """One env's draws ([] or per-joint arrays)."""

    friction: jax.Array
    added_base_mass: jax.Array
    base_com: jax.Array        # [3]
    link_mass_scale: jax.Array  # [nbody]
    kp_scale: jax.Array        # [A]
    kd_scale: jax.Array        # [A]
    joint_friction_scale: jax.Array  # [A]
    joint_damping_scale: jax.Array   # [A]
    armature_scale: jax.Array        # [A]
    joint_offset: jax.Array    # [A]
    action_delay: jax.Array    # [] int32


def sample(cfg: RandomizationConfig, rng: jax.Array, num_bodies: int, num_joints: int
           ) -> Randomization:
    """One env's draws. Switched-off quantities take their neutral values."""
    keys = iter(jax.random.split(rng, 11))

    def u(rng_range, shape=(), on=True, neutral=1.0):
        key = next(keys)
        if not on:
            return jnp.full(shape, neutral, jnp.float32)
        return jax.random.uniform(key, shape, minval=rng_range[0], maxval=rng_range[1])

    return Randomization(
        friction=u(cfg.friction, on=cfg.friction_enabled),  # unused when off
        added_base_mass=u(cfg.added_base_mass, on=cfg.added_base_mass_enabled, neutral=0.0),
        base_com=u((-cfg.base_com, cfg.base_com), (3,), cfg.base_com_enabled, 0.0),
        link_mass_scale=u(cfg.link_mass_scale, (num_bodies,), cfg.link_mass_scale_enabled),
        kp_scale=u(cfg.kp_scale, (num_joints,), cfg.gains_enabled),
        kd_scale=u(cfg.kd_scale, (num_joints,), cfg.gains_enabled),
        joint_friction_scale=u(cfg.joint_friction_scale, (num_joints,), cfg.joint_dynamics_enabled),
        joint_damping_scale=u(cfg.joint_damping_scale, (num_joints,), cfg.joint_dynamics_enabled),
        armature_scale=u(cfg.armature_scale, (num_joints,), cfg.joint_dynamics_enabled),
        joint_offset=u((-cfg.joint_offset, cfg.joint_offset), (num_joints,),
                       cfg.joint_offset_enabled, 0.0),
        action_delay=(jax.random.randint(next(keys), (), 0, cfg.action_delay + 1)
                      if cfg.action_delay_enabled and cfg.action_delay > 0
                      else jnp.zeros((), jnp.int32)),
    )
