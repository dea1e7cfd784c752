"""What every loco-manipulation task shares (``carry``, ``push``, ``door``): the hands that touch
objects, a per-env stage curriculum, the phase and episode-outcome metrics, the
locomotion-quality rows of a velocity reward table, and the choice between end-to-end and
hierarchical training (``jaxloco.tasks.hierarchy``).

A task subclasses ``ManipulationTask`` and defines its objects (``add_to_scene``,
``_scene_reset``, ``_task_model``), phases and success (``PHASE_NAMES``, ``update_info``,
``_done``), failures (``FAILURES``, ``failures``), what it observes of its objects
(``OBJECT_LAYOUT``, ``CRITIC_LAYOUT``, ``NOISY``, ``_object_parts``, ``_critic_parts``),
the signals its reward terms read (``TASK_SIGNALS``, ``_task_signals``) and its own
metrics (``TASK_METRICS``, ``_task_metrics``); the step, the observation assembly, the
terminations and the locomotion signals are this class's. Its info dataclass carries at
least ``phase``, ``max_phase``, ``stage``, ``success_rate``, ``succeeded`` and
``success_time``.

Evaluation by episodes (``jaxloco.evaluation.manipulation``) reads, besides those fields:
``FAILURES`` (names of the ways an episode fails, in the order a report counts them) and
``failures(q, info)``, and ``BIN`` (a per-episode quantity of the info to tabulate success
by, with its label and bin edges).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from brax.envs.base import State

from jaxloco.sim import objects as obj
from jaxloco.sim.env import RobotEnv, SimConfig, SimInfo
from jaxloco.tasks import curriculum, phases
from jaxloco.tasks import rewards as R
from jaxloco.tasks.hierarchy import HierarchyConfig, Walker
from jaxloco.tasks.rewards import Term
from jaxloco.tasks.velocity import (NoiseConfig, TerminationConfig, fell,
                                    isaac_humanoid_rewards, proprioception,
                                    proprioception_noise, with_noise)


@dataclasses.dataclass(frozen=True)
class Span:
    """A range (lo, hi) that widens from ``easy`` at stage 0 to ``full`` at the last stage."""

    easy: tuple[float, float]
    full: tuple[float, float]


@dataclasses.dataclass(frozen=True)
class StageConfig:
    """The per-env stage curriculum (``curriculum.stage``)."""

    num_stages: int = 5
    alpha: float = 0.25
    """Weight of the latest episode in the running success rate."""
    advance: float = 0.6
    retreat: float = 0.15
    max_init_stage: int = 0
    """First episodes start on a stage drawn from 0..max_init_stage."""


@dataclasses.dataclass(frozen=True)
class ManipulationConfig(SimConfig):
    """What every loco-manipulation task's config has (the physics fields are SimConfig's)."""

    stages: StageConfig = StageConfig()
    noise: NoiseConfig = NoiseConfig()
    object_noise: float = 0.01
    """U(-n, n) on the observed object and target positions, m."""
    termination: TerminationConfig = TerminationConfig()
    hierarchy: HierarchyConfig = HierarchyConfig()
    """End to end (default) or a frozen walking policy on the legs (``hierarchy.walker``)."""


# The locomotion-quality rows a manipulation task keeps from a velocity reward table (the rest
# of that table is about tracking a command, which these tasks do not have).
LOCOMOTION_TERMS = ("ang_vel_xy_l2", "flat_orientation_l2", "action_rate_l2", "dof_acc_l2",
                    "dof_torques_l2", "dof_pos_limits", "feet_slide", "joint_deviation_hip",
                    "joint_deviation_torso", "termination_penalty")
LOCOMOTION_SIGNALS = ("yaw", "ang_vel", "projected_gravity", "action", "last_action",
                      "joint_pos", "joint_acc", "torque", "lower", "upper", "default_pos",
                      "foot_vel_xy", "in_contact", "terminated", "success")


def locomotion_terms(table: dict[str, Term] | None = None) -> dict[str, Term]:
    """The ``LOCOMOTION_TERMS`` rows of a velocity table (default Isaac Lab's humanoid one)."""
    table = table if table is not None else isaac_humanoid_rewards()
    return {k: table[k] for k in LOCOMOTION_TERMS}


class ManipulationTask(RobotEnv):
    """The shared part of the loco-manipulation tasks (see the module docstring)."""

    PHASE_NAMES: tuple[str, ...] = ()
    OBJECT_LAYOUT: tuple[tuple[str, int], ...] = ()
    """The task's observation parts between the proprioception and (phase, hands_contact)."""
    CRITIC_LAYOUT: tuple[tuple[str, int], ...] = ()
    """Its privileged parts, before (feet_contact, base_height, difficulty)."""
    NOISY: tuple[str, ...] = ()
    """Parts of OBJECT_LAYOUT observed with ``object_noise``."""
    TASK_SIGNALS: tuple[str, ...] = ()
    TASK_METRICS: tuple[str, ...] = ()
    FAILURES: tuple[str, ...] = ("fell",)
    BIN: tuple[str, str, tuple[float, ...]] = ("", "", ())
    """(info field, label, bin edges) that the evaluation tabulates success by."""
    evaluation = "episodes"
    """eval.py evaluates these tasks by episode outcomes (``evaluation.manipulation``)."""

    def __init__(self, config: ManipulationConfig, **kwargs):
        if "hands" not in config.physics.colliders:
            raise ValueError(f"the {type(self).__name__} task needs env.physics.colliders to "
                             "include hands (the robot's hand shapes that touch its objects)")
        super().__init__(config, **kwargs)
        if self.terrain is not None:
            raise ValueError("the manipulation tasks are on flat ground: set "
                             "env.terrain_enabled=false")
        self._hands = np.array([self.mj_model.geom(g).id
                                for g in self.robot.colliders["hands"]])
        self._hand_sign = np.array([1.0 if "left" in g else -1.0
                                    for g in self.robot.colliders["hands"]], np.float32)
        h = config.hierarchy
        self.walker = (Walker.load(h.walker, self.robot, h, config.ctrl_dt,
                                   config.physics.timestep) if h.walker else None)
        n = self.robot.num_joints
        self.policy_layout = (
            ("base_lin_vel", 3), ("base_ang_vel", 3), ("projected_gravity", 3),
            ("joint_pos", n), ("joint_vel", n), ("last_action", n),
            *self.OBJECT_LAYOUT,
            ("phase", len(self.PHASE_NAMES)), ("hands_contact", len(self._hands)),
        )
        self.critic_extra_layout = (*self.CRITIC_LAYOUT, ("feet_contact", self.robot.num_feet),
                                    ("base_height", 1), ("difficulty", 1))

    def _check_rewards(self) -> None:
        """The reward table reads only signals this task has and names only its phases
        (called by the task once its own ids are set)."""
        R.check_table(self.config.rewards, set(self._signal_names()),
                      num_phases=len(self.PHASE_NAMES))

    # ----------------------------------------------------------------- actions

    @property
    def action_size(self) -> int:
        return self.walker.action_size if self.walker is not None else self.robot.num_joints

    def _joint_action(self, state: State, action: jax.Array) -> jax.Array:
        """Hierarchical mode: the walker's joint action on the current state, the task
        joints from ``action[3:]`` (``Walker.joint_action``)."""
        if self.walker is None:
            return action
        data, sim = state.pipeline_state, state.info["sim"]
        q = self._quantities(data)
        parts = proprioception(q, sim.rand.joint_offset, self.default_pose, sim.last_action)
        if self.walker.scan is not None:
            parts["height_scan"] = self.walker.height_scan(data.qpos[0:3], q["yaw"],
                                                           self.ground_height)
        return self.walker.joint_action(parts, action)

    def hands_touching(self, contact, geoms: np.ndarray) -> jax.Array:
        """[H] bool: each hand shape touches one of ``geoms`` (MJX contacts)."""
        tol = self.config.phase.contact_tolerance
        return jnp.stack([obj.touching(contact, np.array([h]), geoms, tol) for h in self._hands])

    # ----------------------------------------------------------------- curricula

    def difficulty(self, stage: jax.Array) -> jax.Array:
        return stage.astype(jnp.float32) / max(self.config.stages.num_stages - 1, 1)

    def _draw(self, rng: jax.Array, span: Span, difficulty: jax.Array) -> jax.Array:
        lo, hi = curriculum.lerp_range(span.easy, span.full, difficulty)
        return jax.random.uniform(rng, (), minval=lo, maxval=hi)

    def _chance(self, rng: jax.Array, span: Span, difficulty: jax.Array) -> jax.Array:
        """[] bool, true with the probability of ``span``'s upper end at ``difficulty`` (a
        share that widens with the stage; its lower end is not used)."""
        return jax.random.uniform(rng) < curriculum.lerp_range(span.easy, span.full,
                                                               difficulty)[1]

    def initial_curriculum(self, rng: jax.Array) -> dict[str, jax.Array]:
        k_base, k_stage = jax.random.split(rng)
        top = min(self.config.stages.max_init_stage, self.config.stages.num_stages - 1)
        return {**super().initial_curriculum(k_base),
                "stage": jax.random.randint(k_stage, (), 0, top + 1).astype(jnp.int32),
                "success_rate": jnp.zeros(())}

    def checked_stage(self, stage: int | None = None) -> int:
        """``stage`` (default: the last, the full randomisation range), or a ValueError when
        it is not one of this task's stages."""
        last = self.config.stages.num_stages - 1
        stage = last if stage is None else stage
        if not 0 <= stage <= last:
            raise ValueError(f"stage {stage} is outside this task's stages 0..{last}")
        return stage

    def reset_at_stage(self, rng: jax.Array, stage: int) -> State:
        """A fresh episode at curriculum ``stage`` (evaluation: the last one is the full
        randomisation range)."""
        return self.reset_with_curriculum(rng, {**self.initial_curriculum(rng),
                                                "stage": jnp.int32(stage)})

    def task_curriculum(self, info: Any) -> dict[str, jax.Array]:
        return {"stage": info.stage, "success_rate": info.success_rate}

    def next_curriculum(self, state: State, rng: jax.Array) -> dict[str, jax.Array]:
        st = self.config.stages
        info = state.info["task"]
        cur = self.curriculum_state(state)
        cur["stage"], cur["success_rate"] = curriculum.stage(
            info.stage, info.success_rate, info.succeeded, st.num_stages, st.alpha,
            st.advance, st.retreat)
        return cur

    # ----------------------------------------------------------------- outcomes

    def _fell(self, q: dict[str, jax.Array], info: Any) -> jax.Array:
        """The robot's own terminations: base too low, tilted, torso on the ground."""
        return fell(q, self.config.termination)

    def update_info(self, q: dict[str, jax.Array], info: Any, t: jax.Array
                    ) -> tuple[Any, jax.Array]:
        """(the task state after a step that reached ``q``, ``t`` s into the episode; whether
        the task succeeded on that step). The MJX step and the native evaluation share it."""
        raise NotImplementedError

    def failures(self, q: dict[str, jax.Array], info: Any) -> dict[str, jax.Array]:
        """The ways an episode fails, measured now, under the names of ``FAILURES``."""
        return {"fell": self._fell(q, info)}

    def _done(self, q: dict[str, jax.Array], info: Any) -> jax.Array:
        """The task's success ends the episode (measured on the state the step reached)."""
        raise NotImplementedError

    def _terminated(self, q: dict[str, jax.Array], info: Any) -> jax.Array:
        failed = self.failures(q, info)
        return self._done(q, info) | jnp.any(jnp.stack(list(failed.values())))

    def _advance(self, info: Any, reached: jax.Array, back_to: jax.Array | None = None
                 ) -> tuple[jax.Array, jax.Array]:
        """(the next phase, success): one phase on when the current phase's goal is reached
        (``phases.advance``); success when the last phase's goal is reached in it."""
        last = len(self.PHASE_NAMES) - 1
        phase = phases.advance(info.phase, reached, back_to)
        return phase, (info.phase == last) & reached[last] & ~info.succeeded

    # ----------------------------------------------------------------- step

    def _task_step(self, state: State, data: Any, q: dict[str, jax.Array], action: jax.Array,
                   sim: SimInfo, terminated: jax.Array, rng: jax.Array
                   ) -> tuple[Any, dict[str, jax.Array], jax.Array, dict[str, jax.Array]]:
        cfg = self.config
        before = state.info["task"]
        t = (sim.step - sim.first_step).astype(jnp.float32) * cfg.ctrl_dt
        info, success = self.update_info(q, before, t)
        signals = {**self._locomotion_signals(q, action, sim.last_action, success,
                                              terminated & ~success),
                   **self._task_signals(q, info, before)}
        values = R.evaluate(cfg.rewards, signals)
        reward, weighted = R.aggregate(cfg.rewards, values, cfg.ctrl_dt, phase=info.phase)
        ended = (terminated | (sim.step >= self.episode_steps)).astype(jnp.float32)
        metrics = {f"reward/{k}": v for k, v in weighted.items()}
        metrics.update(self.outcome_metrics(q, info, success, ended))
        metrics.update(self._task_metrics(q, info, ended))
        metrics["base_height"] = q["base_height"]
        obs = self._observe(q, info, sim, action,
                            noise_key=rng if cfg.noise.enabled else None)
        return info, obs, reward, metrics

    def _task_signals(self, q: dict[str, jax.Array], info: Any, before: Any
                      ) -> dict[str, jax.Array]:
        """The task's own signals (``TASK_SIGNALS``) for its reward terms; ``before`` is the
        info of the step before."""
        raise NotImplementedError

    def _task_metrics(self, q: dict[str, jax.Array], info: Any, ended: jax.Array
                      ) -> dict[str, jax.Array]:
        """The task's own per-step metrics (``TASK_METRICS``)."""
        return {}

    def _locomotion_signals(self, q: dict[str, jax.Array], action: jax.Array,
                            last_action: jax.Array, success: jax.Array, failed: jax.Array
                            ) -> dict[str, jax.Array]:
        """The robot's signals (``LOCOMOTION_SIGNALS``, the joint-group masks) that the
        locomotion-quality terms and the completion bonus read."""
        signals = {
            "yaw": q["yaw"], "ang_vel": q["base_ang_vel"],
            "projected_gravity": q["projected_gravity"],
            "action": action, "last_action": last_action,
            "joint_pos": q["joint_pos"], "joint_acc": q["joint_acc"], "torque": q["torque"],
            "lower": jnp.asarray(self.ids.soft_lower), "upper": jnp.asarray(self.ids.soft_upper),
            "default_pos": self.default_pose, "foot_vel_xy": q["feet_vel"][:, :2],
            "in_contact": q["feet_contact"], "terminated": failed, "success": success,
        }
        signals.update({f"mask/{g}": m for g, m in self.masks.items()})
        return signals

    def _signal_names(self) -> list[str]:
        return (list(LOCOMOTION_SIGNALS) + list(self.TASK_SIGNALS)
                + [f"mask/{g}" for g in self.masks])

    def metric_names(self) -> list[str]:
        return ([f"reward/{k}" for k, t in self.config.rewards.items() if t.weight != 0.0]
                + self.outcome_metric_names() + list(self.TASK_METRICS) + ["base_height"])

    # ----------------------------------------------------------------- observations

    def _object_parts(self, q: dict[str, jax.Array], info: Any) -> dict[str, jax.Array]:
        """The task's observation parts (``OBJECT_LAYOUT``), clean."""
        raise NotImplementedError

    def _critic_parts(self, q: dict[str, jax.Array], info: Any) -> dict[str, jax.Array]:
        """The task's privileged parts (``CRITIC_LAYOUT``)."""
        raise NotImplementedError

    def _observe(self, q: dict[str, jax.Array], info: Any, sim: SimInfo,
                 last_action: jax.Array, noise_key: jax.Array | None) -> dict[str, jax.Array]:
        """Policy (noisy) and critic (clean + privileged) observations, in the layouts."""
        parts = {
            **proprioception(q, sim.rand.joint_offset, self.default_pose, last_action),
            **self._object_parts(q, info),
            "phase": phases.one_hot(info.phase, len(self.PHASE_NAMES)),
            "hands_contact": q["hands_contact"].astype(jnp.float32),
        }
        clean = jnp.concatenate([parts[name] for name, _ in self.policy_layout])
        noisy = clean
        if noise_key is not None:
            scale = {**proprioception_noise(self.config.noise),
                     **{name: self.config.object_noise for name in self.NOISY}}
            noisy = with_noise(clean, self.policy_layout, scale, noise_key)
        extra = {
            **self._critic_parts(q, info),
            "feet_contact": q["feet_contact"].astype(jnp.float32),
            "base_height": q["base_height"][None], "difficulty": self.difficulty(info.stage)[None],
        }
        critic = jnp.concatenate([clean] + [extra[name] for name, _ in self.critic_extra_layout])
        return {"state": noisy, "privileged_state": critic}

    def outcome_metrics(self, q: dict[str, jax.Array], info: Any, success: jax.Array,
                        ended: jax.Array) -> dict[str, jax.Array]:
        """Per-step metrics of how episodes end. "x@w" weighs metric x (the trainer logs
        sum(x w) / sum(w)): shares of the episodes that ended this iteration; "final" those
        at the last stage."""
        final = ended * (info.stage == self.config.stages.num_stages - 1)
        out = {
            "phase": info.phase.astype(jnp.float32), "stage": info.stage.astype(jnp.float32),
            "success_rate": info.success_rate,
            "episode_success": info.succeeded.astype(jnp.float32), "episode_success@w": ended,
            "episode_success_final": info.succeeded.astype(jnp.float32),
            "episode_success_final@w": final,
            "episode_max_phase": info.max_phase.astype(jnp.float32),
            "episode_max_phase@w": ended,
        }
        for name, failed in self.failures(q, info).items():
            out[f"episode_{name}"] = (failed & ~success).astype(jnp.float32)
            out[f"episode_{name}@w"] = ended
        return out

    def outcome_metric_names(self) -> list[str]:
        names = ["phase", "stage", "success_rate", "episode_success", "episode_success@w",
                 "episode_success_final", "episode_success_final@w", "episode_max_phase",
                 "episode_max_phase@w"]
        return names + [f"episode_{n}{w}" for n in self.FAILURES for w in ("", "@w")]

    # ----------------------------------------------------------------- export

    def export_arrays(self) -> dict[str, np.ndarray]:
        """A hierarchical policy file embeds its walker (``NumpyPolicy.compose``)."""
        return self.walker.policy.arrays("walker/") if self.walker is not None else {}

    def export_meta(self) -> dict[str, Any]:
        term = self.config.termination
        meta = {
            **super().export_meta(),
            "phases": list(self.PHASE_NAMES),
            "termination": {"min_base_height": term.min_base_height, "max_tilt": term.max_tilt,
                            "torso_contact": term.torso_contact},
            "hierarchy": None,
        }
        if self.walker is not None:
            w = self.walker
            meta["hierarchy"] = {
                "walker": self.config.hierarchy.walker, "walker_meta": w.policy.meta,
                "task_joints": self.config.hierarchy.task_joints,
                "task_index": w.task_index.tolist(),
                "command_scale": w.scale.tolist(),
                "command_ranges": np.stack([w.low, w.high], -1).tolist(),
                "action": "[c_x, c_y, c_z, task joints]: the walker's command is "
                          "clip(command_scale * a[:3], command_ranges)",
            }
        return meta


def with_hierarchy_of(config: ManipulationConfig, policy, path) -> ManipulationConfig:
    """``config`` in the mode a policy file was trained in: a hierarchical file's own walker
    (embedded in it; ``Walker.load`` reads it from there), task joints and command scale;
    end to end for an end-to-end file."""
    h = policy.meta.get("hierarchy")
    mode = HierarchyConfig() if h is None else HierarchyConfig(
        walker=str(path), task_joints=h["task_joints"], command_scale=tuple(h["command_scale"]))
    return dataclasses.replace(config, hierarchy=mode)
