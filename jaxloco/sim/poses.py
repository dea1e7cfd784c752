"""World poses of a few chosen bodies, their sites and geoms, from qpos alone.

A velocity task's auto-reset observes the feet of a new pose (the critic's foot heights and
contacts) and nothing else of its kinematics. ``mjx.kinematics`` computes every body, and
in an auto-reset block it was most of what XLA compiled: on the 2-core CPU, an h1_flat
block of 128 envs compiled in 8.5 s with it and in 2.1 s with no placement at all (an
experiment, not a shipped variant; ``bench/compile_time.py`` times the shipped ones).
``Poses`` walks only the chosen bodies' ancestors, with MuJoCo's own rules
(``mj_kinematics``):

- a body with a free joint is at (qpos[0:3], qpos[3:7]);
- otherwise it is at its parent's pose times (body_pos, body_quat), and then each of its
  joints moves it: a slide joint by (q - q0) along the joint axis, a hinge joint by the
  rotation of (q - q0) about the axis through the joint's anchor;
- a site or geom is at its body's pose times its own (pos, quat).

Ball joints and mocap bodies are not supported (no jaxloco robot has them in a chain it
reads); they are refused when the walker is built.
"""

from __future__ import annotations

from typing import Iterable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from jaxloco import math as jmath


def _quat_mul(a: jax.Array, b: jax.Array) -> jax.Array:
    """Hamilton product of [w, x, y, z] quaternions."""
    aw, ax, ay, az = a[0], a[1], a[2], a[3]
    bw, bx, by, bz = b[0], b[1], b[2], b[3]
    return jnp.stack([aw * bw - ax * bx - ay * by - az * bz,
                      aw * bx + ax * bw + ay * bz - az * by,
                      aw * by - ax * bz + ay * bw + az * bx,
                      aw * bz + ax * by - ay * bx + az * bw])


class Poses:
    """``poses(qpos) -> (xpos {body: [3]}, xquat {body: [4]})`` of ``bodies`` and every
    body between them and the world; ``site_pos`` and ``geom_pose`` place what is fixed
    to them."""

    def __init__(self, model: mujoco.MjModel, bodies: Iterable[int]):
        self.model = model
        needed: set[int] = set()
        for b in bodies:
            b = int(b)
            while b > 0 and b not in needed:
                needed.add(b)
                b = int(model.body_parentid[b])
        self.bodies = tuple(sorted(needed))  # a parent's id is below its children's
        for b in self.bodies:
            if model.body_mocapid[b] >= 0:
                raise ValueError(f"body {model.body(b).name!r} is a mocap body")
            for j in range(model.body_jntadr[b], model.body_jntadr[b] + model.body_jntnum[b]):
                if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_BALL:
                    raise ValueError(f"joint {model.joint(j).name!r} is a ball joint")
        self._qpos0 = np.asarray(model.qpos0, np.float32)

    def __call__(self, qpos: jax.Array) -> tuple[dict[int, jax.Array], dict[int, jax.Array]]:
        m = self.model
        xpos = {0: jnp.zeros(3)}
        xquat = {0: jnp.array([1.0, 0.0, 0.0, 0.0])}
        for b in self.bodies:
            parent = int(m.body_parentid[b])
            joints = range(m.body_jntadr[b], m.body_jntadr[b] + m.body_jntnum[b])
            if len(joints) == 1 and m.jnt_type[joints[0]] == mujoco.mjtJoint.mjJNT_FREE:
                adr = int(m.jnt_qposadr[joints[0]])
                xpos[b] = qpos[adr:adr + 3]
                xquat[b] = qpos[adr + 3:adr + 7] / jnp.linalg.norm(qpos[adr + 3:adr + 7])
                continue
            rot = jmath.quat_to_mat(xquat[parent])
            pos = xpos[parent] + rot @ m.body_pos[b].astype(np.float32)
            quat = _quat_mul(xquat[parent], jnp.asarray(m.body_quat[b], jnp.float32))
            for j in joints:
                adr, kind = int(m.jnt_qposadr[j]), m.jnt_type[j]
                axis = m.jnt_axis[j].astype(np.float32)
                q = qpos[adr] - self._qpos0[adr]  # a distance (slide) or an angle (hinge)
                if kind == mujoco.mjtJoint.mjJNT_SLIDE:
                    pos = pos + jmath.quat_to_mat(quat) @ axis * q
                elif kind == mujoco.mjtJoint.mjJNT_HINGE:
                    anchor = pos + jmath.quat_to_mat(quat) @ m.jnt_pos[j].astype(np.float32)
                    half = q / 2
                    local = jnp.concatenate([jnp.cos(half)[None], jnp.sin(half) * axis])
                    quat = _quat_mul(quat, local)
                    pos = anchor - jmath.quat_to_mat(quat) @ m.jnt_pos[j].astype(np.float32)
                else:
                    raise ValueError(f"joint {m.joint(j).name!r}: a free joint below the root")
            xpos[b], xquat[b] = pos, quat / jnp.linalg.norm(quat)
        return xpos, xquat

    def site_pos(self, poses, sites: np.ndarray) -> jax.Array:
        """[S, 3] world positions of ``sites`` (their bodies must be among ``bodies``)."""
        xpos, xquat = poses
        m = self.model
        return jnp.stack([xpos[int(m.site_bodyid[s])] + jmath.quat_to_mat(
            xquat[int(m.site_bodyid[s])]) @ m.site_pos[s].astype(np.float32) for s in sites])

    def geom_pose(self, poses, geoms: np.ndarray) -> tuple[jax.Array, jax.Array]:
        """([G, 3] positions, [G, 3, 3] rotations) of ``geoms`` in the world."""
        xpos, xquat = poses
        m = self.model
        if len(geoms) == 0:
            return jnp.zeros((0, 3)), jnp.zeros((0, 3, 3))
        pos, mat = [], []
        for g in geoms:
            b = int(m.geom_bodyid[g])
            rot = jmath.quat_to_mat(xquat[b])
            pos.append(xpos[b] + rot @ m.geom_pos[g].astype(np.float32))
            mat.append(rot @ jmath.quat_to_mat(jnp.asarray(m.geom_quat[g], jnp.float32)))
        return jnp.stack(pos), jnp.stack(mat)
