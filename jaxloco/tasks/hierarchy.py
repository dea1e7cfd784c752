"""Hierarchical mode of a task: a frozen walking policy drives the legs, the trained task
policy steers it and drives the arms.

A task that allows it (the loco-manipulation tasks, ``ManipulationConfig.hierarchy``) runs,
when ``hierarchy.walker`` names a policy file exported from a velocity task on the same robot
(``g1_flat``, ``g1_walker``), with a policy action of

    a = [c_x, c_y, c_z, a_task]      (3 + the joints of ``hierarchy.task_joints``)

and, every control step,

    command = clip(command_scale * a[:3], the walker's trained command ranges)
    walker  = walker_policy(walker observation of the current state and ``command``)
    joint action = walker, with the task joints' entries replaced by a_task

so the legs (and every joint outside the task group) follow the walker exactly as it runs
alone: its observation is the velocity task's, built by the same functions from the same
state (``proprioception``, the height scan; no observation noise), and its network is the
numpy runner's, in JAX (``jaxloco.deployment.frozen``). The walker's ``last_action`` is the
joint action last commanded (its own for the legs, the task's for the arms), which is what
its ``joint_pos`` follows. Everything after the composition (action delay, PD, the task's
rewards and observations) sees the full joint action, as in end-to-end mode.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from jaxloco import math as jmath
from jaxloco.deployment.frozen import jax_policy
from jaxloco.deployment.numpy_policy import NumpyPolicy, PolicyFileError
from jaxloco.sim import terrain as T

# What a walking policy may observe: the velocity task's parts (jaxloco.tasks.velocity).
WALKER_PARTS = ("base_lin_vel", "base_ang_vel", "projected_gravity", "command", "joint_pos",
                "joint_vel", "last_action", "height_scan")


@dataclasses.dataclass(frozen=True)
class HierarchyConfig:
    """End-to-end (the default) or hierarchical training of a task."""

    walker: str = ""
    """A walking policy file (.npz exported by a velocity task on this robot: a g1_flat or
    g1_walker run's policy.npz) that drives every joint outside ``task_joints`` from the
    velocity command the task policy outputs; "" trains end to end (the policy drives every
    joint). A g1_walker file's arm outputs are zeros (it never drove its arms)."""
    task_joints: str = "arms"
    """The robot's joint group that the task policy drives directly (or a union of groups,
    "torso+arms")."""
    command_scale: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """command = clip(command_scale * action[:3], the walker's command ranges)."""


class Walker:
    """A frozen walking policy inside the env graph, and the action composition."""

    def __init__(self, policy: NumpyPolicy, robot, config: HierarchyConfig,
                 ctrl_dt: float, physics_dt: float, name: str = "walker"):
        meta = policy.meta
        if meta.get("task") != "velocity":
            raise PolicyFileError(f"{name}: a walker must be a velocity task's policy; this "
                                  f"one is of task {meta.get('task')!r}")
        if meta.get("robot") != robot.name or list(meta["joint_names"]) != list(robot.joint_names):
            raise PolicyFileError(f"{name}: trained on robot {meta.get('robot')!r}, not on "
                                  f"{robot.name!r} with its joint order")
        if (not np.allclose(meta["default_pose"], robot.default_pose)
                or meta["action_scale"] != robot.action_scale
                or not all(np.allclose(meta[k], getattr(robot, k))
                           for k in ("kp", "kd", "effort_limit"))):
            raise PolicyFileError(f"{name}: its default pose, action scale, PD gains or effort "
                                  f"limits differ from robot {robot.name}'s")
        if (ctrl_dt, physics_dt) != (meta["ctrl_dt"], meta["physics_dt"]):
            raise PolicyFileError(f"{name}: trained at a control period of {meta['ctrl_dt']} s "
                                  f"and a physics step of {meta['physics_dt']} s, this task runs "
                                  f"{ctrl_dt} s and {physics_dt} s")
        unknown = sorted({n for n, _ in policy.obs_layout} - set(WALKER_PARTS))
        if unknown:
            raise PolicyFileError(f"{name}: observes {unknown}, which a walker cannot be given")
        if "command_ranges" not in meta:
            raise PolicyFileError(f"{name}: has no command_ranges (exported before they were "
                                  "recorded); re-export it from its run")
        self.policy, self.config = policy, config
        self.layout = policy.obs_layout
        self.mask = robot.group_mask(config.task_joints, "hierarchy.task_joints")
        self.task_index = np.flatnonzero(self.mask)
        ranges = np.asarray(meta["command_ranges"], np.float32)   # [3, 2]
        self.low, self.high = ranges[:, 0], ranges[:, 1]
        self.scale = np.asarray(config.command_scale, np.float32)
        scan = meta.get("height_scan")
        self.scan = (None if scan is None else
                     (T.scan_offsets(tuple(scan["size"]), scan["resolution"]),
                      float(scan["offset"]), float(scan["clip"])))
        self._act = jax_policy(policy)

    @classmethod
    def load(cls, path: str | Path, robot, config: HierarchyConfig, ctrl_dt: float,
             physics_dt: float) -> "Walker":
        """A walker from its policy file, or from a hierarchical task policy file (the
        walker embedded in it), for a task running at ``ctrl_dt`` / ``physics_dt``."""
        policy = NumpyPolicy.load(path)
        return cls(policy.walker or policy, robot, config, ctrl_dt, physics_dt, name=str(path))

    @property
    def action_size(self) -> int:
        """The task policy's action: the command and the task joints."""
        return 3 + len(self.task_index)

    def command(self, action: jax.Array) -> jax.Array:
        """[3] the walker's velocity command from the task action's first three entries."""
        return jnp.clip(self.scale * action[:3], self.low, self.high)

    def observation(self, parts: dict[str, jax.Array]) -> jax.Array:
        """[D] the walker's observation, in its file's layout, from the velocity task's parts
        (``proprioception`` plus ``command``, and ``height_scan`` if it has one)."""
        return jnp.concatenate([parts[name] for name, _ in self.layout])

    def joint_action(self, parts: dict[str, jax.Array], action: jax.Array) -> jax.Array:
        """[J] the joint action: the walker's on every joint but the task group's, which
        takes ``action[3:]``. parts: as for ``observation``, without the command."""
        obs = self.observation({**parts, "command": self.command(action)})
        return self._act(obs).at[self.task_index].set(action[3:])

    def height_scan(self, base_pos: jax.Array, yaw: jax.Array, ground_height) -> jax.Array:
        """The walker's height scan as the velocity task computes it (clipped)."""
        offsets, offset, clip = self.scan
        points = base_pos[:2] + jmath.rotate_z(jnp.asarray(offsets), yaw)
        return jnp.clip(base_pos[2] - ground_height(points) - offset, -clip, clip)

