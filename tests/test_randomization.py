"""Domain randomisation, one test per field: drawn per env within its configured range,
changing the physics (or the observation) it should, and neutral when switched off.

One compiled env (h1_flat with randomisation on, and the rough task's physics: ground
friction 0.5 so that the foot's draw decides the contact friction, joint friction loss 0.1
so that its scale has something to scale). Its effects are shown two ways: the model fields
that ``RobotEnv._model(rand)`` writes (no compilation), and one batch of identical envs,
each with one field moved off its neutral value, stepped side by side (``moved``).
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import h1_flat
from jaxloco.sim import randomization as dr
from jaxloco.sim.robot import PhysicsConfig

N = 16  # one batch size for every reset and step: one compilation of each
STEPS = 4
OFF = dr.RandomizationConfig(
    friction_enabled=False, added_base_mass_enabled=False, base_com_enabled=False,
    link_mass_scale_enabled=False, gains_enabled=False, joint_dynamics_enabled=False,
    joint_offset_enabled=False, action_delay_enabled=False, push_enabled=False)


def config(randomization=dr.RandomizationConfig()):
    return dataclasses.replace(
        h1_flat.default_config(), randomization_enabled=True, randomization=randomization,
        physics=PhysicsConfig(ground_friction=0.5, joint_frictionloss=0.1))


@pytest.fixture(scope="module")
def env():
    e = h1_flat.TASK.make(config())
    return e, jax.jit(jax.vmap(e.reset)), jax.jit(jax.vmap(e.step))


@pytest.fixture(scope="module")
def off_env():
    """Randomisation on with every entry off; never compiled, only its _model and _push."""
    return h1_flat.TASK.make(config(OFF))


@pytest.fixture(scope="module")
def drawn(env):
    """The draws of N envs reset with different keys."""
    _, reset, _ = env
    return reset(jax.random.split(jax.random.PRNGKey(0), N)).info["sim"]


def neutral(e):
    return dr.sample(OFF, jax.random.PRNGKey(0), e.mj_model.nbody, e.action_size)


def per_env(values):
    """[N, ...] draws -> [N, k] with at least one column."""
    return np.asarray(values).reshape(N, -1)


def assert_drawn(values, lo, hi):
    """Within [lo, hi] and a different draw in every env (each component)."""
    v = per_env(values)
    assert np.all((v >= lo) & (v <= hi)), (v.min(), v.max())
    for column in v.T:
        assert len(np.unique(column)) == N


def assert_neutral_when_off(e, flag, name, value):
    """With only ``flag`` off, ``name`` is drawn as ``value`` and every other field still
    varies."""
    cfg = dataclasses.replace(dr.RandomizationConfig(), **{flag: False})
    keys = jax.random.split(jax.random.PRNGKey(1), N)
    draws = jax.vmap(lambda k: dr.sample(cfg, k, e.mj_model.nbody, e.action_size))(keys)
    np.testing.assert_array_equal(getattr(draws, name), value)
    others = {"friction": "friction_enabled", "added_base_mass": "added_base_mass_enabled",
              "base_com": "base_com_enabled", "joint_offset": "joint_offset_enabled",
              "link_mass_scale": "link_mass_scale_enabled", "kp_scale": "gains_enabled",
              "armature_scale": "joint_dynamics_enabled"}
    for other, other_flag in others.items():
        if other_flag != flag:
            assert len(np.unique(per_env(getattr(draws, other))[:, 0])) == N, other


def with_rand(state, **fields):
    """The batched state with some envs' draws replaced: fields name -> {env: value}."""
    sim = state.info["sim"]
    rand = sim.rand
    for name, by_env in fields.items():
        arr = getattr(rand, name)
        for i, v in by_env.items():
            arr = arr.at[i].set(v)
        rand = rand.replace(**{name: arr})
    return state.replace(info={**state.info, "sim": sim.replace(rand=rand)})


# Envs of the ``moved`` batch: identical resets and neutral draws, then one change each.
BASE, OFFSET, FRICTION, MASS, COM, LINKS, KP, KD, JFRICTION, DAMPING, ARMATURE, COPY, \
    DELAYED, PUSHED, PUSHED_LATER, SHIFTED = range(N)
# Identical envs of one batch agree only up to float rounding: XLA vectorises the batch
# on CPU, and the neutral COPY, in the other half of the batch, departs from BASE by
# 2.4e-5 (qpos and qvel, after 4 steps; 2.4e-7 after one) where a copy next to BASE
# agrees exactly. ROUNDING is 4x that. Every effect below departs by 0.05 or more
# (the least: joint friction x 2, 0.056), so EFFECT is 40x the rounding and 50x below.
ROUNDING = 1e-4
EFFECT = 1e-3


@pytest.fixture(scope="module")
def moved(env):
    """Per step (after steps 1..STEPS): states of N envs that start identical, sliding at
    0.5 m/s (so that the feet drag and friction matters) under the same joint actions,
    each with one field moved off neutral (the names above). SHIFTED has no delay but gets
    the actions one step late, as DELAYED (delay 1) should apply them."""
    e, reset, step = env
    s = reset(jnp.stack([jax.random.PRNGKey(5)] * N))
    s = s.replace(pipeline_state=s.pipeline_state.replace(
        qvel=s.pipeline_state.qvel.at[:, 0].set(0.5)))
    base = neutral(e)
    s = s.replace(info={**s.info, "sim": s.info["sim"].replace(
        rand=jax.tree.map(lambda x: jnp.stack([x] * N), base))})
    s = with_rand(s, friction={FRICTION: 0.5}, added_base_mass={MASS: 5.0},
                  base_com={COM: jnp.array([0.05, 0.0, 0.0])},
                  link_mass_scale={LINKS: jnp.full(e.mj_model.nbody, 1.1)},
                  kp_scale={KP: jnp.full(19, 0.9)}, kd_scale={KD: jnp.full(19, 1.1)},
                  joint_friction_scale={JFRICTION: jnp.full(19, 2.0)},
                  joint_damping_scale={DAMPING: jnp.full(19, 1.2)},
                  armature_scale={ARMATURE: jnp.full(19, 1.5)},
                  joint_offset={OFFSET: jnp.full(19, 0.05)}, action_delay={DELAYED: 1})
    sim = s.info["sim"]
    timer = sim.push_time_left.at[PUSHED].set(0.0).at[PUSHED_LATER].set(0.5 * e.dt)
    s = s.replace(info={**s.info, "sim": sim.replace(push_time_left=timer)})
    actions = 0.5 * jnp.sin(jnp.arange(19)[None] + jnp.arange(STEPS)[:, None])
    states = []
    for t in range(STEPS):
        a = jnp.stack([actions[t]] * N)
        a = a.at[SHIFTED].set(actions[t - 1] if t > 0 else jnp.zeros(19))
        s = step(s, a)
        states.append(s)
    return states


def physics(state, i):
    """qpos and qvel of env i."""
    ps = state.pipeline_state
    return np.concatenate([np.asarray(ps.qpos[i]), np.asarray(ps.qvel[i])])


def departure(states, i):
    """Largest difference of env i's qpos and qvel from the neutral env's, over the steps."""
    return max(np.max(np.abs(physics(s, i) - physics(s, BASE))) for s in states)


def test_the_neutral_copy_steps_as_the_neutral_env(moved):
    # the yardstick of every "changes the physics" below: differences are the field's
    assert departure(moved, COPY) < ROUNDING
    assert np.asarray(moved[-1].done).sum() == 0


# ------------------------------------------------------------------ one test per field

def test_friction(env, off_env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.friction, 0.5, 1.25)
    feet = np.concatenate(e.ids.foot_geoms)
    rand = neutral(e).replace(friction=jnp.asarray(0.7))
    friction = np.asarray(e._model(rand).geom_friction)
    np.testing.assert_allclose(friction[feet, 0], 0.7)  # the feet's sliding friction ...
    others = np.setdiff1d(np.arange(e.mj_model.ngeom), feet)
    np.testing.assert_array_equal(friction[others], e.mjx_model.geom_friction[others])
    np.testing.assert_array_equal(friction[feet, 1:], e.mjx_model.geom_friction[feet, 1:])
    # ... decides the contact with the 0.5 ground (a pair takes the max): 0.5 instead of
    # the neutral 1.0 changes how the sliding robot moves
    assert departure(moved, FRICTION) > EFFECT
    # off: the model's own friction, whatever the draw
    np.testing.assert_array_equal(off_env._model(rand).geom_friction,
                                  off_env.mjx_model.geom_friction)


def test_added_base_mass(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.added_base_mass, -5.0, 5.0)
    base = e.ids.base_body
    m0, i0 = e.mjx_model.body_mass[base], e.mjx_model.body_inertia[base]
    model = e._model(neutral(e).replace(added_base_mass=jnp.asarray(2.0)))
    # 5.39 kg + 2 kg, inertia scaled with the mass (same shape, denser)
    np.testing.assert_allclose(model.body_mass[base], m0 + 2.0, rtol=1e-6)
    np.testing.assert_allclose(model.body_inertia[base], i0 * (m0 + 2.0) / m0, rtol=1e-6)
    others = np.arange(e.mj_model.nbody) != base
    np.testing.assert_array_equal(model.body_mass[others], e.mjx_model.body_mass[others])
    assert departure(moved, MASS) > EFFECT
    assert_neutral_when_off(e, "added_base_mass_enabled", "added_base_mass", 0.0)


def test_base_com(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.base_com, -0.05, 0.05)
    base = e.ids.base_body
    model = e._model(neutral(e).replace(base_com=jnp.array([0.01, -0.02, 0.03])))
    ipos = np.asarray(model.body_ipos)
    np.testing.assert_allclose(ipos[base], np.asarray(e.mjx_model.body_ipos[base])
                               + [0.01, -0.02, 0.03], atol=1e-7)
    others = np.arange(e.mj_model.nbody) != base
    np.testing.assert_array_equal(ipos[others], e.mjx_model.body_ipos[others])
    assert departure(moved, COM) > EFFECT
    assert_neutral_when_off(e, "base_com_enabled", "base_com", 0.0)


def test_link_masses(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.link_mass_scale, 0.9, 1.1)
    scale = jnp.linspace(0.9, 1.1, e.mj_model.nbody)
    model = e._model(neutral(e).replace(link_mass_scale=scale))
    base = e.ids.base_body
    links = np.arange(e.mj_model.nbody) != base
    # every body but the base (which has its own added mass) scaled, inertia with it
    np.testing.assert_allclose(model.body_mass[links], e.mjx_model.body_mass[links]
                               * np.asarray(scale)[links], rtol=1e-6)
    np.testing.assert_allclose(model.body_inertia[links], e.mjx_model.body_inertia[links]
                               * np.asarray(scale)[links, None], rtol=1e-6)
    np.testing.assert_allclose(model.body_mass[base], e.mjx_model.body_mass[base], rtol=1e-6)
    assert departure(moved, LINKS) > EFFECT
    assert_neutral_when_off(e, "link_mass_scale_enabled", "link_mass_scale", 1.0)


def pd_of(e, state, rand, target):
    """The env's PD torque of env 0 of ``state`` towards ``target`` under ``rand``."""
    data = jax.tree.map(lambda x: x[0], state.pipeline_state)
    return np.asarray(e.pd_torque(data, target, rand))


def test_kp(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.kp_scale, 0.9, 1.1)
    state = moved[0]
    data = state.pipeline_state
    q = data.qpos[0, e.ids.qpos_adr]
    # At zero joint velocity the torque is Kp (target - q) alone: a target 0.01 rad off
    # gives Kp x 0.01 (at most 3 N m for Kp <= 300, under every effort limit), scaled by
    # the draw joint by joint.
    still = state.replace(pipeline_state=data.replace(qvel=data.qvel.at[0].set(0.0)))
    scale = jnp.linspace(0.9, 1.1, 19)
    base = pd_of(e, still, neutral(e), q + 0.01)
    np.testing.assert_allclose(base, np.asarray(e.robot.array("kp")) * 0.01, rtol=1e-3)
    np.testing.assert_allclose(pd_of(e, still, neutral(e).replace(kp_scale=scale), q + 0.01),
                               base * np.asarray(scale), rtol=1e-5)
    assert departure(moved, KP) > EFFECT
    assert_neutral_when_off(e, "gains_enabled", "kp_scale", 1.0)


def test_kd(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.kd_scale, 0.9, 1.1)
    state = moved[0]
    data = state.pipeline_state
    q = data.qpos[0, e.ids.qpos_adr]
    # At the target (zero position error) the torque is -Kd qd alone, scaled by the draw;
    # qd set to 0.1 rad/s: |torque| = Kd x 0.1, at most a few N m.
    slow = state.replace(pipeline_state=data.replace(
        qvel=data.qvel.at[0, e.ids.qvel_adr].set(0.1)))
    scale = jnp.linspace(0.9, 1.1, 19)
    base = pd_of(e, slow, neutral(e), q)
    np.testing.assert_allclose(base, -np.asarray(e.robot.array("kd")) * 0.1, rtol=1e-5)
    np.testing.assert_allclose(pd_of(e, slow, neutral(e).replace(kd_scale=scale), q),
                               base * np.asarray(scale), rtol=1e-5)
    assert departure(moved, KD) > EFFECT
    cfg = dataclasses.replace(dr.RandomizationConfig(), gains_enabled=False)
    np.testing.assert_array_equal(
        dr.sample(cfg, jax.random.PRNGKey(1), e.mj_model.nbody, 19).kd_scale, 1.0)


def joint_dynamics_test(env, drawn, moved, name, field, lo, hi, index):
    e = env[0]
    assert_drawn(getattr(drawn.rand, name), lo, hi)
    scale = jnp.linspace(lo, hi, 19)
    model = e._model(neutral(e).replace(**{name: scale}))
    vadr = e.ids.qvel_adr
    before = np.asarray(getattr(e.mjx_model, field))
    after = np.asarray(getattr(model, field))
    np.testing.assert_allclose(after[vadr], before[vadr] * np.asarray(scale), rtol=1e-6)
    free = np.setdiff1d(np.arange(e.mj_model.nv), vadr)  # the base's free joint: untouched
    np.testing.assert_array_equal(after[free], before[free])
    assert departure(moved, index) > EFFECT
    cfg = dataclasses.replace(dr.RandomizationConfig(), joint_dynamics_enabled=False)
    np.testing.assert_array_equal(
        getattr(dr.sample(cfg, jax.random.PRNGKey(1), e.mj_model.nbody, 19), name), 1.0)
    np.testing.assert_allclose(getattr(e._model(neutral(e)), field), before, rtol=1e-7)


def test_joint_friction(env, drawn, moved):
    joint_dynamics_test(env, drawn, moved, "joint_friction_scale", "dof_frictionloss", 0.5,
                        2.0, JFRICTION)


def test_joint_damping(env, drawn, moved):
    joint_dynamics_test(env, drawn, moved, "joint_damping_scale", "dof_damping", 0.8, 1.2,
                        DAMPING)


def test_armature(env, drawn, moved):
    joint_dynamics_test(env, drawn, moved, "armature_scale", "dof_armature", 1.0, 1.05,
                        ARMATURE)


def test_joint_encoder_offset(env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.rand.joint_offset, -0.05, 0.05)
    # An error of the measurement only: the same physics, the policy's joint positions
    # read 0.05 rad high, and nothing else of the observation changes.
    assert departure(moved, OFFSET) < ROUNDING
    names = [name for name, _ in e.policy_layout]
    start = sum(n for _, n in e.policy_layout[:names.index("joint_pos")])
    for s in moved:
        diff = np.asarray(s.obs["state"][OFFSET] - s.obs["state"][BASE])
        np.testing.assert_allclose(diff[start:start + 19], 0.05, atol=ROUNDING)
        np.testing.assert_allclose(np.delete(diff, np.arange(start, start + 19)), 0.0,
                                   atol=ROUNDING)
    assert_neutral_when_off(e, "joint_offset_enabled", "joint_offset", 0.0)


def test_action_delay(env, off_env, drawn, moved):
    e = env[0]
    delays = np.asarray(drawn.rand.action_delay)
    assert set(delays.tolist()) == {0, 1}  # U{0..1}: both among 16 envs
    assert drawn.action_history.shape == (N, 2, 19)
    # Delay 1 applies the previous action (none before the first step): step for step the
    # same physics as no delay with the actions one step late, and not that of no delay.
    for s in moved:
        np.testing.assert_allclose(physics(s, DELAYED), physics(s, SHIFTED), atol=ROUNDING)
    assert departure(moved, DELAYED) > EFFECT
    # off: no delay drawn and no history kept beyond the current action
    assert off_env._delay == 0
    cfg = dataclasses.replace(dr.RandomizationConfig(), action_delay_enabled=False)
    assert int(dr.sample(cfg, jax.random.PRNGKey(1), e.mj_model.nbody, 19).action_delay) == 0


def test_pushes(env, off_env, drawn, moved):
    e = env[0]
    assert_drawn(drawn.push_time_left, 10.0, 15.0)  # push_interval_s
    dt = e.dt
    timers = [np.asarray(s.info["sim"].push_time_left) for s in moved]
    # The timer ran out (0) before the first step: pushed there, a new interval drawn.
    assert np.max(np.abs(physics(moved[0], PUSHED) - physics(moved[0], BASE))) > 0.1
    assert 10.0 <= timers[0][PUSHED] <= 15.0
    # Half a step left: not pushed at the first step (the neutral env's physics exactly),
    # then at the second, when its timer has reached -dt / 2 <= 0.
    np.testing.assert_allclose(physics(moved[0], PUSHED_LATER), physics(moved[0], BASE),
                               atol=ROUNDING)
    np.testing.assert_allclose(timers[0][PUSHED_LATER], -0.5 * dt, atol=1e-6)
    assert np.max(np.abs(physics(moved[1], PUSHED_LATER) - physics(moved[1], BASE))) > 0.1
    assert 10.0 <= timers[1][PUSHED_LATER] <= 15.0
    # The others count down by dt per step.
    np.testing.assert_allclose(timers[-1][BASE], timers[0][BASE] - (STEPS - 1) * dt, atol=1e-5)
    # The kick itself: the base's xy velocity changes by 0.5..1.0 m/s (push_velocity) when
    # the timer is out, and not at all before; never when pushes are off.
    data = jax.tree.map(lambda x: x[0], moved[0].pipeline_state)
    sim = jax.tree.map(lambda x: x[0], moved[0].info["sim"])
    key = jax.random.PRNGKey(4)
    kicked = e._push(data, sim.replace(push_time_left=jnp.asarray(0.0)), key)
    dv = np.asarray(kicked.qvel - data.qvel)
    assert 0.5 <= np.linalg.norm(dv[:2]) <= 1.0 and np.all(dv[2:] == 0.0)
    kept = e._push(data, sim.replace(push_time_left=jnp.asarray(0.01)), key)
    np.testing.assert_array_equal(kept.qvel, data.qvel)
    off = off_env._push(data, sim.replace(push_time_left=jnp.asarray(0.0)), key)
    np.testing.assert_array_equal(off.qvel, data.qvel)
