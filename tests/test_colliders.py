"""Leg collider sets: which stock shapes they name, and that a switched-on set really touches
the ground in the training model (and a switched-off one passes through it)."""

import mujoco
import numpy as np
import pytest

from jaxloco.robots import get_robot
from jaxloco.sim import robot as rb
from jaxloco.sim.terrain import TerrainConfig


def _ground_contacts(robot, colliders, base_z, pitch=0.0):
    model = rb.build_spec(robot, rb.PhysicsConfig(colliders=colliders)).compile()
    ids = rb.robot_ids(robot, model)
    data = mujoco.MjData(model)
    data.qpos[:3] = [0, 0, base_z]
    data.qpos[3:7] = [np.cos(pitch / 2), 0, np.sin(pitch / 2), 0]
    data.qpos[ids.qpos_adr] = robot.default_pose
    mujoco.mj_forward(model, data)
    floor = model.geom("floor").id
    touching = {model.geom(int(g)).name for c in data.contact[:data.ncon]
                for g in (c.geom1, c.geom2) if floor in (c.geom1, c.geom2) and g != floor}
    return touching


def test_h1_sets_are_menageries_shapes():
    robot = get_robot("h1")
    model = rb.build_spec(robot, rb.PhysicsConfig(colliders=("knees", "shins", "thighs"))
                          ).compile()
    expect = {"knees": (mujoco.mjtGeom.mjGEOM_SPHERE, 0.05),
              "shins": (mujoco.mjtGeom.mjGEOM_CAPSULE, 0.025),
              "thighs": (mujoco.mjtGeom.mjGEOM_CAPSULE, 0.03)}
    for key, (kind, radius) in expect.items():
        for name in robot.colliders[key]:
            g = model.geom(name)
            assert g.type == kind and g.size[0] == pytest.approx(radius), name
            assert model.geom_conaffinity[g.id] == 1 and model.geom_contype[g.id] == 0


def test_h1_upper_shin_is_the_top_of_the_stock_shin_on_a_smaller_grid():
    """The added upper-shin capsule lies along the stock shin capsule from its top end, with
    its radius, and is short enough for a 4 x 4 cell height-field grid (6 x 6 for the shin):
    MJX sizes the grid as ceil(2 * bounding radius / cell) + 1 (collision_driver); it leaves
    every body's mass and inertia as in the stock model."""
    robot = get_robot("h1")
    model = rb.build_spec(robot, rb.PhysicsConfig(colliders=("upper_shins", "shins"))).compile()
    for side in ("left", "right"):
        upper, shin = model.geom(f"{side}_upper_shin"), model.geom(f"{side}_shin")
        assert upper.bodyid == shin.bodyid and upper.type == shin.type
        assert upper.size[0] == pytest.approx(shin.size[0])
        for g in (upper, shin):  # both axes along the knee link's z
            axis = np.zeros(9)
            mujoco.mju_quat2Mat(axis, g.quat)
            assert abs(axis[8]) == pytest.approx(1.0)
        top = lambda g: g.pos + (0, 0, g.size[1])  # noqa: E731
        np.testing.assert_allclose(top(upper), top(shin), atol=1e-9)
        assert upper.size[1] < shin.size[1]
        cell = TerrainConfig().horizontal_scale
        grid = [int(np.ceil(2 * model.geom_rbound[g.id] / cell)) + 1 for g in (upper, shin)]
        assert grid == [4, 6]
    stock = mujoco.MjModel.from_xml_path(str(robot.model_xml()))  # the added shape is massless
    for b in range(1, stock.nbody):
        mine = model.body(stock.body(b).name)
        np.testing.assert_allclose(mine.mass, stock.body_mass[b], rtol=1e-9)
        np.testing.assert_allclose(mine.inertia, stock.body_inertia[b], rtol=1e-9)
        np.testing.assert_allclose(mine.ipos, stock.body_ipos[b], atol=1e-12)


@pytest.mark.parametrize("robot_name, sets", [("h1", ("knees", "shins")), ("h1", ("upper_shins",)),
                                              ("g1", ("shins",))])
def test_a_kneeling_robot_touches_the_ground_only_with_switched_on_sets(robot_name, sets):
    """Pitched forward 80 deg and lowered until the legs lie on the floor: the shin shapes
    touch the ground when their set is on, and nothing but the feet when all are off."""
    robot = get_robot(robot_name)
    legs = {n for key in sets for n in robot.colliders[key]}
    feet = {n for names in robot.foot_geoms for n in names}
    for z in np.linspace(0.6, 0.0, 61):  # lower until a leg shape touches
        touching = _ground_contacts(robot, sets, z, pitch=1.4)
        if touching & legs:
            break
    assert touching & legs, "no leg collider reached the ground"
    off = _ground_contacts(robot, (), z, pitch=1.4)
    assert off <= feet


def test_collider_override_reaches_the_training_model():
    """env.physics.colliders on the command line switches a set on in the built env."""
    from jaxloco import config as cfglib
    from jaxloco.running import experiment

    config = cfglib.override(experiment.default_config("h1_flat"),
                             ["env.physics.colliders=(knees,shins)"])
    assert config.env.physics.colliders == ("knees", "shins")
    model = rb.build_spec(get_robot("h1"), config.env.physics).compile()
    on = {model.geom(g).name for g in range(model.ngeom) if model.geom_conaffinity[g]}
    assert {"left_knee", "right_shin"} <= on and "left_thigh1" not in on


def test_friction_cone_and_impratio_reach_the_training_model():
    """``env.physics.cone`` / ``impratio`` set MuJoCo's options (MJX takes the elliptic cone
    with the G1's hand capsules colliding); bad values are refused naming the field."""
    from mujoco import mjx

    robot = get_robot("g1")
    physics = rb.PhysicsConfig(colliders=("hands",), cone="elliptic", impratio=10.0)
    model = rb.build_spec(robot, physics).compile()
    assert model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and model.opt.impratio == 10.0
    mjx.put_model(model, impl="jax")
    default = rb.build_spec(robot, rb.PhysicsConfig()).compile()
    assert default.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and default.opt.impratio == 1.0
    with pytest.raises(ValueError, match="env.physics.cone='round'"):
        rb.build_spec(robot, rb.PhysicsConfig(cone="round"))
    with pytest.raises(ValueError, match="env.physics.impratio=0.0"):
        rb.build_spec(robot, rb.PhysicsConfig(impratio=0.0))
