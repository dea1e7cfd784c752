"""Velocity-tracking locomotion on MJX, as a Brax ``Env``.

``LocomotionEnv`` holds what every velocity task shares: the PD actuation, commands,
observations (policy and privileged critic), terminations and the reward terms of
``jaxloco.tasks.rewards``. A task in ``envs/`` supplies an ``EnvConfig`` and the robot model.

Actuation: target = q_default + action_scale * action; torque = clip(Kp (target - q) - Kd qd,
+-effort limit), applied for ``ctrl_dt / physics.timestep`` physics steps per policy step.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from flax import struct
from mujoco import mjx

from jaxloco.tasks import curriculum
from jaxloco import math as jmath
from jaxloco import precision
from jaxloco.sim import randomization as dr
from jaxloco.tasks import rewards as R
from jaxloco.sim import terrain as T
from jaxloco.robots import h1

# --------------------------------------------------------------------------- config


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


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Weights of the reward terms of ``jaxloco.tasks.rewards`` (0 turns a term off)."""

    track_lin_vel_xy_exp: float = 1.0
    track_ang_vel_z_exp: float = 1.0
    ang_vel_xy_l2: float = -0.05
    lin_vel_z_l2: float = 0.0
    dof_acc_l2: float = -1.25e-7
    dof_torques_l2: float = 0.0
    action_rate_l2: float = -0.005
    feet_air_time_positive_biped: float = 0.25
    feet_slide: float = -0.25
    flat_orientation_l2: float = -1.0
    dof_pos_limits: float = -1.0
    termination_penalty: float = -200.0
    joint_deviation_hip: float = -0.2
    joint_deviation_arms: float = -0.2
    joint_deviation_torso: float = -0.1
    tracking_std: float = 0.5
    """std of both exp tracking kernels (not a weight)."""
    air_time_threshold: float = 0.4
    """Clamp of feet_air_time_positive_biped in seconds (not a weight)."""

    def weights(self) -> dict[str, float]:
        return {f.name: getattr(self, f.name) for f in dataclasses.fields(self)
                if f.name not in ("tracking_std", "air_time_threshold")}


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    """Non-time-out terminations."""

    min_base_height: float = 0.55
    """Terminate when the pelvis is lower than this above the ground, m."""
    max_tilt: float = 1.0
    """Terminate when the base tilts more than this from upright, rad."""
    torso_contact: bool = True
    """Terminate when any torso collision shape reaches the ground."""


@dataclasses.dataclass(frozen=True)
class ResetConfig:
    """Initial-state distribution of an episode."""

    pos_xy: float = 0.5
    """Base xy drawn from U(-pos_xy, pos_xy) around the origin, m."""
    yaw: float = math.pi
    """Base yaw drawn from U(-yaw, yaw), rad."""
    joint_pos_noise: float = 0.0
    """Joint positions default + U(-n, n), rad."""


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
class EnvConfig:
    """Everything a velocity-tracking task is made of."""

    physics: h1.PhysicsConfig = h1.PhysicsConfig()
    ctrl_dt: float = 0.02
    """Policy period, s (50 Hz)."""
    episode_length_s: float = 20.0
    """Time limit of an episode (a truncation, not a termination), s."""
    action_scale: float = h1.ACTION_SCALE
    contact_tolerance: float = 1e-3
    """A foot is in contact when a foot-ground contact distance is below this, m."""
    commands: CommandConfig = CommandConfig()
    noise: NoiseConfig = NoiseConfig()
    rewards: RewardConfig = RewardConfig()
    termination: TerminationConfig = TerminationConfig()
    reset: ResetConfig = ResetConfig()
    terrain_enabled: bool = False
    """Height-field terrain (``terrain``) instead of a plane."""
    terrain: T.TerrainConfig = T.TerrainConfig()
    height_scan: HeightScanConfig = HeightScanConfig()
    curriculum: CurriculumConfig = CurriculumConfig()
    randomization_enabled: bool = False
    """Per-episode domain randomisation (``randomization``), drawn at every reset."""
    randomization: dr.RandomizationConfig = dr.RandomizationConfig()


# --------------------------------------------------------------------------- state


@struct.dataclass
class LocoInfo:
    """Per-env state carried between steps; fixed shapes, created in ``reset``."""

    rng: jax.Array                # [2] uint32 key
    command: jax.Array            # [3] (v_x, v_y, w_z) in the yaw frame
    heading: jax.Array            # [] target heading, rad
    standing: jax.Array           # [] bool: all-zero command
    command_time_left: jax.Array  # [] s until the next resample
    last_action: jax.Array        # [A]
    feet_air_time: jax.Array      # [2] s in the air of the current swing
    feet_contact_time: jax.Array  # [2] s on the ground of the current stance
    step: jax.Array               # [] int32 policy steps since reset (+ first_step)
    first_step: jax.Array         # [] int32 where the step count began (see desynchronize)
    origin: jax.Array             # [3] where the episode started (terrain origin)
    terrain_level: jax.Array      # [] int32 row of the tile (difficulty)
    terrain_type: jax.Array       # [] int32 column of the tile
    command_range_x: jax.Array    # [2] this env's v_x range (command curriculum)
    track_sum: jax.Array          # [] sum of track_lin_vel_xy_exp over the episode
    action_history: jax.Array     # [D + 1, A] latest actions, newest first (action delay)
    push_time_left: jax.Array     # [] s until the next push
    rand: dr.Randomization        # this episode's domain randomisation draws


POLICY_LAYOUT: tuple[tuple[str, int], ...] = (
    ("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3), ("command", 3),
    ("joint_pos", len(h1.JOINT_NAMES)), ("joint_vel", len(h1.JOINT_NAMES)),
    ("last_action", len(h1.JOINT_NAMES)),
)
"""Order and sizes of the policy observation (joint_pos is relative to the default pose)."""

CRITIC_EXTRA_LAYOUT: tuple[tuple[str, int], ...] = (
    ("feet_contact", 2), ("feet_height", 2), ("feet_vel", 6), ("feet_air_time", 2),
    ("feet_contact_time", 2), ("base_height", 1),
)
"""Privileged terms appended, noise-free, to the clean policy observation for the critic."""


_NO_RANDOMIZATION = dr.RandomizationConfig(
    friction_enabled=False, added_base_mass_enabled=False, base_com_enabled=False,
    link_mass_scale_enabled=False, gains_enabled=False, joint_dynamics_enabled=False,
    joint_offset_enabled=False, action_delay_enabled=False, push_enabled=False)


def _lowest_point_fn(model: mujoco.MjModel, geoms: np.ndarray):
    """Function (geom_xpos [G,3], geom_xmat [G,3,3]) -> lowest z over the given geoms."""
    types = [int(model.geom_type[g]) for g in geoms]
    sizes = model.geom_size[geoms].astype(np.float32)

    def lowest(xpos: jax.Array, xmat: jax.Array) -> jax.Array:
        values = []
        for i, (kind, size) in enumerate(zip(types, sizes)):
            g = geoms[i]
            z, rot_z = xpos[g, 2], xmat[g, 2, :]  # row 2: world z of the local axes
            if kind == mujoco.mjtGeom.mjGEOM_BOX:
                values.append(z - jnp.sum(jnp.abs(rot_z) * size))
            elif kind == mujoco.mjtGeom.mjGEOM_CAPSULE:
                values.append(z - jnp.abs(rot_z[2]) * size[1] - size[0])
            else:  # sphere
                values.append(z - size[0])
        return jnp.min(jnp.stack(values))

    return lowest


class LocomotionEnv(Env):
    """H1 velocity tracking on a plane or a procedural height field."""

    def __init__(self, config: EnvConfig = EnvConfig(), *, visual: bool = False):
        self.config = config
        precision.check(config.physics.matmul_precision, "env.physics.matmul_precision")
        self.terrain = T.generate(config.terrain) if config.terrain_enabled else None
        hfield = self.terrain.mujoco_hfield() if self.terrain is not None else None
        spec = h1.build_spec(config.physics, visual=visual, hfield=hfield)
        self.mj_model = spec.compile()
        self.ids = h1.robot_ids(self.mj_model)
        if not np.array_equal(self.ids.actuator, np.arange(len(h1.JOINT_NAMES))):
            raise ValueError("actuators must be in JOINT_NAMES order")
        self.mjx_model = mjx.put_model(self.mj_model, impl="jax")
        self._data0 = mjx.make_data(self.mjx_model, impl="jax")
        substeps = config.ctrl_dt / config.physics.timestep
        if abs(substeps - round(substeps)) > 1e-6:
            raise ValueError(f"ctrl_dt {config.ctrl_dt} is not a multiple of the physics "
                             f"timestep {config.physics.timestep}")
        self.n_substeps = int(round(substeps))
        self.episode_steps = int(round(config.episode_length_s / config.ctrl_dt))
        self.spawn_height = h1.standing_height(self.mj_model, self.ids) + 0.005
        self._torso_lowest = _lowest_point_fn(self.mj_model, self.ids.torso_geoms)
        self._foot_geom_ids = self.ids.foot_geoms  # [2, 3]
        self._base_rootid = int(self.mj_model.body_rootid[self.ids.base_body])
        self._masks = {g: jnp.asarray(self.ids.group_mask(g)) for g in h1.GROUPS}
        self._scan = jnp.asarray(T.scan_offsets(config.height_scan.size,
                                                config.height_scan.resolution))
        self.policy_layout = POLICY_LAYOUT + (
            (("height_scan", self._scan.shape[0]),) if config.height_scan.enabled else ())
        if self.terrain is not None:
            self._heights = jnp.asarray(self.terrain.heights)
            self._origins = jnp.asarray(self.terrain.origins)
            self._col_types = jnp.asarray(self.terrain.types)
        self._delay = (config.randomization.action_delay
                       if config.randomization_enabled and config.randomization.action_delay_enabled
                       else 0)

    # ----------------------------------------------------------------- Brax contract

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        policy = sum(n for _, n in self.policy_layout)
        critic = policy + sum(n for _, n in CRITIC_EXTRA_LAYOUT)
        return {"state": (policy,), "privileged_state": (critic,)}

    @property
    def action_size(self) -> int:
        return len(h1.JOINT_NAMES)

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.ctrl_dt

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode: new initial state, command and randomisation. rng: [2] key."""
        cfg = self.config
        rng, k_level, k_type = jax.random.split(rng, 3)
        level = jax.random.randint(k_level, (), 0, cfg.curriculum.max_init_level + 1)
        n_levels, n_cols = cfg.terrain.num_levels, cfg.terrain.num_cols
        level = jnp.minimum(level, n_levels - 1).astype(jnp.int32)
        kind = jax.random.randint(k_type, (), 0, n_cols).astype(jnp.int32)
        return self._reset(rng, level, kind, jnp.asarray(cfg.commands.lin_vel_x, jnp.float32))

    def reset_from(self, state: State, rng: jax.Array) -> State:
        """The next episode of an env whose episode ended in ``state``: a fresh reset, with
        the curricula moved on from how that episode went (terrain type kept)."""
        cfg = self.config
        info: LocoInfo = state.info["loco"]
        k_level, rng = jax.random.split(rng)
        level, cmd_range = info.terrain_level, info.command_range_x
        if self.terrain is not None and cfg.curriculum.terrain:
            distance = jnp.linalg.norm(state.pipeline_state.qpos[:2] - info.origin[:2])
            # A desynchronised first episode was shorter: expect that much less distance.
            length_s = cfg.episode_length_s - info.first_step * cfg.ctrl_dt
            level = curriculum.terrain_level(level, distance, info.command[:2], length_s,
                                             cfg.terrain.tile_size, cfg.terrain.num_levels,
                                             k_level)
        if cfg.curriculum.command:
            tracking = info.track_sum / jnp.maximum(info.step - info.first_step, 1)
            cmd_range = curriculum.command_range(cmd_range, tracking,
                                                 cfg.curriculum.command_threshold,
                                                 cfg.curriculum.command_step,
                                                 cfg.curriculum.command_limit)
        return self._reset(rng, level, info.terrain_type, cmd_range)

    def curriculum_state(self, state: State) -> dict[str, jax.Array]:
        """What an env's next episode inherits from its past ones (see reset_with_curriculum)."""
        info: LocoInfo = state.info["loco"]
        return {"terrain_level": info.terrain_level, "terrain_type": info.terrain_type,
                "command_range_x": info.command_range_x}

    def reset_with_curriculum(self, rng: jax.Array, curriculum: dict[str, jax.Array]) -> State:
        """A fresh episode at a saved curriculum state (resuming from a lean checkpoint)."""
        return self._reset(rng, curriculum["terrain_level"], curriculum["terrain_type"],
                           curriculum["command_range_x"])

    def reset_on_tile(self, rng: jax.Array, level: jax.Array, column: jax.Array) -> State:
        """A fresh episode on terrain tile (level, column) (evaluation; needs terrain)."""
        if self.terrain is None:
            raise ValueError("reset_on_tile needs an env with terrain")
        return self._reset(rng, jnp.asarray(level, jnp.int32), jnp.asarray(column, jnp.int32),
                           jnp.asarray(self.config.commands.lin_vel_x, jnp.float32))

    def desynchronize(self, state: State, rng: jax.Array) -> State:
        """Start a fresh env's step count at a uniform draw in [0, episode length), so that
        a batch reset together does not time out together (rsl_rl's init_at_random_ep_len).
        The curricula judge that shortened first episode by the time it really had."""
        info: LocoInfo = state.info["loco"]
        first = jax.random.randint(rng, (), 0, self.episode_steps).astype(jnp.int32)
        info = info.replace(step=first, first_step=first)
        return state.replace(info={**state.info, "loco": info})

    def _reset(self, rng: jax.Array, level: jax.Array, kind: jax.Array,
               cmd_range: jax.Array) -> State:
        with precision.scope(self.config.physics.matmul_precision):
            return self._fresh(rng, level, kind, cmd_range)

    def _fresh(self, rng: jax.Array, level: jax.Array, kind: jax.Array,
               cmd_range: jax.Array) -> State:
        cfg = self.config
        rng, k_xy, k_yaw, k_q, k_cmd, k_rand, k_push = jax.random.split(rng, 7)
        xy = jax.random.uniform(k_xy, (2,), minval=-cfg.reset.pos_xy, maxval=cfg.reset.pos_xy)
        yaw = jax.random.uniform(k_yaw, (), minval=-cfg.reset.yaw, maxval=cfg.reset.yaw)
        origin = self._origins[level, kind] if self.terrain is not None else jnp.zeros(3)
        spawn_xy = origin[:2] + xy
        # Stand on the highest ground under a small cross around the spawn point (the feet).
        cross = jnp.array([[0, 0], [0.25, 0], [-0.25, 0], [0, 0.25], [0, -0.25]])
        ground = jnp.max(self._ground_height(spawn_xy + cross))
        q = jnp.asarray(h1.DEFAULT_POSE) + jax.random.uniform(
            k_q, (self.action_size,), minval=-cfg.reset.joint_pos_noise,
            maxval=cfg.reset.joint_pos_noise)
        qpos = jnp.asarray(self.mj_model.qpos0, dtype=jnp.float32)
        qpos = qpos.at[0:2].set(spawn_xy).at[2].set(ground + self.spawn_height)
        qpos = qpos.at[3:7].set(jmath.yaw_quat(yaw)).at[self.ids.qpos_adr].set(q)
        rand = dr.sample(cfg.randomization if cfg.randomization_enabled
                         else _NO_RANDOMIZATION, k_rand, self.mj_model.nbody, self.action_size)
        data = self._data0.replace(qpos=qpos, qvel=jnp.zeros(self.mj_model.nv))
        data = self._place(self._model(rand), data)
        command, heading, standing = self._sample_command(k_cmd, cmd_range)
        info = LocoInfo(
            rng=rng, command=command, heading=heading, standing=standing,
            command_time_left=jnp.asarray(cfg.commands.resample_time, jnp.float32),
            last_action=jnp.zeros(self.action_size), feet_air_time=jnp.zeros(2),
            feet_contact_time=jnp.zeros(2), step=jnp.zeros((), jnp.int32),
            first_step=jnp.zeros((), jnp.int32), origin=origin,
            terrain_level=level.astype(jnp.int32), terrain_type=kind.astype(jnp.int32),
            command_range_x=cmd_range, track_sum=jnp.zeros(()),
            action_history=jnp.zeros((self._delay + 1, self.action_size)),
            push_time_left=self._push_interval(k_push), rand=rand)
        info = info.replace(command=self._heading_command(info, data))
        obs = self._observe(data, self._quantities(data), info, noise_key=None)
        zero = jnp.zeros(())
        metrics = {name: zero for name in self.metric_names()}
        return State(pipeline_state=data, obs=obs, reward=zero, done=zero, metrics=metrics,
                     info={"loco": info, "truncation": zero, "termination": zero})

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step (``n_substeps`` physics steps). action: [A]."""
        with precision.scope(self.config.physics.matmul_precision):
            return self._step(state, action)

    def _step(self, state: State, action: jax.Array) -> State:
        cfg = self.config
        info: LocoInfo = state.info["loco"]
        rng, k_noise, k_cmd, k_push, k_push_t = jax.random.split(info.rng, 5)
        history = jnp.concatenate([action[None], info.action_history[:-1]])
        applied = history[info.rand.action_delay]
        data = self._push(state.pipeline_state, info, k_push)
        data = self._actuate(data, applied, info.rand)
        quantities = self._quantities(data)
        contact = quantities["feet_contact"]
        air = jnp.where(contact, 0.0, info.feet_air_time + cfg.ctrl_dt)
        stance = jnp.where(contact, info.feet_contact_time + cfg.ctrl_dt, 0.0)

        terminated, finite = self._terminated(data, quantities)
        truncated = (info.step + 1 >= self.episode_steps) & ~terminated
        terms = self._reward_terms(quantities, info, action, air, stance, terminated)
        reward, weighted = R.aggregate(terms, cfg.rewards.weights(), cfg.ctrl_dt)

        # Command bookkeeping for the next step: resample when the timer runs out.
        time_left = info.command_time_left - cfg.ctrl_dt
        new_cmd, new_heading, new_standing = self._sample_command(k_cmd, info.command_range_x)
        resample = time_left <= 0.0
        pushed = info.push_time_left <= 0.0
        info = info.replace(
            rng=rng, last_action=action, feet_air_time=air, feet_contact_time=stance,
            step=info.step + 1, action_history=history,
            track_sum=info.track_sum + terms["track_lin_vel_xy_exp"],
            push_time_left=jnp.where(pushed, self._push_interval(k_push_t),
                                     info.push_time_left - cfg.ctrl_dt),
            command=jnp.where(resample, new_cmd, info.command),
            heading=jnp.where(resample, new_heading, info.heading),
            standing=jnp.where(resample, new_standing, info.standing),
            command_time_left=jnp.where(resample, cfg.commands.resample_time, time_left))
        info = info.replace(command=self._heading_command(info, data))
        obs = self._observe(data, quantities, info,
                            noise_key=k_noise if cfg.noise.enabled else None)
        # A non-finite physics state ends the episode; keep its numbers out of training.
        obs = jax.tree.map(lambda x: jnp.where(finite, x, 0.0), obs)
        reward = jnp.where(finite, reward, cfg.rewards.termination_penalty * cfg.ctrl_dt)

        metrics = self._metrics(quantities, info, weighted, state.info["loco"].command)
        done = (terminated | truncated).astype(jnp.float32)
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics,
            info={"loco": info, "truncation": truncated.astype(jnp.float32),
                  "termination": terminated.astype(jnp.float32)})

    # ----------------------------------------------------------------- physics

    def _model(self, rand: dr.Randomization) -> mjx.Model:
        """This env's model: the shared one with its randomised fields written in."""
        if not self.config.randomization_enabled:
            return self.mjx_model
        m, ids, cfg = self.mjx_model, self.ids, self.config.randomization
        fields = {}
        if cfg.friction_enabled:
            fields["geom_friction"] = m.geom_friction.at[ids.foot_geoms.ravel(), 0].set(
                rand.friction)
        mass = m.body_mass * rand.link_mass_scale
        inertia = m.body_inertia * rand.link_mass_scale[:, None]
        base = ids.base_body
        base_mass = jnp.maximum(m.body_mass[base] + rand.added_base_mass, 1.0)
        mass = mass.at[base].set(base_mass)
        inertia = inertia.at[base].set(m.body_inertia[base] * base_mass / m.body_mass[base])
        fields["body_mass"], fields["body_inertia"] = mass, inertia
        fields["body_ipos"] = m.body_ipos.at[base].add(rand.base_com)
        vadr = ids.qvel_adr
        fields["dof_frictionloss"] = m.dof_frictionloss.at[vadr].multiply(rand.joint_friction_scale)
        fields["dof_damping"] = m.dof_damping.at[vadr].multiply(rand.joint_damping_scale)
        fields["dof_armature"] = m.dof_armature.at[vadr].multiply(rand.armature_scale)
        return m.replace(**fields)

    @staticmethod
    def _place(model: mjx.Model, data: mjx.Data) -> mjx.Data:
        """What a reset's observation reads of a new pose: body and site poses, the centre of
        mass, body velocities and the contacts. Not the full ``mjx.forward``: the next
        ``mjx.step`` recomputes everything from qpos and qvel, so the constraint solver and
        the dynamics would only be compiled into every auto-reset for nothing. A 1024-env reset
        block compiles in 6.3 s instead of 10.7 s and runs in 1.42 ms instead of 2.19 ms on an
        H100 (``bench/compile_time.py``). The observation is bitwise the same (tested)."""
        data = mjx.kinematics(model, data)
        data = mjx.com_pos(model, data)
        data = mjx.com_vel(model, data)
        return mjx.collision(model, data)

    def _push_interval(self, rng: jax.Array) -> jax.Array:
        lo, hi = self.config.randomization.push_interval_s
        return jax.random.uniform(rng, (), minval=lo, maxval=hi)

    def _push(self, data: mjx.Data, info: LocoInfo, rng: jax.Array) -> mjx.Data:
        """Every few seconds, kick the base: a random planar velocity change."""
        cfg = self.config.randomization
        if not (self.config.randomization_enabled and cfg.push_enabled):
            return data
        k_dir, k_mag = jax.random.split(rng)
        angle = jax.random.uniform(k_dir, (), minval=-jnp.pi, maxval=jnp.pi)
        speed = jax.random.uniform(k_mag, (), minval=cfg.push_velocity[0],
                                   maxval=cfg.push_velocity[1])
        kick = speed * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        qvel = data.qvel.at[0:2].add(jnp.where(info.push_time_left <= 0.0, kick, 0.0))
        return data.replace(qvel=qvel)

    def _actuate(self, data: mjx.Data, action: jax.Array, rand: dr.Randomization) -> mjx.Data:
        model = self._model(rand)
        target = jnp.asarray(h1.DEFAULT_POSE) + self.config.action_scale * action
        kp = jnp.asarray(h1.KP) * rand.kp_scale
        kd = jnp.asarray(h1.KD) * rand.kd_scale
        limit = jnp.asarray(h1.EFFORT_LIMIT)
        qadr, vadr = self.ids.qpos_adr, self.ids.qvel_adr

        def substep(d: mjx.Data, _: Any) -> tuple[mjx.Data, None]:
            torque = kp * (target - d.qpos[qadr]) - kd * d.qvel[vadr]
            d = d.replace(ctrl=jnp.clip(torque, -limit, limit))
            return mjx.step(model, d), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        return data
    def _quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        """Physical quantities the observations, rewards and terminations read."""
        quat = data.qpos[3:7]
        rot = jmath.quat_to_mat(quat)
        lin_vel_world = data.qvel[0:3]
        ang_vel = data.qvel[3:6]  # the free joint's angular velocity is in the base frame
        yaw = jmath.yaw_of(quat)
        # Foot point velocity from the com-based body velocity: v = v_c + w x (p - c).
        feet_pos = data.site_xpos[self.ids.foot_sites]
        foot_bodies = self.mj_model.site_bodyid[self.ids.foot_sites]
        cvel = data.cvel[foot_bodies]
        offset = feet_pos - data.subtree_com[self._base_rootid]
        feet_vel = cvel[:, 3:] + jnp.cross(cvel[:, :3], offset)
        contact = data._impl.contact  # MJX JAX implementation: fixed-size contact arrays
        near = contact.dist < self.config.contact_tolerance
        feet_contact = jnp.stack([
            jnp.any(near & jnp.isin(contact.geom, self._foot_geom_ids[f]).any(axis=-1))
            for f in range(2)])
        ground = self._ground_height(data.qpos[0:2])
        torque = data.ctrl
        return {
            "rot": rot, "yaw": yaw,
            "base_lin_vel": rot.T @ lin_vel_world,
            "base_lin_vel_yaw": jmath.rotate_z(lin_vel_world, -yaw),
            "base_ang_vel": ang_vel,
            "ang_vel_z_world": (rot @ ang_vel)[2],
            "projected_gravity": -rot[2, :],
            "base_height": data.qpos[2] - ground,
            "joint_pos": data.qpos[self.ids.qpos_adr],
            "joint_vel": data.qvel[self.ids.qvel_adr],
            "joint_acc": data.qacc[self.ids.qvel_adr],
            "torque": torque,
            "feet_pos": feet_pos, "feet_vel": feet_vel, "feet_contact": feet_contact,
            "feet_height": feet_pos[:, 2] - self._ground_height(feet_pos[:, :2]),
            "torso_lowest": self._torso_lowest(data.geom_xpos, data.geom_xmat) - ground,
        }

    def _ground_height(self, xy: jax.Array) -> jax.Array:
        """Terrain height under [..., 2] points (a plane: zero)."""
        if self.terrain is None:
            return jnp.zeros(xy.shape[:-1])
        return T.height_at(self._heights, self.terrain.x0, self.config.terrain.horizontal_scale, xy)

    def _terminated(self, data: mjx.Data, q: dict[str, jax.Array]) -> tuple[jax.Array, jax.Array]:
        cfg = self.config.termination
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        low = q["base_height"] < cfg.min_base_height
        tilted = q["projected_gravity"][2] > -math.cos(cfg.max_tilt)
        torso = (q["torso_lowest"] < 0.0) if cfg.torso_contact else jnp.zeros((), bool)
        return low | tilted | torso | ~finite, finite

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

    def _heading_command(self, info: LocoInfo, data: mjx.Data) -> jax.Array:
        """Overwrite w_z with the heading controller's output (if heading mode is on)."""
        cfg = self.config.commands
        if not cfg.heading_command:
            return info.command
        yaw = jmath.yaw_of(data.qpos[3:7])
        wz = jnp.clip(cfg.heading_stiffness * jmath.wrap_angle(info.heading - yaw),
                      cfg.ang_vel_z[0], cfg.ang_vel_z[1])
        return info.command.at[2].set(jnp.where(info.standing, 0.0, wz))

    # ----------------------------------------------------------------- observations

    def _observe(self, data: mjx.Data, q: dict[str, jax.Array], info: LocoInfo,
                 noise_key: jax.Array | None) -> dict[str, jax.Array]:
        """Policy (noisy) and critic (clean + privileged) observations; q from _quantities."""
        parts = {
            "base_lin_vel": q["base_lin_vel"], "base_ang_vel": q["base_ang_vel"],
            "projected_gravity": q["projected_gravity"], "command": info.command,
            "joint_pos": q["joint_pos"] + info.rand.joint_offset - jnp.asarray(h1.DEFAULT_POSE),
            "joint_vel": q["joint_vel"], "last_action": info.last_action,
        }
        hs = self.config.height_scan
        if hs.enabled:
            points = data.qpos[:2] + jmath.rotate_z(self._scan, q["yaw"])
            parts["height_scan"] = data.qpos[2] - self._ground_height(points) - hs.offset
        clean = jnp.concatenate([parts[name] for name, _ in self.policy_layout])
        noisy = clean
        if noise_key is not None:
            n = self.config.noise
            scale = {"base_lin_vel": n.lin_vel, "base_ang_vel": n.ang_vel,
                     "projected_gravity": n.gravity, "joint_pos": n.joint_pos,
                     "joint_vel": n.joint_vel, "height_scan": hs.noise}
            amp = jnp.concatenate([jnp.full(size, scale.get(name, 0.0))
                                   for name, size in self.policy_layout])
            noisy = clean + amp * jax.random.uniform(noise_key, clean.shape, minval=-1, maxval=1)
        if hs.enabled:  # Isaac Lab clips the (noisy) scan
            start = sum(n for name, n in self.policy_layout[:-1])
            noisy = noisy.at[start:].set(jnp.clip(noisy[start:], -hs.clip, hs.clip))
            clean = clean.at[start:].set(jnp.clip(clean[start:], -hs.clip, hs.clip))
        extra = {
            "feet_contact": q["feet_contact"].astype(jnp.float32), "feet_height": q["feet_height"],
            "feet_vel": q["feet_vel"].reshape(-1), "feet_air_time": info.feet_air_time,
            "feet_contact_time": info.feet_contact_time, "base_height": q["base_height"][None],
        }
        critic = jnp.concatenate([clean] + [extra[name] for name, _ in CRITIC_EXTRA_LAYOUT])
        return {"state": noisy, "privileged_state": critic}

    # ----------------------------------------------------------------- rewards

    def _reward_terms(self, q: dict[str, jax.Array], info: LocoInfo, action: jax.Array,
                      air: jax.Array, stance: jax.Array, terminated: jax.Array
                      ) -> dict[str, jax.Array]:
        cfg = self.config.rewards
        cmd = info.command
        default = jnp.asarray(h1.DEFAULT_POSE)
        lower, upper = jnp.asarray(self.ids.soft_lower), jnp.asarray(self.ids.soft_upper)
        return {
            "track_lin_vel_xy_exp": R.track_lin_vel_xy_exp(cmd[:2], q["base_lin_vel_yaw"][:2],
                                                           cfg.tracking_std),
            "track_ang_vel_z_exp": R.track_ang_vel_z_exp(cmd[2], q["ang_vel_z_world"],
                                                         cfg.tracking_std),
            "ang_vel_xy_l2": R.ang_vel_xy_l2(q["base_ang_vel"]),
            "lin_vel_z_l2": R.lin_vel_z_l2(q["base_lin_vel"]),
            "dof_acc_l2": R.dof_acc_l2(q["joint_acc"]),
            "dof_torques_l2": R.dof_torques_l2(q["torque"]),
            "action_rate_l2": R.action_rate_l2(action, info.last_action),
            "feet_air_time_positive_biped": R.feet_air_time_positive_biped(
                air, stance, q["feet_contact"], cmd[:2], cfg.air_time_threshold),
            "feet_slide": R.feet_slide(q["feet_vel"][:, :2], q["feet_contact"]),
            "flat_orientation_l2": R.flat_orientation_l2(q["projected_gravity"]),
            "dof_pos_limits": R.dof_pos_limits(q["joint_pos"], lower, upper,
                                               self._masks["ankles"]),
            "termination_penalty": R.termination_penalty(terminated),
            "joint_deviation_hip": R.joint_deviation_l1(q["joint_pos"], default,
                                                        self._masks["hip_yaw_roll"]),
            "joint_deviation_arms": R.joint_deviation_l1(q["joint_pos"], default,
                                                         self._masks["arms"]),
            "joint_deviation_torso": R.joint_deviation_l1(q["joint_pos"], default,
                                                          self._masks["torso"]),
        }

    def metric_names(self) -> list[str]:
        weights = self.config.rewards.weights()
        names = ([f"reward/{k}" for k, w in weights.items() if w != 0.0]
                 + ["lin_vel_error", "ang_vel_error", "base_height", "command_speed"])
        if self.terrain is not None:
            names.append("terrain_level")
            for t in sorted(set(self.terrain.types.tolist())):
                names += [f"terrain_level/{T.TYPES[t]}", f"terrain_level/{T.TYPES[t]}@w"]
        return names

    def _metrics(self, q: dict[str, jax.Array], info: LocoInfo, weighted: dict[str, jax.Array],
                 command: jax.Array) -> dict[str, jax.Array]:
        metrics = {f"reward/{k}": v for k, v in weighted.items()}
        metrics["lin_vel_error"] = jnp.linalg.norm(command[:2] - q["base_lin_vel_yaw"][:2])
        metrics["ang_vel_error"] = jnp.abs(command[2] - q["ang_vel_z_world"])
        metrics["base_height"] = q["base_height"]
        metrics["command_speed"] = jnp.linalg.norm(command[:2])
        if self.terrain is not None:
            level = info.terrain_level.astype(jnp.float32)
            metrics["terrain_level"] = level
            kind = self._col_types[info.terrain_type]
            for t in sorted(set(self.terrain.types.tolist())):
                # "x@w" is the weight of metric x: the trainer logs sum(x * w) / sum(w).
                metrics[f"terrain_level/{T.TYPES[t]}"] = level
                metrics[f"terrain_level/{T.TYPES[t]}@w"] = (kind == t).astype(jnp.float32)
        return metrics
