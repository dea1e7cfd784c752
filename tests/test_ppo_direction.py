"""The PPO update moves the policy the right way, and a time-out inside the real rollout
bootstraps from the value of the true terminal observation."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.learning import losses
from jaxloco.learning import networks as nn
from jaxloco.learning.ppo import PPOConfig, Transition, make_train, policy_apply

SMALL = PPOConfig(num_envs=2, unroll_length=2, actor_hidden=(32, 16), critic_hidden=(32, 16),
                  desynchronize=False)


@pytest.fixture(scope="module")
def start(flat_env):
    """A 2-env trainer and its initial state (every env at step 0 of its episode)."""
    trainer = make_train(SMALL, flat_env)
    return trainer, jax.jit(trainer.init)(jax.random.PRNGKey(0))


# ------------------------------------------------------------------ direction of the update

N = 256  # synthetic samples: one step of 256 one-step episodes


def synthetic_batch(ts, env):
    """Transitions of the current policy with advantage +1 where the first action dimension
    was sampled above the mean and -1 where below, exactly balanced.

    Each episode lasts one step and terminates (termination = done = 1) with value and
    next value 0, so GAE gives A = r (delta = r + 0 - 0) and the return r. The second half
    mirrors the first in the first action dimension, so the rewards +1, -1 have mean 0 and
    standard deviation 1 and the advantage normalisation leaves them as they are.
    """
    k_obs, k_crit, k_eps = jax.random.split(jax.random.PRNGKey(1), 3)
    obs = jax.random.normal(k_obs, (N, env.observation_size["state"][0]))
    critic_obs = jax.random.normal(k_crit, (N, env.observation_size["privileged_state"][0]))
    eps = jax.random.normal(k_eps, (N // 2, env.action_size))
    eps = eps.at[:, 0].set(jnp.abs(eps[:, 0]))
    eps = jnp.concatenate([eps, eps.at[:, 0].multiply(-1.0)])
    reward = jnp.where(jnp.arange(N) < N // 2, 1.0, -1.0)
    mean = policy_apply(ts.params, ts.policy_norm, obs)
    action = mean + jnp.exp(ts.params["log_std"]) * eps
    log_prob = nn.gaussian_log_prob(mean, ts.params["log_std"], action)
    zeros, ones = jnp.zeros(N), jnp.ones(N)
    tr = Transition(obs=obs, critic_obs=critic_obs, action=action, log_prob=log_prob, mean=mean,
                    value=zeros, next_value=zeros, reward=reward, termination=ones, done=ones)
    return jax.tree.map(lambda x: x[None], tr), reward  # [T = 1, B = N, ...]


def objective(params, ts, tr, adv):
    """(PPO loss, per-sample log-prob of the taken actions) under ``params``, through the
    shipped networks and loss; the rollout's values are 0 and the returns equal the
    advantages (see synthetic_batch)."""
    mean = policy_apply(params, ts.policy_norm, tr.obs)
    log_prob = nn.gaussian_log_prob(mean, params["log_std"], tr.action)
    value = nn.mlp_apply(params["critic"], ts.critic_norm.apply(tr.critic_obs))[..., 0]
    loss, _ = losses.ppo_loss(log_prob, tr.log_prob, adv, value, tr.value, adv,
                              nn.gaussian_entropy(params["log_std"]), SMALL.clip,
                              SMALL.value_coef, SMALL.entropy_coef)
    return float(loss), np.asarray(log_prob)


def test_ppo_update_lowers_the_loss_and_favours_positive_advantages(flat_env, start):
    _, ts = start
    config = dataclasses.replace(SMALL, num_envs=N, unroll_length=1, num_epochs=2,
                                 num_minibatches=2, schedule="fixed", learning_rate=1e-3)
    update = jax.jit(make_train(config, flat_env).update)
    traj, adv = synthetic_batch(ts, flat_env)
    flat = jax.tree.map(lambda x: x[0], traj)
    loss0, logp0 = objective(ts.params, ts, flat, adv)
    positive = np.asarray(adv) > 0

    def changes(lr):
        """(change of the loss, of the mean log-prob of the +A and of the -A actions) after
        one update (2 epochs x 2 minibatches of Adam steps) at learning rate ``lr``."""
        params, *_ = update(ts.replace(lr=jnp.asarray(lr, jnp.float32)), traj,
                            jax.random.PRNGKey(2))
        loss, logp = objective(params, ts, flat, adv)
        return (loss - loss0, float(np.mean((logp - logp0)[positive])),
                float(np.mean((logp - logp0)[~positive])))

    d_loss, d_pos, d_neg = changes(1e-3)
    assert d_loss < 0 and d_pos > 0 and d_neg < 0, (d_loss, d_pos, d_neg)
    # The same update with its step negated (p + lr u instead of p - lr u) goes the other
    # way on every count: these checks see a flipped sign.
    d_loss, d_pos, d_neg = changes(-1e-3)
    assert d_loss > 0 and d_pos < 0 and d_neg > 0, (d_loss, d_pos, d_neg)


# ------------------------------------------------------------------ std ceiling

def test_max_std_holds_every_action_std_under_its_ceiling(flat_env, start):
    """With a strong entropy bonus every log-std rises in an update; ppo.max_std keeps each
    at or under log(max_std) after every step, and a run's starting policy is cut to it."""
    from types import SimpleNamespace

    from jaxloco.config import FieldError
    from jaxloco.running import warm_start

    _, ts = start
    traj, _ = synthetic_batch(ts, flat_env)

    def stds(max_std):
        config = dataclasses.replace(SMALL, num_envs=N, unroll_length=1, num_epochs=2,
                                     num_minibatches=2, schedule="fixed", entropy_coef=10.0,
                                     max_std=max_std)
        params, *_ = jax.jit(make_train(config, flat_env).update)(ts, traj,
                                                                   jax.random.PRNGKey(2))
        return np.exp(np.asarray(params["log_std"]))

    assert np.all(stds(0.0) > 1.001)  # no ceiling: up from init_std = 1 on every dimension
    np.testing.assert_allclose(stds(1.0), 1.0, rtol=1e-6)  # held at the ceiling
    capped = stds(1.002)
    assert np.all(capped <= 1.002 * (1 + 1e-6)) and np.max(capped) > 1.0019
    for bad in (0.5, float("nan")):
        with pytest.raises(FieldError, match="max_std"):
            PPOConfig(init_std=1.0, max_std=bad).validate()
    # a starting policy's std above the ceiling is cut to it, the others kept
    file_std = np.linspace(0.5, 3.0, flat_env.action_size).astype(np.float32)
    actor = SimpleNamespace(weights=[(np.asarray(layer["w"]), np.asarray(layer["b"]))
                                     for layer in ts.params["actor"]])
    begun = warm_start.apply(ts, warm_start.Start(policy=actor, log_std=np.log(file_std),
                                                  obs_count=0.0, provenance={}),
                             normalize=False, max_std=1.5)
    np.testing.assert_allclose(np.exp(begun.params["log_std"]), np.minimum(file_std, 1.5),
                               rtol=1e-6)


class Dressed:
    """An env with extra attributes (the protocol's optional ones) over another's."""

    def __init__(self, env, **attributes):
        self._env = env
        self.__dict__.update(attributes)

    def __getattr__(self, name):
        return getattr(self._env, name)


def test_unused_actions_get_no_gradient_and_export_as_zeros(flat_env, start, tmp_path):
    """An env's unused_actions (g1_walker's arms) are left out of the log-probability, the
    entropy and the KL: under a strong entropy bonus the used dimensions' stds rise and the
    unused ones', and their output weights, stay as they were; the exported file outputs
    exactly 0 for them; a mask of the wrong size is refused."""
    from jaxloco.deployment.export import export_policy
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.learning.normalizer import Normalizer

    _, ts = start
    unused = np.arange(flat_env.action_size) >= flat_env.action_size // 2
    env = Dressed(flat_env, unused_actions=unused)
    traj, _ = synthetic_batch(ts, flat_env)
    used = ~unused
    traj = traj.replace(log_prob=nn.gaussian_log_prob(traj.mean[..., used],
                                                      ts.params["log_std"][used],
                                                      traj.action[..., used]))
    config = dataclasses.replace(SMALL, num_envs=N, unroll_length=1, num_epochs=2,
                                 num_minibatches=2, schedule="fixed", entropy_coef=10.0)
    params, *_ = jax.jit(make_train(config, env).update)(ts, traj, jax.random.PRNGKey(2))
    std = np.exp(np.asarray(params["log_std"]))
    assert np.all(std[used] > 1.001)
    np.testing.assert_array_equal(params["log_std"][unused], ts.params["log_std"][unused])
    last, before = params["actor"][-1], ts.params["actor"][-1]
    np.testing.assert_array_equal(last["w"][:, unused], before["w"][:, unused])
    np.testing.assert_array_equal(last["b"][unused], before["b"][unused])
    assert not np.array_equal(last["w"][:, used], before["w"][:, used])
    size = flat_env.observation_size["state"][0]
    policy = NumpyPolicy.load(export_policy(tmp_path / "p.npz", params, Normalizer.create(size),
                                            env, "h1_flat"))
    out = policy.act(np.random.default_rng(0).normal(size=(4, size)))
    assert not np.any(out[:, unused]) and np.all(out[:, used] != 0)
    with pytest.raises(ValueError, match="unused_actions has shape"):
        make_train(SMALL, Dressed(flat_env, unused_actions=unused[:-1]))


def test_a_fresh_actor_starts_at_the_envs_nominal_action(flat_env, start):
    """ppo.init_at_nominal: the actor's output bias is the env's nominal_action (the same
    weights otherwise, so its mean starts within 1% of it); without one, or switched off, the
    init is unchanged; a nominal action of the wrong size is refused."""
    _, ts = start
    nominal = np.linspace(-1.0, 1.0, flat_env.action_size).astype(np.float32)
    init = lambda env, cfg=SMALL: jax.jit(make_train(cfg, env).init)(jax.random.PRNGKey(0))
    dressed = Dressed(flat_env, nominal_action=nominal)
    begun = init(dressed)
    for layer, fresh in zip(begun.params["actor"], ts.params["actor"]):
        np.testing.assert_array_equal(layer["w"], fresh["w"])
    np.testing.assert_array_equal(begun.params["actor"][-1]["b"], nominal)
    np.testing.assert_array_equal(begun.params["actor"][0]["b"], ts.params["actor"][0]["b"])
    obs = jax.random.normal(jax.random.PRNGKey(3), (8, flat_env.observation_size["state"][0]))
    mean = policy_apply(begun.params, begun.policy_norm, obs)
    np.testing.assert_allclose(mean, np.broadcast_to(nominal, mean.shape), atol=0.01)
    off = dataclasses.replace(SMALL, init_at_nominal=False)
    np.testing.assert_array_equal(init(dressed, off).params["actor"][-1]["b"],
                                  ts.params["actor"][-1]["b"])
    with pytest.raises(ValueError, match="nominal_action has shape"):
        make_train(SMALL, Dressed(flat_env, nominal_action=nominal[:-1]))


# ------------------------------------------------------------------ time-out bootstrap

def test_time_out_in_the_rollout_bootstraps_from_the_terminal_observation(flat_env, start):
    trainer, ts = start
    rollout = jax.jit(trainer.rollout)
    sim = ts.env_state.info["sim"]

    def from_step(first):
        """The rollout of ``ts`` with env 0 starting at step ``first`` of its episode."""
        s = ts.env_state.replace(info={**ts.env_state.info,
                                       "sim": sim.replace(step=sim.step.at[0].set(first))})
        return rollout(ts.replace(env_state=s), jax.random.PRNGKey(3))[3]

    timed_out = from_step(flat_env.episode_steps - 1)  # its first step reaches the limit
    running = from_step(0)  # the same physics (the step count is in no observation)
    # env 0's first step: a truncation, not a termination
    assert float(timed_out.done[0, 0]) == 1.0 and float(timed_out.termination[0, 0]) == 0.0
    assert float(running.done[0, 0]) == 0.0
    # next_value is V of the observation the episode really reached, as in the unbroken
    # episode, where it is also the value of the next transition...
    np.testing.assert_allclose(running.next_value[0, 0], running.value[1, 0], rtol=1e-6)
    np.testing.assert_allclose(timed_out.next_value[0, 0], running.next_value[0, 0], rtol=1e-6)
    # ...and not V of the reset observation that replaced it (the next transition's value)
    assert abs(float(timed_out.next_value[0, 0] - timed_out.value[1, 0])) > 1e-3
    # env 1 ran the same in both
    np.testing.assert_array_equal(timed_out.next_value[:, 1], running.next_value[:, 1])
