"""jaxloco's height-field colliders against geometry, MJX's colliders and native MuJoCo."""

import jax.numpy as jnp
import numpy as np
import pytest

from bench.hfield_contacts import mjx_contacts, native_deepest, random_poses, scene, surface_z
from jaxloco.sim import hfield_contact as hc

RADIUS = 0.03
CAPSULE = (0.014, 0.048)  # the H1's mid-foot capsule: radius, half-length
UPPER_SHIN = (0.025, 0.12)  # jaxloco's H1 upper shin
LEVEL = [np.cos(np.pi / 4), 0.0, np.sin(np.pi / 4), 0.0]  # a capsule's axis along x
YAW_30 = [np.cos(np.pi / 12), 0.0, 0.0, np.sin(np.pi / 12)]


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


@pytest.fixture(scope="module")
def rough():
    """A rough field (0.3 m high), ball centres from 1.5 radii above to 1.5 radii under it."""
    rng = np.random.default_rng(0)
    model = scene(rng.uniform(0, 1, (12, 16)), RADIUS, height=0.3)
    xy = rng.uniform([-0.5, -0.6], [0.7, 0.2], (600, 2))
    offset = rng.uniform(-1.5, 1.5, 600) * RADIUS
    return model, np.column_stack([xy, surface_z(model, xy) + offset]), offset > 0


def test_deepest_contact_is_mjx_s(rough):
    """Where MJX's prism collider finds a contact and the centre is above the surface,
    jaxloco's deepest contact has its distance and normal."""
    model, centres, above = rough
    ref_dist, ref_n = mjx_contacts(model, centres, closest=False)
    dist, n = mjx_contacts(model, centres, closest=True)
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
    dist, n = mjx_contacts(model, centres, closest=True)
    deep = ~above
    assert deep.sum() > 150
    up_depth = surface_z(model, centres[:, :2]) - centres[:, 2]  # > 0 under the surface
    assert (dist[deep, 1] > 0).all()
    assert (-dist[deep, 0] >= RADIUS - 1e-5).all()
    assert (-dist[deep, 0] <= up_depth[deep] + RADIUS + 1e-5).all()
    assert (n[deep, 0, 2] > 0).all()


def test_a_second_contact_only_on_another_face(rough):
    model, centres, _ = rough
    dist, n = mjx_contacts(model, centres, closest=True)
    both = (dist < 0).all(1)
    assert both.any()
    assert (np.sum(n[:, 0] * n[:, 1], axis=1)[both] < hc.SECOND_NORMAL_COS).all()


def test_a_ball_on_flat_ground_has_one_contact_even_by_a_cell_edge():
    """On a flat field the neighbouring triangle's nearest point is the shared edge, with a
    tilted normal: it must not become a second, sideways contact."""
    model = scene(np.zeros((12, 16)), 0.005)  # the G1's foot sphere
    xs = 0.1 - 0.75 + 0.1 * 7 + np.array([-0.0015, -0.0005, 0.0, 0.0005, 0.0015])  # a cell edge
    centres = np.column_stack([xs, np.full(5, -0.2 + 0.001), np.full(5, 0.05 + 0.0045)])
    dist, n = mjx_contacts(model, centres, closest=True)
    np.testing.assert_allclose(dist[:, 0], -0.0005, atol=1e-6)
    assert (dist[:, 1] > 0).all()
    np.testing.assert_allclose(n[:, 0, 2], 1.0, atol=1e-6)


def test_a_ball_in_a_stair_corner_touches_tread_and_riser():
    heights = np.zeros((12, 16))
    heights[:, 8:] = 1.0  # a 0.3 m step up along +x
    model = scene(heights, RADIUS, height=0.3)
    riser_x = 0.1 + 8 / 15 * 1.5 - 0.75  # the top of the riser: it slopes over one cell
    # in the corner: just above the lower tread, pressed against the (sloped) riser
    centre = np.array([[riser_x - 0.11, -0.2, 0.05 + RADIUS - 0.002]])
    dist, n = mjx_contacts(model, centre, closest=True)
    assert (dist[0] < 0).all(), dist
    ups = sorted(n[0][:, 2])
    assert ups[-1] > 0.999 and ups[0] < 0.9  # the tread's normal and the riser's
    ref_dist, _ = mjx_contacts(model, centre, closest=False)
    assert dist[0].min() == pytest.approx(ref_dist[0].min(), abs=2e-5)


@pytest.mark.parametrize("field_quat,capsule", [((1.0, 0.0, 0.0, 0.0), CAPSULE),
                                                 (YAW_30, CAPSULE),
                                                 ((1.0, 0.0, 0.0, 0.0), UPPER_SHIN)],
                         ids=["aligned", "field_turned", "upper_shin"])
def test_capsule_deepest_contact_is_native_mujoco_s(field_quat, capsule):
    """Where the capsule's axis stays above the surface (less than a radius deep), the deepest
    of jaxloco's 3 contacts is native MuJoCo's deepest contact (its convex / height-field
    collider), distance and normal, on a field turned or not, for a capsule of 3 x 3 cells
    and one of 4 x 4 (the spheres of both meet only the 2 x 2 cells around each)."""
    rng = np.random.default_rng(2)
    model = scene(rng.uniform(0, 1, (12, 16)), *capsule, field_quat=field_quat)
    poses = random_poses(model, *capsule, 200, rng)
    native, native_n = native_deepest(model, poses)
    dist, n = mjx_contacts(model, poses, closest=True)
    assert dist.shape[1] == 3
    shallow = (native < 0) & (native > -capsule[0])
    assert shallow.sum() > 90
    np.testing.assert_allclose(dist.min(1)[shallow], native[shallow], atol=2e-4)
    deepest = n[np.arange(len(poses)), dist.argmin(1)]
    assert (np.sum(deepest * native_n, axis=1)[shallow] > 0.99).mean() > 0.97
    assert ((dist.min(1) < 0) == (native < 0))[native > -capsule[0]].mean() > 0.99
    assert (n[dist < 0][:, 2] > 0).all()  # every active normal points out of the terrain


def _field(rng, cells=101):
    """A rough HFieldInfo, 0.1 m cells, heights up to 0.3 m."""
    from mujoco.mjx._src.collision_types import HFieldInfo

    return HFieldInfo(pos=jnp.zeros(3), mat=jnp.eye(3), size=np.array([5.0, 5.0, 0.3, 0.1]),
                      nrow=cells, ncol=cells,
                      data=jnp.asarray(rng.uniform(0, 1, (cells, cells)), jnp.float32))


@pytest.mark.parametrize("grid", [(2, 2), (3, 3), (4, 4), (3, 5)])
def test_each_cell_edge_is_searched_once(grid):
    h = _field(np.random.default_rng(0))
    key = lambda e: tuple(sorted(map(tuple, np.round(e, 5))))  # noqa: E731
    sx, sy = grid
    # inside the field; then by its corner, where clipped cells repeat (every edge, not once)
    for centre, once in (([0.31, 0.22, 0.1], True), ([-4.99, 4.98, 0.1], False)):
        tris = np.asarray(hc._triangles(h, jnp.array(centre), 0.145, grid))
        edges = np.stack([tris, np.roll(tris, -1, axis=1)], axis=2).reshape(-1, 2, 3)
        kept = [key(e) for e in edges[hc._unique_edges(grid)]]
        assert set(kept) == {key(e) for e in edges}
        if once:
            assert len(kept) == len(set(kept)) == 3 * sx * sy + sx + sy


def test_a_long_capsule_s_spheres_need_only_their_own_cells():
    """The upper-shin capsule (4 x 4 cells): each of its three spheres against its own 2 x 2
    cells gives the contacts it gets against all 16, wherever it is less than a radius deep."""
    import jax
    from mujoco.mjx._src.collision_types import GeomInfo

    rng = np.random.default_rng(0)
    h, count = _field(rng), 2048
    pos = np.column_stack([rng.uniform(-2, 2, (count, 2)), rng.uniform(0.1, 0.4, count)])
    mats = np.linalg.qr(rng.normal(size=(count, 3, 3)))[0]
    size = np.tile([*UPPER_SHIN, 0.0], (count, 1))

    def contacts(cells):
        def one(p, m, s):
            return hc._capsule_hfield(h, GeomInfo(pos=p, mat=m, size=s), (4, 4), cells)
        args = (jnp.asarray(a, jnp.float32) for a in (pos, mats, size))
        return [np.asarray(x) for x in jax.jit(jax.vmap(one))(*args)]

    (dist, p, n), (ref, ref_p, ref_n) = contacts((2, 2)), contacts((4, 4))
    shallow = ((dist < 0) | (ref < 0)) & (dist > -UPPER_SHIN[0]) & (ref > -UPPER_SHIN[0])
    assert shallow.sum() > 800
    np.testing.assert_allclose(dist[shallow], ref[shallow], atol=2e-5)
    # Where two faces are about as near (a corner), float rounding may pick the other one
    # (4 of these contacts): as deep, its point and normal a little off.
    moved = np.linalg.norm(p - ref_p, axis=-1)[shallow]
    assert np.mean(moved < 1e-5) > 0.99 and moved.max() < 1e-3
    assert np.mean(np.sum(n * ref_n, axis=-1)[shallow] > 1 - 1e-6) > 0.99


def test_sphere_cells_are_sized_by_the_widest_capsule():
    assert hc.sphere_cells(scene(np.zeros((12, 16)), *CAPSULE)) == (2, 2)
    assert hc.sphere_cells(scene(np.zeros((12, 16)), 0.08, 0.1)) == (3, 3)
    # 0.05 m cells along x (31 columns over 1.5 m), 0.1 m along y: (x, y), not the other way
    assert hc.sphere_cells(scene(np.zeros((12, 31)), 0.08, 0.1)) == (5, 3)
    assert hc.sphere_cells(scene(np.zeros((12, 16)), RADIUS)) == (1, 1)  # no capsule


def test_the_env_collides_capsules_with_its_model_s_cells(rough_h1):
    """RobotEnv puts the capsule collider sized for its own model in MJX's table."""
    from mujoco.mjx._src import collision_driver

    env = rough_h1
    assert env._sphere_cells == hc.sphere_cells(env.mj_model) == (2, 2)
    with env.physics_scope():
        assert collision_driver._COLLISION_FUNC[hc.CAPSULE].sphere_cells == (2, 2)
    assert collision_driver._COLLISION_FUNC[hc.CAPSULE] is hc.MJX_FUNCTIONS[hc.CAPSULE]


@pytest.fixture(scope="module")
def rough_h1():
    """h1_rough with its leg capsules, on a small terrain (nothing compiled)."""
    from jaxloco import config as cfglib
    from jaxloco.running import experiment

    small = ["env.terrain.num_levels=2", "env.terrain.num_cols=7", "env.terrain.border=2.0"]
    return experiment.build_env(cfglib.override(experiment.default_config("h1_rough"), small))


def test_a_capsule_across_a_ridge_gets_a_middle_contact():
    """A level capsule lying across a ridge under its middle touches with its middle, as the
    ends hang clear: only the third contact is active, at MJX's and native MuJoCo's depth."""
    heights = np.zeros((12, 16))
    heights[:, 8] = 1.0  # a 0.1 m ridge along y, at x = 0.15
    model = scene(heights, *CAPSULE)
    pose = np.array([[0.15, -0.2, 0.05 + 0.1 + CAPSULE[0] - 0.002, *LEVEL]])
    dist, n = mjx_contacts(model, pose, closest=True)
    assert (dist[0, :2] > 0).all() and dist[0, 2] == pytest.approx(-0.002, abs=1e-4)
    assert n[0, 2, 2] > 0.999
    assert dist[0, 2] == pytest.approx(native_deepest(model, pose)[0][0], abs=1e-4)
    assert dist[0, 2] == pytest.approx(mjx_contacts(model, pose, closest=False)[0].min(),
                                       abs=1e-4)


def test_env_choice_sizes_the_contacts_and_is_restored():
    from mujoco.mjx._src import collision_driver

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
    assert collision_driver._COLLISION_FUNC[hc.SPHERE] is hc.MJX_FUNCTIONS[hc.SPHERE]
    with pytest.raises(ValueError, match="hfield_contacts='prisms'"):
        experiment.build_env(cfglib.override(base, [*small,
                                                    "env.physics.hfield_contacts=prisms"]))
