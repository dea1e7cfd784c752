"""PPO whose whole iteration (rollout, GAE, epochs x minibatches, normaliser) is one jitted graph.

``make_train(config, env)`` returns a ``Trainer`` with

- ``init(rng) -> TrainState``: networks, optimiser, normalisers and a batch of fresh envs;
- ``train_step(state) -> (state, metrics)``: ``config.iterations_per_call`` iterations in one
  ``lax.scan`` (jitted, state buffers donated), metrics stacked over those iterations.

The env implements ``jaxloco.learning.protocol.TrainEnv``.

The defaults are rsl_rl's H1 rough PPO settings (REFERENCE.md section 3).
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax
from brax.envs.base import Env, State
from flax import struct
from jax.sharding import Mesh, NamedSharding
from jax.sharding import PartitionSpec as P

from jaxloco.learning import networks as nn
from jaxloco import precision
from jaxloco.config import FieldError
from jaxloco.learning.autoreset import autoreset
from jaxloco.learning.normalizer import Normalizer
from jaxloco.learning import losses
from jaxloco.learning import protocol


@dataclasses.dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (defaults: rsl_rl H1 rough) and batch layout."""

    num_envs: int = 8192
    """Parallel envs (the global batch over all devices)."""
    unroll_length: int = 24
    """Env steps per env per iteration."""
    num_iterations: int = 1500
    """Iterations of a whole run."""
    iterations_per_call: int = 10
    """Iterations fused into one jitted call (fewer host round trips)."""
    num_epochs: int = 5
    num_minibatches: int = 4
    learning_rate: float = 1e-3
    """Initial Adam learning rate."""
    schedule: str = "adaptive"
    """'adaptive' (KL-driven, rsl_rl) or 'fixed'."""
    desired_kl: float = 0.01
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip: float = 0.2
    entropy_coef: float = 0.01
    value_coef: float = 1.0
    clip_value_loss: bool = True
    max_grad_norm: float = 1.0
    normalize_advantages: bool = True
    actor_hidden: tuple[int, ...] = (512, 256, 128)
    critic_hidden: tuple[int, ...] = (512, 256, 128)
    init_std: float = 1.0
    """Initial action std (learned, state-independent)."""
    max_std: float = 0.0
    """A ceiling on each action dimension's std, kept after every update (and on a policy
    the run starts from); 0: none. Where an action's effect saturates (a command clipped to
    a range), nothing opposes the entropy bonus and Adam raises that log-std by a near-constant
    step per update without end: a hierarchical g1_carry_box run's command stds reached
    40-150 in 930 iterations."""
    init_at_nominal: bool = True
    """A fresh actor's output bias is the env's ``nominal_action`` where it has one (the carry
    task: the arms holding the box), so that the policy's mean starts there; otherwise, and
    when false, the bias is PyTorch's small uniform one (the mean starts near zero, the
    default pose)."""
    normalize_observations: bool = True
    asymmetric_critic: bool = True
    """The critic reads the privileged observation; otherwise the policy's."""
    reset_capacity: int = 0
    """Envs reset per auto-reset block; 0 means an eighth of the envs of a device."""
    matmul_precision: str = ""
    """Matmul precision of the actor and critic, in the rollout and the updates
    (``jaxloco.precision``): "" follows the global JAX setting, "highest" is full float32,
    "tensorfloat32" is TF32 on NVIDIA GPUs. The env's physics has its own setting."""
    critic_warmup_iterations: int = 0
    """Iterations at the start of a run in which only the critic learns: the actor, its
    action std and the learning rate stay as they are, while Adam's moments of the actor's
    gradients warm up. For a run whose actor starts from a trained policy (``run.init_from``)
    and whose critic starts from scratch, so that the first policy updates follow a critic
    that already knows that policy's values, with steps of a running Adam's size."""
    desynchronize: bool = True
    """Start the envs at random points of their first episode (if the env can), so that
    they do not all time out in the same step (rsl_rl: init_at_random_ep_len)."""

    def validate(self) -> None:
        """Ranges, choices and divisibility, checked where the config is parsed."""
        for name in ("num_envs", "unroll_length", "num_iterations", "iterations_per_call",
                     "num_epochs", "num_minibatches"):
            if getattr(self, name) < 1:
                raise FieldError(name, getattr(self, name), "an integer >= 1")
        if self.num_iterations % self.iterations_per_call:
            raise FieldError("num_iterations", self.num_iterations,
                             f"a multiple of iterations_per_call = {self.iterations_per_call}")
        batch = self.num_envs * self.unroll_length
        if batch % self.num_minibatches:
            raise FieldError("num_minibatches", self.num_minibatches,
                             f"a divisor of num_envs * unroll_length = {batch}")
        if self.schedule not in ("adaptive", "fixed"):
            raise FieldError("schedule", self.schedule, "'adaptive' or 'fixed'")
        for name in ("learning_rate", "desired_kl", "clip", "max_grad_norm", "init_std"):
            if getattr(self, name) <= 0:
                raise FieldError(name, getattr(self, name), "a number > 0")
        for name in ("gamma", "gae_lambda"):
            if not 0 <= getattr(self, name) <= 1:
                raise FieldError(name, getattr(self, name), "a number in [0, 1]")
        if self.max_std and not self.max_std >= self.init_std:  # nan fails too
            raise FieldError("max_std", self.max_std,
                             f"0 (no ceiling) or a number >= init_std = {self.init_std}")
        for name in ("entropy_coef", "value_coef", "reset_capacity", "critic_warmup_iterations"):
            if getattr(self, name) < 0:
                raise FieldError(name, getattr(self, name), "a number >= 0")
        for name in ("actor_hidden", "critic_hidden"):
            if any(width < 1 for width in getattr(self, name)):
                raise FieldError(name, getattr(self, name), "layer widths >= 1")
        if 0 < self.num_iterations <= self.critic_warmup_iterations:
            raise FieldError("critic_warmup_iterations", self.critic_warmup_iterations,
                             f"fewer than num_iterations = {self.num_iterations}, or the actor "
                             "never learns")
        if self.matmul_precision not in precision.NAMES:
            raise FieldError("matmul_precision", self.matmul_precision,
                             f"one of {', '.join(repr(n) for n in precision.NAMES)}")


@struct.dataclass
class EpisodeStats:
    """Running sums of the unfinished episode of every env ([B] arrays)."""

    ret: jax.Array
    length: jax.Array
    terms: dict[str, jax.Array]


@struct.dataclass
class TrainState:
    params: dict[str, Any]
    opt_state: Any
    policy_norm: Normalizer
    critic_norm: Normalizer
    env_state: State
    episode: EpisodeStats
    rng: jax.Array
    lr: jax.Array
    iteration: jax.Array


@struct.dataclass
class Transition:
    obs: jax.Array
    critic_obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    mean: jax.Array
    value: jax.Array
    next_value: jax.Array
    reward: jax.Array
    termination: jax.Array
    done: jax.Array


def _step_metrics(metrics: dict[str, jax.Array]) -> dict[str, dict[str, jax.Array]]:
    """One step's per-env metrics reduced over the batch: "mean" holds each metric's batch
    mean; a metric "x" with a weight "x@w" (e.g. the terrain level of the envs on one terrain
    type, or the success of the episodes that ended) gets sum(x * w) and sum(w) instead, so
    that the iteration's value is the ratio of their sums over every step and device
    (``_weighted_means``), not a mean of per-step ratios: steps where no weight falls would
    count as zeros."""
    out = {"mean": {}, "num": {}, "den": {}}
    for k, v in metrics.items():
        if k.endswith("@w"):
            continue
        w = metrics.get(k + "@w")
        if w is None:
            out["mean"][k] = jnp.mean(v)
        else:
            out["num"][k], out["den"][k] = jnp.sum(v * w), jnp.sum(w)
    return out


def _weighted_means(steps: dict[str, dict[str, jax.Array]], pmean, psum
                    ) -> dict[str, jax.Array]:
    """The iteration's value of each metric from ``_step_metrics`` stacked over the steps."""
    out = {k: pmean(jnp.mean(v)) for k, v in steps["mean"].items()}
    for k, num in steps["num"].items():
        out[k] = psum(jnp.sum(num)) / jnp.maximum(psum(jnp.sum(steps["den"][k])), 1e-6)
    return out


def policy_apply(params: dict[str, Any], norm: Normalizer, obs: jax.Array,
                 normalize: bool = True) -> jax.Array:
    """Deterministic action (the Gaussian's mean). obs: [..., D] raw observation."""
    x = norm.apply(obs) if normalize else obs
    return nn.mlp_apply(params["actor"], x)


@dataclasses.dataclass
class Trainer:
    config: PPOConfig
    env: Env
    init: Callable[[jax.Array], TrainState]
    train_step: Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]
    iteration: Callable[[TrainState], tuple[TrainState, dict[str, jax.Array]]]
    start_envs: Callable[[State, jax.Array], tuple[State, EpisodeStats]]
    """(reset env_state, [num_envs] phase keys) -> (env_state, episode): fresh envs as
    ``init`` starts them (desynchronised, empty episode sums), for a rebuilt state."""
    rollout: Callable[..., Any]
    """(state, rng) -> (env_state, episode, finished, trajectory, step metrics): the unroll
    with auto-reset, un-jitted (one device). The two halves of ``iteration``, for profiling."""
    update: Callable[..., Any]
    """(state, trajectory, rng) -> (params, opt_state, lr, stats): GAE and the epochs x
    minibatches of PPO updates, un-jitted (one device)."""
    reset_capacity: int = 1
    """Envs per auto-reset block on each device (ppo.reset_capacity, or its default)."""
    mesh: Mesh | None = None
    shardings: TrainState | None = None
    """NamedShardings of a TrainState over the mesh (None without one)."""

    def place(self, state: TrainState) -> TrainState:
        """Lay a global TrainState out over the mesh (identity without one).

        Built from host copies with ``make_array_from_callback``, which also works when the
        mesh spans several processes (each holds the same global value).
        """
        if self.mesh is None:
            return state
        host = jax.tree.map(np.asarray, state)
        return jax.tree.map(
            lambda x, p: jax.make_array_from_callback(
                x.shape, NamedSharding(self.mesh, p), lambda idx, x=x: x[idx]),
            host, state_specs(state))

    @property
    def steps_per_iteration(self) -> int:
        return self.config.num_envs * self.config.unroll_length


def _split_obs(obs: Any, asymmetric: bool) -> tuple[jax.Array, jax.Array]:
    if isinstance(obs, dict):
        return obs["state"], obs["privileged_state"] if asymmetric else obs["state"]
    return obs, obs


DATA_AXIS = "data"


def _action_array(env: Env, name: str) -> np.ndarray | None:
    """The env's optional per-action array ``name`` (``protocol``), shape-checked; None when
    it has none."""
    value = getattr(env, name, None)
    if value is not None and np.shape(value) != (env.action_size,):
        raise ValueError(f"the env's {name} has shape {np.shape(value)}, its action_size is "
                         f"{env.action_size}")
    return value


def make_train(config: PPOConfig, env: Env, mesh: Mesh | None = None) -> Trainer:
    """Build the PPO trainer for ``env``.

    mesh: a device mesh with one axis named "data" (``jaxloco.learning.parallel.data_mesh``). The
    envs and their rollouts are split across it, networks, optimiser and normalisers are
    replicated, and gradients, KL, advantage and observation statistics are averaged over it,
    so the learner sees the same global batch on any number of devices. Random draws are
    made for the global batch and sliced per device, so a run on D devices follows the
    1-device run up to floating-point reduction order. None: one device, no collectives.
    """
    cfg = config
    devices = mesh.shape[DATA_AXIS] if mesh is not None else 1
    axis_name = DATA_AXIS if mesh is not None else None
    if cfg.num_envs % devices:
        raise ValueError(f"ppo.num_envs = {cfg.num_envs} is not divisible by the "
                         f"{devices} devices of the mesh")
    n_envs = cfg.num_envs // devices
    batch = n_envs * cfg.unroll_length
    if batch % cfg.num_minibatches:
        raise ValueError(f"num_envs * unroll_length = {batch} is not divisible by "
                         f"num_minibatches = {cfg.num_minibatches}")
    if cfg.schedule not in ("adaptive", "fixed"):
        raise ValueError(f"ppo.schedule must be 'adaptive' or 'fixed', not {cfg.schedule!r}")
    precision.check(cfg.matmul_precision, "ppo.matmul_precision")
    learner = lambda: precision.scope(cfg.matmul_precision)
    capacity = cfg.reset_capacity or max(1, n_envs // 8)
    obs_sizes = env.observation_size
    if isinstance(obs_sizes, dict):
        policy_size = obs_sizes["state"][0]
        critic_size = obs_sizes["privileged_state" if cfg.asymmetric_critic else "state"][0]
    else:
        policy_size = critic_size = obs_sizes
    act_size = env.action_size
    nominal = _action_array(env, "nominal_action") if cfg.init_at_nominal else None
    unused = _action_array(env, "unused_actions")
    # Actions the env never applies (a g1_walker's arms) are sampled but left out of the
    # log-probability, the entropy and the KL: they would carry no signal, and the entropy
    # bonus alone would raise their stds without end. Their weights get no gradient.
    used = None if unused is None or not np.any(unused) else np.flatnonzero(~np.asarray(unused))

    def own(x):
        """[..., A] -> [..., used]: the entries of the actions the env applies."""
        return x if used is None else x[..., used]

    optimizer = optax.chain(optax.clip_by_global_norm(cfg.max_grad_norm), optax.scale_by_adam())
    protocol.check(env)
    v_reset, v_step = jax.vmap(env.reset), jax.vmap(env.step)
    v_reset_from = jax.vmap(env.reset_from)

    def pmean(x):
        return jax.lax.pmean(x, axis_name) if axis_name else x

    def psum(x):
        return jax.lax.psum(x, axis_name) if axis_name else x

    def env_offset():
        """Index of this device's first env in the global batch."""
        return jax.lax.axis_index(axis_name) * n_envs if axis_name else 0

    def local_slice(x):
        """This device's rows of a global [num_envs, ...] array."""
        return jax.lax.dynamic_slice_in_dim(x, env_offset(), n_envs) if axis_name else x

    def actor(params, norm, obs):
        with learner():
            return policy_apply(params, norm, obs, cfg.normalize_observations)

    def value_fn(params, norm, critic_obs):
        with learner():
            x = norm.apply(critic_obs) if cfg.normalize_observations else critic_obs
            return nn.mlp_apply(params["critic"], x)[..., 0]

    def start_envs(env_state: State, phase_keys: jax.Array) -> tuple[State, EpisodeStats]:
        """Freshly reset envs, desynchronised (ppo.desynchronize), with empty episode sums.
        phase_keys: [num_envs] keys of the desynchronisation draws."""
        if cfg.desynchronize:
            env_state = jax.vmap(env.desynchronize)(env_state, phase_keys)
        zeros = jnp.zeros(cfg.num_envs)
        terms = {k: zeros for k in env_state.metrics if k.startswith("reward/")}
        episode = EpisodeStats(ret=zeros, length=zeros, terms=terms)
        return env_state, episode

    def init(rng: jax.Array) -> TrainState:
        k_actor, k_critic, k_env, k_phase, rng = jax.random.split(rng, 5)
        actor = nn.mlp_init(k_actor, (policy_size, *cfg.actor_hidden, act_size), 0.01)
        if nominal is not None:
            actor[-1] = dict(actor[-1], b=jnp.asarray(nominal, jnp.float32))
        params = {
            "actor": actor,
            "critic": nn.mlp_init(k_critic, (critic_size, *cfg.critic_hidden, 1)),
            "log_std": jnp.full((act_size,), jnp.log(cfg.init_std), jnp.float32),
        }
        env_state, episode = start_envs(v_reset(jax.random.split(k_env, cfg.num_envs)),
                                        jax.random.split(k_phase, cfg.num_envs))
        return TrainState(params=params, opt_state=optimizer.init(params),
                          policy_norm=Normalizer.create(policy_size),
                          critic_norm=Normalizer.create(critic_size), env_state=env_state,
                          episode=episode, rng=rng, lr=jnp.asarray(cfg.learning_rate, jnp.float32),
                          iteration=jnp.zeros((), jnp.int32))

    def rollout(ts: TrainState, rng: jax.Array):
        params = ts.params
        std = jnp.exp(params["log_std"])

        def one(carry, _):
            env_state, episode, finished, rng = carry
            rng, k_act, k_reset = jax.random.split(rng, 3)
            obs, critic_obs = _split_obs(env_state.obs, cfg.asymmetric_critic)
            mean = actor(params, ts.policy_norm, obs)
            noise = local_slice(jax.random.normal(k_act, (cfg.num_envs, act_size)))
            action = mean + std * noise
            log_prob = nn.gaussian_log_prob(own(mean), own(params["log_std"]), own(action))
            value = value_fn(params, ts.critic_norm, critic_obs)
            nxt = v_step(env_state, action)
            _, next_critic_obs = _split_obs(nxt.obs, cfg.asymmetric_critic)
            next_value = value_fn(params, ts.critic_norm, next_critic_obs)
            term, done = nxt.info["termination"], nxt.done
            # Episode bookkeeping: sums of the episodes that end at this step.
            ret, length = episode.ret + nxt.reward, episode.length + 1
            terms = {k: v + nxt.metrics[k] for k, v in episode.terms.items()}
            finished = {
                "count": finished["count"] + jnp.sum(done),
                "falls": finished["falls"] + jnp.sum(term),
                "return": finished["return"] + jnp.sum(done * ret),
                "length": finished["length"] + jnp.sum(done * length),
                "terms": {k: finished["terms"][k] + jnp.sum(done * v) for k, v in terms.items()},
            }
            keep = 1.0 - done
            episode = EpisodeStats(ret=ret * keep, length=length * keep,
                                   terms={k: v * keep for k, v in terms.items()})
            step_metrics = _step_metrics({k: v for k, v in nxt.metrics.items()
                                          if not k.startswith("reward/")})
            tr = Transition(obs=obs, critic_obs=critic_obs, action=action, log_prob=log_prob,
                            mean=mean, value=value, next_value=next_value, reward=nxt.reward,
                            termination=term, done=done)
            nxt = autoreset(v_reset_from, nxt, k_reset, capacity, offset=env_offset())
            return (nxt, episode, finished, rng), (tr, step_metrics)

        zero = jnp.zeros(())
        finished = {"count": zero, "falls": zero, "return": zero, "length": zero,
                    "terms": {k: zero for k in ts.episode.terms}}
        (env_state, episode, finished, _), (traj, step_metrics) = jax.lax.scan(
            one, (ts.env_state, ts.episode, finished, rng), None, length=cfg.unroll_length)
        return env_state, episode, finished, traj, step_metrics

    warmup = cfg.critic_warmup_iterations  # 0 leaves the graph as it was without it

    def warmed_up(ts: TrainState) -> jax.Array:
        """Whether the critic warm-up (ppo.critic_warmup_iterations) is over: the actor learns."""
        return ts.iteration >= warmup

    def loss_fn(params, ts: TrainState, mb: Transition, adv: jax.Array, ret: jax.Array):
        mean = actor(params, ts.policy_norm, mb.obs)
        log_prob = nn.gaussian_log_prob(own(mean), own(params["log_std"]), own(mb.action))
        value = value_fn(params, ts.critic_norm, mb.critic_obs)
        clip_value = cfg.clip_value_loss
        if warmup and clip_value:
            # a fresh critic must leave its values quickly: the clip would hold it within
            # ppo.clip of them per iteration through the warm-up
            clip_value = warmed_up(ts)
        loss, stats = losses.ppo_loss(log_prob, mb.log_prob, adv, value, mb.value, ret,
                                      nn.gaussian_entropy(own(params["log_std"])), cfg.clip,
                                      cfg.value_coef, cfg.entropy_coef, clip_value)
        return loss, (stats, mean)

    def update(ts: TrainState, traj: Transition, rng: jax.Array):
        adv, ret = losses.gae(traj.reward, traj.value, traj.next_value, traj.termination,
                              traj.done, cfg.gamma, cfg.gae_lambda)
        if cfg.normalize_advantages:
            count = psum(jnp.asarray(adv.size, jnp.float32))
            mu = psum(jnp.sum(adv)) / count
            var = psum(jnp.sum(jnp.square(adv - mu))) / count
            adv = (adv - mu) / (jnp.sqrt(var) + 1e-8)
        # Minibatches of the global batch, the same on any number of devices: every device
        # gathers the [T, num_envs] batch (envs in global order), draws the same permutation
        # of its T * num_envs rows (same key) and takes its own share, positions
        # d * share .. (d + 1) * share, of each global minibatch; the pmean of the shares'
        # gradients is then the global minibatch's gradient, up to summation order. (A
        # device permuting only its local rows would form other minibatches than one
        # device does.) The price: each device holds a copy of the global batch.
        def gather(x):  # [T, n_envs, ...] -> [T, num_envs, ...]
            return jax.lax.all_gather(x, axis_name, axis=1, tiled=True) if axis_name else x

        global_batch = cfg.num_envs * cfg.unroll_length
        share = batch // cfg.num_minibatches  # rows of each minibatch on each device
        device = jax.lax.axis_index(axis_name) if axis_name else 0
        flat = jax.tree.map(lambda x: gather(x).reshape((global_batch,) + x.shape[2:]),
                            (traj, adv, ret))
        old_log_std = ts.params["log_std"]
        grad_fn = jax.grad(loss_fn, has_aux=True)
        learn_actor = warmed_up(ts)

        def minibatch_step(carry, mb):
            params, opt_state, lr = carry
            tr, mb_adv, mb_ret = mb
            grads, (stats, mean) = grad_fn(params, ts, tr, mb_adv, mb_ret)
            # rsl_rl: the KL between the rollout policy and the current one (from the loss's
            # own forward pass, before this step) sets the size of this minibatch's step.
            kl = pmean(jnp.mean(nn.gaussian_kl(own(tr.mean), own(old_log_std), own(mean),
                                               own(params["log_std"]))))
            if cfg.schedule == "adaptive":
                adapted = losses.adaptive_lr(lr, kl, cfg.desired_kl)
                lr = jnp.where(learn_actor, adapted, lr) if warmup else adapted
            grads = pmean(grads)
            updates, opt_state = optimizer.update(grads, opt_state, params)
            if warmup:
                # The critic alone moves. Adam still sees the actor's gradients, so that its
                # moments are warm when the actor joins: a fresh Adam's first step is the
                # learning rate on every weight at once, enough to wreck a trained policy.
                keep = learn_actor.astype(jnp.float32)
                updates = dict(updates, log_std=updates["log_std"] * keep,
                               actor=jax.tree.map(lambda u: u * keep, updates["actor"]))
            params = jax.tree.map(lambda p, u: p - lr * u, params, updates)
            if cfg.max_std:
                params = dict(params, log_std=jnp.minimum(params["log_std"],
                                                          np.float32(np.log(cfg.max_std))))
            stats = dict(stats, kl=kl, grad_norm=optax.global_norm(grads))
            return (params, opt_state, lr), stats

        def epoch(carry, key):
            perm = jax.random.permutation(key, global_batch)
            rows = jax.lax.dynamic_index_in_dim(  # [num_minibatches, share]
                perm.reshape(cfg.num_minibatches, devices, share), device, axis=1,
                keepdims=False)
            shuffled = jax.tree.map(lambda x: x[rows], flat)
            return jax.lax.scan(minibatch_step, carry, shuffled)

        (params, opt_state, lr), stats = jax.lax.scan(
            epoch, (ts.params, ts.opt_state, ts.lr), jax.random.split(rng, cfg.num_epochs))
        return params, opt_state, lr, jax.tree.map(jnp.mean, stats)

    def iteration(ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        rng, k_roll, k_update = jax.random.split(ts.rng, 3)
        env_state, episode, finished, traj, step_metrics = rollout(ts, k_roll)
        params, opt_state, lr, stats = update(ts, traj, k_update)
        policy_norm, critic_norm = ts.policy_norm, ts.critic_norm
        if cfg.normalize_observations:
            policy_norm = policy_norm.update(traj.obs, axis_name)
            critic_norm = critic_norm.update(traj.critic_obs, axis_name)
        finished = jax.tree.map(psum, finished)
        count = jnp.maximum(finished["count"], 1.0)
        metrics = {f"train/{k}": v for k, v in stats.items()}
        metrics.update({
            "train/learning_rate": lr,
            "train/action_std": jnp.mean(jnp.exp(own(params["log_std"]))),
            "train/action_std_max": jnp.max(jnp.exp(own(params["log_std"]))),
            "episode/count": finished["count"],
            "episode/return": finished["return"] / count,
            "episode/length_s": finished["length"] / count * env.dt,
            "episode/fall_rate": finished["falls"] / count,
            "rollout/reward": jnp.mean(traj.reward),
        })
        metrics.update({f"episode/{k}": v / count for k, v in finished["terms"].items()})
        rollout_metrics = _weighted_means(step_metrics, pmean, psum)  # already reduced
        metrics = jax.tree.map(pmean, metrics)  # identical on every device
        metrics.update({f"rollout/{k}": v for k, v in rollout_metrics.items()})
        ts = TrainState(params=params, opt_state=opt_state, policy_norm=policy_norm,
                        critic_norm=critic_norm, env_state=env_state, episode=episode, rng=rng,
                        lr=lr, iteration=ts.iteration + 1)
        return ts, metrics

    def many(ts: TrainState) -> tuple[TrainState, dict[str, jax.Array]]:
        return jax.lax.scan(lambda s, _: iteration(s), ts, None, length=cfg.iterations_per_call)

    if mesh is None:
        return Trainer(config=cfg, env=env, init=init, iteration=iteration,
                       train_step=jax.jit(many, donate_argnums=0),
                       start_envs=start_envs, rollout=rollout, update=update,
                       reset_capacity=capacity)
    specs = state_specs(jax.eval_shape(init, jax.random.PRNGKey(0)))
    sharded = jax.shard_map(many, mesh=mesh, in_specs=(specs,), out_specs=(specs, P()),
                            check_vma=False)
    # Explicit shardings: XLA would otherwise mark the zero-size leaves of MJX data as
    # replicated on output, and the next call's inputs would no longer match.
    shardings = jax.tree.map(lambda p: NamedSharding(mesh, p), specs)
    step = jax.jit(sharded, in_shardings=(shardings,),
                   out_shardings=(shardings, NamedSharding(mesh, P())), donate_argnums=0)
    return Trainer(config=cfg, env=env, init=init, iteration=iteration, train_step=step,
                   start_envs=start_envs, rollout=rollout, update=update,
                   reset_capacity=capacity, mesh=mesh, shardings=shardings)


def state_specs(state: TrainState) -> TrainState:
    """PartitionSpecs of a TrainState: per-env leaves split over "data", the rest replicated."""
    spec = lambda tree, p: jax.tree.map(lambda _: p, tree)
    return state.replace(
        params=spec(state.params, P()), opt_state=spec(state.opt_state, P()),
        policy_norm=spec(state.policy_norm, P()), critic_norm=spec(state.critic_norm, P()),
        env_state=spec(state.env_state, P(DATA_AXIS)), episode=spec(state.episode, P(DATA_AXIS)),
        rng=P(), lr=P(), iteration=P())
