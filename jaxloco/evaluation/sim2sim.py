"""Sim-to-sim: run an exported policy in native (CPU) MuJoCo with its robot's stock model.

No JAX anywhere in the loop: the stock Menagerie scene of the robot the policy file names (all
collision shapes active, its own timestep, solver and actuator ranges), an observation built
with numpy from ``MjData`` in the policy file's layout, the numpy-only runner, and the PD law
from the policy file at every physics step. Everything comes from the ``.npz``: robot, joint
order, gains, spawn height and terminations. The metrics match
``jaxloco.evaluation.evaluate`` so the two can be compared.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.report import summarize


def stock_scene(robot: str) -> Path:
    """The stock Menagerie scene (robot with meshes on a floor) of the named robot."""
    from jaxloco.robots import get_robot

    return get_robot(robot).scene_xml()


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


class NativeRobot:
    """One native MuJoCo robot (the one the policy file names) driven by a ``NumpyPolicy``
    at its control rate."""

    def __init__(self, policy: NumpyPolicy, model: mujoco.MjModel | None = None):
        self.policy = policy
        meta = policy.meta
        if model is None:
            model = mujoco.MjModel.from_xml_path(str(stock_scene(meta["robot"])))
        self.model = model
        self.data = mujoco.MjData(self.model)
        self.base = self.model.body(meta["base_body"]).id
        names = policy.joint_names
        self.qadr = np.array([self.model.joint(n).qposadr[0] for n in names])
        self.vadr = np.array([self.model.joint(n).dofadr[0] for n in names])
        self.act = np.array([self.model.actuator(n).id for n in names])
        ratio = meta["ctrl_dt"] / self.model.opt.timestep
        self.decimation = int(round(ratio))
        if abs(ratio - self.decimation) > 1e-6:
            raise ValueError(f"control period {meta['ctrl_dt']} is not a multiple of the "
                             f"model timestep {self.model.opt.timestep}")
        self.default = np.asarray(meta["default_pose"])
        self.last_action = np.zeros(len(names))

    def reset(self, base_height: float, yaw: float = 0.0) -> None:
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:3] = [0.0, 0.0, base_height]
        self.data.qpos[3:7] = [np.cos(yaw / 2), 0, 0, np.sin(yaw / 2)]
        self.data.qpos[self.qadr] = self.default
        mujoco.mj_forward(self.model, self.data)
        self.last_action[:] = 0.0

    def observation(self, command: np.ndarray) -> np.ndarray:
        """The policy observation, in ``policy.obs_layout`` order, from the native state."""
        d = self.data
        rot = _quat_to_mat(d.qpos[3:7])
        parts = {
            "base_lin_vel": rot.T @ d.qvel[0:3],
            "base_ang_vel": d.qvel[3:6].copy(),
            "projected_gravity": -rot[2, :],
            "command": np.asarray(command, float),
            "joint_pos": d.qpos[self.qadr] - self.default,
            "joint_vel": d.qvel[self.vadr].copy(),
            "last_action": self.last_action.copy(),
        }
        scan = self.policy.meta.get("height_scan")
        if scan is not None:  # the stock scene is flat: every point's ground is at z = 0
            size = dict(self.policy.obs_layout)["height_scan"]
            value = np.clip(d.qpos[2] - scan["offset"], -scan["clip"], scan["clip"])
            parts["height_scan"] = np.full(size, value)
        missing = [n for n, _ in self.policy.obs_layout if n not in parts]
        if missing:
            raise ValueError(f"native MuJoCo has no {missing} observation")
        return np.concatenate([parts[n] for n, _ in self.policy.obs_layout]).astype(np.float32)

    def step(self, command: np.ndarray) -> None:
        action = self.policy.act(self.observation(command))
        target = self.policy.joint_targets(action)
        for _ in range(self.decimation):
            q, qd = self.data.qpos[self.qadr], self.data.qvel[self.vadr]
            self.data.ctrl[self.act] = self.policy.pd_torque(target, q, qd)
            mujoco.mj_step(self.model, self.data)
        self.last_action = action

    def com_velocity(self) -> np.ndarray:
        """World velocity of the base body's centre of mass (what the rewards and the
        tracking errors read, as Isaac Lab's root_lin_vel_w): v + w x (com - origin)."""
        d = self.data
        w = _quat_to_mat(d.qpos[3:7]) @ d.qvel[3:6]
        return d.qvel[0:3] + np.cross(w, d.xipos[self.base] - d.xpos[self.base])


def evaluate_native(policy: NumpyPolicy, commands: np.ndarray, episodes_per_command: int = 1,
                    episode_s: float = 20.0, seed: int = 0, record: int = 0) -> dict:
    """Episodes of the command grid in native MuJoCo; same report layout as
    ``jaxloco.evaluation.evaluate`` (record: keep the qpos of the first episode of the first
    ``record`` commands). Spawn height and terminations are the policy file's."""
    sim = NativeRobot(policy)
    base_height = policy.meta["spawn_height"]
    min_base_height = policy.meta["termination"]["min_base_height"]
    max_tilt = policy.meta["termination"]["max_tilt"]
    rng = np.random.default_rng(seed)
    steps = int(round(episode_s / policy.meta["ctrl_dt"]))
    n = len(commands) * episodes_per_command
    acc = {k: np.zeros(n) for k in ("steps", "fell", "lin_err", "ang_err", "distance")}
    acc["terms"] = {}
    recorded = []
    for e, command in enumerate(np.repeat(commands, episodes_per_command, axis=0)):
        sim.reset(base_height, yaw=float(rng.uniform(-np.pi, np.pi)))
        keep = e % episodes_per_command == 0 and e // episodes_per_command < record
        traj = []
        for _ in range(steps):
            sim.step(command)
            if keep:
                traj.append(sim.data.qpos.copy())
            d = sim.data
            rot = _quat_to_mat(d.qpos[3:7])
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            c, s = np.cos(-yaw), np.sin(-yaw)
            v = sim.com_velocity()
            v_yaw = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
            acc["steps"][e] += 1
            acc["lin_err"][e] += np.linalg.norm(command[:2] - v_yaw)
            acc["ang_err"][e] += abs(command[2] - (rot @ d.qvel[3:6])[2])
            fallen = d.qpos[2] < min_base_height or -rot[2, 2] > -np.cos(max_tilt)
            if fallen or not np.all(np.isfinite(d.qpos)):
                acc["fell"][e] = 1.0
                break
        acc["distance"][e] = float(np.linalg.norm(sim.data.qpos[:2]))
        if keep:
            recorded.append(np.array(traj))
    report = summarize(acc, commands, episodes_per_command, policy.meta["ctrl_dt"])
    if record:
        report["qpos"] = recorded
    return report
