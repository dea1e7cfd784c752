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
from typing import Callable

import mujoco
import numpy as np

from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.report import summarize
from jaxloco.evaluation.tiles import (TileSelectionError, column_types, terrain_columns,
                                      tile_placement)
from jaxloco.sim import terrain as T
from jaxloco.sim.terrain import Terrain, scan_offsets

# Only the ground (group 0) is seen by the height rays: the stock models put their collision
# shapes in group 3 and their meshes in group 2.
_GROUND_GROUP = np.array([1, 0, 0, 0, 0, 0], np.uint8)
_BOX_GEOM = "terrain_box"  # the name prefix of native_model's terrain boxes
_CROSS = np.array([[0, 0], [0.25, 0], [-0.25, 0], [0, 0.25], [0, -0.25]])


def stock_scene(robot: str) -> Path:
    """The stock Menagerie scene (robot with meshes on a floor) of the named robot."""
    from jaxloco.robots import get_robot

    return get_robot(robot).scene_xml()


def stock_spec(robot: str) -> mujoco.MjSpec:
    """The stock scene as a spec, its actuators made torque motors (ctrl in N m, the policy
    file's PD law drives them; a stock position servo gets its joint's force range)."""
    from jaxloco.robots import get_robot
    from jaxloco.sim.robot import torque_motors

    spec = mujoco.MjSpec.from_file(str(stock_scene(robot)))
    torque_motors(spec, get_robot(robot).joint_names)
    return spec


def native_model(robot: str, terrain: Terrain | None = None,
                 spec: mujoco.MjSpec | None = None, box_tiles=None) -> mujoco.MjModel:
    """The robot's stock Menagerie scene, every collision shape active (or ``spec``, a stock
    scene edited beforehand, e.g. by ``collide_only``; the terrain is added to it in place);
    on ``terrain``'s height field (the one MJX trains on) in place of the floor plane, if
    given. box_tiles: [(level, column)] of the terrain's stairs and boxes tiles to build from
    box geoms instead (``terrain.tile_boxes``), on flat ground, with no height field."""
    if box_tiles is not None and terrain is None:
        raise ValueError("native_model: box_tiles are tiles of a terrain; pass the terrain")
    spec = stock_spec(robot) if spec is None else spec
    if terrain is None:
        return spec.compile()
    for geom in [g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE]:
        spec.delete(geom)
    if box_tiles is not None:
        for k, (x, y, z, hx, hy, hz) in enumerate(T.tile_boxes(terrain, box_tiles)):
            shade = 0.5 + 0.1 * ((k * 7) % 4) / 3
            spec.worldbody.add_geom(name=f"{_BOX_GEOM}{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                    pos=[x, y, z], size=[hx, hy, hz],
                                    rgba=[shade, shade + 0.05, shade, 1])
    else:
        data, size, pos = terrain.mujoco_hfield()
        spec.add_hfield(name="terrain", size=list(size), nrow=data.shape[0], ncol=data.shape[1],
                        userdata=np.asarray(data, np.float32).ravel().tolist())
        spec.worldbody.add_geom(name="terrain", type=mujoco.mjtGeom.mjGEOM_HFIELD,
                                hfieldname="terrain", pos=list(pos), rgba=[0.55, 0.6, 0.55, 1])
    return spec.compile()


def has_terrain(model: mujoco.MjModel) -> bool:
    """Whether ``native_model`` built a terrain into ``model`` (a height field or boxes)."""
    return model.nhfield > 0 or any(model.geom(i).name.startswith(_BOX_GEOM)
                                    for i in range(model.ngeom))


def collide_only(spec: mujoco.MjSpec, robot, sets: tuple[str, ...]) -> mujoco.MjSpec:
    """``spec`` (a stock scene of ``robot``, a ``Robot``) edited in place so that of the
    robot's shapes only those of its training model with the collider ``sets`` collide, with
    the world and not with each other (``jaxloco.sim.robot.collide_only``), the robot's own
    shapes named and added first (``Robot.prepare``). ValueError on an unknown set, or on a
    shape the stock model lacks. The torso's shapes collide with nothing then, so
    ``NativeRobot.torso_on_ground`` cannot see a torso on the ground: a fall is then seen only
    by base height and tilt."""
    from jaxloco.sim import robot as sim_robot

    if robot.prepare is not None:
        robot.prepare(spec)
    sim_robot.collide_only(spec, robot, sets)
    return spec


def rotation_matrix(q: np.ndarray) -> np.ndarray:
    """The 3 x 3 rotation of a MuJoCo quaternion (w, x, y, z), in numpy."""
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
        torso = self.model.body(meta.get("torso_body", "")).id if "torso_body" in meta else -1
        self._torso = torso if meta.get("termination", {}).get("torso_contact") else -1
        ground = self.model.geom_group == 0
        self._ground_geoms = set(np.flatnonzero(ground & (self.model.geom_bodyid == 0)).tolist())

    def torso_on_ground(self) -> bool:
        """Whether a collision shape of the torso body touches the ground (the training
        termination, when the policy file has it on)."""
        if self._torso < 0:
            return False
        d, body = self.data, self.model.geom_bodyid
        for c in d.contact[: d.ncon]:
            pair = (int(c.geom1), int(c.geom2))
            for mine, other in (pair, pair[::-1]):
                if body[mine] == self._torso and other in self._ground_geoms and c.dist < 0:
                    return True
        return False

    def fell(self, ground: float, torso: bool = True) -> bool:
        """Whether the state ends the episode by the policy file's terminations: a non-finite
        state, the base under ``min_base_height`` above ``ground`` (the ground height under
        it), tilted past ``max_tilt``, or (``torso``) the torso on the ground."""
        d, term = self.data, self.policy.meta["termination"]
        if not np.all(np.isfinite(d.qpos)):
            return True
        rot = rotation_matrix(d.qpos[3:7])
        return bool(d.qpos[2] - ground < term["min_base_height"]
                    or -rot[2, 2] > -np.cos(term["max_tilt"])
                    or (torso and self.torso_on_ground()))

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

    def proprioception(self) -> dict[str, np.ndarray]:
        """The velocity task's proprioceptive parts of the native state: base velocities and
        gravity in the base frame, joint positions relative to the default pose, joint
        velocities, the last action."""
        d = self.data
        rot = rotation_matrix(d.qpos[3:7])
        return {
            "base_lin_vel": rot.T @ d.qvel[0:3],
            "base_ang_vel": d.qvel[3:6].copy(),
            "projected_gravity": -rot[2, :],
            "joint_pos": d.qpos[self.qadr] - self.default,
            "joint_vel": d.qvel[self.vadr].copy(),
            "last_action": self.last_action.copy(),
        }

    def observation(self, command: np.ndarray) -> np.ndarray:
        """The policy observation, in ``policy.obs_layout`` order, from the native state."""
        d = self.data
        rot = rotation_matrix(d.qpos[3:7])
        parts = {**self.proprioception(), "command": np.asarray(command, float)}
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
        mujoco.mj_kinematics(self.model, d)  # mj_step leaves the poses one substep old
        w = rotation_matrix(d.qpos[3:7]) @ d.qvel[3:6]
        return d.qvel[0:3] + np.cross(w, d.xipos[self.base] - d.xpos[self.base])


def evaluate_native(policy: NumpyPolicy, commands: np.ndarray, episodes_per_command: int = 1,
                    episode_s: float = 20.0, seed: int = 0, record: int = 0,
                    terrain: Terrain | None = None, levels=None, terrain_types=None,
                    pos_xy: float = 0.5, model: mujoco.MjModel | None = None) -> dict:
    """Episodes of the command grid in native MuJoCo; same report layout as
    ``jaxloco.evaluation.evaluate`` (record: keep the qpos of the first episode of the first
    ``record`` commands). Spawn height and terminations are the policy file's.

    terrain: run on its height field (``native_model``), episode i on tile i mod (levels x
    columns) of the chosen ``levels`` and ``terrain_types`` as the MJX evaluation places
    them, starting within ``pos_xy`` of the tile's centre; the report adds success and
    distance per terrain type and level. model: run in this scene instead of the stock one
    (``bench/sim2sim_gap.py`` changes one physics setting of it at a time); with terrain, one
    built on it (``native_model(robot, terrain, spec)``).
    """
    if terrain is None and (levels is not None or terrain_types is not None):
        raise TileSelectionError("terrain levels and types need a task with terrain; this one "
                                 "is flat")
    if model is not None and terrain is not None and not has_terrain(model):
        raise ValueError("evaluate_native: the model has no height field or tiles of boxes for "
                         "the terrain; build it with native_model(robot, terrain)")
    sim = NativeRobot(policy, model if model is not None
                      else native_model(policy.meta["robot"], terrain))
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
            rot = rotation_matrix(d.qpos[3:7])
            yaw = np.arctan2(rot[1, 0], rot[0, 0])
            c, s = np.cos(-yaw), np.sin(-yaw)
            v = sim.com_velocity()
            v_yaw = np.array([c * v[0] - s * v[1], s * v[0] + c * v[1]])
            acc["steps"][e] += 1
            acc["lin_err"][e] += np.linalg.norm(command[:2] - v_yaw)
            acc["ang_err"][e] += abs(command[2] - (rot @ d.qvel[3:6])[2])
            if sim.fell(sim.ground(d.qpos[None, :2])[0]):
                acc["fell"][e] = 1.0
                break
        acc["distance"][e] = float(np.linalg.norm(sim.data.qpos[:2] - starts[e]))
        if keep:
            recorded.append(np.array(traj))
    report = summarize(acc, commands, episodes_per_command, policy.meta["ctrl_dt"], tiles)
    if record:
        report["qpos"] = recorded
    return report


def stairs_model(robot: str, step_height: float, steps: int = 8, tread: float = 0.3,
                 width: float = 3.0, start: float = 1.0, landing: float = 3.0,
                 spec: mujoco.MjSpec | None = None) -> mujoco.MjModel:
    """The robot's stock scene (or ``spec``, an edited one) with a straight staircase of real
    boxes along +x: ``steps`` risers of ``step_height`` and ``tread`` m treads from
    x = ``start``, then a landing."""
    spec = stock_spec(robot) if spec is None else spec
    end = start + steps * tread + landing
    for i in range(steps):
        x0, top = start + i * tread, (i + 1) * step_height
        spec.worldbody.add_geom(name=f"step{i}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                size=[(end - x0) / 2, width / 2, top / 2],
                                pos=[(x0 + end) / 2, 0.0, top / 2], rgba=[0.6, 0.55, 0.5, 1])
    return spec.compile()


def evaluate_stairs(policy: NumpyPolicy, step_height: float, commands: np.ndarray,
                    episodes_per_command: int = 10, episode_s: float = 20.0, seed: int = 0,
                    yaw: float = 0.3, steps: int = 8, tread: float = 0.3,
                    record: int = 0, model: mujoco.MjModel | None = None,
                    on_step: Callable[[NativeRobot], bool] | None = None) -> dict:
    """Climb ``stairs_model``'s staircase: each episode starts 1 m before the first riser,
    facing the stairs within U(-yaw, yaw) rad, under a fixed command. Success: the base
    reaches the top landing (0.2 m past the last riser, with the landing under it: walking
    round the side of the staircase is not a climb) without a fall; the report gives
    success, falls and the mean height climbed (the highest ground under the base) per
    command. model: a ``stairs_model`` of an edited scene to run in instead, built with the
    same ``steps`` and ``tread`` (the top landing's x comes from them). on_step: called with
    the robot after each control step that neither fell nor reached the top; True ends the
    episode there (counted as neither)."""
    if model is None:
        model = stairs_model(policy.meta["robot"], step_height, steps, tread)
    sim = NativeRobot(policy, model)
    rng = np.random.default_rng(seed)
    top_x = 1.0 + steps * tread + 0.2
    horizon = int(round(episode_s / policy.meta["ctrl_dt"]))
    rows, recorded = [], []
    for c, command in enumerate(np.asarray(commands, np.float32)):
        outcome = {"success": 0, "falls": 0, "climbed": []}
        for e in range(episodes_per_command):
            sim.reset((0.0, 0.0), yaw=float(rng.uniform(-yaw, yaw)))
            climbed, traj = 0.0, []
            for _ in range(horizon):
                sim.step(command)
                d = sim.data
                if c < record and e == 0:
                    traj.append(d.qpos.copy())
                ground = sim.ground(d.qpos[None, :2])[0]
                climbed = max(climbed, ground)
                if sim.fell(ground):
                    outcome["falls"] += 1
                    break
                if d.qpos[0] > top_x and ground > (steps - 0.5) * step_height:
                    outcome["success"] += 1
                    break
                if on_step is not None and on_step(sim):
                    break
            outcome["climbed"].append(climbed)
            if traj:
                recorded.append(np.array(traj))
        rows.append({"command": [float(x) for x in command], "episodes": episodes_per_command,
                     "success_rate": outcome["success"] / episodes_per_command,
                     "fall_rate": outcome["falls"] / episodes_per_command,
                     "climbed_m": float(np.mean(outcome["climbed"]))})
    report = {"step_height": step_height, "steps": steps, "tread": tread, "per_command": rows}
    if record:
        report["qpos"] = recorded
    return report


def format_stairs(report: dict) -> str:
    head = (f"{'v_x':>5} {'v_y':>5} {'w_z':>5} | {'episodes':>8} {'success':>8} {'falls':>6} "
            f"{'climbed m':>9}")
    lines = [f"stairs: {report['steps']} x {report['step_height']:.3f} m risers, "
             f"{report['tread']:.2f} m treads", head, "-" * len(head)]
    for r in report["per_command"]:
        c = r["command"]
        lines.append(f"{c[0]:5.2f} {c[1]:5.2f} {c[2]:5.2f} | {r['episodes']:8d} "
                     f"{r['success_rate']:8.1%} {r['fall_rate']:6.1%} {r['climbed_m']:9.2f}")
    return "\n".join(lines)
