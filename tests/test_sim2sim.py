"""Sim-to-sim: the native-MuJoCo observation equals the MJX env's, and a policy runs in the
stock model with numpy and MuJoCo alone."""

import json
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from jaxloco.evaluation.evaluate import command_grid
from jaxloco.evaluation.sim2sim import NativeRobot, evaluate_native


@pytest.fixture(scope="module")
def policy_file(tmp_path_factory, flat_env):
    from jaxloco.deployment.export import export_policy
    from jaxloco.learning.normalizer import Normalizer
    from jaxloco.learning import networks as nn

    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (69, 16, 19), 0.5),
              "log_std": jnp.zeros(19)}
    norm = Normalizer.create(69).update(jax.random.normal(jax.random.PRNGKey(1), (64, 69)))
    return export_policy(tmp_path_factory.mktemp("p") / "policy.npz", params, norm, flat_env,
                         "h1_flat")


def test_native_observation_matches_mjx(flat_env, jit_env, policy_file):
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    reset, step = jit_env
    s = reset(jax.random.split(jax.random.PRNGKey(4), 3))
    for t in range(5):
        s = step(s, 0.3 * jnp.cos(jnp.arange(19) + t)[None].repeat(3, 0))
    sim = NativeRobot(NumpyPolicy.load(policy_file), model=flat_env.mj_model)
    info = s.info["task"]
    for i in range(3):
        sim.data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        sim.last_action[:] = np.asarray(s.info["sim"].last_action[i])
        import mujoco

        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(info.command[i]))
        mjx_clean = np.asarray(s.obs["privileged_state"][i, :69])
        np.testing.assert_allclose(native, mjx_clean, atol=2e-5)


def test_native_height_scan_matches_mjx_on_flat_ground(tmp_path):
    """A policy with a height scan (h1_rough's observation) on the plane: native == MJX."""
    import dataclasses

    import mujoco

    from jaxloco.learning import networks as nn
    from jaxloco.deployment.export import export_policy
    from jaxloco.tasks.velocity import HeightScanConfig, VelocityConfig, VelocityTask
    from jaxloco.learning.normalizer import Normalizer
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    env = VelocityTask(dataclasses.replace(VelocityConfig(), height_scan=HeightScanConfig(True)))
    size = env.observation_size["state"][0]
    s = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(1), 2))
    s = jax.jit(jax.vmap(env.step))(s, jnp.full((2, 19), 0.2))
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (size, 8, 19)), "log_std": jnp.zeros(19)}
    policy = NumpyPolicy.load(export_policy(tmp_path / "p.npz", params, Normalizer.create(size),
                                            env, "h1_scan"))
    sim = NativeRobot(policy, model=env.mj_model)
    for i in range(2):
        sim.data.qpos[:] = np.asarray(s.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(s.pipeline_state.qvel[i])
        sim.last_action[:] = np.asarray(s.info["sim"].last_action[i])
        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(s.info["task"].command[i]))
        np.testing.assert_allclose(native, np.asarray(s.obs["privileged_state"][i, :size]),
                                   atol=2e-5)


def test_policy_runs_in_the_stock_model(policy_file):
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    report = evaluate_native(NumpyPolicy.load(policy_file), command_grid()[:2], 1, episode_s=0.5)
    assert report["overall"]["episodes"] == 2
    for key in ("lin_vel_error", "ang_vel_error", "fall_rate", "episode_length_s", "distance_m"):
        assert np.isfinite(report["overall"][key])
    assert 0 < report["overall"]["episode_length_s"] <= 0.5 + 1e-6


def test_sim2sim_loop_has_no_jax():
    code = ("import sys, jaxloco.evaluation.sim2sim; "
            "assert 'jax' not in sys.modules, 'sim2sim imported jax'")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_video_of_recorded_episodes(tmp_path, policy_file):
    """Native episodes recorded and rendered with the meshes (headless EGL), in a subprocess
    because MUJOCO_GL must be set before the first GL context; a scene of over 10,000 geoms
    draws the robot too."""
    import os

    out = tmp_path / "clip.gif"
    code = f"""
import numpy as np
from jaxloco.deployment.numpy_policy import NumpyPolicy
from jaxloco.evaluation.sim2sim import evaluate_native, native_model
from jaxloco.evaluation.video import render
from jaxloco.evaluation.evaluate import command_grid
cmds = command_grid()[:2]
rep = evaluate_native(NumpyPolicy.load({str(policy_file)!r}), cmds, 1, episode_s=0.3, record=2)
assert len(rep['qpos']) == 2 and rep['qpos'][0].shape[1] == 26
render(rep['qpos'], cmds, {str(out)!r}, native_model('h1'))
# a scene of more geoms than MuJoCo's default 10,000 (the whole grid's stairs and boxes tiles
# built from boxes, world geoms first): the robot's are drawn too
import mujoco
import envs
from jaxloco.evaluation.tiles import box_tiles
from jaxloco.evaluation.video import make_renderer
from jaxloco.sim import terrain as T
from jaxloco.tasks import get_task
terrain = T.of_config(get_task('h1_rough').config())
model = native_model('h1', terrain, box_tiles=box_tiles(terrain, None, None)[1])
assert model.ngeom > 10000
data = mujoco.MjData(model)
mujoco.mj_forward(model, data)
renderer = make_renderer(model, 48, 64)
renderer.update_scene(data)
robot = {{g for g in range(model.ngeom) if model.geom_bodyid[g] != 0}}
drawn = {{int(renderer.scene.geoms[i].objid) for i in range(renderer.scene.ngeom)}}
assert robot & drawn, 'no robot geom drawn'
"""
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames >= 6 and im.size == (256, 192)


def test_exported_facts_are_the_envs_robot(flat_env, policy_file):
    """The policy file carries its env's robot: joint order as the model's qpos addresses and
    actuators, gains, limits, default pose, spawn height, and the same PD law."""
    import mujoco

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.sim.randomization import RandomizationConfig, sample

    policy = NumpyPolicy.load(policy_file)
    meta, robot = policy.meta, flat_env.robot
    assert meta["robot"] == "h1" and meta["base_body"] == robot.base_body
    model = mujoco.MjModel.from_xml_path(str(robot.scene_xml()))  # the stock scene
    np.testing.assert_array_equal([model.joint(n).qposadr[0] for n in meta["joint_names"]],
                                  flat_env.ids.qpos_adr)
    np.testing.assert_array_equal([model.actuator(n).id for n in meta["joint_names"]],
                                  np.arange(19))
    for key in ("kp", "kd", "effort_limit", "default_pose"):
        np.testing.assert_allclose(meta[key], robot.array(key), err_msg=key)
    assert meta["spawn_height"] == pytest.approx(flat_env.spawn_height)
    assert meta["termination"] == {"min_base_height": 0.55, "max_tilt": 1.0,
                                   "torso_contact": True}
    assert meta["terrain"] is None
    # the numpy PD law is the env's, on random states and targets (saturating some joints)
    rng = np.random.default_rng(0)
    data = flat_env._data0
    neutral = sample(RandomizationConfig(gains_enabled=False), jax.random.PRNGKey(0),
                     flat_env.mj_model.nbody, 19)
    for _ in range(3):
        qpos = data.qpos.at[flat_env.ids.qpos_adr].set(rng.normal(0, 0.5, 19))
        qvel = data.qvel.at[flat_env.ids.qvel_adr].set(rng.normal(0, 5, 19))
        target = rng.normal(0, 1.0, 19).astype(np.float32)
        want = flat_env.pd_torque(data.replace(qpos=qpos, qvel=qvel), jnp.asarray(target),
                                  neutral)
        got = policy.pd_torque(target, np.asarray(qpos)[flat_env.ids.qpos_adr],
                               np.asarray(qvel)[flat_env.ids.qvel_adr])
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-4)
    assert np.any(np.abs(want) == robot.array("effort_limit"))  # the clip was exercised


def test_stairs_scene_is_real_boxes(policy_file):
    """--scene stairs: a staircase of box geoms the height rays see (ground = riser count x
    height under each tread), and an episode report per command."""
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import NativeRobot, evaluate_stairs, stairs_model

    policy = NumpyPolicy.load(policy_file)
    sim = NativeRobot(policy, stairs_model("h1", 0.2, steps=3, tread=0.3))
    sim.reset((0.0, 0.0))
    # before the stairs, on tread 1 (x = 1.45: two risers up) and on the landing
    np.testing.assert_allclose(sim.ground(np.array([[0.5, 0.0], [1.45, 0.0], [3.0, 0.2]])),
                               [0.0, 0.4, 0.6], atol=1e-6)
    report = evaluate_stairs(policy, 0.2, np.array([[0.5, 0, 0]], np.float32), 1,
                             episode_s=0.1, steps=3)
    row = report["per_command"][0]
    assert row["episodes"] == 1 and row["success_rate"] == 0.0 and row["climbed_m"] == 0.0

    # success is the landing under the base past the last riser; beside the staircase (it is
    # 3 m wide) just as far along is not one
    import mujoco

    def moved_to(y, z):
        def move(robot):
            robot.data.qpos[:3] = [1.0 + 3 * 0.3 + 0.5, y, z + robot.data.qpos[2]]
            mujoco.mj_forward(robot.model, robot.data)
        return move

    for y, z, success in ((2.0, 0.0, 0.0), (0.0, 0.6, 1.0)):
        report = evaluate_stairs(policy, 0.2, np.array([[0.5, 0, 0]], np.float32), 1,
                                 episode_s=0.1, steps=3, on_step=moved_to(y, z))
        row = report["per_command"][0]
        assert (row["success_rate"], row["fall_rate"]) == (success, 0.0), (y, z)


def test_terrain_tiles_of_boxes_in_the_native_evaluation():
    """--scene boxes: a level-9 stairs tile of h1_rough's terrain built from boxes, no height
    field; the height rays read its treads, and an episode runs on it and is reported under
    its type and level."""
    from pathlib import Path

    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.evaluation.sim2sim import native_model
    from jaxloco.sim import terrain as T
    from jaxloco.tasks import get_task

    import envs  # noqa: F401

    policy = NumpyPolicy.load(Path(__file__).resolve().parents[1] / "policies" / "h1_rough.npz")
    terrain = T.of_config(get_task("h1_rough").config())
    column = int(np.flatnonzero(terrain.types == T.TYPES.index("inverted_pyramid_stairs"))[0])
    model = native_model("h1", terrain, box_tiles=[(9, column)])
    assert model.nhfield == 0
    sim = NativeRobot(policy, model)
    sim.reset(terrain.origins[9, column, :2])
    # the tile's centre (its pit's floor), a point of its fourth ring, and a flat tile
    n, b, hs = 80, 200, terrain.config.horizontal_scale
    r, c = b + column * n + 40, b + 9 * n + 10
    points = np.array([terrain.origins[9, column, :2], [terrain.x0 + c * hs, terrain.x0 + r * hs],
                       terrain.origins[8, column, :2]])
    want = [terrain.heights[b + column * n + 40, b + 9 * n + 40], terrain.heights[r, c], 0.0]
    assert want[0] < want[1] < 0
    np.testing.assert_allclose(sim.ground(points), want, atol=1e-6)
    report = evaluate_native(policy, np.array([[0.5, 0, 0]], np.float32), 1, episode_s=0.1,
                             terrain=terrain, levels=[9],
                             terrain_types=["inverted_pyramid_stairs"], model=model)
    assert report["per_level"][0]["level"] == 9 and report["per_level"][0]["episodes"] == 1
    assert list(report["per_terrain_type"]) == ["inverted_pyramid_stairs"]


def test_gap_bench_changes_one_setting_at_a_time():
    """bench/sim2sim_gap.py's scenes: each variant sets only its own settings of the stock
    scene to the training model's, and evaluate_native runs in the scene it is given."""
    import dataclasses

    import mujoco

    from bench.sim2sim_gap import scene, training_model
    from jaxloco import config as cfglib
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.sim.robot import PhysicsConfig
    from jaxloco.tasks import get_task

    # the training physics of the first g1_flat policy, the one the bench was written for (no
    # joint friction, no self-collisions), so that every variant differs from the stock scene
    first = cfglib.to_dict(PhysicsConfig())
    shipped = NumpyPolicy.load("policies/g1_flat.npz")
    policy = dataclasses.replace(shipped, meta={**shipped.meta, "physics": first})
    train = training_model("g1_flat", json.dumps(first))
    stock = scene(policy, "stock")

    def pairs(m):
        on = lambda a, b: bool((m.geom_contype[a] & m.geom_conaffinity[b])  # noqa: E731
                               | (m.geom_contype[b] & m.geom_conaffinity[a]))
        n = m.ngeom
        return {(a, b) for a in range(n) for b in range(a + 1, n) if on(a, b)}

    dofs = [stock.joint(n).dofadr[0] for n in policy.joint_names]
    integ = scene(policy, "integrator")
    assert integ.opt.timestep == train.opt.timestep != stock.opt.timestep
    assert integ.opt.integrator == mujoco.mjtIntegrator.mjINT_EULER
    assert integ.opt.iterations == stock.opt.iterations
    fric = scene(policy, "joint_friction")
    np.testing.assert_array_equal(fric.dof_frictionloss[dofs], train.dof_frictionloss[
        [train.joint(n).dofadr[0] for n in policy.joint_names]])
    assert np.any(stock.dof_frictionloss[dofs] != fric.dof_frictionloss[dofs])
    assert fric.opt.timestep == stock.opt.timestep
    # the training model is the one the file records (then --train-set), not the defaults
    recorded = {**get_task("g1_flat").config().physics.__dict__, "joint_frictionloss": 0.15}
    newer = dataclasses.replace(policy, meta={**policy.meta, "physics": recorded})
    np.testing.assert_allclose(scene(newer, "joint_friction").dof_frictionloss[dofs], 0.15)
    np.testing.assert_allclose(scene(newer, "joint_friction", (
        "env.physics.joint_frictionloss=0.05",)).dof_frictionloss[dofs], 0.05)
    own = scene(policy, "self_collision")
    robot = lambda m, g: m.geom_bodyid[g] != 0  # noqa: E731
    before, after = pairs(stock), pairs(own)
    assert any(robot(stock, a) and robot(stock, b) for a, b in before)
    assert not any(robot(own, a) and robot(own, b) for a, b in after)
    assert after == {p for p in before if not (robot(stock, p[0]) and robot(stock, p[1]))}
    both = scene(policy, "integrator+self_collision")
    assert both.opt.timestep == train.opt.timestep and pairs(both) == after
    # the scene given is the one run: under 20 g the policy falls within 0.5 s, in the stock
    # scene it walks on
    heavy = scene(policy, "stock")
    heavy.opt.gravity[2] = -200.0
    run = lambda m: evaluate_native(policy, np.array([[0.5, 0.0, 0.0]]), 1,  # noqa: E731
                                    episode_s=0.5, model=m)["overall"]["fall_rate"]
    assert run(heavy) == 1.0 and run(stock) == 0.0


def test_stairs_collider_bench_switches_only_the_named_shapes():
    """bench/stairs_colliders.py's scenes: "all" is the stock stairs scene; otherwise the
    robot's feet and the named sets are its only shapes that collide, with the floor and the
    stairs and not with each other; an unknown set is refused."""
    from bench.stairs_colliders import scene
    from jaxloco.evaluation.sim2sim import stairs_model
    from jaxloco.robots import get_robot

    robot = get_robot("h1")
    stock = stairs_model("h1", 0.2)
    every = scene(robot, 0.2, "all")
    for field in ("geom_contype", "geom_conaffinity"):
        np.testing.assert_array_equal(getattr(every, field), getattr(stock, field))
    mine = every.geom_bodyid != 0   # the stock robot's shapes collide with each other too
    assert np.sum(every.geom_contype[mine] & every.geom_conaffinity[mine] > 0) > 20
    feet = {n for names in robot.foot_geoms for n in names}
    for sets, extra in (("none", set()), ("knees,upper_shins", {
            "left_knee", "right_knee", "left_upper_shin", "right_upper_shin"})):
        m = scene(robot, 0.2, sets)
        mine = [g for g in range(m.ngeom) if m.geom_bodyid[g] != 0]
        on = {m.geom(g).name for g in mine if m.geom_conaffinity[g]}
        assert on == feet | extra and not any(m.geom_contype[g] for g in mine)
        world = [g for g in range(m.ngeom) if m.geom_bodyid[g] == 0]
        assert all(m.geom_contype[g] for g in world)  # floor and steps still collide
    with pytest.raises(SystemExit, match="no collider sets \\['elbows'\\]"):
        scene(robot, 0.2, "elbows")


def test_gap_bench_colliders_variant_on_the_training_terrain():
    """bench/sim2sim_gap.py on a terrain policy: the scene holds the policy's height field,
    "colliders" leaves the training model's shapes (here the feet) as the robot's only
    colliding ones, with the terrain and not with each other, and evaluate_native runs its
    tiles in that scene."""
    import mujoco

    from bench.sim2sim_gap import policy_config, scene
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.robots import get_robot
    from jaxloco.sim import terrain as T
    from jaxloco.sim.robot import training_geoms

    policy = NumpyPolicy.load("policies/g1_rough.npz")
    terrain = T.of_config(policy_config(policy))
    stock = scene(policy, "stock", terrain=terrain)
    own = scene(policy, "colliders", terrain=terrain)
    for m in (stock, own):
        assert m.nhfield == 1 and m.hfield_nrow[0] == terrain.mujoco_hfield()[0].shape[0]
    mine = [g for g in range(own.ngeom) if own.geom_bodyid[g] != 0]
    on = {own.geom(g).name for g in mine if own.geom_conaffinity[g]}
    assert on == training_geoms(get_robot("g1"), tuple(policy.meta["physics"]["colliders"]))
    assert not any(own.geom_contype[g] for g in mine)
    assert sum(bool(stock.geom_conaffinity[g]) for g in range(stock.ngeom)
               if stock.geom_bodyid[g] != 0) > len(on)
    feet = np.isin(stock.geom_bodyid, [stock.body(b).id for b in get_robot("g1").foot_bodies])
    gripped = scene(policy, "foot_friction", terrain=terrain)
    assert np.sum(stock.geom_friction[feet, 0] == 0.6) == 8  # the stock G1's foot spheres
    np.testing.assert_array_equal(gripped.geom_friction[feet, 0], 1.0)  # the training model's
    np.testing.assert_array_equal(gripped.geom_friction[~feet], stock.geom_friction[~feet])
    # the big_foot_spheres probe: the 8 foot spheres 2 cm, their lowest points where they were
    big = scene(policy, "big_foot_spheres", terrain=terrain)
    spheres = feet & (stock.geom_type == mujoco.mjtGeom.mjGEOM_SPHERE)
    assert spheres.sum() == 8
    np.testing.assert_allclose(big.geom_size[spheres, 0], 0.02)
    np.testing.assert_allclose(big.geom_pos[spheres, 2] - big.geom_size[spheres, 0],
                               stock.geom_pos[spheres, 2] - stock.geom_size[spheres, 0])
    np.testing.assert_array_equal(big.geom_size[~spheres], stock.geom_size[~spheres])
    report = evaluate_native(policy, np.array([[0.5, 0.0, 0.0]]), 2, episode_s=0.1,
                             model=own, terrain=terrain, levels=[9],
                             terrain_types=["pyramid_slope"])
    assert set(report["per_terrain_type"]) == {"pyramid_slope"}
    assert report["per_level"][0]["level"] == 9
    # --boxes: a variant's episodes on the tiles built from boxes (the probe's spheres there)
    from bench.sim2sim_gap import run_variant
    from jaxloco.evaluation.tiles import box_tiles

    types, tiles = box_tiles(terrain, [9], ["boxes"])
    row = run_variant({"policy": "policies/g1_rough.npz", "variant": "big_foot_spheres",
                       "commands": [(0.5, 0.0, 0.0)], "episodes": 1, "seconds": 0.1,
                       "seed": 1, "train_set": (), "levels": [9], "terrain_types": types,
                       "box_tiles": tiles})
    assert set(row["per_terrain_type"]) == {"boxes"} and row["overall"]["episodes"] == 1
