"""Push a cart: walk to a four-wheeled cart, take its push bar in both hands, push it to a goal
some metres away and park it there on the goal's heading. A multi-phase loco-manipulation task
on any robot of ``jaxloco/robots/`` with a ``hands`` collider set.

Scene (``jaxloco.sim.objects.add_cart``): the cart rolls on two fixed rear wheels (hinges) and
two front casters (ball joints), with viscous rolling resistance in every wheel joint; only its
wheels and platform touch the floor, only its bar touches the robot. The goal is a marker on
the floor (it collides with nothing). Every reset draws, relative to where the robot stands:
the cart ahead of the robot with its bar towards it, the goal's distance and bearing from the
cart and its heading, the cart's mass and rolling resistance. How far and how heavy grow with
each env's stage (``curriculum.stage``): stage 0 is a light cart and a goal 1.5-2 m straight
ahead, the last stage a 8-30 kg cart and a goal 5-10 m away, up to 0.8 rad to a side.

Phases (``jaxloco.tasks.phases``): approach (base within ``reach_distance`` of the bar), grasp
(both hands on the bar), push (the cart within ``near_goal`` of the goal; both hands off the
bar goes back to grasp), park (success: the cart within ``goal_tolerance`` of the goal and
``heading_tolerance`` of its heading, both hands on the bar for at least ``min_grip_share``
of the steps since the grasp, no fall).

Episode ends: success; a fall; the base inside the cart's footprint (the cart's body does not
touch the robot in the training model); the cart tipped over; the bar more than ``lost_distance``
from the base after the grasp (the cart got away); the time limit.
"""

from __future__ import annotations

import dataclasses
import math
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

PHASES = ("approach", "grasp", "push", "park")
APPROACH, GRASP, PUSH, PARK = range(len(PHASES))


@dataclasses.dataclass(frozen=True)
class PushLayoutConfig:
    """What each reset draws (uniformly, within the env's stage's ranges)."""

    cart: obj.CartGeometry = obj.CartGeometry()
    cart_mass: Span = Span((10.0, 15.0), (8.0, 30.0))
    """kg, the whole cart."""
    rolling: Span = Span((1.0, 1.0), (0.5, 2.0))
    """Scale of the wheels' rolling resistance (joint damping)."""
    cart_distance: Span = Span((0.6, 0.6), (0.6, 1.2))
    """Robot base to the push bar, along the robot's heading, m."""
    cart_lateral: Span = Span((0.0, 0.0), (-0.2, 0.2))
    cart_yaw: Span = Span((0.0, 0.0), (-0.3, 0.3))
    """The cart's yaw relative to the robot's, rad."""
    goal_distance: Span = Span((1.5, 2.0), (5.0, 10.0))
    """Cart to goal, m."""
    goal_bearing: Span = Span((0.0, 0.0), (-0.8, 0.8))
    """Direction cart -> goal relative to the cart's heading, rad."""
    goal_heading: Span = Span((0.0, 0.0), (-0.4, 0.4))
    """The goal's heading relative to the direction cart -> goal, rad."""


@dataclasses.dataclass(frozen=True)
class PushPhaseConfig:
    """The measured conditions that move the phase on, success and failure."""

    reach_distance: float = 0.7
    """Approach ends when the base is this close to the bar's centre, in xy, m."""
    near_goal: float = 1.0
    """Push ends (park begins) when the cart is this close to the goal, m."""
    goal_tolerance: float = 0.5
    heading_tolerance: float = 0.3
    """rad."""
    min_grip_share: float = 0.8
    """Success needs both hands on the bar for this share of the steps since the grasp."""
    lost_distance: float = 1.5
    """After the grasp, the bar this far from the base (xy) ends the episode, m."""
    max_tilt: float = 0.5
    """The cart tipped: its up axis more than this from vertical, rad."""
    cart_margin: float = 0.05
    """The base may not come closer than this to the cart's footprint, m."""
    contact_tolerance: float = 0.005
    """A hand touches the bar when their contact distance is below this, m."""


def push_rewards(locomotion: dict[str, Term] | None = None) -> dict[str, Term]:
    """The phase terms (gated to their phases) and the locomotion-quality rows of a velocity
    reward table, in every phase. Weights are per second."""
    a, g, p, k = range(len(PHASES))
    return {
        "approach": Term("point_to_target_exp", 1.0, {"std": 0.5},
                         inputs={"point": "base_xy", "target": "stand_xy"}, phases=(a,)),
        "face_goal": Term("heading_to_target_cos", 0.3, inputs={"target_xy": "goal_xy"}),
        "reach": Term("hands_to_grips_exp", 1.0, {"std": 0.2}),
        "grasp": Term("both_hands_contact", 1.0, phases=(g, p, k)),
        "progress": Term("object_progress_clipped", 2.0, {"max_speed": 0.8},
                         inputs={"target_xy": "cart_goal_xy"}, phases=(p, k)),
        "near_goal": Term("point_to_target_exp", 1.0, {"std": 2.0},
                          inputs={"point": "object_xy", "target": "cart_goal_xy"},
                          phases=(p, k)),
        "align": Term("yaw_alignment_cos", 1.0, phases=(k,)),
        "smooth": Term("object_acc_l2", -0.01, phases=(p, k)),
        "success": Term("task_success", 1000.0),
        **locomotion_terms(locomotion),
    }


@dataclasses.dataclass(frozen=True)
class PushConfig(ManipulationConfig):
    """Everything the push-cart task is made of (the shared fields are ManipulationConfig's)."""

    layout: PushLayoutConfig = PushLayoutConfig()
    phase: PushPhaseConfig = PushPhaseConfig()
    rewards: dict[str, Term] = dataclasses.field(default_factory=push_rewards)


@struct.dataclass
class PushInfo:
    """The push task's per-env state; fixed shapes, created in ``reset``."""

    phase: jax.Array          # [] int32 current phase
    max_phase: jax.Array      # [] int32 furthest phase reached this episode
    stage: jax.Array          # [] int32 curriculum stage of this episode
    success_rate: jax.Array   # [] running success rate (the stage curriculum's)
    goal: jax.Array           # [3] where the cart's frame should end, world (z = 0)
    goal_yaw: jax.Array       # [] the heading the cart should end on, rad
    cart_mass: jax.Array      # [] kg
    rolling: jax.Array        # [] scale of the wheels' damping
    grip_steps: jax.Array     # [] steps with both hands on the bar since the grasp
    push_steps: jax.Array     # [] steps since the grasp
    succeeded: jax.Array      # [] bool, latched
    success_time: jax.Array   # [] s from reset to success (-1 while not)


class PushTask(ManipulationTask):
    """Push a cart to a goal and park it on the goal's heading."""

    CART, GOAL = "cart", "goal"
    PHASE_NAMES = PHASES
    OBJECT_LAYOUT = (("handle_pos", 3), ("cart_rot", 6), ("cart_lin_vel", 3), ("goal", 3),
                     ("goal_heading", 2))
    CRITIC_LAYOUT = (("cart_ang_vel", 3), ("cart_mass", 1), ("rolling", 1), ("grip_share", 1))
    NOISY = ("handle_pos", "goal")
    TASK_SIGNALS = ("base_xy", "stand_xy", "goal_xy", "cart_goal_xy", "hands_pos",
                    "grips_pos", "hands_contact", "object_xy", "object_lin_vel", "object_yaw",
                    "target_yaw", "object_lin_acc")
    TASK_METRICS = ("cart_to_goal", "grip_share", "grip_share@w")
    FAILURES = ("fell", "into_cart", "tipped", "lost_cart")
    BIN = ("cart_mass", "cart kg", (8.0, 13.5, 19.0, 24.5, 30.0))

    def __init__(self, config: PushConfig = PushConfig(), **kwargs):
        super().__init__(config, **kwargs)
        m = self.mj_model
        self.cart = obj.free_object_ids(m, self.CART)
        self._handle = np.array([m.geom(f"{self.CART}_handle").id])
        self._wheel_dofs = np.concatenate([
            np.arange(m.jnt_dofadr[m.joint(f"{self.CART}_wheel{i}").id],
                      m.jnt_dofadr[m.joint(f"{self.CART}_wheel{i}").id]
                      + (1 if i < 2 else 3)) for i in range(4)])
        self._wheel_bodies = np.array([m.body(f"{self.CART}_wheel{i}").id for i in range(4)])
        self._goal_mocap = obj.mocap_index(m, self.GOAL)
        g = config.layout.cart
        self._bar = np.array([-g.platform_half[0], 0.0, g.handle_height], np.float32)
        self._check_rewards()

    # ----------------------------------------------------------------- scene

    def add_to_scene(self, spec: mujoco.MjSpec) -> None:
        lay = self.config.layout
        obj.add_cart(spec, self.CART, lay.cart, mass=float(np.mean(lay.cart_mass.full)))
        obj.add_marker(spec, self.GOAL, (0.45, 0.35))
        obj.collide_with_objects(spec, self.robot.torso_body)  # the torso is blocked by the bar

    def _scene_reset(self, rng: jax.Array, data: mjx.Data, sim: SimInfo,
                     cur: dict[str, jax.Array]) -> tuple[mjx.Data, dict[str, jax.Array]]:
        lay = self.config.layout
        d = self.difficulty(cur["stage"])
        keys = jax.random.split(rng, 9)
        yaw = jmath.yaw_of(data.qpos[3:7])
        heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
        left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw)])
        bar_xy = (data.qpos[:2] + self._draw(keys[0], lay.cart_distance, d) * heading
                  + self._draw(keys[1], lay.cart_lateral, d) * left)
        cart_yaw = yaw + self._draw(keys[2], lay.cart_yaw, d)
        forward = jnp.stack([jnp.cos(cart_yaw), jnp.sin(cart_yaw)])
        cart_xy = bar_xy - self._bar[0] * forward   # the bar is at x = -platform half length
        bearing = cart_yaw + self._draw(keys[3], lay.goal_bearing, d)
        goal_xy = cart_xy + self._draw(keys[4], lay.goal_distance, d) * jnp.stack(
            [jnp.cos(bearing), jnp.sin(bearing)])
        goal_yaw = jmath.wrap_angle(bearing + self._draw(keys[5], lay.goal_heading, d))
        a = self.cart.qpos_adr
        qpos = data.qpos.at[a:a + 3].set(jnp.concatenate([cart_xy, jnp.zeros(1)]))
        qpos = qpos.at[a + 3:a + 7].set(jmath.yaw_quat(cart_yaw))
        mocap_pos = data.mocap_pos.at[self._goal_mocap].set(
            jnp.concatenate([goal_xy, jnp.full(1, 0.002)]))
        mocap_quat = data.mocap_quat.at[self._goal_mocap].set(jmath.yaw_quat(goal_yaw))
        scene = {"goal": jnp.concatenate([goal_xy, jnp.zeros(1)]), "goal_yaw": goal_yaw,
                 "cart_mass": self._draw(keys[6], lay.cart_mass, d),
                 "rolling": self._draw(keys[7], lay.rolling, d)}
        return data.replace(qpos=qpos, mocap_pos=mocap_pos, mocap_quat=mocap_quat), scene

    def _task_model(self, model: mjx.Model, info: PushInfo) -> mjx.Model:
        body = self.cart.body
        wheels = float(np.sum(self.mj_model.body_mass[self._wheel_bodies]))
        base = float(self.mj_model.body_mass[body])
        platform = jnp.maximum(info.cart_mass - wheels, 0.5)
        return model.replace(
            body_mass=model.body_mass.at[body].set(platform),
            body_inertia=model.body_inertia.at[body].set(
                jnp.asarray(self.mj_model.body_inertia[body]) * platform / base),
            dof_damping=model.dof_damping.at[self._wheel_dofs].set(
                jnp.asarray(self.mj_model.dof_damping[self._wheel_dofs]) * info.rolling))

    # ----------------------------------------------------------------- quantities

    def _quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        q = super()._quantities(data)
        pos, rot = obj.object_pose(data.qpos, self.cart)
        v = self.cart.qvel_adr
        q.update({
            "cart_pos": pos, "cart_rot": rot, "cart_yaw": jnp.arctan2(rot[1, 0], rot[0, 0]),
            "cart_lin_vel": data.qvel[v:v + 3], "cart_ang_vel": rot @ data.qvel[v + 3:v + 6],
            "cart_lin_acc": data.qacc[v:v + 3],
            "handle_pos": pos + rot @ self._bar,
            "hands_pos": data.geom_xpos[self._hands],
            "hands_contact": self.hands_touching(data._impl.contact, self._handle),
            "base_pos": data.qpos[0:3],
        })
        return q

    def _into_cart(self, q: dict[str, jax.Array]) -> jax.Array:
        """The base inside the cart's footprint (platform, grown by the margin), in xy."""
        px, py, _ = self.config.layout.cart.platform_half
        local = jmath.rotate_z(q["base_pos"][:2] - q["cart_pos"][:2], -q["cart_yaw"])
        m = self.config.phase.cart_margin
        return (jnp.abs(local[0]) < px + m) & (jnp.abs(local[1]) < py + m)

    def _tipped(self, q: dict[str, jax.Array]) -> jax.Array:
        return q["cart_rot"][2, 2] < math.cos(self.config.phase.max_tilt)

    def _lost(self, q: dict[str, jax.Array], info: PushInfo) -> jax.Array:
        far = jnp.linalg.norm(q["handle_pos"][:2] - q["base_pos"][:2])
        return (info.max_phase >= PUSH) & (far > self.config.phase.lost_distance)

    def failures(self, q: dict[str, jax.Array], info: PushInfo) -> dict[str, jax.Array]:
        return {"fell": self._fell(q, info), "into_cart": self._into_cart(q),
                "tipped": self._tipped(q), "lost_cart": self._lost(q, info)}

    def _parked(self, q: dict[str, jax.Array], info: PushInfo) -> jax.Array:
        ph = self.config.phase
        near = jnp.linalg.norm(q["cart_pos"][:2] - info.goal[:2]) < ph.goal_tolerance
        aligned = jnp.abs(jmath.wrap_angle(q["cart_yaw"] - info.goal_yaw)) < ph.heading_tolerance
        return near & aligned & (self._grip_share(info) >= ph.min_grip_share)

    @staticmethod
    def _grip_share(info: PushInfo) -> jax.Array:
        return info.grip_steps / jnp.maximum(info.push_steps, 1.0)

    # ----------------------------------------------------------------- reset and step

    def _task_reset(self, rng: jax.Array, data: mjx.Data, q: dict[str, jax.Array],
                    sim: SimInfo, cur: dict[str, jax.Array], scene: dict[str, jax.Array]
                    ) -> tuple[PushInfo, dict[str, jax.Array]]:
        zero = jnp.zeros(())
        info = PushInfo(
            phase=jnp.zeros((), jnp.int32), max_phase=jnp.zeros((), jnp.int32),
            stage=cur["stage"], success_rate=cur["success_rate"], goal=scene["goal"],
            goal_yaw=scene["goal_yaw"], cart_mass=scene["cart_mass"], rolling=scene["rolling"],
            grip_steps=zero, push_steps=zero, succeeded=jnp.zeros((), bool),
            success_time=-jnp.ones(()))
        return info, self._observe(q, info, sim, sim.last_action, noise_key=None)

    def _done(self, q: dict[str, jax.Array], info: PushInfo) -> jax.Array:
        """Parked in the park phase, the grip share counted with this step (as
        ``update_info`` does), so that the episode ends exactly on its success."""
        return (info.phase == PARK) & self._parked(q, self._count_grip(q, info))

    def next_phase(self, q: dict[str, jax.Array], info: PushInfo
                   ) -> tuple[jax.Array, jax.Array]:
        """(the phase after this step, whether the task succeeds on it): one phase on when
        the current one's goal is reached; back to grasp when both hands leave the bar while
        pushing or parking; success when parked (the park phase's goal)."""
        ph = self.config.phase
        both = jnp.all(q["hands_contact"])
        reached = jnp.stack([
            jnp.linalg.norm(q["base_pos"][:2] - q["handle_pos"][:2]) < ph.reach_distance,
            both,
            jnp.linalg.norm(q["cart_pos"][:2] - info.goal[:2]) < ph.near_goal,
            self._parked(q, info),
        ])
        lost = (info.phase >= PUSH) & ~jnp.any(q["hands_contact"])
        return self._advance(info, reached, jnp.where(lost, GRASP, -1))

    def _count_grip(self, q: dict[str, jax.Array], info: PushInfo) -> PushInfo:
        """The grip bookkeeping of a step: counted from the step after the one that reached
        the push phase (``max_phase`` of the step before)."""
        pushing = (info.max_phase >= PUSH).astype(jnp.float32)
        both = jnp.all(q["hands_contact"]).astype(jnp.float32)
        return info.replace(push_steps=info.push_steps + pushing,
                            grip_steps=info.grip_steps + pushing * both)

    def update_info(self, q: dict[str, jax.Array], info: PushInfo, t: jax.Array
                    ) -> tuple[PushInfo, jax.Array]:
        """The task state after a step that reached ``q`` at ``t`` s into the episode, and
        whether the task succeeded on it (also run on native MuJoCo states)."""
        info = self._count_grip(q, info)
        phase, success = self.next_phase(q, info)
        return info.replace(phase=phase, max_phase=jnp.maximum(info.max_phase, phase),
                            succeeded=info.succeeded | success,
                            success_time=jnp.where(success, t, info.success_time)), success

    # ----------------------------------------------------------------- observations

    def _object_parts(self, q: dict[str, jax.Array], info: PushInfo) -> dict[str, jax.Array]:
        rot, base = q["rot"], q["base_pos"]
        relative = info.goal_yaw - q["yaw"]
        return {
            "handle_pos": obj.in_frame(q["handle_pos"], base, rot),
            "cart_rot": obj.rot6(rot.T @ q["cart_rot"]),
            "cart_lin_vel": rot.T @ q["cart_lin_vel"],
            "goal": obj.in_frame(info.goal, base, rot),
            "goal_heading": jnp.stack([jnp.cos(relative), jnp.sin(relative)]),
        }

    def _critic_parts(self, q: dict[str, jax.Array], info: PushInfo) -> dict[str, jax.Array]:
        return {"cart_ang_vel": q["rot"].T @ q["cart_ang_vel"], "cart_mass": info.cart_mass[None],
                "rolling": info.rolling[None], "grip_share": self._grip_share(info)[None]}

    # ----------------------------------------------------------------- rewards

    def _task_signals(self, q: dict[str, jax.Array], info: PushInfo, before: PushInfo
                      ) -> dict[str, jax.Array]:
        """The quantities the push terms read, under their argument names."""
        half_width = self.config.layout.cart.handle_half_width
        cart_left = q["cart_rot"][:, 1]
        # Grip points on the bar, 30% in from its ends; the left hand's on the cart's left
        # (the robot faces along the cart's heading while pushing).
        grips = q["handle_pos"] + 0.7 * half_width * self._hand_sign[:, None] * cart_left
        forward = q["cart_rot"][:2, 0]
        stand = q["handle_pos"][:2] - 0.8 * self.config.phase.reach_distance * forward
        goal_xy = jnp.where(info.phase >= PUSH, info.goal[:2], q["handle_pos"][:2])
        return {
            "base_xy": q["base_pos"][:2], "stand_xy": stand,
            "goal_xy": goal_xy, "cart_goal_xy": info.goal[:2],
            "hands_pos": q["hands_pos"], "grips_pos": grips, "hands_contact": q["hands_contact"],
            "object_xy": q["cart_pos"][:2], "object_lin_vel": q["cart_lin_vel"],
            "object_yaw": q["cart_yaw"], "target_yaw": info.goal_yaw,
            "object_lin_acc": q["cart_lin_acc"],
        }

    def _task_metrics(self, q: dict[str, jax.Array], info: PushInfo, ended: jax.Array
                      ) -> dict[str, jax.Array]:
        return {"cart_to_goal": jnp.linalg.norm(q["cart_pos"][:2] - info.goal[:2]),
                "grip_share": self._grip_share(info), "grip_share@w": ended}

    def export_meta(self) -> dict[str, Any]:
        return {**super().export_meta(), "task": "push",
                "cart": dataclasses.asdict(self.config.layout.cart),
                "phase_rules": dataclasses.asdict(self.config.phase)}
