"""Carry a box: walk to a table, grasp the box with both hands, lift it, carry it to a target
and put it down there. A multi-phase loco-manipulation task on any robot of
``jaxloco/robots/`` with a ``hands`` collider set.

Scene (``jaxloco.sim.objects``): a free box and two fixtures, the pick table and the place
target (a second table, or a patch of floor: a fixture sunk until its top is at 0). Every
reset draws the layout relative to where the robot stands: the box on the pick table ahead of
the robot, the target some metres from it to a side or behind, the box's mass and friction,
the table heights. How far and how heavy grow with each env's stage (a curriculum from its
running success rate, ``curriculum.stage``): stage 0 is a light box within reach and a target
beside the table, the last stage the full ranges. A reverse curriculum on top: a share of the
episodes (half at stage 0, none at the last) start with the box already in both hands, in the
carry phase (the arms in a holding pose that ``holding.holding_pose`` solves for the robot),
anywhere along the carry from the pick table to the target (``held_progress``), so that
putting the box down, then carrying it, are practised before the whole task succeeds.

Phases (``jaxloco.tasks.phases``): approach (base within ``reach_distance`` of the box),
grasp (both hands touch it), lift (raised ``lift_height`` above where it lay, both hands on
it; losing a hand goes back to grasp), carry (within ``near_target`` of the target, in xy),
place (resting on the target: success). The phase is observed; the reward table gates its
terms to phases (``Term.phases``), and its locomotion terms count in every phase.

Episode ends: success (terminal, with the completion bonus), a drop (the box on the floor
away from the target), a fall (base height, tilt, torso contact) or walking into a table's
footprint (the fixtures do not touch the robot in the training model), or the time limit. The
drop's penalty is also paid by a fall or a walk into a table with the box lifted (the box is
lost either way).
The policy sees the robot's proprioception, the box pose, the two table tops and the
target in the base frame, the phase and its hands' contacts; the critic also sees the box's
velocity, mass and friction and the stage.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import State
from flax import struct
from mujoco import mjx

from jaxloco import math as jmath
from jaxloco.sim import objects as obj
from jaxloco.sim.env import SimInfo
from jaxloco.tasks import holding
from jaxloco.tasks.manipulation import (LOCOMOTION_TERMS, ManipulationConfig,  # noqa: F401
                                        ManipulationTask, Span, StageConfig, locomotion_terms)
from jaxloco.tasks.rewards import Term

PHASES = ("approach", "grasp", "lift", "carry", "place")
APPROACH, GRASP, LIFT, CARRY, PLACE = range(len(PHASES))


@dataclasses.dataclass(frozen=True)
class LayoutConfig:
    """What each reset draws (uniformly, within the env's stage's ranges)."""

    box_half_size: tuple[float, float, float] = (0.15, 0.15, 0.1)
    """The box, 0.3 x 0.3 x 0.2 m."""
    table_half_xy: tuple[float, float] = (0.3, 0.4)
    """Both tables' tops, 0.6 m deep and 0.8 m wide."""
    box_mass: Span = Span((1.0, 2.0), (1.0, 8.0))
    """kg."""
    box_friction: Span = Span((0.8, 0.8), (0.5, 1.0))
    box_distance: Span = Span((0.5, 0.5), (1.0, 2.0))
    """Robot base to box centre, along the robot's heading, m."""
    box_lateral: Span = Span((0.0, 0.0), (-0.3, 0.3))
    """Box centre sideways of the robot's heading, m."""
    table_height: Span = Span((0.8, 0.8), (0.7, 0.9))
    """Pick table top (and a target table's top), m."""
    target_distance: Span = Span((1.0, 1.4), (2.0, 5.0))
    """Box to target, in xy, m."""
    target_bearing: Span = Span((1.4, 1.8), (1.2, math.pi))
    """|Angle| from the robot's heading of the direction box -> target (0: beyond the
    table, pi: back past the robot); its side is drawn at random, rad."""
    target_floor_share: Span = Span((0.0, 0.0), (0.5, 0.5))
    """Share of targets on the floor instead of a second table (only the upper end counts)."""
    held_share: Span = Span((0.5, 0.5), (0.0, 0.0))
    """Share of episodes that start with the box already in both hands, in the carry phase,
    the robot a step back from the pick table or further along the carry (``held_progress``;
    only the upper end counts): a reverse curriculum, half of the stage-0 episodes, none at
    the full stage."""
    held_progress: Span = Span((0.0, 1.0), (0.0, 1.0))
    """How far along the carry a held start begins, drawn uniformly in this range: 0 a step
    back from the pick table, facing it (the carry's start), 1 where the carry ends (facing
    the target, the box over it); between, the base and its heading interpolated. A reverse
    curriculum within the held starts: the near end asks only for putting the box down, the
    far end for the whole carry. A start whose base would come within 0.15 m of a table's
    footprint begins at the carry's end instead (the line cuts the pick table's corner: 15%
    of stage 0's held starts); where the held box would not clear both tables' tops by 1 cm,
    the held start begins at the carry's start."""
    hold_height: float = 0.22
    """The held box's centre above the base at such a start, m (``holding.holding_pose``
    solves the arms for it; 0.22 m puts a box off a 0.8 m table 0.1 m above where it lay)."""
    hold_reach: tuple[float, float] = (0.25, 0.45)
    """How far ahead of the base the held box's centre may be, m (the solve picks)."""


@dataclasses.dataclass(frozen=True)
class PhaseConfig:
    """The measured conditions that move the phase on, and success."""

    reach_distance: float = 0.6
    """Approach ends when the base is this close to the box, in xy, m."""
    lift_height: float = 0.05
    """Lift ends when the box is this much higher than it lay (both hands on it), m."""
    near_target: float = 0.3
    """Carry ends when the box is this close to the target, in xy, m."""
    place_tolerance: float = 0.1
    """Success: box centre within this of the target in xy, m, ..."""
    rest_tolerance: float = 0.015
    """... lying on a face: its centre within this of that face's half size above the
    target's top, m (a box tipped by 12 degrees onto a corner sits 2.9 cm higher), ..."""
    rest_tilt: float = 0.26
    """... its most nearly vertical axis within this of the vertical, rad (15 degrees), ..."""
    rest_speed: float = 0.2
    """... and slower than this, m/s."""
    drop_height: float = 0.03
    """The box is dropped when its bottom is this low above the floor away from the target."""
    table_margin: float = 0.05
    """The base may not come closer than this to a table's footprint, m."""
    contact_tolerance: float = 0.005
    """A hand touches the box when their contact distance is below this, m."""


def carry_rewards(locomotion: dict[str, Term] | None = None) -> dict[str, Term]:
    """The phase terms (gated to their phases) and the locomotion-quality rows of a velocity
    reward table (default Isaac Lab's humanoid one; a robot's task file passes its own), in
    every phase. Weights are per second (times dt per step, as every jaxloco table)."""
    a, g, l, c, p = range(len(PHASES))
    return {
        "approach": Term("point_to_target_exp", 1.0, {"std": 0.5},
                         inputs={"point": "base_xy", "target": "stand_xy"}, phases=(a,)),
        "face_goal": Term("heading_to_target_cos", 0.3,
                          inputs={"target_xy": "goal_xy"}),
        "reach": Term("hands_to_grips_exp", 1.0, {"std": 0.2}, phases=(a, g, l)),
        "grasp": Term("both_hands_contact", 1.0, phases=(g, l, c, p)),
        "lift": Term("object_lift_clipped", 2.0, {"lift_height": 0.1}, phases=(l, c)),
        "carry": Term("point_to_target_exp", 2.0, {"std": 2.0},
                      inputs={"point": "object_xy", "target": "target_xy"}, phases=(c, p)),
        # the box's speed towards the target: a 1.2 m carry is worth as much at its start
        # as at its end (the exp term above alone barely changes over the first metre)
        "carry_progress": Term("object_progress_clipped", 2.0, {"max_speed": 0.5},
                               phases=(c,)),
        "place": Term("point_to_target_exp", 3.0, {"std": 0.5},
                      inputs={"point": "object_pos", "target": "target_pos"}, phases=(p,)),
        "object_speed": Term("object_speed_l2", -0.1, phases=(l, c, p)),
        "success": Term("task_success", 1000.0),
        "drop": Term("object_dropped", -500.0),
        **locomotion_terms(locomotion),
    }


@dataclasses.dataclass(frozen=True)
class CarryConfig(ManipulationConfig):
    """Everything the carry task is made of (the shared fields are ManipulationConfig's)."""

    layout: LayoutConfig = LayoutConfig()
    phase: PhaseConfig = PhaseConfig()
    rewards: dict[str, Term] = dataclasses.field(default_factory=carry_rewards)


@struct.dataclass
class CarryInfo:
    """The carry task's per-env state; fixed shapes, created in ``reset``."""

    phase: jax.Array          # [] int32 current phase
    max_phase: jax.Array      # [] int32 furthest phase reached this episode
    stage: jax.Array          # [] int32 curriculum stage of this episode
    success_rate: jax.Array   # [] running success rate (the stage curriculum's)
    box_start_z: jax.Array    # [] box centre height at reset, m
    table: jax.Array          # [3] pick table top centre, world
    target: jax.Array         # [3] where the box centre rests when placed, world
    target_top: jax.Array     # [] height of the target's surface, m
    table_yaw: jax.Array      # [] the pick table's yaw (the robot's at reset), rad
    target_table: jax.Array   # [2] the target table's (or floor patch's) centre, world xy
    target_yaw: jax.Array     # [] its yaw: its near edge faces the box's start, rad
    box_mass: jax.Array       # []
    box_friction: jax.Array   # []
    succeeded: jax.Array      # [] bool, latched
    dropped: jax.Array        # [] bool, latched
    success_time: jax.Array   # [] s from reset to success (-1 while not)
    held: jax.Array           # [] bool: the episode started with the box in hand
    progress: jax.Array       # [] how far along the carry a held start began (0..1); -1: none


class CarryTask(ManipulationTask):
    """Carry a box from one table to a target, with phases and a stage curriculum."""

    BOX, TABLE, TARGET = "box", "pick_table", "place_target"
    PHASE_NAMES = PHASES
    OBJECT_LAYOUT = (("box_pos", 3), ("box_rot", 6), ("table", 3), ("target", 3))
    CRITIC_LAYOUT = (("box_lin_vel", 3), ("box_ang_vel", 3), ("box_mass", 1),
                     ("box_friction", 1))
    NOISY = ("box_pos", "table", "target")
    TASK_SIGNALS = ("base_xy", "stand_xy", "goal_xy", "hands_pos", "grips_pos",
                    "hands_contact", "object_height_gain", "object_xy", "target_xy",
                    "object_pos", "target_pos", "object_lin_vel", "dropped")
    TASK_METRICS = ("box_to_target", "held_start", "episode_success_from_table",
                    "episode_success_from_table@w", "episode_max_phase_from_table",
                    "episode_max_phase_from_table@w", "episode_success_held_far",
                    "episode_success_held_far@w", "episode_success_held_near",
                    "episode_success_held_near@w")
    FAILURES = ("dropped", "fell", "into_table")
    BIN = ("box_mass", "box kg", (1.0, 2.75, 4.5, 6.25, 8.0))

    def __init__(self, config: CarryConfig = CarryConfig(), **kwargs):
        super().__init__(config, **kwargs)
        self.box = obj.free_object_ids(self.mj_model, self.BOX)
        self._table_mocap = obj.mocap_index(self.mj_model, self.TABLE)
        self._target_mocap = obj.mocap_index(self.mj_model, self.TARGET)
        self._box_geom = np.array([self.box.geom])
        self._check_rewards()
        self.hold = self._holding_pose()

    def _holding_pose(self) -> holding.Hold | None:
        """The arms' pose with the box in both hands (for the starts with the box held; None
        when no stage has any)."""
        lay, robot = self.config.layout, self.robot
        if max(lay.held_share.easy[1], lay.held_share.full[1]) <= 0.0:
            return None
        if "arms" not in robot.groups:
            raise ValueError(f"robot {robot.name} has no 'arms' joint group to hold the box with")
        arms = np.flatnonzero(robot.group_mask("arms"))
        default = np.asarray(robot.default_pose)
        hold = holding.holding_pose(
            self.mj_model, self.ids.qpos_adr, arms, default, self.ids.soft_lower,
            self.ids.soft_upper, self.spawn_height, self._hands, self._hand_sign,
            lay.box_half_size, lay.hold_height, lay.hold_reach)
        # The arms and the waist (the joints above the hips) hold the pose up against
        # gravity and a box of stage 0's mean mass, the stage with most held starts.
        upper = np.flatnonzero(sum(robot.group_mask(g) for g in ("arms", "torso")
                                   if g in robot.groups))
        return holding.with_support(
            hold, self.mj_model, self.ids.qpos_adr, self.ids.qvel_adr, default,
            self.spawn_height, self._hands, upper, np.asarray(robot.array("kp")),
            float(np.mean(lay.box_mass.easy)))

    # ----------------------------------------------------------------- scene

    def add_to_scene(self, spec: mujoco.MjSpec) -> None:
        lay = self.config.layout
        obj.add_free_box(spec, self.BOX, lay.box_half_size, mass=float(np.mean(
            lay.box_mass.full)))
        obj.add_fixture_box(spec, self.TABLE, lay.table_half_xy)
        obj.add_fixture_box(spec, self.TARGET, lay.table_half_xy, rgba=(0.3, 0.6, 0.35, 1.0))
        # The torso's shapes block the box (the arms and legs do not, in the training model).
        obj.collide_with_objects(spec, self.robot.torso_body)

    def _scene_reset(self, rng: jax.Array, data: mjx.Data, sim: SimInfo,
                     cur: dict[str, jax.Array]) -> tuple[mjx.Data, dict[str, jax.Array]]:
        lay = self.config.layout
        d = self.difficulty(cur["stage"])
        keys = jax.random.split(rng, 12)
        yaw = jmath.yaw_of(data.qpos[3:7])
        heading = jnp.stack([jnp.cos(yaw), jnp.sin(yaw)])
        left = jnp.stack([-jnp.sin(yaw), jnp.cos(yaw)])
        base_xy = data.qpos[:2]
        distance = self._draw(keys[0], lay.box_distance, d)
        box_xy = base_xy + distance * heading + self._draw(keys[1], lay.box_lateral, d) * left
        top = self._draw(keys[2], lay.table_height, d)
        # The box lies 5 cm in from the table's near edge.
        inset = lay.table_half_xy[0] - lay.box_half_size[0] - 0.05
        table_xy = box_xy + inset * heading
        # A held start: the box in both hands (the arms in the holding pose); the robot steps
        # back where the held box's front face would come within 5 cm of the pick table's
        # near edge (``distance + inset - table_half_x`` ahead of the robot).
        held, f = jnp.zeros((), bool), -jnp.ones(())
        if self.hold is not None:
            held = self._chance(keys[10], lay.held_share, d)
            front = self.hold.box_offset[0] + lay.box_half_size[0]
            edge = distance + inset - lay.table_half_xy[0]
            back = jnp.maximum(0.0, front + 0.05 - edge)
            base_xy = jnp.where(held, base_xy - back * heading, base_xy)
        bearing = self._draw(keys[3], lay.target_bearing, d) * jnp.where(
            jax.random.bernoulli(keys[4]), 1.0, -1.0)
        direction = jmath.rotate_z(jnp.concatenate([heading, jnp.zeros(1)]), bearing)[:2]
        target_xy = box_xy + self._draw(keys[5], lay.target_distance, d) * direction
        # The target table faces the way the box comes from, and the box is to rest 5 cm in
        # from its near edge, as it lay on the pick table: putting it down asks no longer a
        # reach than picking it up.
        target_yaw = yaw + bearing
        target_table = target_xy + inset * direction
        on_floor = self._chance(keys[6], lay.target_floor_share, d)
        # A target table that would stand within 0.3 m of the robot's start moves 1.5 m
        # further out (a floor target can be walked on).
        covers = self._in_footprint(base_xy, target_table, target_yaw, 0.3) & ~on_floor
        target_xy = jnp.where(covers, target_xy + 1.5 * direction, target_xy)
        target_table = jnp.where(covers, target_table + 1.5 * direction, target_table)
        target_top = jnp.where(on_floor, 0.0, self._draw(keys[7], lay.table_height, d))
        half_z = lay.box_half_size[2]
        a = self.box.qpos_adr
        box_pos = jnp.concatenate([box_xy, (top + half_z)[None]])
        quat = jmath.yaw_quat(yaw)
        qpos, box_quat = data.qpos, quat
        if self.hold is not None:
            # Where along the carry the held start begins (``held_progress``).
            reach, lift = self.hold.box_offset[0], self.hold.box_offset[2]
            end_xy = target_xy - reach * direction
            along = lambda f: base_xy + f * (end_xy - base_xy)  # noqa: E731
            f = self._draw(keys[11], lay.held_progress, d)
            near = self._in_footprint(along(f), table_xy, yaw, 0.15) | (
                ~on_floor & self._in_footprint(along(f), target_table, target_yaw, 0.15))
            clears = qpos[2] + lift - half_z > jnp.maximum(top, target_top) + 0.01
            f = jnp.where(clears, jnp.where(near, 1.0, f), 0.0)
            held_yaw, held_xy = yaw + f * bearing, along(f)
            held_quat = jmath.yaw_quat(held_yaw)
            base_xy = jnp.where(held, held_xy, base_xy)
            qpos = qpos.at[3:7].set(jnp.where(held, held_quat, qpos[3:7]))
            arms = self.ids.qpos_adr[self.hold.joints]
            qpos = qpos.at[arms].set(jnp.where(held, jnp.asarray(self.hold.angles), qpos[arms]))
            ahead = jnp.stack([jnp.cos(held_yaw), jnp.sin(held_yaw)])
            in_hands = jnp.concatenate([held_xy + reach * ahead, (qpos[2] + lift)[None]])
            box_pos = jnp.where(held, in_hands, box_pos)
            box_quat = jnp.where(held, held_quat, quat)
        qpos = qpos.at[0:2].set(base_xy).at[a:a + 3].set(box_pos).at[a + 3:a + 7].set(box_quat)
        mocap_pos = data.mocap_pos.at[self._table_mocap].set(obj.fixture_mocap_pos(table_xy, top))
        mocap_pos = mocap_pos.at[self._target_mocap].set(
            obj.fixture_mocap_pos(target_table, target_top))
        mocap_quat = data.mocap_quat.at[self._table_mocap].set(quat).at[self._target_mocap].set(
            jmath.yaw_quat(target_yaw))
        scene = {
            "table": jnp.concatenate([table_xy, top[None]]),
            "target": jnp.concatenate([target_xy, (target_top + half_z)[None]]),
            "target_top": target_top, "box_start_z": top + half_z, "table_yaw": yaw,
            "target_table": target_table, "target_yaw": target_yaw,
            "box_mass": self._draw(keys[8], lay.box_mass, d),
            "box_friction": self._draw(keys[9], lay.box_friction, d), "held": held,
            "progress": jnp.where(held, f, -1.0),
        }
        return data.replace(qpos=qpos, mocap_pos=mocap_pos, mocap_quat=mocap_quat), scene

    def _joint_hold(self) -> np.ndarray | None:
        """[J] the joint action that holds the box still (``Hold.action``); in hierarchical
        mode only the task's joints' entries (the walker drives the rest, the waist too
        unless it is a task joint, without its support). None without held starts."""
        if self.hold is None:
            return None
        robot = self.robot
        hold = self.hold.action(np.asarray(robot.default_pose), robot.action_scale,
                                robot.num_joints)
        return hold if self.walker is None else hold * self.walker.mask

    @property
    def nominal_action(self) -> np.ndarray | None:
        """[A] the policy action that holds the box still: where a fresh policy's mean starts
        (``ppo.init_at_nominal``), so that it holds a box it starts with and reaches for one
        on a table with its hands a box's width apart, not with its arms down. Hierarchical
        mode: a zero (standing) command and the task joints' hold."""
        hold = self._joint_hold()
        if hold is None or self.walker is None:
            return hold
        return np.concatenate([np.zeros(3, np.float32), hold[self.walker.task_index]])

    def _start_action(self, scene: dict[str, jax.Array]) -> jax.Array | None:
        """A held start begins as if the hold action had been sent already: an action
        delay's first applied action and the observed last action hold the box, not the
        default pose's arms-down targets (``_joint_hold``)."""
        hold = self._joint_hold()
        return None if hold is None else jnp.where(scene["held"], jnp.asarray(hold), 0.0)

    def _task_model(self, model: mjx.Model, info: CarryInfo) -> mjx.Model:
        box = self.box
        base_mass = float(self.mj_model.body_mass[box.body])
        scale = info.box_mass / base_mass
        return model.replace(
            body_mass=model.body_mass.at[box.body].set(info.box_mass),
            body_inertia=model.body_inertia.at[box.body].set(
                jnp.asarray(self.mj_model.body_inertia[box.body]) * scale),
            geom_friction=model.geom_friction.at[box.geom, 0].set(info.box_friction))

    # ----------------------------------------------------------------- quantities

    def _quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        q = super()._quantities(data)
        pos, rot = obj.object_pose(data.qpos, self.box)
        v = self.box.qvel_adr
        contact = data._impl.contact
        q.update({
            "box_pos": pos, "box_rot": rot,
            "box_lin_vel": data.qvel[v:v + 3], "box_ang_vel": rot @ data.qvel[v + 3:v + 6],
            "hands_pos": data.geom_xpos[self._hands],
            "hands_contact": self.hands_touching(contact, self._box_geom),
            "base_pos": data.qpos[0:3],
        })
        return q

    def _in_footprint(self, point: jax.Array, center: jax.Array, yaw: jax.Array,
                      margin: float) -> jax.Array:
        """A point inside a table's footprint (centre, yaw), grown by ``margin`` (xy only)."""
        hx, hy = self.config.layout.table_half_xy
        local = jmath.rotate_z(point[:2] - center[:2], -yaw)
        return (jnp.abs(local[0]) < hx + margin) & (jnp.abs(local[1]) < hy + margin)

    def _box_bottom(self, q: dict[str, jax.Array]) -> jax.Array:
        return obj.box_lowest_z(q["box_pos"], q["box_rot"], self.config.layout.box_half_size)

    def _placed(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        """The box rests on the target on one of its faces: near its centre, a face down (not
        tilted past ``rest_tilt``) with its centre that face's half size above the target's
        top (a box tipped on a corner or an edge sits higher), nearly still."""
        ph = self.config.phase
        near = jnp.linalg.norm(q["box_pos"][:2] - info.target[:2]) < ph.place_tolerance
        # rot[2, k]: the box's k-th axis's vertical component; the most vertical is the one
        # it would lie along
        up = jnp.abs(q["box_rot"][2, :])
        half = jnp.asarray(self.config.layout.box_half_size)[jnp.argmax(up)]
        resting = jnp.abs(q["box_pos"][2] - half - info.target_top) < ph.rest_tolerance
        flat = jnp.max(up) > math.cos(ph.rest_tilt)
        slow = jnp.linalg.norm(q["box_lin_vel"]) < ph.rest_speed
        return near & resting & flat & slow

    def _dropped(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        """The box on the floor, outside a floor target's patch (a box set down on the patch
        but not yet placed is not dropped; a table target has no patch on the floor)."""
        on_floor = self._box_bottom(q) < self.config.phase.drop_height
        on_patch = (info.target_top <= 0.0) & self._in_footprint(
            q["box_pos"], info.target_table, info.target_yaw, 0.0)
        return on_floor & ~on_patch & ~self._placed(q, info)

    def _in_table(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        """The base inside a table's footprint (grown by the margin); a floor target is
        walkable."""
        margin = self.config.phase.table_margin
        pick = self._in_footprint(q["base_pos"], info.table, info.table_yaw, margin)
        target = self._in_footprint(q["base_pos"], info.target_table, info.target_yaw, margin)
        return pick | ((info.target_top > 0.0) & target)

    # ----------------------------------------------------------------- reset and step

    def _task_reset(self, rng: jax.Array, data: mjx.Data, q: dict[str, jax.Array],
                    sim: SimInfo, cur: dict[str, jax.Array], scene: dict[str, jax.Array]
                    ) -> tuple[CarryInfo, dict[str, jax.Array]]:
        start = jnp.where(scene["held"], CARRY, APPROACH).astype(jnp.int32)
        info = CarryInfo(
            phase=start, max_phase=start,
            stage=cur["stage"], success_rate=cur["success_rate"],
            box_start_z=scene["box_start_z"], table=scene["table"], target=scene["target"],
            target_top=scene["target_top"], table_yaw=scene["table_yaw"],
            target_table=scene["target_table"], target_yaw=scene["target_yaw"],
            box_mass=scene["box_mass"],
            box_friction=scene["box_friction"], succeeded=jnp.zeros((), bool),
            dropped=jnp.zeros((), bool), success_time=-jnp.ones(()), held=scene["held"],
            progress=scene["progress"])
        return info, self._observe(q, info, sim, sim.last_action, noise_key=None)

    def next_curriculum(self, state: State, rng: jax.Array) -> dict[str, jax.Array]:
        """The stage rule on the episodes that started with the box on the table: one that
        started with it in hand leaves the stage and the running rate as they were (it is the
        easier part of the task, and would move envs up without the rest)."""
        cur = super().next_curriculum(state, rng)
        info = state.info["task"]
        cur["stage"] = jnp.where(info.held, info.stage, cur["stage"])
        cur["success_rate"] = jnp.where(info.held, info.success_rate, cur["success_rate"])
        return cur

    def _done(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        return self._placed(q, info) & (info.phase == PLACE)

    def failures(self, q: dict[str, jax.Array], info: CarryInfo) -> dict[str, jax.Array]:
        return {"dropped": info.dropped | self._dropped(q, info), "fell": self._fell(q, info),
                "into_table": self._in_table(q, info)}

    def _reached(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        """[P] bool: the goal of each phase, measured now."""
        ph = self.config.phase
        both = jnp.all(q["hands_contact"])
        return jnp.stack([
            jnp.linalg.norm(q["base_pos"][:2] - q["box_pos"][:2]) < ph.reach_distance,
            both,
            both & (q["box_pos"][2] - info.box_start_z > ph.lift_height),
            jnp.linalg.norm(q["box_pos"][:2] - info.target[:2]) < ph.near_target,
            self._placed(q, info),
        ])

    def next_phase(self, q: dict[str, jax.Array], info: CarryInfo
                   ) -> tuple[jax.Array, jax.Array]:
        """(the phase after this step, whether the task succeeds on it): one phase on when
        the current one's goal is reached, back to grasp when a hand lets go while lifting;
        success when the place phase's goal (resting on the target) is reached."""
        reached = self._reached(q, info)
        lost = (info.phase == LIFT) & ~jnp.all(q["hands_contact"])
        return self._advance(info, reached, jnp.where(lost, GRASP, -1))

    def update_info(self, q: dict[str, jax.Array], info: CarryInfo, t: jax.Array
                    ) -> tuple[CarryInfo, jax.Array]:
        """The task state after a step that reached ``q`` at ``t`` s into the episode, and
        whether the task succeeded on it (also run on native MuJoCo states)."""
        phase, success = self.next_phase(q, info)
        dropped = self._dropped(q, info)
        return info.replace(
            phase=phase, max_phase=jnp.maximum(info.max_phase, phase),
            succeeded=info.succeeded | success, dropped=info.dropped | dropped,
            success_time=jnp.where(success, t, info.success_time)), success

    # ----------------------------------------------------------------- observations

    def _goal_xy(self, q: dict[str, jax.Array], info: CarryInfo) -> jax.Array:
        """Where the robot should be heading: the box until it is lifted, then the target."""
        return jnp.where(info.phase >= CARRY, info.target[:2], q["box_pos"][:2])

    def _object_parts(self, q: dict[str, jax.Array], info: CarryInfo) -> dict[str, jax.Array]:
        rot, base = q["rot"], q["base_pos"]
        return {
            "box_pos": obj.in_frame(q["box_pos"], base, rot),
            "box_rot": obj.rot6(rot.T @ q["box_rot"]),
            "table": obj.in_frame(info.table, base, rot),
            "target": obj.in_frame(info.target, base, rot),
        }

    def _critic_parts(self, q: dict[str, jax.Array], info: CarryInfo) -> dict[str, jax.Array]:
        rot = q["rot"]
        return {"box_lin_vel": rot.T @ q["box_lin_vel"], "box_ang_vel": rot.T @ q["box_ang_vel"],
                "box_mass": info.box_mass[None], "box_friction": info.box_friction[None]}

    # ----------------------------------------------------------------- rewards

    def _task_signals(self, q: dict[str, jax.Array], info: CarryInfo, before: CarryInfo
                      ) -> dict[str, jax.Array]:
        """The quantities the carry terms read, under their argument names."""
        box = q["box_pos"]
        half_y = self.config.layout.box_half_size[1]
        left = jnp.stack([-jnp.sin(q["yaw"]), jnp.cos(q["yaw"]), 0.0])
        # Grip points: the middle of the box's two sides as the robot sees them, out by the
        # hand shape's radius; the left hand's on the robot's left.
        radius = float(self.mj_model.geom_size[self._hands[0], 0])
        grips = box + (half_y + radius) * self._hand_sign[:, None] * left
        away = q["base_pos"][:2] - box[:2]
        away = away / jnp.maximum(jnp.linalg.norm(away), 1e-6)
        # Ending the episode with the box lifted off its table (a fall, or walking into a
        # table) loses it as surely as letting go, and costs the drop's penalty too: else a
        # policy that cannot yet hold the box learns to end the episode before the box
        # reaches the floor (that is cheaper, and comes sooner).
        carried = (info.phase >= CARRY) & ~info.succeeded
        ended = self._fell(q, info) | self._in_table(q, info)
        lost = ~before.dropped & (info.dropped | (carried & ended))
        return {
            "base_xy": q["base_pos"][:2],
            "stand_xy": box[:2] + 0.8 * self.config.phase.reach_distance * away,
            "goal_xy": self._goal_xy(q, info),
            "hands_pos": q["hands_pos"], "grips_pos": grips,
            "hands_contact": q["hands_contact"],
            "object_height_gain": box[2] - info.box_start_z,
            "object_xy": box[:2], "target_xy": info.target[:2],
            "object_pos": box, "target_pos": info.target,
            "object_lin_vel": q["box_lin_vel"], "dropped": lost,
        }

    def _task_metrics(self, q: dict[str, jax.Array], info: CarryInfo, ended: jax.Array
                      ) -> dict[str, jax.Array]:
        """The box's distance to the target; the share of envs in a held start; the success
        and furthest phase of the episodes that ended this iteration having started with the
        box on the table (the whole task: ``episode_success`` and ``episode_max_phase`` count
        the held starts too, which start in the carry phase); the success of those that
        started with it in hand in the first third of the carry ("far" from the target) and
        in the last third ("near"), to follow the reverse curriculum."""
        table = jnp.where(info.held, 0.0, ended)
        success = info.succeeded.astype(jnp.float32)
        far = jnp.where(info.held & (info.progress < 1.0 / 3.0), ended, 0.0)
        near = jnp.where(info.held & (info.progress >= 2.0 / 3.0), ended, 0.0)
        return {"box_to_target": jnp.linalg.norm(q["box_pos"][:2] - info.target[:2]),
                "held_start": info.held.astype(jnp.float32),
                "episode_success_from_table": success,
                "episode_success_from_table@w": table,
                "episode_max_phase_from_table": info.max_phase.astype(jnp.float32),
                "episode_max_phase_from_table@w": table,
                "episode_success_held_far": success, "episode_success_held_far@w": far,
                "episode_success_held_near": success, "episode_success_held_near@w": near}

    def export_meta(self) -> dict[str, Any]:
        lay = self.config.layout
        return {
            **super().export_meta(),
            "task": "carry",
            "box_half_size": list(lay.box_half_size),
            "table_half_xy": list(lay.table_half_xy),
            "phase_rules": dataclasses.asdict(self.config.phase),
        }
