"""poses.Poses against MuJoCo's own kinematics: the feet and torso of H1 and G1 poses, slide
joints and off-centre hinges in one body, and the refusals; robot.support_spheres against
robot.lowest_z."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxloco import math as jmath
from jaxloco.robots import get_robot
from jaxloco.sim import poses as P
from jaxloco.sim import robot as rb


def random_qpos(model: mujoco.MjModel, rng: np.random.Generator) -> np.ndarray:
    """qpos0 with a random base pose and every hinge within its range."""
    qpos = model.qpos0.copy()
    qpos[0:3] = rng.uniform(-1, 1, 3)
    quat = rng.normal(size=4)
    qpos[3:7] = quat / np.linalg.norm(quat)
    for j in range(model.njnt):
        if model.jnt_type[j] == mujoco.mjtJoint.mjJNT_HINGE:
            lo, hi = model.jnt_range[j] if model.jnt_limited[j] else (-np.pi, np.pi)
            qpos[model.jnt_qposadr[j]] = rng.uniform(lo, hi)
    return qpos


def check(model: mujoco.MjModel, bodies, sites, geoms, seed: int = 0, poses: int = 5):
    walker = P.Poses(model, bodies)
    fn = jax.jit(lambda q: (walker.site_pos(walker(q), sites),
                            *walker.geom_pose(walker(q), geoms)))
    data = mujoco.MjData(model)
    rng = np.random.default_rng(seed)
    for _ in range(poses):
        data.qpos[:] = random_qpos(model, rng)
        mujoco.mj_kinematics(model, data)
        site, gpos, gmat = fn(jnp.asarray(data.qpos, jnp.float32))
        np.testing.assert_allclose(site, data.site_xpos[sites], atol=2e-5)
        np.testing.assert_allclose(gpos, data.geom_xpos[geoms], atol=2e-5)
        np.testing.assert_allclose(gmat, data.geom_xmat[geoms].reshape(-1, 3, 3), atol=2e-5)


@pytest.mark.parametrize("name", ["h1", "g1"])
def test_feet_and_torso_match_mujoco_kinematics(name):
    robot = get_robot(name)
    model = rb.build_spec(robot, rb.PhysicsConfig()).compile()
    ids = rb.robot_ids(robot, model)
    feet = np.concatenate(ids.foot_geoms)
    geoms = np.concatenate([feet, ids.torso_geoms])
    bodies = [*model.site_bodyid[ids.foot_sites], *model.geom_bodyid[geoms]]
    check(model, bodies, ids.foot_sites, geoms)


SLIDER = """
<mujoco>
  <worldbody>
    <body name="cart" pos="0.3 -0.2 0.5" quat="0.92 0 0.38 0">
      <joint name="rail" type="slide" axis="1 1 0"/>
      <geom type="box" size="0.1 0.1 0.1"/>
      <body name="arm" pos="0.1 0 0.2" quat="0.7 0.7 0 0">
        <joint name="pivot" type="hinge" axis="0 1 1" pos="0.05 0.02 -0.1" ref="0.4"/>
        <joint name="reach" type="slide" axis="0.3 0 1" ref="-0.1"/>
        <joint name="twist" type="hinge" axis="1 0 0" pos="-0.03 0.04 0.06"/>
        <geom name="tip" type="capsule" size="0.02 0.1" pos="0 0 0.1" quat="0.5 0.5 0.5 0.5"/>
        <site name="end" pos="0.01 0.02 0.2"/>
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def test_slide_joints_and_off_centre_hinges_with_references_in_one_body():
    model = mujoco.MjModel.from_xml_string(SLIDER)
    walker = P.Poses(model, [model.body("arm").id])
    data = mujoco.MjData(model)
    # qpos0 of each joint is its ref: pivot 0.4, reach -0.1; the arm has three joints
    for q in ([0.0, 0.4, -0.1, 0.0], [0.3, -1.2, 0.2, 0.7], [-0.5, 2.0, -0.3, -2.5]):
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        poses = walker(jnp.asarray(q, jnp.float32))
        np.testing.assert_allclose(walker.site_pos(poses, np.array([0])), data.site_xpos,
                                   atol=1e-6)
        pos, mat = walker.geom_pose(poses, np.array([1]))
        np.testing.assert_allclose(pos, data.geom_xpos[1:], atol=1e-6)
        np.testing.assert_allclose(mat, data.geom_xmat[1:].reshape(-1, 3, 3), atol=1e-6)


def test_ball_joints_and_mocap_bodies_are_refused():
    ball = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body name="b"><joint name="j" type="ball"/>'
        '<geom size="0.1"/></body></worldbody></mujoco>')
    with pytest.raises(ValueError, match="joint 'j' is a ball joint"):
        P.Poses(ball, [1])
    mocap = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><body name="m" mocap="true"><geom size="0.1"/></body>'
        '</worldbody></mujoco>')
    with pytest.raises(ValueError, match="body 'm' is a mocap body"):
        P.Poses(mocap, [1])


@pytest.mark.parametrize("kind,size", [(mujoco.mjtGeom.mjGEOM_SPHERE, [0.05, 0, 0]),
                                       (mujoco.mjtGeom.mjGEOM_CAPSULE, [0.02, 0.1, 0]),
                                       (mujoco.mjtGeom.mjGEOM_BOX, [0.1, 0.05, 0.02])])
def test_support_spheres_reach_down_to_lowest_z(kind, size):
    """The lowest support sphere of a shape in any orientation touches lowest_z's height."""
    rng = np.random.default_rng(1)
    points, radius = rb.support_spheres(int(kind), size, capsule_points=5)
    for _ in range(10):
        quat = rng.normal(size=4)
        rot = np.asarray(jmath.quat_to_mat(jnp.asarray(quat / np.linalg.norm(quat))))
        lowest = (0.7 + points @ rot[2, :]).min() - radius
        np.testing.assert_allclose(lowest, rb.lowest_z(int(kind), np.asarray(size), 0.7,
                                                       rot[2, :]), atol=1e-6)
