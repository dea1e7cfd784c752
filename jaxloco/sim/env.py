"""The MJX robot env base, as a Brax ``Env``: everything a task on one robot shares.

``RobotEnv`` owns the MJX model (built from the robot description, plus the bodies a task
adds), PD actuation, the physics substeps, reset placement, terrain and height lookup, domain
randomisation and pushes. A task subclasses it and owns its commands, observations (policy
and critic), reward table, terminations, per-env info and metrics (``jaxloco.tasks``).

Actuation: target = q_default + action_scale * action; torque = clip(Kp (target - q) - Kd qd,
+-effort limit), applied for ``ctrl_dt / physics.timestep`` physics steps per policy step.

Per-env state lives in ``State.info``: ``"sim"`` (``SimInfo``, this module's), ``"task"``
(the task's own dataclass), and the ``"truncation"`` / ``"termination"`` flags, kept apart.

The methods the PPO trainer calls on every env (``jaxloco.learning.protocol.TrainEnv``) are
all defined here: reset, step, reset_from, desynchronize, curriculum_state and
reset_with_curriculum.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from typing import Any, Iterator

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from flax import struct
from mujoco import mjx

from jaxloco import config as cfglib
from jaxloco import math as jmath
from jaxloco import precision
from jaxloco.robots import get_robot
from jaxloco.sim import hfield_contact
from jaxloco.sim import poses as P
from jaxloco.sim import randomization as dr
from jaxloco.sim import robot as rb
from jaxloco.sim import terrain as T

HFIELD_CONTACTS = ("closest", "mjx")
"""Choices of ``PhysicsConfig.hfield_contacts``."""
CAPSULE_POINTS = 9
"""Spheres along a foot capsule's axis in a light reset's contact test (``_rest_quantities``)."""


@dataclasses.dataclass(frozen=True)
class ResetConfig:
    """Initial-state distribution of an episode."""

    pos_xy: float = 0.5
    """Base xy drawn from U(-pos_xy, pos_xy) around the tile origin, m."""
    yaw: float = math.pi
    """Base yaw drawn from U(-yaw, yaw), rad."""
    joint_pos_noise: float = 0.0
    """Joint positions default + U(-n, n), rad."""


@dataclasses.dataclass(frozen=True)
class SimConfig:
    """What the physics side of any task is made of; a task's config extends it."""

    robot: str = "h1"
    """Robot description: a module of ``jaxloco/robots/``."""
    physics: rb.PhysicsConfig = rb.PhysicsConfig()
    ctrl_dt: float = 0.02
    """Policy period, s (50 Hz)."""
    episode_length_s: float = 20.0
    """Time limit of an episode (a truncation, not a termination), s."""
    contact_tolerance: float = 1e-3
    """A foot is in contact when a foot-ground contact distance is below this, m."""
    reset: ResetConfig = ResetConfig()
    terrain_enabled: bool = False
    """Height-field terrain (``terrain``) instead of a plane."""
    terrain: T.TerrainConfig = T.TerrainConfig()
    randomization_enabled: bool = False
    """Per-episode domain randomisation (``randomization``), drawn at every reset."""
    randomization: dr.RandomizationConfig = dr.RandomizationConfig()


@struct.dataclass
class SimInfo:
    """The physics side's per-env state; fixed shapes, created in ``reset``."""

    rng: jax.Array                # [2] uint32 key
    step: jax.Array               # [] int32 policy steps since reset (+ first_step)
    first_step: jax.Array         # [] int32 where the step count began (see desynchronize)
    last_action: jax.Array        # [J] the previous joint action (at reset: _start_action)
    action_history: jax.Array     # [D + 1, J] latest joint actions, newest first (action delay)
    push_time_left: jax.Array     # [] s until the next push
    origin: jax.Array             # [3] where the episode started (tile origin)
    terrain_level: jax.Array      # [] int32 row of the tile (difficulty)
    terrain_type: jax.Array       # [] int32 column of the tile
    rand: dr.Randomization        # this episode's domain randomisation draws


_NO_RANDOMIZATION = dr.RandomizationConfig(**{
    f.name: False for f in dataclasses.fields(dr.RandomizationConfig)
    if f.name.endswith("_enabled")})


def _lowest_points_fn(model: mujoco.MjModel, geoms: np.ndarray):
    """Function (xpos [G,3], xmat [G,3,3] of the given geoms) -> [G] lowest z of each."""
    types = [int(model.geom_type[g]) for g in geoms]
    sizes = model.geom_size[geoms].astype(np.float32)

    def lowest(xpos: jax.Array, xmat: jax.Array) -> jax.Array:
        if not types:
            return jnp.zeros(0)
        return jnp.stack([rb.lowest_z(kind, size, xpos[i, 2], xmat[i, 2, :], jnp)
                          for i, (kind, size) in enumerate(zip(types, sizes))])

    return lowest


def _support_points(model: mujoco.MjModel, geoms: np.ndarray, capsule_points: int
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``robot.support_spheres`` of each of ``geoms``: (centres [P, 3] in their geom's frame,
    radii [P], index into ``geoms`` [P])."""
    local, radius, index = [], [], []
    for i, g in enumerate(geoms):
        points, r = rb.support_spheres(int(model.geom_type[g]), model.geom_size[g],
                                       capsule_points)
        local.append(points)
        radius += [r] * len(points)
        index += [i] * len(points)
    return (np.concatenate(local).astype(np.float32), np.asarray(radius, np.float32),
            np.asarray(index))


class RobotEnv(Env):
    """One robot on a plane or a procedural height field; tasks subclass it.

    A subclass sets ``policy_layout`` and ``critic_extra_layout`` and implements
    ``_task_reset``, ``_terminated``, ``_task_step`` and ``metric_names``; it may override
    ``add_to_scene`` (its bodies), ``initial_curriculum``, ``next_curriculum``,
    ``task_curriculum`` and ``export_meta``.
    """

    policy_layout: tuple[tuple[str, int], ...] = ()
    """Order and sizes of the policy observation."""
    critic_extra_layout: tuple[tuple[str, int], ...] = ()
    """Privileged terms appended, noise-free, to the clean policy observation for the critic."""
    max_init_level: int = 0
    """Highest terrain level of a first episode (tasks with a curriculum raise it)."""
    light_autoreset: bool = False
    """Auto-resets (``reset_from``) place the new pose with ``poses.Poses`` (the feet and the
    torso only) instead of the MJX kinematics, centre of mass and contacts: for a task whose
    reset observation reads nothing else of the pose, and which neither adds bodies to place
    (``_scene_reset``) nor quantities (``_quantities``); see ``_rest_quantities``."""

    def __init__(self, config: SimConfig, *, visual: bool = False):
        self.config = config
        self.robot: rb.Robot = get_robot(config.robot)
        precision.check(config.physics.matmul_precision, "env.physics.matmul_precision")
        self.terrain = T.of_config(config)
        hfield = self.terrain.mujoco_hfield() if self.terrain is not None else None
        spec = rb.build_spec(self.robot, config.physics, visual=visual, hfield=hfield)
        self.add_to_scene(spec)
        self.mj_model = spec.compile()
        self.ids = rb.robot_ids(self.robot, self.mj_model)
        if not np.array_equal(self.ids.actuator, np.arange(self.robot.num_joints)):
            raise ValueError(f"robot {self.robot.name}: actuators must be in joint_names order")
        if config.physics.hfield_contacts not in HFIELD_CONTACTS:
            raise ValueError(f"env.physics.hfield_contacts={config.physics.hfield_contacts!r}: "
                             f"expected one of {', '.join(HFIELD_CONTACTS)}")
        self.mjx_model = mjx.put_model(self.mj_model, impl="jax")
        self._sphere_cells = hfield_contact.sphere_cells(self.mj_model)
        with self.physics_scope():  # the contact arrays are sized by the collision functions
            self._data0 = mjx.make_data(self.mjx_model, impl="jax")
        substeps = config.ctrl_dt / config.physics.timestep
        if abs(substeps - round(substeps)) > 1e-6:
            raise ValueError(f"ctrl_dt {config.ctrl_dt} is not a multiple of the physics "
                             f"timestep {config.physics.timestep}")
        self.n_substeps = int(round(substeps))
        self.episode_steps = int(round(config.episode_length_s / config.ctrl_dt))
        self.spawn_height = rb.standing_height(self.robot, self.mj_model, self.ids) + 0.005
        self._torso_lowest = _lowest_points_fn(self.mj_model, self.ids.torso_geoms)
        self._base_rootid = int(self.mj_model.body_rootid[self.ids.base_body])
        self._foot_bodies = self.mj_model.site_bodyid[self.ids.foot_sites]
        self._foot_geoms = np.concatenate(self.ids.foot_geoms)
        self._foot_of_geom = np.concatenate([np.full(len(g), i)
                                             for i, g in enumerate(self.ids.foot_geoms)])
        self._foot_points = _support_points(self.mj_model, self._foot_geoms, CAPSULE_POINTS)
        if self.light_autoreset:
            own = [name for name in ("_scene_reset", "_quantities")
                   if getattr(type(self), name) is not getattr(RobotEnv, name)]
            if own:
                raise TypeError(f"{type(self).__name__}: light_autoreset with its own "
                                f"{' and '.join(own)} (a light reset would not see them)")
        self._poses = P.Poses(self.mj_model, [
            *self._foot_bodies, *self.mj_model.geom_bodyid[self._foot_geoms],
            *self.mj_model.geom_bodyid[self.ids.torso_geoms]])
        self.masks = {g: jnp.asarray(self.robot.group_mask(g))
                      for g in ("all", *self.robot.groups)}
        self.default_pose = jnp.asarray(self.robot.array("default_pose"))
        if self.terrain is not None:
            self._heights = jnp.asarray(self.terrain.heights)
            self._origins = jnp.asarray(self.terrain.origins)
            self._col_types = jnp.asarray(self.terrain.types)
        rand = config.randomization
        self._randomized = config.randomization_enabled
        self._delay = rand.action_delay if self._randomized and rand.action_delay_enabled else 0

    # ----------------------------------------------------------------- task hooks

    def add_to_scene(self, spec: mujoco.MjSpec) -> None:
        """Add the task's bodies (objects, fixtures) to the training model before it is
        compiled. Default: none."""

    def _scene_reset(self, rng: jax.Array, data: mjx.Data, sim: SimInfo,
                     curriculum: dict[str, jax.Array]) -> tuple[mjx.Data, Any]:
        """Place the task's objects in a fresh episode (their qpos, the fixtures'
        ``mocap_pos``) before its first kinematics; returns (data, what was drawn), and what
        was drawn is passed on to ``_task_reset``. Default: nothing to place."""
        return data, None

    def _start_action(self, scene: Any) -> jax.Array | None:
        """[J] the joint action an episode starts with as if sent before its first step (the
        action history behind an action delay, and the last action the policy observes), from
        what ``_scene_reset`` drew. Default None: zeros, the default pose's targets."""
        return None

    def _task_model(self, model: mjx.Model, info: Any) -> mjx.Model:
        """This env's model with the task's per-episode object properties written in (an
        object's mass or friction drawn at reset, kept in the task info). Default: as is."""
        return model

    def initial_curriculum(self, rng: jax.Array) -> dict[str, jax.Array]:
        """The curriculum state of an env's first episode: a random tile (levels
        0..max_init_level) and whatever the task adds."""
        k_level, k_type = jax.random.split(rng)
        top = min(self.max_init_level, self.config.terrain.num_levels - 1)
        return {"terrain_level": jax.random.randint(k_level, (), 0, top + 1).astype(jnp.int32),
                "terrain_type": jax.random.randint(k_type, (), 0, self.config.terrain.num_cols
                                                   ).astype(jnp.int32)}

    def next_curriculum(self, state: State, rng: jax.Array) -> dict[str, jax.Array]:
        """The curriculum state of the episode after the one that ended in ``state``.
        Default: unchanged."""
        return self.curriculum_state(state)

    def task_curriculum(self, info: Any) -> dict[str, jax.Array]:
        """The task's part of an env's curriculum state, from its info. Default: none."""
        return {}

    def _task_reset(self, rng: jax.Array, data: mjx.Data, q: dict[str, jax.Array],
                    sim: SimInfo, curriculum: dict[str, jax.Array], scene: Any
                    ) -> tuple[Any, dict[str, jax.Array]]:
        """(task info, observation) of a fresh episode; scene: what ``_scene_reset`` drew."""
        raise NotImplementedError

    def _terminated(self, q: dict[str, jax.Array], info: Any) -> jax.Array:
        """The task's terminations (a non-finite state always terminates as well)."""
        raise NotImplementedError

    def _task_step(self, state: State, data: mjx.Data, q: dict[str, jax.Array],
                   action: jax.Array, sim: SimInfo, terminated: jax.Array, rng: jax.Array
                   ) -> tuple[Any, dict[str, jax.Array], jax.Array, dict[str, jax.Array]]:
        """(task info, observation, reward, metrics) after a physics step. ``sim`` is the
        updated SimInfo (``sim.last_action`` is still the previous action)."""
        raise NotImplementedError

    def metric_names(self) -> list[str]:
        raise NotImplementedError

    def _joint_action(self, state: State, action: jax.Array) -> jax.Array:
        """The joint action [J] of a policy action (a hierarchical task composes it with a
        frozen walking policy's). Default: the policy drives every joint."""
        return action

    def export_arrays(self) -> dict[str, np.ndarray]:
        """Arrays a policy file carries besides the actor and normaliser. Default: none."""
        return {}

    def export_meta(self) -> dict[str, Any]:
        """What a deployed policy needs to know of this env (robot facts, observation
        layout, timing); tasks add theirs."""
        return {**self.robot.facts(), "obs_layout": [list(x) for x in self.policy_layout],
                "ctrl_dt": self.config.ctrl_dt, "physics_dt": self.config.physics.timestep,
                "spawn_height": self.spawn_height,
                # the training model's settings, for sim-to-sim (bench/sim2sim_gap.py)
                "physics": cfglib.to_dict(self.config.physics),
                "base_frame": f"{self.robot.base_body}; joint_pos is relative to default_pose"}

    # ----------------------------------------------------------------- Brax contract

    @property
    def observation_size(self) -> dict[str, tuple[int, ...]]:
        policy = sum(n for _, n in self.policy_layout)
        critic = policy + sum(n for _, n in self.critic_extra_layout)
        return {"state": (policy,), "privileged_state": (critic,)}

    @property
    def action_size(self) -> int:
        return self.robot.num_joints

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self.config.ctrl_dt

    def reset(self, rng: jax.Array) -> State:
        """A fresh episode: new initial state, randomisation and task state. rng: [2] key."""
        rng, k_cur = jax.random.split(rng)
        return self._reset(rng, self.initial_curriculum(k_cur))

    def reset_from(self, state: State, rng: jax.Array) -> State:
        """The next episode of an env whose episode ended in ``state``: a fresh reset, with
        the curricula moved on from how that episode went."""
        k_cur, rng = jax.random.split(rng)
        return self._reset(rng, self.next_curriculum(state, k_cur), light=self.light_autoreset)

    def curriculum_state(self, state: State) -> dict[str, jax.Array]:
        """What an env's next episode inherits from its past ones (the terrain tile and
        the task's part); ``reset_with_curriculum`` starts an episode from it."""
        sim: SimInfo = state.info["sim"]
        return {"terrain_level": sim.terrain_level, "terrain_type": sim.terrain_type,
                **self.task_curriculum(state.info["task"])}

    def reset_with_curriculum(self, rng: jax.Array, curriculum: dict[str, jax.Array]) -> State:
        """A fresh episode at a saved curriculum state (e.g. resuming a lean checkpoint)."""
        return self._reset(rng, curriculum)

    def reset_on_tile(self, rng: jax.Array, level: jax.Array, column: jax.Array) -> State:
        """A fresh episode on terrain tile (level, column) (evaluation; needs terrain)."""
        if self.terrain is None:
            raise ValueError("reset_on_tile needs an env with terrain")
        rng, k_cur = jax.random.split(rng)
        curriculum = {**self.initial_curriculum(k_cur),
                      "terrain_level": jnp.asarray(level, jnp.int32),
                      "terrain_type": jnp.asarray(column, jnp.int32)}
        return self._reset(rng, curriculum)

    def desynchronize(self, state: State, rng: jax.Array) -> State:
        """Start a fresh env's step count at a uniform draw in [0, episode length), so that
        a batch reset together does not time out together (rsl_rl's init_at_random_ep_len).
        Curricula judge that shortened first episode by the time it really had."""
        sim: SimInfo = state.info["sim"]
        first = jax.random.randint(rng, (), 0, self.episode_steps).astype(jnp.int32)
        return state.replace(info={**state.info, "sim": sim.replace(step=first,
                                                                     first_step=first)})

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step (``n_substeps`` physics steps). action: [A]."""
        with self.physics_scope():
            return self._step(state, action)

    @contextlib.contextmanager
    def physics_scope(self) -> Iterator[None]:
        """What every trace of this env's MJX physics runs under: its matmul precision and
        its height-field colliders (``PhysicsConfig.hfield_contacts``)."""
        physics = self.config.physics
        with precision.scope(physics.matmul_precision), \
                hfield_contact.use(physics.hfield_contacts == "closest", self._sphere_cells):
            yield

    # ----------------------------------------------------------------- reset and step

    def _reset(self, rng: jax.Array, curriculum: dict[str, jax.Array], light: bool = False
               ) -> State:
        with self.physics_scope():
            return self._fresh(rng, curriculum, light)

    def _fresh(self, rng: jax.Array, curriculum: dict[str, jax.Array], light: bool) -> State:
        """A new episode. light: the pose's quantities from ``_rest_quantities``, and the
        pipeline state's derived fields (body poses, contacts) left at ``mjx.make_data``'s
        zeros, since the next ``mjx.step`` recomputes them all from qpos and qvel."""
        cfg = self.config
        rng, k_xy, k_yaw, k_q, k_rand, k_push, k_task = jax.random.split(rng, 7)
        level = curriculum["terrain_level"].astype(jnp.int32)
        kind = curriculum["terrain_type"].astype(jnp.int32)
        xy = jax.random.uniform(k_xy, (2,), minval=-cfg.reset.pos_xy, maxval=cfg.reset.pos_xy)
        yaw = jax.random.uniform(k_yaw, (), minval=-cfg.reset.yaw, maxval=cfg.reset.yaw)
        origin = self._origins[level, kind] if self.terrain is not None else jnp.zeros(3)
        spawn_xy = origin[:2] + xy
        # Stand on the highest ground under a small cross around the spawn point (the feet).
        cross = jnp.array([[0, 0], [0.25, 0], [-0.25, 0], [0, 0.25], [0, -0.25]])
        ground = jnp.max(self.ground_height(spawn_xy + cross))
        noise = cfg.reset.joint_pos_noise
        q = self.default_pose + jax.random.uniform(k_q, (self.robot.num_joints,), minval=-noise,
                                                   maxval=noise)
        qpos = jnp.asarray(self.mj_model.qpos0, dtype=jnp.float32)
        qpos = qpos.at[0:2].set(spawn_xy).at[2].set(ground + self.spawn_height)
        qpos = qpos.at[3:7].set(jmath.yaw_quat(yaw)).at[self.ids.qpos_adr].set(q)
        rand = dr.sample(cfg.randomization if self._randomized else _NO_RANDOMIZATION, k_rand,
                         self.mj_model.nbody, self.robot.num_joints)
        data = self._data0.replace(qpos=qpos, qvel=jnp.zeros(self.mj_model.nv))
        sim = SimInfo(
            rng=rng, step=jnp.zeros((), jnp.int32), first_step=jnp.zeros((), jnp.int32),
            last_action=jnp.zeros(self.robot.num_joints),
            action_history=jnp.zeros((self._delay + 1, self.robot.num_joints)),
            push_time_left=self._push_interval(k_push), origin=origin, terrain_level=level,
            terrain_type=kind, rand=rand)
        data, scene = self._scene_reset(jax.random.fold_in(k_task, 1), data, sim, curriculum)
        start = self._start_action(scene)
        if start is not None:
            sim = sim.replace(last_action=start, action_history=jnp.broadcast_to(
                start, sim.action_history.shape))
        if light:
            q = self._rest_quantities(data)
        else:
            data = self._place(self._model(rand), data)
            q = self._quantities(data)
        info, obs = self._task_reset(k_task, data, q, sim, curriculum, scene)
        zero = jnp.zeros(())
        metrics = {name: zero for name in self.metric_names()}
        return State(pipeline_state=data, obs=obs, reward=zero, done=zero, metrics=metrics,
                     info={"sim": sim, "task": info, "truncation": zero, "termination": zero})

    def _step(self, state: State, action: jax.Array) -> State:
        action = self._joint_action(state, action)  # from here on, every joint's
        sim: SimInfo = state.info["sim"]
        rng, k_push, k_push_t, k_task = jax.random.split(sim.rng, 4)
        history = jnp.concatenate([action[None], sim.action_history[:-1]])
        applied = history[sim.rand.action_delay]
        data = self._push(state.pipeline_state, sim, k_push)
        data = self._actuate(data, applied, sim.rand, state.info["task"])
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        # A non-finite physics state ends the episode. Its quantities are zeroed, so that the
        # observation, every reward term and every metric of that step stay finite (a NaN
        # must not reach the trainer's episode sums); the env is reset at once.
        q = jax.tree.map(lambda x: jnp.where(finite, x, jnp.zeros_like(x)),
                         self._quantities(data))
        pushed = sim.push_time_left <= 0.0
        sim = sim.replace(
            rng=rng, step=sim.step + 1, action_history=history,
            push_time_left=jnp.where(pushed, self._push_interval(k_push_t),
                                     sim.push_time_left - self.config.ctrl_dt))
        terminated = self._terminated(q, state.info["task"]) | ~finite
        truncated = (sim.step >= self.episode_steps) & ~terminated
        info, obs, reward, metrics = self._task_step(state, data, q, action, sim, terminated,
                                                     k_task)
        # What a task reads of the raw data (a height scan around qpos) is masked too.
        obs = jax.tree.map(lambda x: jnp.where(finite, x, jnp.zeros_like(x)), obs)
        done = (terminated | truncated).astype(jnp.float32)
        return state.replace(
            pipeline_state=data, obs=obs, reward=reward, done=done, metrics=metrics,
            info={"sim": sim.replace(last_action=action), "task": info,
                  "truncation": truncated.astype(jnp.float32),
                  "termination": terminated.astype(jnp.float32)})

    # ----------------------------------------------------------------- physics

    def _model(self, rand: dr.Randomization) -> mjx.Model:
        """This env's model: the shared one with its randomised fields written in."""
        if not self._randomized:
            return self.mjx_model
        m, ids, cfg = self.mjx_model, self.ids, self.config.randomization
        fields = {}
        if cfg.friction_enabled:
            feet = np.concatenate(ids.foot_geoms)
            fields["geom_friction"] = m.geom_friction.at[feet, 0].set(rand.friction)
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
        return mjx.collision(model, RobotEnv._refresh(model, data))

    @staticmethod
    def _refresh(model: mjx.Model, data: mjx.Data) -> mjx.Data:
        """Body and site poses, the centre of mass and body velocities of qpos and qvel."""
        data = mjx.kinematics(model, data)
        data = mjx.com_pos(model, data)
        return mjx.com_vel(model, data)

    def _push_interval(self, rng: jax.Array) -> jax.Array:
        lo, hi = self.config.randomization.push_interval_s
        return jax.random.uniform(rng, (), minval=lo, maxval=hi)

    def _push(self, data: mjx.Data, sim: SimInfo, rng: jax.Array) -> mjx.Data:
        """Every few seconds, kick the base: a random planar velocity change."""
        cfg = self.config.randomization
        if not (self._randomized and cfg.push_enabled):
            return data
        k_dir, k_mag = jax.random.split(rng)
        angle = jax.random.uniform(k_dir, (), minval=-jnp.pi, maxval=jnp.pi)
        speed = jax.random.uniform(k_mag, (), minval=cfg.push_velocity[0],
                                   maxval=cfg.push_velocity[1])
        kick = speed * jnp.stack([jnp.cos(angle), jnp.sin(angle)])
        qvel = data.qvel.at[0:2].add(jnp.where(sim.push_time_left <= 0.0, kick, 0.0))
        return data.replace(qvel=qvel)

    def pd_torque(self, data: mjx.Data, target: jax.Array, rand: dr.Randomization) -> jax.Array:
        """The PD law of every substep: clip(Kp (target - q) - Kd qd, +-effort limit)."""
        r = self.robot
        kp = jnp.asarray(r.array("kp")) * rand.kp_scale
        kd = jnp.asarray(r.array("kd")) * rand.kd_scale
        limit = jnp.asarray(r.array("effort_limit"))
        torque = kp * (target - data.qpos[self.ids.qpos_adr]) - kd * data.qvel[self.ids.qvel_adr]
        return jnp.clip(torque, -limit, limit)

    def _actuate(self, data: mjx.Data, action: jax.Array, rand: dr.Randomization,
                 task_info: Any = None) -> mjx.Data:
        """The substeps of one policy step, then the kinematics of the state they reached."""
        model = self._task_model(self._model(rand), task_info)
        target = self.default_pose + self.robot.action_scale * action

        def substep(d: mjx.Data, _: Any) -> tuple[mjx.Data, None]:
            return mjx.step(model, d.replace(ctrl=self.pd_torque(d, target, rand))), None

        data, _ = jax.lax.scan(substep, data, None, length=self.n_substeps)
        # mjx.step leaves body poses and velocities at the start of its last substep (it
        # integrates after computing them): refresh them, so that what the task reads of the
        # feet (positions, velocities for feet_slide) and of the torso is of the state
        # returned, not 5 ms older. Contacts stay those of the last substep's start.
        return self._refresh(model, data)

    def _point_velocity(self, data: mjx.Data, body: Any, point: jax.Array) -> jax.Array:
        """World linear velocity of a point fixed to ``body`` from its com-based velocity:
        v = v_c + w x (p - c), c the root subtree's centre of mass."""
        cvel = data.cvel[body]
        offset = point - data.subtree_com[self._base_rootid]
        return cvel[..., 3:] + jnp.cross(cvel[..., :3], offset)

    def _quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        """Physical quantities of the robot that observations, rewards and terminations read."""
        base = self.ids.base_body
        # Isaac Lab's root_lin_vel_w is the root body's centre-of-mass velocity; the free
        # joint's qvel[0:3] is the velocity of the base frame's origin.
        com_vel = self._point_velocity(data, base, data.xipos[base])
        feet_pos = data.site_xpos[self.ids.foot_sites]
        feet_vel = self._point_velocity(data, self._foot_bodies, feet_pos)
        contact = data._impl.contact  # MJX JAX implementation: fixed-size contact arrays
        near = contact.dist < self.config.contact_tolerance
        feet_contact = jnp.stack([jnp.any(near & jnp.isin(contact.geom, geoms).any(axis=-1))
                                  for geoms in self.ids.foot_geoms])
        torso = self._torso_lowest(data.geom_xpos[self.ids.torso_geoms],
                                   data.geom_xmat[self.ids.torso_geoms])
        return self._assemble(data, com_vel, feet_pos, feet_vel, feet_contact, torso)

    def _rest_quantities(self, data: mjx.Data) -> dict[str, jax.Array]:
        """``_quantities`` of a new pose at rest (qvel = 0, as every reset starts) from qpos
        alone: every velocity is zero; the feet and the torso shapes come from
        ``poses.Poses``; a foot is in contact when one of its shapes' support spheres
        (``robot.support_spheres``, ``CAPSULE_POINTS`` along a capsule) is within
        ``contact_tolerance`` of the ground straight under its centre. On a plane that is the
        distance MJX's plane contacts measure. On a height field the collider's closest
        points can be nearer, on a slope or a step edge, so a few contacts are missed
        (``bench/light_reset.py``: 1 of 34 on h1_rough's tiles, 2 of 30 on g1_rough's), never
        added. A reset stands the robot 5 mm above the highest ground of a cross around its
        spawn point."""
        poses = self._poses(data.qpos)
        feet_pos = self._poses.site_pos(poses, self.ids.foot_sites)
        xpos, xmat = self._poses.geom_pose(poses, self._foot_geoms)
        local, radius, geom = self._foot_points
        points = xpos[geom] + jnp.einsum("pij,pj->pi", xmat[geom], local)
        gap = points[:, 2] - radius - self.ground_height(points[:, :2])
        near = gap < self.config.contact_tolerance
        feet_contact = jnp.stack([jnp.any(near[self._foot_of_geom[geom] == i])
                                  for i in range(self.robot.num_feet)])
        torso = self._torso_lowest(*self._poses.geom_pose(poses, self.ids.torso_geoms))
        zero = jnp.zeros(3)
        return self._assemble(data, zero, feet_pos, jnp.zeros_like(feet_pos), feet_contact,
                              torso)

    def _assemble(self, data: mjx.Data, com_vel: jax.Array, feet_pos: jax.Array,
                  feet_vel: jax.Array, feet_contact: jax.Array, torso_lowest: jax.Array
                  ) -> dict[str, jax.Array]:
        """The quantities' dict: what comes of qpos, qvel, qacc and ctrl, and the rest."""
        quat = data.qpos[3:7]
        rot = jmath.quat_to_mat(quat)
        yaw = jmath.yaw_of(quat)
        ang_vel = data.qvel[3:6]  # the free joint's angular velocity is in the base frame
        ground = self.ground_height(data.qpos[0:2])
        return {
            "rot": rot, "yaw": yaw,
            "base_lin_vel": rot.T @ data.qvel[0:3],
            "base_lin_vel_com": rot.T @ com_vel,
            "lin_vel_yaw_com": jmath.rotate_z(com_vel, -yaw),
            "base_ang_vel": ang_vel,
            "ang_vel_z_world": (rot @ ang_vel)[2],
            "projected_gravity": -rot[2, :],
            "base_height": data.qpos[2] - ground,
            "joint_pos": data.qpos[self.ids.qpos_adr],
            "joint_vel": data.qvel[self.ids.qvel_adr],
            "joint_acc": data.qacc[self.ids.qvel_adr],
            "torque": data.ctrl,
            "feet_pos": feet_pos, "feet_vel": feet_vel, "feet_contact": feet_contact,
            "feet_height": feet_pos[:, 2] - self.ground_height(feet_pos[:, :2]),
            "torso_lowest": jnp.min(torso_lowest, initial=jnp.inf) - ground,
        }

    def ground_height(self, xy: jax.Array) -> jax.Array:
        """Terrain height under [..., 2] points (a plane: zero)."""
        if self.terrain is None:
            return jnp.zeros(xy.shape[:-1])
        return T.height_at(self._heights, self.terrain.x0, self.config.terrain.horizontal_scale,
                           xy)

    def tile_type(self, sim: SimInfo) -> jax.Array:
        """[] int32 sub-terrain type (index of ``terrain.TYPES``) of the env's tile."""
        return self._col_types[sim.terrain_type]
