"""Unitree G1: the training model, the env contract, its reward table where it differs from
H1's, and sim-to-sim parity with the stock G1 scene."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxloco.robots import get_robot
from jaxloco.sim import robot as rb
from jaxloco.tasks import get_task
from jaxloco.tasks import rewards as R

N = 2
J = 29


@pytest.fixture(scope="module")
def g1_env():
    return get_task("g1_flat").make()


@pytest.fixture(scope="module")
def g1_jit(g1_env):
    return jax.jit(jax.vmap(g1_env.reset)), jax.jit(jax.vmap(g1_env.step))


@pytest.fixture(scope="module")
def g1_rollout(g1_jit):
    reset, step = g1_jit
    states = [reset(jax.random.split(jax.random.PRNGKey(0), N))]
    for _ in range(50):  # 1 s of zero actions: the default pose held by the PD law
        states.append(step(states[-1], jnp.zeros((N, J))))
    return states


def test_training_model():
    robot = get_robot("g1")
    assert robot.num_joints == J and robot.joint_names[12] == "waist_yaw_joint"
    model = rb.build_spec(robot, rb.PhysicsConfig(colliders=("shins", "thighs"))).compile()
    colliding = {model.geom(g).name for g in range(model.ngeom) if model.geom_conaffinity[g]}
    feet = {n for names in robot.foot_geoms for n in names}
    assert len(feet) == 8 and colliding == feet | {"left_shin", "right_shin", "left_thigh",
                                                   "right_thigh"}
    assert not np.any(model.geom_contype[model.geom_bodyid != 0])  # the ground is the other side
    assert np.all(model.geom_type[[model.geom(n).id for n in feet]] == mujoco.mjtGeom.mjGEOM_SPHERE)
    # stock position servos (kp 500) became unit-gain torque motors at the effort limits
    np.testing.assert_array_equal(model.actuator_biastype, 0)
    np.testing.assert_array_equal(model.actuator_gainprm[:, 0], 1.0)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], robot.array("effort_limit"))
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    ids = rb.robot_ids(robot, model)
    assert len(ids.torso_geoms) == 2  # the added torso capsule and head sphere (no meshes)
    assert 0.7 < rb.standing_height(robot, model, ids) < 0.8
    # the added shapes carry no mass: the stock bodies' inertials are unchanged
    stock = mujoco.MjModel.from_xml_path(str(robot.model_xml()))
    np.testing.assert_allclose(model.body_mass.sum(), stock.body_mass.sum())
    with pytest.raises(ValueError, match="no collider sets \\['arms'\\]"):
        rb.build_spec(robot, rb.PhysicsConfig(colliders=("arms",)))


@pytest.fixture(scope="module")
def g1_self_collision_model():
    return rb.build_spec(get_robot("g1"),
                         rb.PhysicsConfig(self_collisions=("wrists_hips",))).compile()


def test_self_collision_pairs(g1_self_collision_model):
    """"wrists_hips" adds exactly four explicit pairs, wrist against hip on each side, whose
    shapes collide with nothing else (contype = conaffinity = 0); off by default."""
    model = g1_self_collision_model
    pairs = {frozenset((model.geom(int(a)).name, model.geom(int(b)).name))
             for a, b in zip(model.pair_geom1, model.pair_geom2)}
    assert model.npair == 4 and pairs == {frozenset((f"{side}_wrist", f"{side}_{hip}"))
                                          for side in ("left", "right")
                                          for hip in ("hip_roll", "hip_motor")}
    for side in ("left", "right"):
        bodies = {"wrist": "wrist_yaw_link", "hip_roll": "hip_roll_link",
                  "hip_motor": "hip_pitch_link"}
        for part, body in bodies.items():
            geom = model.geom(f"{side}_{part}")
            assert model.body(int(geom.bodyid[0])).name == f"{side}_{body}"
            assert geom.contype[0] == 0 and geom.conaffinity[0] == 0
    assert rb.build_spec(get_robot("g1")).compile().npair == 0
    with pytest.raises(ValueError, match="no sets \\['elbows_knees'\\]"):
        rb.build_spec(get_robot("g1"), rb.PhysicsConfig(self_collisions=("elbows_knees",)))


def _wrist_hip(model, side: str, shoulder_roll: float | None = None
               ) -> tuple[list[float], float]:
    """Standing in the default pose, one shoulder's roll set if given (left-side sign):
    the signed distances of that side's wrist-hip contacts from mj_forward, and the stock
    meshes' smallest wrist-hip distance in the same pose."""
    from bench.fit_self_collisions import mesh_distance, wrist_hip_geoms
    from jaxloco.evaluation.sim2sim import native_model

    robot = get_robot("g1")
    stock = native_model("g1")
    sign = 1.0 if side == "left" else -1.0
    datas = []
    for m in (model, stock):
        data = mujoco.MjData(m)
        data.qpos[2], data.qpos[3] = 0.8, 1.0
        for name, q in zip(robot.joint_names, robot.default_pose):
            data.qpos[m.joint(name).qposadr[0]] = q
        if shoulder_roll is not None:
            data.qpos[m.joint(f"{side}_shoulder_roll_joint").qposadr[0]] = sign * shoulder_roll
        mujoco.mj_forward(m, data)
        datas.append(data)
    data, sdata = datas
    wrist = model.geom(f"{side}_wrist").id
    pairs = {frozenset((wrist, model.geom(f"{side}_{h}").id)) for h in ("hip_roll", "hip_motor")}
    dists = [float(c.dist) for c in data.contact[:data.ncon]
             if frozenset((int(c.geom1), int(c.geom2))) in pairs]
    return dists, mesh_distance(stock, sdata, *wrist_hip_geoms(stock, side))


@pytest.mark.parametrize("side", ["left", "right"])
def test_wrist_pressed_on_hip_collides(g1_self_collision_model, side):
    """The arm swung in (shoulder roll 0.16 -> 0.04 rad) presses the wrist onto the hip: the
    stock meshes overlap, and so do the added shapes, which mj_forward reports as a contact
    (about 6 mm deep); in the default pose the wrist is over 2 cm clear, and no contact."""
    model = g1_self_collision_model
    dists, mesh = _wrist_hip(model, side, shoulder_roll=0.04)
    assert mesh < 0 and dists and min(dists) < 0, (mesh, dists)
    assert abs(min(dists) - mesh) < 0.003
    dists, mesh = _wrist_hip(model, side)
    assert mesh > 0.02 and not dists, (mesh, dists)


def test_explicit_pd_is_stable_at_the_gains(g1_env):
    """dt * Kd / I well below the explicit PD law's stability bound of 2 on every joint (I
    from the mass matrix in the default pose): at most 1 except Isaac Lab's hip-yaw gain
    (1.2, whose overshoot decays by 0.2 per step), so +10% randomised Kd stays stable."""
    model, robot = g1_env.mj_model, g1_env.robot
    data = mujoco.MjData(model)
    data.qpos[2] = 0.8
    data.qpos[3] = 1.0
    data.qpos[g1_env.ids.qpos_adr] = robot.default_pose
    mujoco.mj_forward(model, data)
    full = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, full)
    inv = np.diag(np.linalg.inv(full))[g1_env.ids.qvel_adr]
    margin = model.opt.timestep * robot.array("kd") * inv
    assert margin.max() < 1.25, dict(zip(robot.joint_names, margin.round(2)))


def test_env_contract(g1_env, g1_rollout):
    layout = dict(g1_env.policy_layout)
    assert layout["joint_pos"] == layout["last_action"] == J and g1_env.action_size == J
    assert g1_env.observation_size == {"state": (12 + 3 * J,), "privileged_state": (114,)}
    for s in g1_rollout:
        assert s.obs["state"].shape == (N, 99) and s.reward.shape == (N,)
        assert np.all(np.isfinite(s.obs["privileged_state"])) and np.all(np.isfinite(s.reward))
    last = g1_rollout[-1]
    assert not np.any(np.asarray(last.done))
    # standing: pelvis near its spawn height, the joints near the default pose, both feet down
    np.testing.assert_allclose(last.pipeline_state.qpos[:, 2], g1_env.spawn_height, atol=0.04)
    joint_pos = np.asarray(last.obs["privileged_state"][:, 12:12 + J])
    ankles = np.asarray(g1_env.masks["ankles"], bool)
    assert np.abs(joint_pos[:, ~ankles]).max() < 0.1
    assert np.abs(joint_pos[:, ankles]).max() < 0.4  # Kp 20 gives under the body's weight
    assert np.all(np.asarray(last.obs["privileged_state"][:, 99:101]) == 1.0)


def test_termination_and_truncation(g1_env, g1_jit):
    reset, step = g1_jit
    s = reset(jax.random.split(jax.random.PRNGKey(3), N))
    sim = s.info["sim"]
    s = s.replace(info={**s.info, "sim": sim.replace(step=sim.step.at[0].set(
        g1_env.episode_steps - 1))},
        pipeline_state=s.pipeline_state.replace(qpos=s.pipeline_state.qpos.at[1, 2].set(0.2)))
    s = step(s, jnp.zeros((N, J)))
    np.testing.assert_array_equal(s.info["truncation"], [1.0, 0.0])
    np.testing.assert_array_equal(s.info["termination"], [0.0, 1.0])


def test_torso_on_the_ground_terminates(g1_env, g1_jit):
    """The added torso shapes let the torso-contact termination see a G1 lying face down."""
    reset, step = g1_jit
    s = reset(jax.random.split(jax.random.PRNGKey(5), N))
    pitch = np.pi / 2  # rotated 90 deg about y, pelvis 0.1 m up: the torso lies on the floor
    quat = jnp.array([np.cos(pitch / 2), 0.0, np.sin(pitch / 2), 0.0])
    qpos = s.pipeline_state.qpos.at[0, 2].set(0.1).at[0, 3:7].set(quat)
    s = step(s.replace(pipeline_state=s.pipeline_state.replace(qpos=qpos)), jnp.zeros((N, J)))
    np.testing.assert_array_equal(s.info["termination"], [1.0, 0.0])


def _signals(env, **values):
    """Neutral quantities for the G1 reward table, overridden by ``values``."""
    zeros = jnp.zeros(J)
    base = {"command_xy": jnp.zeros(2), "command_wz": jnp.zeros(()), "lin_vel_xy": jnp.zeros(2),
            "ang_vel_z": jnp.zeros(()), "ang_vel": jnp.zeros(3), "lin_vel": jnp.zeros(3),
            "joint_pos": env.default_pose, "joint_acc": zeros, "torque": zeros,
            "action": zeros, "last_action": zeros, "air_time": jnp.zeros(2),
            "contact_time": jnp.zeros(2), "in_contact": jnp.ones(2, bool),
            "foot_vel_xy": jnp.zeros((2, 2)), "projected_gravity": jnp.array([0.0, 0, -1]),
            "lower": jnp.asarray(env.ids.soft_lower), "upper": jnp.asarray(env.ids.soft_upper),
            "default_pos": env.default_pose, "terminated": jnp.zeros((), bool)}
    base.update({f"mask/{g}": m for g, m in env.masks.items()})
    base.update(values)
    return base


def test_g1_reward_table_by_hand(g1_env):
    """The G1 terms that differ from H1's, weight x value x dt derived by hand."""
    from envs.g1_flat import flat_rewards
    from envs.g1_rough import isaac_g1_rewards

    dt = 0.02
    ones = jnp.ones(J)
    rough, flat = isaac_g1_rewards(), flat_rewards()

    def weighted(table, name, **values):
        vals = R.evaluate({name: table[name]}, _signals(g1_env, **values))
        return float(R.aggregate({name: table[name]}, vals, dt)[1][name])

    # joint accelerations of 10 rad/s^2 everywhere: only the 8 hip and knee joints count
    assert weighted(rough, "dof_acc_l2", joint_acc=10 * ones) == pytest.approx(
        -1.25e-7 * 8 * 100 * dt)
    assert weighted(flat, "dof_acc_l2", joint_acc=10 * ones) == pytest.approx(
        -1.0e-7 * 8 * 100 * dt)
    # torques of 2 N m: the 12 leg joints on rough, the 8 hips and knees on flat
    assert weighted(rough, "dof_torques_l2", torque=2 * ones) == pytest.approx(
        -1.5e-7 * 12 * 4 * dt)
    assert weighted(flat, "dof_torques_l2", torque=2 * ones) == pytest.approx(
        -2.0e-6 * 8 * 4 * dt)
    # yaw-rate error 0.5 rad/s: exp(-0.25 / 0.25) at weight 2 (rough), 1 (flat)
    assert weighted(rough, "track_ang_vel_z_exp", command_wz=jnp.array(0.5)) == pytest.approx(
        2.0 * np.exp(-1.0) * dt, rel=1e-6)
    assert weighted(flat, "track_ang_vel_z_exp", command_wz=jnp.array(0.5)) == pytest.approx(
        1.0 * np.exp(-1.0) * dt, rel=1e-6)
    # every joint 0.1 rad off the default: the torso term sees the 3 waist joints, the arm
    # term the 14 arm and wrist joints, the hip term hip yaw and roll (4)
    off = g1_env.default_pose + 0.1
    assert weighted(rough, "joint_deviation_torso", joint_pos=off) == pytest.approx(
        -0.1 * 3 * 0.1 * dt, rel=1e-5)
    assert weighted(rough, "joint_deviation_arms", joint_pos=off) == pytest.approx(
        -0.1 * 14 * 0.1 * dt, rel=1e-5)
    assert weighted(rough, "joint_deviation_hip", joint_pos=off) == pytest.approx(
        -0.1 * 4 * 0.1 * dt, rel=1e-5)
    # feet sliding at 0.3 m/s each, both in contact: -0.1 x 0.6
    assert weighted(rough, "feet_slide", foot_vel_xy=jnp.array([[0.3, 0], [0, 0.3]])
                    ) == pytest.approx(-0.1 * 0.6 * dt, rel=1e-6)
    # flat only: v_z 0.5 m/s costs -0.2 x 0.25; rough has the term off
    assert weighted(flat, "lin_vel_z_l2", lin_vel=jnp.array([0, 0, 0.5])) == pytest.approx(
        -0.2 * 0.25 * dt)
    assert rough["lin_vel_z_l2"].weight == 0.0
    assert flat["feet_air_time_positive_biped"].weight == 0.75


@pytest.fixture(scope="module")
def g1_policy(tmp_path_factory, g1_env):
    from jaxloco.deployment.export import export_policy
    from jaxloco.learning import networks as nn
    from jaxloco.learning.normalizer import Normalizer

    size = g1_env.observation_size["state"][0]
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (size, 16, J), 0.01),
              "log_std": jnp.zeros(J)}
    return export_policy(tmp_path_factory.mktemp("g1") / "policy.npz", params,
                         Normalizer.create(size), g1_env, "g1_flat")


def test_native_observation_matches_mjx(g1_env, g1_rollout, g1_policy):
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot

    s = g1_rollout[10]
    sim = NativeRobot(NumpyPolicy.load(g1_policy), model=g1_env.mj_model)
    for i in range(N):
        sim.data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        sim.last_action[:] = np.asarray(s.info["sim"].last_action[i])
        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(s.info["task"].command[i]))
        np.testing.assert_allclose(native, np.asarray(s.obs["privileged_state"][i, :99]),
                                   atol=2e-5)


def test_stock_scene_runs_the_policy(g1_policy):
    """In the stock G1 scene (mesh collisions, its own timestep and friction), with its
    position servos made motors, a near-zero policy stands for 1 s."""
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot, native_model

    policy = NumpyPolicy.load(g1_policy)
    assert policy.meta["robot"] == "g1"
    model = native_model("g1")
    np.testing.assert_array_equal(model.actuator_biastype, 0)
    np.testing.assert_allclose(model.actuator_ctrlrange[:, 1], get_robot("g1").effort_limit)
    sim = NativeRobot(policy, model)
    sim.reset()
    for _ in range(50):
        sim.step(np.zeros(3))
    assert sim.data.qpos[2] > 0.7 and np.all(np.isfinite(sim.data.qpos))
