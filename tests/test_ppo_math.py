"""GAE, the PPO loss, the adaptive learning rate and the normaliser, worked by hand."""

import jax.numpy as jnp
import numpy as np

from jaxloco.learning import networks as nn
from jaxloco.learning.normalizer import Normalizer
from jaxloco.learning import losses


def test_gae_with_one_truncation_and_one_termination():
    # One env, T = 4, gamma = 0.5, lambda = 0.5 (so gamma * lambda = 0.25).
    # t=0 ordinary, t=1 truncated (time-out), t=2 ordinary (new episode), t=3 terminated.
    r = jnp.array([[1.0], [1.0], [1.0], [1.0]])
    v = jnp.array([[2.0], [2.0], [2.0], [2.0]])
    # V of the true next observation; at t=1 it is V(terminal obs of episode 1) = 4,
    # not V of the reset state that follows.
    nv = jnp.array([[2.0], [4.0], [2.0], [3.0]])
    term = jnp.array([[0.0], [0.0], [0.0], [1.0]])
    done = jnp.array([[0.0], [1.0], [0.0], [1.0]])
    adv, ret = losses.gae(r, v, nv, term, done, gamma=0.5, lam=0.5)
    # deltas: t0 = 1 + 0.5*2 - 2 = 0
    #         t1 = 1 + 0.5*4 - 2 = 1      (truncation bootstraps from V(s_terminal) = 4)
    #         t2 = 1 + 0.5*2 - 2 = 0
    #         t3 = 1 + 0       - 2 = -1   (termination: no bootstrap)
    # A3 = -1; A2 = 0 + 0.25 * A3 = -0.25; A1 = 1 (done cuts the recursion); A0 = 0 + 0.25 * 1
    np.testing.assert_allclose(adv[:, 0], [0.25, 1.0, -0.25, -1.0], atol=1e-6)
    np.testing.assert_allclose(ret[:, 0], [2.25, 3.0, 1.75, 1.0], atol=1e-6)


def test_gae_batch_columns_are_independent():
    r = jnp.ones((3, 2))
    v = jnp.zeros((3, 2))
    nv = jnp.zeros((3, 2))
    done = jnp.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    adv, _ = losses.gae(r, v, nv, jnp.zeros((3, 2)), done, gamma=1.0, lam=1.0)
    # column 0: A = 3, 2, 1 (no cuts); column 1: cut after t=0 -> 1, 2, 1
    np.testing.assert_allclose(adv, [[3, 1], [2, 2], [1, 1]], atol=1e-6)


def test_ppo_loss_by_hand():
    logp_old = jnp.log(jnp.array([0.5, 0.5]))
    # ratios 1.5 (clipped to 1.2 for a positive advantage) and 0.5 (clipped to 0.8)
    logp_new = jnp.log(jnp.array([0.75, 0.25]))
    adv = jnp.array([1.0, -1.0])
    v_old, ret = jnp.array([0.0, 0.0]), jnp.array([1.0, -1.0])
    v_new = jnp.array([0.5, 0.5])
    loss, stats = losses.ppo_loss(logp_new, logp_old, adv, v_new, v_old, ret,
                                  entropy=jnp.array(2.0), clip=0.2, value_coef=1.0,
                                  entropy_coef=0.01)
    # policy: sample 0: max(-1*1.5, -1*1.2) = -1.2; sample 1: max(1*0.5, 1*0.8) = 0.8
    # -> mean = -0.2
    np.testing.assert_allclose(stats["policy_loss"], -0.2, atol=1e-6)
    # value: clipped values 0.2, 0.2. s0: max((0.5-1)^2, (0.2-1)^2) = 0.64;
    # s1: max((0.5+1)^2, (0.2+1)^2) = 2.25 -> mean 1.445
    np.testing.assert_allclose(stats["value_loss"], 1.445, atol=1e-6)
    np.testing.assert_allclose(loss, -0.2 + 1.445 - 0.02, atol=1e-6)
    np.testing.assert_allclose(stats["clip_fraction"], 1.0)


def test_adaptive_lr():
    lr = jnp.array(1e-3)
    np.testing.assert_allclose(losses.adaptive_lr(lr, jnp.array(0.03), 0.01), 1e-3 / 1.5)
    np.testing.assert_allclose(losses.adaptive_lr(lr, jnp.array(0.004), 0.01), 1.5e-3)
    np.testing.assert_allclose(losses.adaptive_lr(lr, jnp.array(0.01), 0.01), 1e-3)
    np.testing.assert_allclose(losses.adaptive_lr(jnp.array(1e-5), jnp.array(1.0), 0.01), 1e-5)
    np.testing.assert_allclose(losses.adaptive_lr(jnp.array(1e-2), jnp.array(1e-4), 0.01), 1e-2)


def test_gaussian_helpers():
    mean, log_std = jnp.zeros(2), jnp.log(jnp.array([1.0, 2.0]))
    # log N(0 | 0, 1) + log N(2 | 0, 2) = -0.5 log 2pi + (-0.5 - log 2 - 0.5 log 2pi)
    expected = -jnp.log(2 * jnp.pi) - 0.5 - jnp.log(2.0)
    np.testing.assert_allclose(nn.gaussian_log_prob(mean, log_std, jnp.array([0.0, 2.0])),
                               expected, rtol=1e-6)
    # KL(N(0,1) || N(1,1)) = 0.5 per dim
    kl = nn.gaussian_kl(jnp.zeros(2), jnp.zeros(2), jnp.ones(2), jnp.zeros(2))
    np.testing.assert_allclose(kl, 1.0, rtol=1e-6)


def test_normalizer_matches_numpy():
    rng = np.random.default_rng(0)
    a, b = rng.normal(3.0, 2.0, (50, 4)), rng.normal(-1.0, 0.5, (30, 4))
    norm = Normalizer.create(4).update(jnp.asarray(a)).update(jnp.asarray(b))
    both = np.concatenate([a, b])
    np.testing.assert_allclose(norm.mean, both.mean(0), rtol=1e-5)
    np.testing.assert_allclose(norm.var, both.var(0), rtol=1e-4)
    np.testing.assert_allclose(norm.count, 80)


def test_weighted_metrics_are_ratios_of_sums_over_the_unroll():
    import jax

    from jaxloco.learning.ppo import _step_metrics, _weighted_means

    # Two steps of 3 envs: an episode ends (weight 1) only at step 0 (env 0, a success) and at
    # step 1 (envs 1 and 2, one success): 2 of 3 ended episodes succeeded.
    steps = [{"success": jnp.array([1.0, 0.0, 0.0]), "success@w": jnp.array([1.0, 0.0, 0.0]),
              "height": jnp.array([1.0, 2.0, 3.0])},
             {"success": jnp.array([0.0, 1.0, 0.0]), "success@w": jnp.array([0.0, 1.0, 1.0]),
              "height": jnp.array([3.0, 4.0, 5.0])}]
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *[_step_metrics(s) for s in steps])
    out = _weighted_means(stacked, lambda x: x, lambda x: x)
    np.testing.assert_allclose(out["success"], 2 / 3)  # a mean of per-step ratios: 0.75
    np.testing.assert_allclose(out["height"], 3.0)
    assert "success@w" not in out
    # no weight anywhere: 0, not NaN
    none = jax.tree.map(lambda x: x * 0, stacked)
    assert float(_weighted_means(none, lambda x: x, lambda x: x)["success"]) == 0.0
