"""Open a door and walk through: walk to a door in a wall, turn its lever handle down past the
latch, push the door open (it opens away from the robot) and walk through the doorway. A
multi-phase loco-manipulation task on any robot of ``jaxloco/robots/`` with a ``hands``
collider set.

Scene (``jaxloco.sim.objects.add_door``): a door at the world's origin (two walls, fixtures
that keep out only free objects; the env places the robot relative to it), a leaf on a
vertical hinge with a return spring and damping, and a lever handle on its own sprung hinge.
The latch is the hinge's range: while the door is closed and the lever is above
``latch_angle``, the env's model pins the hinge at 0 (``_task_model`` writes ``jnt_range``
per env and step); turning the lever past the latch angle, or a door already ajar, frees it
to ``open_max``. The leaf and the lever touch the robot's hand capsules, feet and torso, and
not the ground.

Every reset draws where the robot stands relative to the door (the doorway's distance ahead
of it, its side offset and the door's yaw relative to the robot's heading), the hinge's
damping and spring and whether the latch is on. How far, how stiff and how often latched
grow with each env's stage (``curriculum.stage``): stage 0 is an unlatched, light door 0.9 m
ahead, the last stage a latched door 1-2.5 m away, turned up to 0.4 rad, damping U(0.5, 5) N
m s/rad and spring U(0, 5) N m/rad.

Phases: approach (base within ``reach_distance`` of the lever), reach (a hand on the lever),
turn (the latch free: the lever past the latch angle, or the door ajar), push (the door
open past ``pass_angle``), walk through (success: the base ``through_distance`` beyond the
door's plane, no fall). Episode ends: success, a fall, the base walking into a wall or into
the leaf (the legs do not collide with it in the training model), or the time limit.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from flax import struct
from mujoco import mjx

from jaxloco import math as jmath
from jaxloco.sim import objects as obj
from jaxloco.sim.env import SimInfo
from jaxloco.tasks.manipulation import (ManipulationConfig, ManipulationTask, Span,
                                        locomotion_terms)
from jaxloco.tasks.rewards import Term

PHASES = ("approach", "reach", "turn", "push", "through")
APPROACH, REACH, TURN, PUSH, THROUGH = range(len(PHASES))


@dataclasses.dataclass(frozen=True)
class DoorLayoutConfig:
    """What each reset draws (uniformly, within the env's stage's ranges)."""

    door: obj.DoorGeometry = obj.DoorGeometry()
    distance: Span = Span((0.9, 0.9), (1.0, 2.5))
    """Robot base to the doorway's centre, along the robot's heading, m."""
    lateral: Span = Span((0.2, 0.2), (-0.1, 0.5))
    """The doorway's centre sideways of the robot's heading (positive: to its left, which puts
    the robot before the lever, on the latch side), m."""
    yaw: Span = Span((0.0, 0.0), (-0.4, 0.4))
    """The door's yaw relative to the robot's, rad."""
    damping: Span = Span((0.5, 1.0), (0.5, 5.0))
    """Hinge damping, N m s/rad."""
    stiffness: Span = Span((0.0, 0.0), (0.0, 5.0))
    """Hinge return spring (towards closed), N m/rad."""
    latch_share: Span = Span((0.0, 0.0), (1.0, 1.0))
    """Share of doors that are latched (the upper end counts)."""
    latch_angle: float = 0.6
    """The lever angle that frees the latch, rad."""


@dataclasses.dataclass(frozen=True)
class DoorPhaseConfig:
    reach_distance: float = 0.8
    """Approach ends when the base is this close to the lever, in xy, m."""
    ajar: float = 0.03
    """A door opened this far (rad) no longer latches, until it closes again."""
    pass_angle: float = 1.2
    """Push ends when the door is open this far, rad."""
    through_distance: float = 0.5
    """Success: the base this far beyond the door's plane, m."""
    wall_margin: float = 0.2
    """The base may not come closer than this to a wall's mid-plane, m (outside the
    doorway)."""
    doorway_margin: float = 0.15
    """... the doorway counts as this much narrower on each side, m."""
    leaf_margin: float = 0.12
    """The base may not come closer than this to the leaf, m."""
    contact_tolerance: float = 0.005


def door_rewards(locomotion: dict[str, Term] | None = None) -> dict[str, Term]:
    """The phase terms and the locomotion-quality rows of a velocity reward table. Per second."""
    a, r, t, p, w = range(len(PHASES))
    return {
        "approach": Term("point_to_target_exp", 1.0, {"std": 0.5},
                         inputs={"point": "base_xy", "target": "stand_xy"}, phases=(a,)),
        "face_goal": Term("heading_to_target_cos", 0.3, inputs={"target_xy": "goal_xy"}),
        "reach": Term("nearest_hand_to_point_exp", 1.0, {"std": 0.2},
                      inputs={"point": "handle_pos"}, phases=(a, r, t)),
        "turn": Term("joint_opening_clipped", 2.0, inputs={"angle": "handle_angle",
                                                          "target": "latch_angle"},
                     phases=(r, t)),
        "open": Term("joint_opening_clipped", 2.0, inputs={"angle": "door_angle",
                                                          "target": "pass_angle"},
                     phases=(t, p, w)),
        "through": Term("point_to_target_exp", 2.0, {"std": 1.0},
                        inputs={"point": "base_xy", "target": "beyond_xy"}, phases=(p, w)),
        "success": Term("task_success", 1000.0),
        **locomotion_terms(locomotion),
    }


@dataclasses.dataclass(frozen=True)
class DoorConfig(ManipulationConfig):
    """Everything the door task is made of (the shared fields are ManipulationConfig's)."""

    layout: DoorLayoutConfig = DoorLayoutConfig()
    phase: DoorPhaseConfig = DoorPhaseConfig()
    rewards: dict[str, Term] = dataclasses.field(default_factory=door_rewards)


@struct.dataclass
class DoorInfo:
    """The door task's per-env state; fixed shapes, created in ``reset``."""

    phase: jax.Array          # [] int32
    max_phase: jax.Array      # [] int32
    stage: jax.Array          # [] int32
    success_rate: jax.Array   # []
    damping: jax.Array        # [] hinge damping
    stiffness: jax.Array      # [] hinge spring
    latch_on: jax.Array       # [] bool: this door has a latch
    latched: jax.Array        # [] bool: the hinge is pinned now
    succeeded: jax.Array      # [] bool, latched
    success_time: jax.Array   # [] s (-1 while not)


class DoorTask(ManipulationTask):
    """Open a (latched) door and walk through it."""

    DOOR = "door"
    PHASE_NAMES = PHASES
    OBJECT_LAYOUT = (("handle_pos", 3), ("door_frame", 3), ("door_heading", 2),
                     ("door_angle", 1), ("handle_angle", 1))
    CRITIC_LAYOUT = (("damping", 1), ("stiffness", 1), ("latched", 1))
    NOISY = ("handle_pos", "door_frame")
    TASK_SIGNALS = ("base_xy", "stand_xy", "beyond_xy", "goal_xy", "hands_pos", "handle_pos",
                    "handle_angle", "latch_angle", "door_angle", "pass_angle")
    TASK_METRICS = ("door_angle", "handle_angle")
    FAILURES = ("fell", "into_wall", "into_door")
    BIN = ("damping", "damping N m s", (0.5, 1.625, 2.75, 3.875, 5.0))

    def __init__(self, config: DoorConfig = DoorConfig(), **kwargs):
        super().__init__(config, **kwargs)
        m, name = self.mj_model, self.DOOR
        leaf, lever = m.joint(f"{name}_leaf"), m.joint(f"{name}_handle")
        self._leaf_joint, self._lever_joint = leaf.id, lever.id
        self._leaf_q, self._lever_q = int(leaf.qposadr[0]), int(lever.qposadr[0])
        self._leaf_dof = int(leaf.dofadr[0])
        self._leaf_body = m.body(f"{name}_leaf").id
        self._lever_geom = np.array([m.geom(f"{name}_handle").id])
        self._leaf_geom = m.geom(f"{name}_leaf").id
        self._check_rewards()

    # ----------------------------------------------------------------- scene

    def add_to_scene(self, spec: mujoco.MjSpec) -> None:
        obj.add_door(spec, self.DOOR, self.config.layout.door)
        obj.collide_with_objects(spec, self.robot.torso_body)  # the leaf blocks the torso

    def _scene_reset(self, rng: jax.Array, data: mjx.Data, sim: SimInfo,
                     cur: dict[str, jax.Array]) -> tuple[mjx.Data, dict[str, jax.Array]]:
        """The robot placed before the door (the door frame is the world frame: x through the
        doorway, away from the robot; y along the wall), and the hinge's draws."""
        lay = self.config.layout
        d = self.difficulty(cur["stage"])
        keys = jax.random.split(rng, 6)
        yaw = -self._draw(keys[2], lay.yaw, d)   # the door's yaw relative to the robot's
        heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
        left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw)])
        # the doorway's centre (the origin) lies distance ahead and lateral to the left
        base_xy = -(self._draw(keys[0], lay.distance, d) * heading
                    + self._draw(keys[1], lay.lateral, d) * left)
        qpos = data.qpos.at[0:2].set(base_xy).at[3:7].set(jmath.yaw_quat(yaw))
        share = lay.latch_share.easy[1] + (lay.latch_share.full[1] - lay.latch_share.easy[1]) * d
        scene = {"latch_on": jax.random.uniform(keys[3]) < share,
                 "damping": self._draw(keys[4], lay.damping, d),
                 "stiffness": self._draw(keys[5], lay.stiffness, d)}
        return data.replace(qpos=qpos), scene

    def _task_model(self, model: mjx.Model, info: DoorInfo) -> mjx.Model:
        """The hinge's damping and spring, and the latch: the hinge's range pinned at 0 while
        the door is latched."""
        j = self._leaf_joint
        open_max = self.config.layout.door.open_max
        return model.replace(
            dof_damping=model.dof_damping.at[self._leaf_dof].set(info.damping),
            jnt_stiffness=model.jnt_stiffness.at[j].set(info.stiffness),
            jnt_range=model.jnt_range.at[j, 1].set(jnp.where(info.latched, 0.0, open_max)))

    # ----------------------------------------------------------------- quantities

    def _quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        q = super()._quantities(data)
        q.update({
            "door_angle": data.qpos[self._leaf_q], "handle_angle": data.qpos[self._lever_q],
            "handle_pos": data.geom_xpos[self._lever_geom[0]],   # the lever's middle
            "leaf_pos": data.geom_xpos[self._leaf_geom],
            "leaf_rot": data.geom_xmat[self._leaf_geom],
            "hands_pos": data.geom_xpos[self._hands],
            "hands_contact": self.hands_touching(data._impl.contact, self._lever_geom),
            "base_pos": data.qpos[0:3],
        })
        return q

    def _into_wall(self, q: dict[str, jax.Array], info: DoorInfo) -> jax.Array:
        ph, g = self.config.phase, self.config.layout.door
        local = q["base_pos"][:2]   # the door frame is the world frame
        return ((jnp.abs(local[0]) < ph.wall_margin)
                & (jnp.abs(local[1]) > g.width / 2 - ph.doorway_margin)
                & (jnp.abs(local[1]) < g.width / 2 + g.wall_length))

    def _into_door(self, q: dict[str, jax.Array]) -> jax.Array:
        """The base inside the leaf's footprint, grown by the margin (in the leaf's frame)."""
        g, m = self.config.layout.door, self.config.phase.leaf_margin
        local = q["leaf_rot"].T @ (q["base_pos"] - q["leaf_pos"])
        return ((jnp.abs(local[0]) < g.thickness / 2 + m)
                & (jnp.abs(local[1]) < g.width / 2 + m))

    def failures(self, q: dict[str, jax.Array], info: DoorInfo) -> dict[str, jax.Array]:
        return {"fell": self._fell(q, info), "into_wall": self._into_wall(q, info),
                "into_door": self._into_door(q)}

    def _through(self, q: dict[str, jax.Array], info: DoorInfo) -> jax.Array:
        return q["base_pos"][0] > self.config.phase.through_distance

    def _latched(self, q: dict[str, jax.Array], info: DoorInfo) -> jax.Array:
        """The latch holds when the door has one, is closed and the lever is above the latch
        angle."""
        closed = q["door_angle"] < self.config.phase.ajar
        return info.latch_on & closed & (q["handle_angle"] < self.config.layout.latch_angle)

    # ----------------------------------------------------------------- reset and step

    def _task_reset(self, rng: jax.Array, data: mjx.Data, q: dict[str, jax.Array],
                    sim: SimInfo, cur: dict[str, jax.Array], scene: dict[str, jax.Array]
                    ) -> tuple[DoorInfo, dict[str, jax.Array]]:
        info = DoorInfo(
            phase=jnp.zeros((), jnp.int32), max_phase=jnp.zeros((), jnp.int32),
            stage=cur["stage"], success_rate=cur["success_rate"],
            damping=scene["damping"], stiffness=scene["stiffness"],
            latch_on=scene["latch_on"], latched=scene["latch_on"],
            succeeded=jnp.zeros((), bool), success_time=-jnp.ones(()))
        return info, self._observe(q, info, sim, sim.last_action, noise_key=None)

    def _done(self, q: dict[str, jax.Array], info: DoorInfo) -> jax.Array:
        return (info.phase == THROUGH) & self._through(q, info)

    def next_phase(self, q: dict[str, jax.Array], info: DoorInfo
                   ) -> tuple[jax.Array, jax.Array]:
        """(the phase after this step, whether the task succeeds on it): one phase on when
        the current one's goal is reached; success on walking through."""
        ph = self.config.phase
        reached = jnp.stack([
            jnp.linalg.norm(q["base_pos"][:2] - q["handle_pos"][:2]) < ph.reach_distance,
            jnp.any(q["hands_contact"]),
            ~self._latched(q, info),
            q["door_angle"] > ph.pass_angle,
            self._through(q, info),
        ])
        return self._advance(info, reached)

    def update_info(self, q: dict[str, jax.Array], info: DoorInfo, t: jax.Array
                    ) -> tuple[DoorInfo, jax.Array]:
        phase, success = self.next_phase(q, info)
        return info.replace(phase=phase, max_phase=jnp.maximum(info.max_phase, phase),
                            latched=self._latched(q, info),
                            succeeded=info.succeeded | success,
                            success_time=jnp.where(success, t, info.success_time)), success

    # ----------------------------------------------------------------- observations

    def _object_parts(self, q: dict[str, jax.Array], info: DoorInfo) -> dict[str, jax.Array]:
        rot, base = q["rot"], q["base_pos"]
        relative = -q["yaw"]   # the door's heading (+x) relative to the robot's
        return {
            "handle_pos": obj.in_frame(q["handle_pos"], base, rot),
            "door_frame": obj.in_frame(jnp.zeros(3), base, rot),
            "door_heading": jnp.stack([jnp.cos(relative), jnp.sin(relative)]),
            "door_angle": q["door_angle"][None], "handle_angle": q["handle_angle"][None],
        }

    def _critic_parts(self, q: dict[str, jax.Array], info: DoorInfo) -> dict[str, jax.Array]:
        return {"damping": info.damping[None], "stiffness": info.stiffness[None],
                "latched": info.latched.astype(jnp.float32)[None]}

    # ----------------------------------------------------------------- rewards

    def _task_signals(self, q: dict[str, jax.Array], info: DoorInfo, before: DoorInfo
                      ) -> dict[str, jax.Array]:
        """The quantities the door terms read, under their argument names."""
        cfg = self.config
        g = cfg.layout.door
        # stand before the lever, beside the leaf's swing; walk through to 1.5 m beyond
        stand = jnp.array([-0.45, -(g.width / 2 - g.handle_inset)])
        beyond = jnp.array([1.5, 0.0])
        return {
            "base_xy": q["base_pos"][:2], "stand_xy": stand, "beyond_xy": beyond,
            "goal_xy": jnp.where(info.phase >= PUSH, beyond, q["handle_pos"][:2]),
            "hands_pos": q["hands_pos"], "handle_pos": q["handle_pos"],
            "handle_angle": q["handle_angle"], "latch_angle": jnp.asarray(cfg.layout.latch_angle),
            "door_angle": q["door_angle"], "pass_angle": jnp.asarray(cfg.phase.pass_angle),
        }

    def _task_metrics(self, q: dict[str, jax.Array], info: DoorInfo, ended: jax.Array
                      ) -> dict[str, jax.Array]:
        return {"door_angle": q["door_angle"], "handle_angle": q["handle_angle"]}

    def export_meta(self) -> dict[str, Any]:
        return {**super().export_meta(), "task": "door",
                "door": dataclasses.asdict(self.config.layout.door),
                "latch_angle": self.config.layout.latch_angle,
                "phase_rules": dataclasses.asdict(self.config.phase)}
