"""Small rotation helpers on [w, x, y, z] quaternions (MuJoCo's convention)."""

from __future__ import annotations

import jax.numpy as jnp


def quat_to_mat(q: jnp.ndarray) -> jnp.ndarray:
    """[..., 4] unit quaternion -> [..., 3, 3] rotation matrix (body to world)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.stack([
        jnp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)], -1),
        jnp.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)], -1),
        jnp.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], -1),
    ], -2)


def yaw_of(q: jnp.ndarray) -> jnp.ndarray:
    """Heading angle (rotation about world z) of a [..., 4] quaternion."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return jnp.arctan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))


def rotate_z(v: jnp.ndarray, angle: jnp.ndarray) -> jnp.ndarray:
    """Rotate [..., 3] (or [..., 2]) vectors about z by ``angle``."""
    c, s = jnp.cos(angle), jnp.sin(angle)
    x, y = v[..., 0], v[..., 1]
    xy = jnp.stack([c * x - s * y, s * x + c * y], -1)
    return jnp.concatenate([xy, v[..., 2:]], -1)


def wrap_angle(a: jnp.ndarray) -> jnp.ndarray:
    """Wrap to [-pi, pi)."""
    return (a + jnp.pi) % (2 * jnp.pi) - jnp.pi


def yaw_quat(angle: jnp.ndarray) -> jnp.ndarray:
    """Quaternion [..., 4] of a rotation about z."""
    half = angle / 2
    zero = jnp.zeros_like(half)
    return jnp.stack([jnp.cos(half), zero, zero, jnp.sin(half)], -1)
