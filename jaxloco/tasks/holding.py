"""The arm pose that holds a box: joint angles that put a robot's two hand shapes flat on the
two side faces of a box in front of it, solved once per task by least squares on the task's
own MuJoCo model (``holding_pose``). A task that starts some episodes with the object already
in hand (the carry task's reverse curriculum) sets these angles and puts the box there.
``with_support`` adds the PD target offsets that hold that pose up against gravity and the
box's weight (the arms' and waist's gains alone let it sag until the box slides out).

The solve holds the base level at the robot's spawn height and every other joint at the
default pose. Each hand shape (a capsule along its local z, or a sphere) is to lie on its
face's plane (the left hand on the box's left face, by the sign of the hand's name), at the
box centre's height, centred on the face front to back; the box centre is at a fixed height
above the base, and its distance ahead is a variable of the fit, within a given range. The
angles are kept near the default pose by a small weight, within the soft joint limits.
"""

from __future__ import annotations

import dataclasses

import mujoco
import numpy as np
from scipy.optimize import least_squares

from jaxloco.sim.robot import support_spheres

_PULL = 0.005
"""Weight of (angle - default) in the residuals, m per rad: picks one pose among many."""
_MAX_ERROR = 0.003
"""Largest residual (m) of a pose that counts as holding the box."""


@dataclasses.dataclass(frozen=True)
class Hold:
    """A solved holding pose (numpy, fixed for the task)."""

    joints: np.ndarray
    """[K] indices of the posed joints in the robot's joint order."""
    angles: np.ndarray
    """[K] their angles with the hands on the faces, rad."""
    press: np.ndarray
    """[K] their angles with the faces ``press`` m further in: a PD target there squeezes."""
    box_offset: np.ndarray
    """[3] the box centre in the base frame (base level at its spawn height), m."""
    error: float
    """Largest residual of the solve (both poses), m."""
    support: np.ndarray | None = None
    """[J] PD target offsets of every joint, rad, that hold the pose against gravity and the
    box's weight (``with_support``); None: none."""

    def action(self, default_pose: np.ndarray, action_scale: float,
               num_joints: int) -> np.ndarray:
        """[J] the policy action whose PD targets are the pressing pose (other joints at
        their defaults), raised by the support offsets: what a policy that holds the box
        still would output."""
        a = np.zeros(num_joints, np.float32)
        a[self.joints] = (self.press - default_pose[self.joints]) / action_scale
        if self.support is not None:
            a += self.support / action_scale
        return a


_SHAPES = (int(mujoco.mjtGeom.mjGEOM_CAPSULE), int(mujoco.mjtGeom.mjGEOM_SPHERE))


def _hand_ends(model: mujoco.MjModel, data: mujoco.MjData, geom: int) -> np.ndarray:
    """[E, 3] the end points of a capsule's axis, or a sphere's centre, in the world (its
    ``support_spheres``)."""
    local, _ = support_spheres(int(model.geom_type[geom]), model.geom_size[geom])
    return data.geom_xpos[geom] + local @ data.geom_xmat[geom].reshape(3, 3).T


def holding_pose(model: mujoco.MjModel, qpos_adr: np.ndarray, joints: np.ndarray,
                 default_pose: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                 base_height: float, hands: np.ndarray, hand_sign: np.ndarray,
                 half_size: tuple[float, float, float], height: float,
                 reach: tuple[float, float], press: float = 0.06,
                 touch: float = 0.002) -> Hold:
    """Solve the holding pose of ``joints`` (indices into the robot's joint order, whose
    qpos addresses are ``qpos_adr``) for a box of ``half_size`` whose centre is ``height``
    above the base and ``reach`` (lo, hi) ahead of it. ``hands``: the hand geoms, with
    ``hand_sign`` +1 for a left hand. The hands sink ``touch`` m into the faces (in contact);
    ``press`` is how far in the faces are for ``Hold.press``. A ValueError if the arms cannot
    reach the box to within 3 mm."""
    if sorted(np.asarray(hand_sign).tolist()) != [-1.0, 1.0]:
        raise ValueError(f"holding a box needs one left and one right hand shape, not signs "
                         f"{list(hand_sign)} (a hand's side is read from 'left' in its name)")
    for g in hands:
        if int(model.geom_type[g]) not in _SHAPES:
            raise ValueError(f"hand shape {model.geom(g).name}: holding needs a capsule or a "
                             "sphere")
    if not reach[0] < reach[1]:
        raise ValueError(f"hold reach {tuple(reach)}: needs lo < hi")
    data = mujoco.MjData(model)
    joints = np.asarray(joints)
    radius = model.geom_size[hands, 0]

    def place(angles: np.ndarray) -> None:
        _place(model, data, qpos_adr, default_pose, base_height, joints, angles)

    def residuals(x: np.ndarray, inset: float, ahead: float | None) -> np.ndarray:
        angles, x_box = (x[:-1], x[-1]) if ahead is None else (x, ahead)
        place(angles)
        out = []
        for geom, sign, r in zip(hands, hand_sign, radius):
            ends = _hand_ends(model, data, geom)
            face = sign * (half_size[1] + r - inset)
            out += [*(ends[:, 1] - face), *(ends[:, 2] - base_height - height),
                    ends[:, 0].mean() - x_box]
        out += list(_PULL * (angles - default_pose[joints]))
        return np.asarray(out)

    lo, hi = lower[joints], upper[joints]
    start = np.clip(default_pose[joints], lo, hi)
    x0 = np.append(start, np.mean(reach))
    tight = dict(xtol=1e-12, ftol=1e-12, gtol=1e-12, diff_step=1e-6, max_nfev=5000)
    sol = least_squares(residuals, x0, bounds=(np.append(lo, reach[0]), np.append(hi, reach[1])),
                        args=(touch, None), **tight)
    angles, ahead = sol.x[:-1], float(sol.x[-1])
    n = len(joints)
    error = float(np.abs(residuals(sol.x, touch, None)[:-n]).max())
    pressed = least_squares(residuals, angles, bounds=(lo, hi), args=(press, ahead), **tight).x
    error_pressed = float(np.abs(residuals(pressed, press, ahead)[:-n]).max())
    if max(error, error_pressed) > _MAX_ERROR:
        raise ValueError(f"the hands cannot hold a box of half size {tuple(half_size)} "
                         f"{height} m above the base, pressed {press} m in (closest: "
                         f"{max(error, error_pressed) * 1000:.1f} mm off)")
    return Hold(joints=joints, angles=angles.astype(np.float32),
                press=pressed.astype(np.float32),
                box_offset=np.array([ahead, 0.0, height], np.float32),
                error=max(error, error_pressed))


def _place(model: mujoco.MjModel, data: mujoco.MjData, qpos_adr: np.ndarray,
           default_pose: np.ndarray, base_height: float, joints: np.ndarray,
           angles: np.ndarray) -> None:
    """The robot at the solve's stance: base level at ``base_height``, ``joints`` at
    ``angles``, the rest at the default pose; kinematics only."""
    q = np.array(default_pose, np.float64)
    q[joints] = angles
    data.qpos[:] = model.qpos0
    data.qpos[0:3] = (0.0, 0.0, base_height)
    data.qpos[3:7] = (1.0, 0.0, 0.0, 0.0)
    data.qpos[qpos_adr] = q
    mujoco.mj_kinematics(model, data)


def with_support(hold: Hold, model: mujoco.MjModel, qpos_adr: np.ndarray,
                 dof_adr: np.ndarray, default_pose: np.ndarray, base_height: float,
                 hands: np.ndarray, joints: np.ndarray, kp: np.ndarray,
                 box_mass: float) -> Hold:
    """``hold`` with the PD target offsets (torque / Kp) of ``joints`` (e.g. the arms and the
    waist) that balance, at the holding pose and at rest, gravity on the robot and a box of
    ``box_mass`` kg whose weight the ``hands`` share equally at their shapes' centres:
    tau = qfrc_bias + sum_h J_h^T (0, 0, m g / n_hands). The other joints get none."""
    data = mujoco.MjData(model)
    _place(model, data, qpos_adr, default_pose, base_height, hold.joints, hold.angles)
    data.qvel[:] = 0.0
    mujoco.mj_forward(model, data)
    tau = data.qfrc_bias.copy()
    weight = np.array([0.0, 0.0, box_mass * -model.opt.gravity[2] / len(hands)])
    jac = np.zeros((3, model.nv))
    for g in hands:
        mujoco.mj_jac(model, data, jac, None, data.geom_xpos[g], int(model.geom_bodyid[g]))
        tau += jac.T @ weight
    joints = np.asarray(joints)
    support = np.zeros(len(default_pose), np.float32)
    support[joints] = tau[np.asarray(dof_adr)[joints]] / np.asarray(kp)[joints]
    return dataclasses.replace(hold, support=support)
