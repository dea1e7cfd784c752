"""jaxloco's sphere / height-field collider against geometry and against MJX's own."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from jaxloco.sim import hfield_contact as hc

RADIUS = 0.03
CAPSULE = (0.014, 0.048)  # radius, half-length


def test_closest_point_on_triangle_is_the_nearest_of_dense_samples():
    rng = np.random.default_rng(1)
    for _ in range(20):
        a, b, c = rng.normal(size=(3, 3))
        p = rng.normal(size=3) * 2
        u, v = np.meshgrid(np.linspace(0, 1, 201), np.linspace(0, 1, 201))
        keep = u + v <= 1
        samples = a + u[keep, None] * (b - a) + v[keep, None] * (c - a)
        best = np.linalg.norm(samples - p, axis=1).min()
        got = np.asarray(hc.closest_point_on_triangle(*map(jnp.asarray, (p, a, b, c))))
        assert np.linalg.norm(got - p) <= best + 1e-5
        assert np.linalg.norm(got - p) >= best - 0.02  # the samples are 0.005 apart in u, v


def _scene(heights: np.ndarray, size=(0.75, 0.55, 0.3, 0.1), capsule=False) -> mujoco.MjModel:
    spec = mujoco.MjSpec()
    spec.add_hfield(name="t", size=list(size), nrow=heights.shape[0], ncol=heights.shape[1],
                    userdata=heights.astype(np.float32).ravel().tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="t",
                            pos=[0.1, -0.2, 0.05])
    body = spec.worldbody.add_body(name="ball", pos=[0, 0, 1])
    body.add_freejoint()
    if capsule:  # the H1's mid-foot capsule
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[CAPSULE[0], CAPSULE[1], 0])
    else:
        body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[RADIUS, 0, 0])
    return spec.compile()


def _contacts(model: mujoco.MjModel, centres: np.ndarray, closest: bool):
    """(dist [N, ncon], normal [N, ncon, 3]) of the body at each centre ([N, 3] positions or
    [N, 7] positions and quaternions)."""
    with hc.use(closest):
        mx = mjx.put_model(model, impl="jax")
        d0 = mjx.make_data(mx, impl="jax")

        def collide(xyz):
            d = mjx.kinematics(mx, d0.replace(qpos=d0.qpos.at[:xyz.shape[0]].set(xyz)))
            return mjx.collision(mx, d)._impl.contact

        contact = jax.jit(jax.vmap(collide))(jnp.asarray(centres, jnp.float32))
    return np.asarray(contact.dist), np.asarray(contact.frame)[:, :, 0]


def _surface_z(model: mujoco.MjModel, xy: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    geom = np.array([-1], np.int32)
    top = 3.0
    return np.array([top - mujoco.mj_ray(model, data, np.array([x, y, top]),
                                         np.array([0.0, 0.0, -1.0]), None, 1, 1, geom)
                     for x, y in xy])


@pytest.fixture(scope="module")
def rough():
    rng = np.random.default_rng(0)
    model = _scene(rng.uniform(0, 1, (12, 16)))
    xy = rng.uniform([-0.5, -0.6], [0.7, 0.2], (600, 2))
    # from 1.5 radii above the surface to 1.5 radii below it (the centre under the surface)
    offset = rng.uniform(-1.5, 1.5, 600) * RADIUS
    return model, np.column_stack([xy, _surface_z(model, xy) + offset]), offset > 0


def test_deepest_contact_is_mjx_s(rough):
    """Where MJX's prism collider finds a contact and the centre is above the surface,
    jaxloco's deepest contact has its distance and normal."""
    model, centres, above = rough
    ref_dist, ref_n = _contacts(model, centres, closest=False)
    dist, n = _contacts(model, centres, closest=True)
    assert ref_dist.shape[1] == 4 and dist.shape[1] == 2
    touching = (ref_dist.min(1) < 0) & above
    assert touching.sum() > 150
    # A centre above the surface is at most a radius deep. MJX's convex test against a prism
    # beside the one under the centre can report more (through that prism's side wall, which
    # lies inside the terrain): 1 of these 260 states; there jaxloco's is within the radius.
    artefact = touching & (ref_dist.min(1) < -RADIUS - 1e-4)
    assert artefact.sum() <= 2 and (dist.min(1)[artefact] >= -RADIUS - 1e-5).all()
    touching &= ~artefact
    rows = np.arange(len(centres))
    got_n, want_n = n[rows, dist.argmin(1)], ref_n[rows, ref_dist.argmin(1)]
    np.testing.assert_allclose(dist.min(1)[touching], ref_dist.min(1)[touching], atol=2e-5)
    assert (np.sum(got_n * want_n, axis=1)[touching] > 0.9999).all()
    assert ((dist.min(1) >= 0) == (ref_dist.min(1) >= 0))[above].all()


def test_a_centre_under_the_surface_leaves_through_the_nearest_point(rough):
    """Deeper than the radius: one contact, at least a radius deep, no deeper than straight
    up would be, its normal pointing out of the terrain."""
    model, centres, above = rough
    dist, n = _contacts(model, centres, closest=True)
    deep = ~above
    assert deep.sum() > 150
    up_depth = _surface_z(model, centres[:, :2]) - centres[:, 2]  # > 0 under the surface
    assert (dist[deep, 1] > 0).all()
    assert (-dist[deep, 0] >= RADIUS - 1e-5).all()
    assert (-dist[deep, 0] <= up_depth[deep] + RADIUS + 1e-5).all()
    assert (n[deep, 0, 2] > 0).all()


def test_a_second_contact_only_on_another_face(rough):
    model, centres, _ = rough
    dist, n = _contacts(model, centres, closest=True)
    both = (dist < 0).all(1)
    assert both.any()
    assert (np.sum(n[:, 0] * n[:, 1], axis=1)[both] < hc.SECOND_NORMAL_COS).all()


def test_a_ball_in_a_stair_corner_touches_tread_and_riser():
    heights = np.zeros((12, 16))
    heights[:, 8:] = 1.0  # a 0.3 m step up along +x, at x = 0.1 + (8/15 * 1.5 - 0.75)
    model = _scene(heights)
    riser_x = 0.1 + 8 / 15 * 1.5 - 0.75  # the top of the riser: it slopes over one cell
    # in the corner: just above the lower tread, pressed against the (sloped) riser
    centre = np.array([[riser_x - 0.11, -0.2, 0.05 + RADIUS - 0.002]])
    dist, n = _contacts(model, centre, closest=True)
    assert (dist[0] < 0).all(), dist
    ups = sorted(n[0][:, 2])
    assert ups[-1] > 0.999 and ups[0] < 0.9  # the tread's normal and the riser's
    ref_dist, _ = _contacts(model, centre, closest=False)
    assert dist[0].min() == pytest.approx(ref_dist[0].min(), abs=2e-5)


def test_env_choice_sizes_the_contacts_and_is_restored():
    from jaxloco import config as cfglib
    from jaxloco.running import experiment

    base = experiment.default_config("g1_rough")
    small = ["env.terrain.num_levels=2", "env.terrain.num_cols=7", "env.terrain.border=2.0"]
    sizes = {}
    for choice in ("mjx", "closest"):
        config = cfglib.override(base, [*small, f"env.physics.hfield_contacts={choice}"])
        env = experiment.build_env(config)
        sizes[choice] = env._data0._impl.contact.dist.shape[0]
    feet = sum(len(f) for f in env.robot.foot_geoms)  # the G1's foot spheres
    assert sizes["mjx"] - sizes["closest"] == 2 * feet
    from mujoco.mjx._src import collision_driver
    assert collision_driver._COLLISION_FUNC[hc.SPHERE] is hc.MJX_FUNCTIONS[hc.SPHERE]
    with pytest.raises(ValueError, match="hfield_contacts='prisms'"):
        experiment.build_env(cfglib.override(base, [*small, "env.physics.hfield_contacts=prisms"]))


@pytest.fixture(scope="module")
def capsules():
    """A rough field and random capsule poses whose axis is within a radius of the surface."""
    rng = np.random.default_rng(2)
    model = _scene(rng.uniform(0, 1, (12, 16)), size=(0.75, 0.55, 0.1, 0.1), capsule=True)
    radius, half = CAPSULE
    poses = []
    for _ in range(300):
        x, y = rng.uniform([-0.5, -0.6], [0.7, 0.2])
        quat = rng.normal(size=4)
        quat /= np.linalg.norm(quat)
        mat = np.zeros(9)
        mujoco.mju_quat2Mat(mat, quat)
        axis = mat.reshape(3, 3)[:, 2]
        t = np.linspace(-half, half, 9)
        ground = _surface_z(model, np.column_stack([x + t * axis[0], y + t * axis[1]]))
        z = np.max(ground - t * axis[2]) + rng.uniform(-0.5, 1.5) * radius
        poses.append([x, y, z, *quat])
    return model, np.array(poses)


def _native_depth(model: mujoco.MjModel, poses: np.ndarray) -> np.ndarray:
    data = mujoco.MjData(model)
    out = []
    for pose in poses:
        data.qpos[:] = pose
        mujoco.mj_forward(model, data)
        out.append(min((data.contact[i].dist for i in range(data.ncon)), default=1.0))
    return np.array(out)


def test_capsule_deepest_contact_is_native_mujoco_s(capsules):
    """Where the capsule's axis stays above the surface (less than a radius deep), the deepest
    of jaxloco's 3 contacts is native MuJoCo's deepest contact (its convex-hfield collider)."""
    model, poses = capsules
    native = _native_depth(model, poses)
    dist, n = _contacts(model, poses, closest=True)
    assert dist.shape[1] == 3
    shallow = (native < 0) & (native > -CAPSULE[0])
    assert shallow.sum() > 150
    np.testing.assert_allclose(dist.min(1)[shallow], native[shallow], atol=2e-4)
    assert ((dist.min(1) < 0) == (native < 0))[native > -CAPSULE[0]].mean() > 0.99
    assert (n[dist < 0][:, 2] > 0).all()  # every active normal points out of the terrain


def test_a_capsule_across_a_ridge_gets_a_middle_contact():
    """A level capsule lying across a ridge under its middle touches with its middle, as the
    ends hang clear: only the third contact is active, at MJX's and native MuJoCo's depth."""
    heights = np.zeros((12, 16))
    heights[:, 8] = 1.0  # a 0.1 m ridge along y, at x = 0.15
    model = _scene(heights, size=(0.75, 0.55, 0.1, 0.1), capsule=True)
    level = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # axis along x
    pose = np.array([[0.15, -0.2, 0.05 + 0.1 + CAPSULE[0] - 0.002, *level]])
    dist, n = _contacts(model, pose, closest=True)
    assert (dist[0, :2] > 0).all() and dist[0, 2] == pytest.approx(-0.002, abs=1e-4)
    assert n[0, 2, 2] > 0.999
    assert dist[0, 2] == pytest.approx(_native_depth(model, pose)[0], abs=1e-4)
    assert dist[0, 2] == pytest.approx(_contacts(model, pose, closest=False)[0].min(), abs=1e-4)
