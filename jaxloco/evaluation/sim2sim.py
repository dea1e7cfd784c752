"""Sim-to-sim: run an exported policy in native (CPU) MuJoCo with its robot's stock model.

No JAX anywhere in the loop: the stock Menagerie scene of the robot the policy file names (all
collision shapes active, its own timestep, solver and actuator ranges), an observation built
with numpy from ``MjData`` in the policy file's layout, the numpy-only runner, and the PD law
from the policy file at every physics step. Everything comes from the ``.npz``: robot, joint
order, gains, spawn height and terminations. On a terrain task the scene is the same
generated height field MJX trains on (``native_model``), episodes start on the tiles the MJX
evaluation would choose, and the height scan and the ground under the base are read off the
native scene with rays. The metrics match ``jaxloco.evaluation.evaluate`` so the two can be
compared.
"""

from __future__ import annotations

from pathlib import Path

import mujoco
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.report import summarize
from jaxloco.evaluation.tiles import (TileSelectionError, column_types, terrain_columns,
                                      tile_placement)
from jaxloco.sim.terrain import Terrain, scan_offsets

# Only the ground (group 0) is seen by the height rays: the stock models put their collision
# shapes in group 3 and their meshes in group 2.
_GROUND_GROUP = np.array([1, 0, 0, 0, 0, 0], np.uint8)
_CROSS = np.array([[0, 0], [0.25, 0], [-0.25, 0], [0, 0.25], [0, -0.25]])


def stock_scene(robot: str) -> Path:
    """The stock Menagerie scene (robot with meshes on a floor) of the named robot."""
    from jaxloco.robots import get_robot

    return get_robot(robot).scene_xml()


def native_model(robot: str, terrain: Terrain | None = None) -> mujoco.MjModel:
    """The robot's stock Menagerie scene, every collision shape active; on ``terrain``'s
    height field (the one MJX trains on) in place of the floor plane, if given."""
    spec = mujoco.MjSpec.from_file(str(stock_scene(robot)))
    if terrain is not None:
        for geom in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]:
            spec.delete(geom)
        data, size, pos = terrain.mujoco_hfield()
        spec.add_hfield(name="terrain", size=list(size), nrow=data.shape[0], ncol=data.shape[1],
                        userdata=np.asarray(data, np.float32).ravel().tolist())
        spec.worldbody.add_geom(name="terrain", type=mujoco.mjtGeom.mjGEOM_HFIELD,
                                hfieldname="terrain", pos=list(pos), rgba=[0.55, 0.6, 0.55, 1])
    return spec.compile()


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    m = np.zeros(9)
    mujoco.mju_quat2Mat(m, q)
    return m.reshape(3, 3)


class NativeRobot:
    """One native MuJoCo robot (the one the policy file names) driven by a ``NumpyPolicy``
    at its control rate."""

    def __init__(self, policy: NumpyPolicy, model: mujoco.MjModel | None = None):
        """model: the scene (default: the robot's stock one, ``native_model``); the ground
        under any point is found by a ray against its group-0 geoms (floor or height field)."""
        self.policy = policy
        meta = policy.meta
        self.model = model if model is not None else native_model(meta["robot"])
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
        scan = meta.get("height_scan")
        self.scan = (scan_offsets(tuple(scan["size"]), scan["resolution"])
                     if scan is not None else None)
        self._geomid = np.zeros(1, np.int32)

    def ground(self, xy: np.ndarray) -> np.ndarray:
        """Ground height under [N, 2] world points: a ray straight down onto the scene's
        ground geoms (the height field triangulated as MuJoCo collides with it)."""
        out = np.empty(len(xy))
        down = np.array([0.0, 0.0, -1.0])
        for i, (x, y) in enumerate(xy):
            dist = mujoco.mj_ray(self.model, self.data, np.array([x, y, 50.0]), down,
                                 _GROUND_GROUP, 1, -1, self._geomid)
            out[i] = 50.0 - dist if dist >= 0 else 0.0
        return out

    def reset(self, xy: np.ndarray | tuple[float, float] = (0.0, 0.0), yaw: float = 0.0) -> None:
        """The default pose at ``xy``, standing on the highest ground under its feet (as
        MJX spawns), at the policy file's spawn height."""
        mujoco.mj_resetData(self.model, self.data)
        mujoco.mj_kinematics(self.model, self.data)
        xy = np.asarray(xy, float)
        height = self.ground(xy + _CROSS).max() + self.policy.meta["spawn_height"]
        self.data.qpos[:3] = [xy[0], xy[1], height]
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
        if scan is not None:  # yaw-aligned grid around the base, read off the native scene
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            c, s = np.cos(yaw), np.sin(yaw)
            points = d.qpos[:2] + self.scan @ np.array([[c, s], [-s, c]])
            value = d.qpos[2] - self.ground(points) - scan["offset"]
            parts["height_scan"] = np.clip(value, -scan["clip"], scan["clip"])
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
                    episode_s: float = 20.0, seed: int = 0, record: int = 0,
                    terrain: Terrain | None = None, levels=None, terrain_types=None,
                    pos_xy: float = 0.5) -> dict:
    """Episodes of the command grid in native MuJoCo; same report layout as
    ``jaxloco.evaluation.evaluate`` (record: keep the qpos of the first episode of the first
    ``record`` commands). Spawn height and terminations are the policy file's.

    terrain: run on its height field (``native_model``), episode i on tile i mod (levels x
    columns) of the chosen ``levels`` and ``terrain_types`` as the MJX evaluation places
    them, starting within ``pos_xy`` of the tile's centre; the report adds success and
    distance per terrain type and level."""
    if terrain is None and (levels is not None or terrain_types is not None):
        raise TileSelectionError("terrain levels and types need a task with terrain; this one "
                                 "is flat")
    sim = NativeRobot(policy, native_model(policy.meta["robot"], terrain))
    min_base_height = policy.meta["termination"]["min_base_height"]
    max_tilt = policy.meta["termination"]["max_tilt"]
    rng = np.random.default_rng(seed)
    steps = int(round(episode_s / policy.meta["ctrl_dt"]))
    n = len(commands) * episodes_per_command
    starts, tiles = np.zeros((n, 2)), None
    if terrain is not None:
        cfg = terrain.config
        lv, co = tile_placement(n, cfg.num_levels, cfg.num_cols, levels,
                                terrain_columns(terrain, terrain_types))
        starts = terrain.origins[lv, co, :2] + rng.uniform(-pos_xy, pos_xy, (n, 2))
        tiles = {"level": lv, "type": column_types(terrain)[co]}
    acc = {k: np.zeros(n) for k in ("steps", "fell", "lin_err", "ang_err", "distance")}
    acc["terms"] = {}
    recorded = []
    for e, command in enumerate(np.repeat(commands, episodes_per_command, axis=0)):
        sim.reset(starts[e], yaw=float(rng.uniform(-np.pi, np.pi)))
        keep = e % episodes_per_command == 0 and e // episodes_per_command < record
        traj = []
        for _ in range(steps):
            sim.step(command)
            if keep:
                traj.append(sim.data.qpos.copy())
            d = sim.data
            if not np.all(np.isfinite(d.qpos)):
                acc["fell"][e] = 1.0
                break
            rot = _quat_to_mat(d.qpos[3:7])
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            c, s = np.cos(-yaw), np.sin(-yaw)
            v = sim.com_velocity()
            v_yaw = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
            acc["steps"][e] += 1
            acc["lin_err"][e] += np.linalg.norm(command[:2] - v_yaw)
            acc["ang_err"][e] += abs(command[2] - (rot @ d.qvel[3:6])[2])
            height = d.qpos[2] - sim.ground(d.qpos[None, :2])[0]
            if height < min_base_height or -rot[2, 2] > -np.cos(max_tilt):
                acc["fell"][e] = 1.0
                break
        acc["distance"][e] = float(np.linalg.norm(sim.data.qpos[:2] - starts[e]))
        if keep:
            recorded.append(np.array(traj))
    report = summarize(acc, commands, episodes_per_command, policy.meta["ctrl_dt"], tiles)
    if record:
        report["qpos"] = recorded
    return report
