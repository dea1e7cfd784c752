"""Velocity tracking: a task on any biped of ``jaxloco/robots/``.

``VelocityTask`` owns the commands (Isaac Lab's UniformVelocityCommand with heading mode),
the observations (policy, noisy; critic, clean plus privileged), the reward table, the
terminations, the per-env ``VelocityInfo`` and the terrain-level and command curricula. The
physics (model, PD actuation, resets, terrain, randomisation, pushes) is ``RobotEnv``'s.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State
from flax import struct
from mujoco import mjx

from jaxloco import config as cfglib
from jaxloco import math as jmath
from jaxloco import precision
from jaxloco.sim import terrain as T
from jaxloco.sim.env import RobotEnv, SimConfig, SimInfo
from jaxloco.tasks import curriculum
from jaxloco.tasks import rewards as R
from jaxloco.tasks.rewards import Term


@dataclasses.dataclass(frozen=True)
class UpperBodyConfig:
    """Episodes in which a joint group (the arms) follows random targets instead of the policy,
    with a payload on each of its end links: a walker for the hierarchical tasks, whose task
    policy takes the arms and puts a box in the hands (HOMIE's and AMO's lower-body
    training). Off by default (``share`` 0: nothing of it is traced)."""

    share: float = 0.0
    """Share of episodes so driven, drawn at reset; 0: none."""
    joints: str = "arms"
    """The joint group (a robot's group, or a union such as torso+arms)."""
    reach: float = 0.5
    """Each target is drawn uniformly between default + reach x (soft limit - default) on
    either side, in each joint."""
    resample_time: float = 2.0
    """Seconds between targets; the first is drawn at reset, from the default pose."""
    ramp_time: float = 0.5
    """Seconds over which the joints' targets move, linearly, from the last target to the new."""
    payload: tuple[float, float] = (0.0, 0.0)
    """Mass added to each end link of the group (the bodies of its joints that move none of
    its other joints: the G1's wrists), kg, drawn per episode in those episodes."""


@dataclasses.dataclass(frozen=True)
class CommandConfig:
    """Velocity command ranges and sampling (Isaac Lab's UniformVelocityCommand)."""

    lin_vel_x: tuple[float, float] = (0.0, 1.0)
    """Forward velocity range, m/s."""
    lin_vel_y: tuple[float, float] = (0.0, 0.0)
    """Lateral velocity range, m/s."""
    ang_vel_z: tuple[float, float] = (-1.0, 1.0)
    """Yaw rate range, rad/s (also the clip of the heading controller)."""
    heading_command: bool = True
    """If true, yaw rate follows a sampled heading: w_z = clip(k * wrap(heading - yaw))."""
    heading_stiffness: float = 0.5
    """k of the heading controller."""
    standing_share: float = 0.02
    """Share of commands that are all zero (standing still)."""
    resample_time: float = 10.0
    """Seconds between command resamples."""


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    """Additive uniform noise U(-n, n) on the policy observation (none on the critic's)."""

    enabled: bool = True
    lin_vel: float = 0.1
    ang_vel: float = 0.2
    gravity: float = 0.05
    joint_pos: float = 0.01
    joint_vel: float = 1.5


def proprioception(q: dict[str, jax.Array], joint_offset: jax.Array, default_pose: jax.Array,
                   last_action: jax.Array) -> dict[str, jax.Array]:
    """The robot's own observation parts, by name: base velocities and gravity in the base
    frame, joint positions (measured, encoder offset included) relative to the default pose,
    joint velocities and the last action."""
    return {
        "base_lin_vel": q["base_lin_vel"], "base_ang_vel": q["base_ang_vel"],
        "projected_gravity": q["projected_gravity"],
        "joint_pos": q["joint_pos"] + joint_offset - default_pose,
        "joint_vel": q["joint_vel"], "last_action": last_action,
    }


def proprioception_noise(noise: NoiseConfig) -> dict[str, float]:
    """NoiseConfig's amplitudes under the names of ``proprioception``'s parts."""
    return {"base_lin_vel": noise.lin_vel, "base_ang_vel": noise.ang_vel,
            "projected_gravity": noise.gravity, "joint_pos": noise.joint_pos,
            "joint_vel": noise.joint_vel}


def with_noise(clean: jax.Array, layout: tuple[tuple[str, int], ...], scale: dict[str, float],
               key: jax.Array) -> jax.Array:
    """clean + U(-a, a) per entry, a the amplitude of its part in ``scale`` (0 if absent)."""
    amp = jnp.concatenate([jnp.full(size, scale.get(name, 0.0)) for name, size in layout])
    return clean + amp * jax.random.uniform(key, clean.shape, minval=-1, maxval=1)


def isaac_humanoid_rewards() -> dict[str, Term]:
    """Isaac Lab's H1 rough velocity reward table (REFERENCE.md section 1), on the joint
    groups hip_yaw_roll, arms, torso and ankles of the robot description."""
    return {
        "track_lin_vel_xy_exp": Term("track_lin_vel_xy_exp", 1.0, {"std": 0.5}),
        "track_ang_vel_z_exp": Term("track_ang_vel_z_exp", 1.0, {"std": 0.5}),
        "ang_vel_xy_l2": Term("ang_vel_xy_l2", -0.05),
        "lin_vel_z_l2": Term("lin_vel_z_l2", 0.0),
        "dof_acc_l2": Term("dof_acc_l2", -1.25e-7, inputs={"mask": "mask/all"}),
        "dof_torques_l2": Term("dof_torques_l2", 0.0, inputs={"mask": "mask/all"}),
        "action_rate_l2": Term("action_rate_l2", -0.005),
        "feet_air_time_positive_biped": Term("feet_air_time_positive_biped", 0.25,
                                             {"threshold": 0.4}),
        "feet_slide": Term("feet_slide", -0.25),
        "flat_orientation_l2": Term("flat_orientation_l2", -1.0),
        "dof_pos_limits": Term("dof_pos_limits", -1.0, inputs={"mask": "mask/ankles"}),
        "termination_penalty": Term("termination_penalty", -200.0),
        "joint_deviation_hip": Term("joint_deviation_l1", -0.2,
                                    inputs={"mask": "mask/hip_yaw_roll"}),
        "joint_deviation_arms": Term("joint_deviation_l1", -0.2, inputs={"mask": "mask/arms"}),
        "joint_deviation_torso": Term("joint_deviation_l1", -0.1, inputs={"mask": "mask/torso"}),
    }


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    """Non-time-out terminations."""

    min_base_height: float = 0.55
    """Terminate when the base is lower than this above the ground, m."""
    max_tilt: float = 1.0
    """Terminate when the base tilts more than this from upright, rad."""
    torso_contact: bool = True
    """Terminate when any torso collision shape reaches the ground."""


def fell(q: dict[str, jax.Array], cfg: TerminationConfig) -> jax.Array:
    """The robot's own terminations, from the env's quantities: base too low, tilted too
    far, or a torso shape on the ground."""
    low = q["base_height"] < cfg.min_base_height
    tilted = q["projected_gravity"][2] > -math.cos(cfg.max_tilt)
    torso = (q["torso_lowest"] < 0.0) if cfg.torso_contact else jnp.zeros((), bool)
    return low | tilted | torso


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """Terrain-level and command curricula, applied per env at its reset."""

    terrain: bool = True
    """Move envs up/down terrain levels by distance walked (only with terrain)."""
    max_init_level: int = 5
    """First episodes start on a level drawn from 0..max_init_level."""
    command: bool = False
    """Widen each env's v_x range when its tracking was good."""
    command_threshold: float = 0.8
    """Mean track_lin_vel_xy_exp over the episode (fraction of its max) that widens."""
    command_step: float = 0.5
    command_limit: float = 2.0


@dataclasses.dataclass(frozen=True)
class HeightScanConfig:
    enabled: bool = False
    """Append the height scan to the policy observation."""
    size: tuple[float, float] = (1.6, 1.0)
    resolution: float = 0.1
    offset: float = 0.5
    """value = base_z - ground_z - offset (Isaac Lab)."""
    noise: float = 0.1
    clip: float = 1.0


@dataclasses.dataclass(frozen=True)
class VelocityConfig(SimConfig):
    """Everything a velocity-tracking task is made of (the physics fields are SimConfig's)."""

    commands: CommandConfig = CommandConfig()
    noise: NoiseConfig = NoiseConfig()
    rewards: dict[str, Term] = dataclasses.field(default_factory=isaac_humanoid_rewards)
    """The reward table: term name -> Term (``jaxloco.tasks.rewards``)."""
    termination: TerminationConfig = TerminationConfig()
    height_scan: HeightScanConfig = HeightScanConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    upper_body: UpperBodyConfig = UpperBodyConfig()


@struct.dataclass
class UpperBody:
    """Per-env state of the upper-body targets (``UpperBodyConfig``)."""

    on: jax.Array                 # [] bool: this episode's group follows the targets
    start: jax.Array              # [J] the action the ramp starts from (0 at reset)
    goal: jax.Array               # [J] the latest target, as a joint action
    time: jax.Array               # [] s since it was drawn
    payload: jax.Array            # [E] kg on each end link


@struct.dataclass
class VelocityInfo:
    """The velocity task's per-env state; fixed shapes, created in ``reset``."""

    command: jax.Array            # [3] (v_x, v_y, w_z) in the yaw frame
    heading: jax.Array            # [] target heading, rad
    standing: jax.Array           # [] bool: all-zero command
    command_time_left: jax.Array  # [] s until the next resample
    feet_air_time: jax.Array      # [F] s in the air of the current swing
    feet_contact_time: jax.Array  # [F] s on the ground of the current stance
    command_range_x: jax.Array    # [2] this env's v_x range (command curriculum)
    track_sum: jax.Array          # [] sum of track_lin_vel_xy_exp over the episode
    upper: UpperBody | None = None  # the upper-body targets; None when they are off


class VelocityTask(RobotEnv):
    """Track a commanded planar velocity and yaw rate, on a plane or a height field."""

    light_autoreset = True  # a reset's observation reads only the feet of the pose

    def __init__(self, config: VelocityConfig = VelocityConfig(), **kwargs):
        super().__init__(config, **kwargs)
        n, feet = self.robot.num_joints, self.robot.num_feet
        self._scan = jnp.asarray(T.scan_offsets(config.height_scan.size,
                                                config.height_scan.resolution))
        self.policy_layout = (
            ("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3), ("command", 3),
            ("joint_pos", n), ("joint_vel", n), ("last_action", n),
        ) + ((("height_scan", self._scan.shape[0]),) if config.height_scan.enabled else ())
        self.critic_extra_layout = (
            ("feet_contact", feet), ("feet_height", feet), ("feet_vel", 3 * feet),
            ("feet_air_time", feet), ("feet_contact_time", feet), ("base_height", 1),
        )
        self.max_init_level = config.curriculum.max_init_level
        self._upper = self._upper_body_setup(config.upper_body)
        if self._upper is not None:  # the critic knows the load and where the arms go next
            self.critic_extra_layout += (
                ("upper_payload", len(self._upper["ends"])),
                ("upper_goal", len(self._upper["joints"])))
        if config.termination.torso_contact and len(self.ids.torso_geoms) == 0:
            raise ValueError(f"robot {self.robot.name}: {self.robot.torso_body} has no box, "
                             "capsule or sphere collision shape, so env.termination."
                             "torso_contact cannot see it touch the ground")
        R.check_table(config.rewards, set(self._signal_names()))

    # ----------------------------------------------------------------- upper body

    def _upper_body_setup(self, cfg: UpperBodyConfig) -> dict[str, Any] | None:
        """The fixed arrays of the upper-body targets, or None when they are off."""
        if not 0.0 <= cfg.share <= 1.0:
            raise ValueError(f"upper_body.share {cfg.share}: a share in [0, 1]")
        if cfg.share == 0.0:
            return None
        if not 0.0 < cfg.reach <= 1.0:
            raise ValueError(f"upper_body.reach {cfg.reach}: a share of the range in (0, 1]")
        for name in ("resample_time", "ramp_time"):
            if not getattr(cfg, name) > 0:
                raise ValueError(f"upper_body.{name} {getattr(cfg, name)}: seconds > 0")
        if not 0.0 <= cfg.payload[0] <= cfg.payload[1]:
            raise ValueError(f"upper_body.payload {tuple(cfg.payload)}: a range (low, high) "
                             "of masses >= 0, kg")
        mask = self.robot.group_mask(cfg.joints, "upper_body.joints")
        joints = np.flatnonzero(mask)
        m = self.mj_model
        bodies = {int(m.jnt_bodyid[m.joint(self.robot.joint_names[j]).id]) for j in joints}
        # an end link: a body of the group that is no other body's ancestor in the group
        ancestors = set()
        for b in bodies:
            p = int(m.body_parentid[b])
            while p > 0:
                ancestors.add(p)
                p = int(m.body_parentid[p])
        ends = np.array(sorted(bodies - ancestors))
        default, scale = np.asarray(self.robot.default_pose), self.robot.action_scale
        lo = default + cfg.reach * (self.ids.soft_lower - default)
        hi = default + cfg.reach * (self.ids.soft_upper - default)
        return {"mask": jnp.asarray(mask > 0), "joints": joints, "ends": ends,
                "low": jnp.asarray(np.where(mask > 0, (lo - default) / scale, 0.0), jnp.float32),
                "high": jnp.asarray(np.where(mask > 0, (hi - default) / scale, 0.0), jnp.float32)}

    def _upper_goal(self, rng: jax.Array) -> jax.Array:
        u = self._upper
        return jax.random.uniform(rng, u["low"].shape, minval=u["low"], maxval=u["high"])

    def _upper_reset(self, rng: jax.Array) -> UpperBody | None:
        if self._upper is None:
            return None
        cfg = self.config.upper_body
        k_on, k_goal, k_mass = jax.random.split(rng, 3)
        n = len(self._upper["ends"])
        return UpperBody(
            on=jax.random.uniform(k_on) < cfg.share, start=jnp.zeros(self.robot.num_joints),
            goal=self._upper_goal(k_goal), time=jnp.zeros(()),
            payload=jax.random.uniform(k_mass, (n,), minval=cfg.payload[0],
                                       maxval=cfg.payload[1]))

    def _upper_target(self, upper: UpperBody) -> jax.Array:
        """[J] the group's joint action now: the ramp from ``start`` to ``goal``."""
        w = jnp.clip(upper.time / self.config.upper_body.ramp_time, 0.0, 1.0)
        return upper.start + w * (upper.goal - upper.start)

    def _upper_next(self, upper: UpperBody | None, rng: jax.Array) -> UpperBody | None:
        """The targets after one control step: a new goal every ``resample_time``."""
        if upper is None:
            return None
        cfg, dt = self.config.upper_body, self.config.ctrl_dt
        time = upper.time + dt
        new = time >= cfg.resample_time - dt / 2  # float sums of dt fall short of it
        return upper.replace(start=jnp.where(new, self._upper_target(upper), upper.start),
                             goal=jnp.where(new, self._upper_goal(rng), upper.goal),
                             time=jnp.where(new, 0.0, time))

    @property
    def unused_actions(self) -> np.ndarray | None:
        """[A] bool: the group's entries when every episode's group follows the targets
        (``share`` 1; the policy never drives them), else None (``jaxloco.learning.protocol``)."""
        if self._upper is None or self.config.upper_body.share < 1.0:
            return None
        return np.asarray(self._upper["mask"])

    def _joint_action(self, state: State, action: jax.Array) -> jax.Array:
        """The policy's action, with the upper-body group's entries replaced by the targets'
        in the episodes they drive."""
        upper = state.info["task"].upper
        if upper is None:
            return action
        return jnp.where(upper.on & self._upper["mask"], self._upper_target(upper), action)

    def _task_model(self, model: mjx.Model, info: VelocityInfo) -> mjx.Model:
        """The payload on the group's end links (their inertia scaled with their mass)."""
        upper = info.upper
        if upper is None or self.config.upper_body.payload[1] == 0.0:
            return model
        ends = self._upper["ends"]
        added = jnp.where(upper.on, upper.payload, 0.0)
        mass = model.body_mass[ends]
        return model.replace(
            body_mass=model.body_mass.at[ends].add(added),
            body_inertia=model.body_inertia.at[ends].multiply(((mass + added) / mass)[:, None]))

    # ----------------------------------------------------------------- curricula

    def initial_curriculum(self, rng: jax.Array) -> dict[str, jax.Array]:
        return {**super().initial_curriculum(rng),
                "command_range_x": jnp.asarray(self.config.commands.lin_vel_x, jnp.float32)}

    def task_curriculum(self, info: VelocityInfo) -> dict[str, jax.Array]:
        return {"command_range_x": info.command_range_x}

    def next_curriculum(self, state: State, rng: jax.Array) -> dict[str, jax.Array]:
        """Terrain level by distance walked against the distance commanded (the terrain
        type is kept); the v_x range widened after good tracking."""
        cfg = self.config
        sim: SimInfo = state.info["sim"]
        info: VelocityInfo = state.info["task"]
        cur = self.curriculum_state(state)
        if self.terrain is not None and cfg.curriculum.terrain:
            distance = jnp.linalg.norm(state.pipeline_state.qpos[:2] - sim.origin[:2])
            distance = jnp.where(jnp.isfinite(distance), distance, 0.0)  # a blown-up env
            # A desynchronised first episode was shorter: expect that much less distance.
            length_s = cfg.episode_length_s - sim.first_step * cfg.ctrl_dt
            cur["terrain_level"] = curriculum.terrain_level(
                sim.terrain_level, distance, info.command[:2], length_s, cfg.terrain.tile_size,
                cfg.terrain.num_levels, rng)
        if cfg.curriculum.command:
            tracking = info.track_sum / jnp.maximum(sim.step - sim.first_step, 1)
            cur["command_range_x"] = curriculum.command_range(
                info.command_range_x, tracking, cfg.curriculum.command_threshold,
                cfg.curriculum.command_step, cfg.curriculum.command_limit)
        return cur

    # ----------------------------------------------------------------- reset and step

    def _task_reset(self, rng: jax.Array, data: mjx.Data, q: dict[str, jax.Array],
                    sim: SimInfo, cur: dict[str, jax.Array], scene: Any = None
                    ) -> tuple[VelocityInfo, dict[str, jax.Array]]:
        feet = self.robot.num_feet
        command, heading, standing = self._sample_command(rng, cur["command_range_x"])
        info = VelocityInfo(
            command=command, heading=heading, standing=standing,
            command_time_left=jnp.asarray(self.config.commands.resample_time, jnp.float32),
            feet_air_time=jnp.zeros(feet), feet_contact_time=jnp.zeros(feet),
            command_range_x=cur["command_range_x"], track_sum=jnp.zeros(()),
            upper=self._upper_reset(jax.random.fold_in(rng, 2)))  # 1: the scene's
        info = info.replace(command=self._heading_command(info, q["yaw"]))
        return info, self._observe(data, q, info, sim, sim.last_action, noise_key=None)

    def _terminated(self, q: dict[str, jax.Array], info: VelocityInfo) -> jax.Array:
        return fell(q, self.config.termination)

    def _task_step(self, state: State, data: mjx.Data, q: dict[str, jax.Array],
                   action: jax.Array, sim: SimInfo, terminated: jax.Array, rng: jax.Array
                   ) -> tuple[VelocityInfo, dict[str, jax.Array], jax.Array, dict[str, jax.Array]]:
        cfg = self.config
        info: VelocityInfo = state.info["task"]
        k_noise, k_cmd = jax.random.split(rng)
        contact = q["feet_contact"]
        air = jnp.where(contact, 0.0, info.feet_air_time + cfg.ctrl_dt)
        stance = jnp.where(contact, info.feet_contact_time + cfg.ctrl_dt, 0.0)
        signals = self._signals(q, info, action, sim.last_action, air, stance, terminated)
        values = R.evaluate(cfg.rewards, signals)
        reward, weighted = R.aggregate(cfg.rewards, values, cfg.ctrl_dt)
        metrics = self._metrics(q, sim, weighted, info.command)

        # Command bookkeeping for the next step: resample when the timer runs out.
        time_left = info.command_time_left - cfg.ctrl_dt
        new_cmd, new_heading, new_standing = self._sample_command(k_cmd, info.command_range_x)
        resample = time_left <= 0.0
        # The command curriculum judges an episode by its mean linear tracking kernel.
        track = (values["track_lin_vel_xy_exp"] if "track_lin_vel_xy_exp" in values
                 else R.track_lin_vel_xy_exp(signals["command_xy"], signals["lin_vel_xy"]))
        info = info.replace(
            feet_air_time=air, feet_contact_time=stance, track_sum=info.track_sum + track,
            command=jnp.where(resample, new_cmd, info.command),
            heading=jnp.where(resample, new_heading, info.heading),
            standing=jnp.where(resample, new_standing, info.standing),
            command_time_left=jnp.where(resample, cfg.commands.resample_time, time_left),
            upper=self._upper_next(info.upper, jax.random.fold_in(rng, 2)))
        info = info.replace(command=self._heading_command(info, q["yaw"]))
        obs = self._observe(data, q, info, sim, action,
                            noise_key=k_noise if cfg.noise.enabled else None)
        return info, obs, reward, metrics

    def with_command(self, state: State, command: jax.Array) -> State:
        """``state`` with its command set to ``command`` [3] (held fixed when the heading
        controller and resampling are off), its observation rebuilt to match (evaluation).
        A state fresh from a reset is read as one at rest (``_rest_quantities``), since a light
        auto-reset leaves its body poses and contacts unset."""
        info = state.info["task"].replace(command=jnp.asarray(command, jnp.float32))
        data, sim = state.pipeline_state, state.info["sim"]
        with precision.scope(self.config.physics.matmul_precision):
            fresh = sim.step == sim.first_step
            q = jax.tree.map(lambda rest, placed: jnp.where(fresh, rest, placed),
                             self._rest_quantities(data), self._quantities(data))
            obs = self._observe(data, q, info, sim, sim.last_action, noise_key=None)
        return state.replace(obs=obs, info={**state.info, "task": info})

    # ----------------------------------------------------------------- commands

    def _sample_command(self, rng: jax.Array, lin_vel_x: jax.Array
                        ) -> tuple[jax.Array, jax.Array, jax.Array]:
        cfg = self.config.commands
        k_x, k_y, k_z, k_h, k_s = jax.random.split(rng, 5)
        draw = lambda k, r: jax.random.uniform(k, (), minval=r[0], maxval=r[1])
        command = jnp.stack([draw(k_x, lin_vel_x), draw(k_y, cfg.lin_vel_y),
                             draw(k_z, cfg.ang_vel_z)])
        standing = jax.random.uniform(k_s) < cfg.standing_share
        heading = jax.random.uniform(k_h, (), minval=-math.pi, maxval=math.pi)
        return jnp.where(standing, 0.0, command), heading, standing

    def _heading_command(self, info: VelocityInfo, yaw: jax.Array) -> jax.Array:
        """Overwrite w_z with the heading controller's output (if heading mode is on)."""
        cfg = self.config.commands
        if not cfg.heading_command:
            return info.command
        wz = jnp.clip(cfg.heading_stiffness * jmath.wrap_angle(info.heading - yaw),
                      cfg.ang_vel_z[0], cfg.ang_vel_z[1])
        return info.command.at[2].set(jnp.where(info.standing, 0.0, wz))

    # ----------------------------------------------------------------- observations

    def _observe(self, data: mjx.Data, q: dict[str, jax.Array], info: VelocityInfo,
                 sim: SimInfo, last_action: jax.Array, noise_key: jax.Array | None
                 ) -> dict[str, jax.Array]:
        """Policy (noisy) and critic (clean + privileged) observations; q from _quantities."""
        parts = {**proprioception(q, sim.rand.joint_offset, self.default_pose, last_action),
                 "command": info.command}
        hs = self.config.height_scan
        if hs.enabled:
            points = data.qpos[:2] + jmath.rotate_z(self._scan, q["yaw"])
            parts["height_scan"] = data.qpos[2] - self.ground_height(points) - hs.offset
        clean = jnp.concatenate([parts[name] for name, _ in self.policy_layout])
        noisy = clean
        if noise_key is not None:
            scale = {**proprioception_noise(self.config.noise), "height_scan": hs.noise}
            noisy = with_noise(clean, self.policy_layout, scale, noise_key)
        if hs.enabled:  # Isaac Lab clips the (noisy) scan
            start = sum(n for name, n in self.policy_layout[:-1])
            noisy = noisy.at[start:].set(jnp.clip(noisy[start:], -hs.clip, hs.clip))
            clean = clean.at[start:].set(jnp.clip(clean[start:], -hs.clip, hs.clip))
        extra = {
            "feet_contact": q["feet_contact"].astype(jnp.float32), "feet_height": q["feet_height"],
            "feet_vel": q["feet_vel"].reshape(-1), "feet_air_time": info.feet_air_time,
            "feet_contact_time": info.feet_contact_time, "base_height": q["base_height"][None],
        }
        if info.upper is not None:
            upper = info.upper
            extra["upper_payload"] = jnp.where(upper.on, upper.payload, 0.0)
            extra["upper_goal"] = jnp.where(upper.on, upper.goal, 0.0)[self._upper["joints"]]
        critic = jnp.concatenate([clean] + [extra[name] for name, _ in self.critic_extra_layout])
        return {"state": noisy, "privileged_state": critic}

    # ----------------------------------------------------------------- rewards and metrics

    def _signals(self, q: dict[str, jax.Array], info: VelocityInfo, action: jax.Array,
                 last_action: jax.Array, air: jax.Array, stance: jax.Array,
                 terminated: jax.Array) -> dict[str, jax.Array]:
        """The quantities reward terms read, under their argument names. Velocities are the
        root body's centre-of-mass velocities, as Isaac Lab's root_lin_vel_w."""
        cmd = info.command
        signals = {
            "command_xy": cmd[:2], "command_wz": cmd[2],
            "lin_vel_xy": q["lin_vel_yaw_com"][:2], "ang_vel_z": q["ang_vel_z_world"],
            "ang_vel": q["base_ang_vel"], "lin_vel": q["base_lin_vel_com"],
            "joint_pos": q["joint_pos"], "joint_acc": q["joint_acc"], "torque": q["torque"],
            "action": action, "last_action": last_action,
            "air_time": air, "contact_time": stance, "in_contact": q["feet_contact"],
            "foot_vel_xy": q["feet_vel"][:, :2], "projected_gravity": q["projected_gravity"],
            "lower": jnp.asarray(self.ids.soft_lower), "upper": jnp.asarray(self.ids.soft_upper),
            "default_pos": self.default_pose, "terminated": terminated,
        }
        signals.update({f"mask/{g}": m for g, m in self.masks.items()})
        return signals

    def _signal_names(self) -> list[str]:
        """Names of ``_signals``, to check the reward table when the env is built (a test
        keeps the two equal)."""
        fixed = ["command_xy", "command_wz", "lin_vel_xy", "ang_vel_z", "ang_vel", "lin_vel",
                 "joint_pos", "joint_acc", "torque", "action", "last_action", "air_time",
                 "contact_time", "in_contact", "foot_vel_xy", "projected_gravity", "lower",
                 "upper", "default_pos", "terminated"]
        return fixed + [f"mask/{g}" for g in self.masks]

    def metric_names(self) -> list[str]:
        names = ([f"reward/{k}" for k, t in self.config.rewards.items() if t.weight != 0.0]
                 + ["lin_vel_error", "ang_vel_error", "base_height", "command_speed"])
        if self.terrain is not None:
            names.append("terrain_level")
            for t in sorted(set(self.terrain.types.tolist())):
                names += [f"terrain_level/{T.TYPES[t]}", f"terrain_level/{T.TYPES[t]}@w"]
        return names

    def _metrics(self, q: dict[str, jax.Array], sim: SimInfo, weighted: dict[str, jax.Array],
                 command: jax.Array) -> dict[str, jax.Array]:
        metrics = {f"reward/{k}": v for k, v in weighted.items()}
        metrics["lin_vel_error"] = jnp.linalg.norm(command[:2] - q["lin_vel_yaw_com"][:2])
        metrics["ang_vel_error"] = jnp.abs(command[2] - q["ang_vel_z_world"])
        metrics["base_height"] = q["base_height"]
        metrics["command_speed"] = jnp.linalg.norm(command[:2])
        if self.terrain is not None:
            level = sim.terrain_level.astype(jnp.float32)
            metrics["terrain_level"] = level
            kind = self.tile_type(sim)
            for t in sorted(set(self.terrain.types.tolist())):
                # "x@w" is the weight of metric x: the trainer logs sum(x * w) / sum(w).
                metrics[f"terrain_level/{T.TYPES[t]}"] = level
                metrics[f"terrain_level/{T.TYPES[t]}@w"] = (kind == t).astype(jnp.float32)
        return metrics

    def command_ranges(self) -> list[list[float]]:
        """[[lo, hi]] of v_x, v_y and w_z that the policy was trained on (v_x up to the
        command curriculum's limit where it is on)."""
        c, cur = self.config.commands, self.config.curriculum
        x = [-cur.command_limit, cur.command_limit] if cur.command else list(c.lin_vel_x)
        return [[float(v) for v in x], [float(v) for v in c.lin_vel_y],
                [float(v) for v in c.ang_vel_z]]

    def export_meta(self) -> dict[str, Any]:
        hs, term = self.config.height_scan, self.config.termination
        return {
            **super().export_meta(),
            "task": "velocity",
            "command": "[v_x, v_y, w_z] in the yaw-aligned base frame (m/s, m/s, rad/s)",
            "command_ranges": self.command_ranges(),
            "termination": {"min_base_height": term.min_base_height, "max_tilt": term.max_tilt,
                            "torso_contact": term.torso_contact},
            "terrain": (dataclasses.asdict(self.config.terrain) if self.terrain is not None
                        else None),
            "height_scan": ({"offset": hs.offset, "clip": hs.clip, "size": list(hs.size),
                             "resolution": hs.resolution,
                             "value": "clip(base_z - ground_z(point) - offset, -clip, clip); "
                                      "points on a yaw-aligned grid around the base, y fastest"}
                            if hs.enabled else None),
            # the joints that followed the upper-body targets in training; with share 1 the
            # policy never drove them and its file outputs 0 for them (the default pose);
            # "config" lets eval rebuild the targets as trained (``trained_config``)
            "upper_body": ({"joints": self._upper["joints"].tolist(),
                            "share": self.config.upper_body.share,
                            "config": cfglib.to_dict(self.config.upper_body)}
                           if self._upper is not None else None),
        }
