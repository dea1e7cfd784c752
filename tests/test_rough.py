"""h1_rough on a small terrain: height-field contact, height scan, curriculum at reset,
and domain randomisation that changes across resets and really changes the physics."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from env_helpers import light_and_placed
from envs import h1_rough
from jaxloco.sim import terrain as T

SMALL = T.TerrainConfig(num_levels=3, num_cols=7, proportions=(1,) * 7, border=2.0, seed=1)
N = 4


@pytest.fixture(scope="module")
def rough():
    cfg = dataclasses.replace(h1_rough.default_config(), terrain=SMALL)
    cfg = dataclasses.replace(cfg, curriculum=dataclasses.replace(cfg.curriculum,
                                                                  max_init_level=2))
    env = h1_rough.TASK.make(cfg)
    return env, jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step)), jax.jit(
        jax.vmap(env.reset_from))


@pytest.fixture(scope="module")
def stepped(rough):
    env, reset, step, _ = rough
    s = reset(jax.random.split(jax.random.PRNGKey(0), N))
    for _ in range(10):
        s = step(s, jnp.zeros((N, 19)))
    return s


def test_observation_has_the_height_scan(rough, stepped):
    env = rough[0]
    assert env.observation_size["state"] == (256,)  # the reference's 256-D policy input
    assert env.policy_layout[-1] == ("height_scan", 187)
    scan = np.asarray(stepped.obs["privileged_state"][:, 69:256])
    assert np.all(np.abs(scan) <= 1.0) and np.all(np.isfinite(scan))


def test_height_scan_is_base_height_above_the_terrain(rough, stepped):
    env = rough[0]
    qpos = np.asarray(stepped.pipeline_state.qpos[0])
    scan = np.asarray(stepped.obs["privileged_state"][0, 69:256])
    yaw = float(np.arctan2(2 * (qpos[3] * qpos[6] + qpos[4] * qpos[5]),
                           1 - 2 * (qpos[5] ** 2 + qpos[6] ** 2)))
    c, s = np.cos(yaw), np.sin(yaw)
    off = T.scan_offsets()
    pts = qpos[:2] + np.stack([c * off[:, 0] - s * off[:, 1], s * off[:, 0] + c * off[:, 1]], -1)
    ground = np.asarray(T.height_at(jnp.asarray(env.terrain.heights), env.terrain.x0, 0.1,
                                    jnp.asarray(pts, jnp.float32)))
    np.testing.assert_allclose(scan, np.clip(qpos[2] - ground - 0.5, -1, 1), atol=1e-4)


def test_robots_stand_on_their_tiles(rough, stepped):
    info = stepped.info["sim"]
    # spawned at their tile's origin and standing on the height field, not through it
    np.testing.assert_allclose(stepped.pipeline_state.qpos[:, :2], info.origin[:, :2], atol=0.8)
    assert np.all(np.asarray(stepped.metrics["base_height"]) > 0.7)
    assert np.all(np.asarray(info.terrain_level) <= 2)
    assert np.asarray(stepped.done).sum() == 0


def test_curriculum_moves_levels_at_reset(rough, stepped):
    env, _, _, reset_from = rough
    sim, task = stepped.info["sim"], stepped.info["task"]
    # Pretend env 0 walked 5 m (up) and env 1 stayed put under a 1 m/s command (down).
    qpos = stepped.pipeline_state.qpos
    qpos = qpos.at[0, 0].set(sim.origin[0, 0] + 5.0).at[1, :2].set(sim.origin[1, :2])
    cmd = task.command.at[1].set(jnp.array([1.0, 0.0, 0.0]))
    lv = sim.terrain_level.at[0].set(1).at[1].set(1)
    s = stepped.replace(pipeline_state=stepped.pipeline_state.replace(qpos=qpos),
                        info={**stepped.info, "sim": sim.replace(terrain_level=lv),
                              "task": task.replace(command=cmd)})
    new = reset_from(s, jax.random.split(jax.random.PRNGKey(3), N)).info["sim"]
    levels = np.asarray(new.terrain_level)
    assert levels[0] == 2 and levels[1] == 0
    np.testing.assert_array_equal(new.terrain_type, sim.terrain_type)
    np.testing.assert_allclose(new.origin[0], env.terrain.origins[2, int(sim.terrain_type[0])],
                               atol=1e-6)


def test_curriculum_judges_a_shortened_first_episode_by_its_length(rough, stepped):
    _, _, _, reset_from = rough
    sim, task = stepped.info["sim"], stepped.info["task"]
    # Both envs stood still under 1 m/s. Env 0 had the full 20 s (down a level); env 1 was
    # desynchronised to start 1 s before the limit and had 1 s, too short to judge it slow.
    qpos = stepped.pipeline_state.qpos.at[:2, :2].set(sim.origin[:2, :2] + 0.4)
    cmd = task.command.at[:2].set(jnp.array([1.0, 0.0, 0.0]))
    lv = sim.terrain_level.at[:2].set(1)
    first = sim.first_step.at[1].set(950)
    s = stepped.replace(pipeline_state=stepped.pipeline_state.replace(qpos=qpos),
                        info={**stepped.info, "task": task.replace(command=cmd),
                              "sim": sim.replace(terrain_level=lv, first_step=first,
                                                 step=first + 50)})
    levels = np.asarray(reset_from(s, jax.random.split(jax.random.PRNGKey(3), N))
                        .info["sim"].terrain_level)
    assert levels[0] == 0 and levels[1] == 1


def test_randomisation_redrawn_at_every_reset(rough, stepped):
    _, _, _, reset_from = rough
    a = stepped.info["sim"].rand
    b = reset_from(stepped, jax.random.split(jax.random.PRNGKey(9), N)).info["sim"].rand
    for name in ("friction", "added_base_mass", "kp_scale", "joint_offset", "link_mass_scale"):
        va, vb = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert not np.allclose(va, vb), name
        assert len(np.unique(np.round(va.reshape(N, -1)[:, 0], 6))) == N, name  # per env
    mass = np.asarray(a.added_base_mass)
    assert np.all((mass >= -5) & (mass <= 5))


def test_randomisation_off_means_neutral(rough):
    env = rough[0]
    cfg = dataclasses.replace(env.config, randomization_enabled=False)
    off = h1_rough.TASK.make(cfg)
    s = jax.jit(jax.vmap(off.reset))(jax.random.split(jax.random.PRNGKey(0), N))
    r = s.info["sim"].rand
    np.testing.assert_array_equal(r.added_base_mass, 0.0)
    np.testing.assert_array_equal(r.kp_scale, 1.0)
    np.testing.assert_array_equal(r.link_mass_scale, 1.0)
    np.testing.assert_array_equal(r.joint_offset, 0.0)
    np.testing.assert_array_equal(r.action_delay, 0)


def test_heavier_base_changes_the_dynamics(rough):
    env, reset, step, _ = rough
    s = reset(jnp.stack([jax.random.PRNGKey(5)] * N))  # N identical envs
    rand = s.info["sim"].rand
    rand = rand.replace(added_base_mass=jnp.array([-5.0, 5.0, 0.0, 0.0]),
                        kp_scale=rand.kp_scale.at[3].set(0.9))
    s = s.replace(info={**s.info, "sim": s.info["sim"].replace(rand=rand)})
    for _ in range(15):
        s = step(s, jnp.zeros((N, 19)))
    z = np.asarray(s.pipeline_state.qpos[:, 2])
    # +5 kg sags more than -5 kg; weaker gains change the motion too
    assert z[1] < z[0] - 1e-3, z
    assert abs(z[3] - z[2]) > 1e-4, z


def test_evaluation_covers_every_tile_and_reports_per_terrain(rough, tmp_path):
    from jaxloco.evaluation import evaluate as ev
    from jaxloco.learning import networks as nn
    from jaxloco.deployment.export import export_policy
    from jaxloco.learning.normalizer import Normalizer
    from jaxloco.deployment.numpy_policy import NumpyPolicy

    env = rough[0]
    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (256, 8, 19), 0.01),
              "log_std": jnp.zeros(19)}
    policy = NumpyPolicy.load(export_policy(tmp_path / "p.npz", params, Normalizer.create(256),
                                            env, "h1_rough"))
    cells = SMALL.num_levels * SMALL.num_cols  # 21 tiles; 2 commands x 11 episodes = 22
    report = ev.evaluate(env, policy, np.array([[0.5, 0, 0], [0, 0, 0]], np.float32), 11,
                         steps=3)
    types, levels = report["per_terrain_type"], report["per_level"]
    assert set(types) == set(T.TYPES) and [r["level"] for r in levels] == [0, 1, 2]
    assert sum(r["episodes"] for r in types.values()) == 22 > cells
    assert [r["episodes"] for r in levels] == [8, 7, 7]  # tile i mod 21, levels fastest
    for r in [*types.values(), *levels]:
        assert 0.0 <= r["success_rate"] <= 1.0 and np.isfinite(r["distance_m"])
    assert "level 2" in ev.format_table(report) and "random rough" in ev.format_table(report)


def test_tile_placement_over_chosen_levels():
    from jaxloco.evaluation.evaluate import tile_placement

    levels, cols = tile_placement(10, 3, 7)  # all levels: levels vary fastest
    assert list(levels) == [0, 1, 2, 0, 1, 2, 0, 1, 2, 0] and list(cols) == [0, 0, 0, 1, 1, 1,
                                                                             2, 2, 2, 3]
    levels, cols = tile_placement(16, 10, 7, levels=[9, 4])  # 14 tiles, then wrap around
    assert list(levels) == [9, 4] * 8
    assert list(cols) == [0, 0, 1, 1, 2, 2, 3, 3, 4, 4, 5, 5, 6, 6, 0, 0]
    levels, cols = tile_placement(5, 10, 7, levels=[9], columns=[2, 5])
    assert list(levels) == [9] * 5 and list(cols) == [2, 5, 2, 5, 2]
    with pytest.raises(ValueError, match="levels \\[10\\] outside 0..9"):
        tile_placement(4, 10, 7, levels=[10])
    with pytest.raises(ValueError, match="columns \\[7\\] outside 0..6"):
        tile_placement(4, 10, 7, columns=[7])


def test_terrain_columns_by_type():
    from jaxloco.evaluation.evaluate import terrain_columns

    terrain = T.generate(SMALL)  # one column per type, in TYPES order
    assert terrain_columns(terrain, None) is None
    assert list(terrain_columns(terrain, ["boxes", "wave"])) == [T.TYPES.index("boxes"),
                                                                T.TYPES.index("wave")]
    with pytest.raises(ValueError, match="unknown terrain types \\['stair'\\]"):
        terrain_columns(terrain, ["stair"])


@pytest.fixture(scope="module")
def rough_policy(rough, tmp_path_factory):
    from jaxloco.deployment.export import export_policy
    from jaxloco.deployment.numpy_policy import NumpyPolicy
    from jaxloco.learning import networks as nn
    from jaxloco.learning.normalizer import Normalizer

    params = {"actor": nn.mlp_init(jax.random.PRNGKey(0), (256, 8, 19), 0.01),
              "log_std": jnp.zeros(19)}
    path = tmp_path_factory.mktemp("rough_policy") / "p.npz"
    return NumpyPolicy.load(export_policy(path, params, Normalizer.create(256), rough[0],
                                          "h1_rough"))


def test_native_terrain_scan_matches_mjx(rough, stepped, rough_policy):
    """Native MuJoCo on the same height field (stock H1, every collision shape): the height
    scan read off the native scene with rays equals MJX's, on robots standing on their
    tiles."""
    import mujoco

    from jaxloco.evaluation.sim2sim import NativeRobot, native_model

    env = rough[0]
    sim = NativeRobot(rough_policy, native_model("h1", env.terrain))
    relief = [np.ptp(np.asarray(stepped.obs["privileged_state"][i, 69:256])) for i in range(N)]
    assert max(relief) > 0.02  # some robot stands on uneven ground
    for i in range(N):
        sim.data.qpos[:] = np.asarray(stepped.pipeline_state.qpos[i])
        sim.data.qvel[:] = np.asarray(stepped.pipeline_state.qvel[i])
        mujoco.mj_forward(sim.model, sim.data)
        native = sim.observation(np.asarray(stepped.info["task"].command[i]))
        mjx_scan = np.asarray(stepped.obs["privileged_state"][i, 69:256])
        np.testing.assert_allclose(native[69:256], mjx_scan, atol=1e-4)


def test_native_evaluation_on_the_terrain_grid(rough, rough_policy):
    from jaxloco.evaluation.sim2sim import evaluate_native
    from jaxloco.evaluation.tiles import TileSelectionError

    env = rough[0]
    report = evaluate_native(rough_policy, np.array([[0.5, 0, 0]], np.float32), 3,
                             episode_s=0.1, terrain=env.terrain, levels=[2],
                             terrain_types=["boxes", "wave"])
    assert [r["level"] for r in report["per_level"]] == [2]
    assert {k: r["episodes"] for k, r in report["per_terrain_type"].items()} == {"boxes": 2,
                                                                                 "wave": 1}
    assert report["overall"]["episode_length_s"] == pytest.approx(0.1)  # none fell in 0.1 s
    with pytest.raises(TileSelectionError, match="need a task with terrain"):
        evaluate_native(rough_policy, np.zeros((1, 3), np.float32), 1, levels=[1])


def test_non_finite_state_keeps_the_height_scan_finite(rough, stepped):
    """A blown-up env on terrain: terminated, and its observation (height scan included),
    reward and metrics finite, so that nothing non-finite reaches the learner."""
    _, _, step, _ = rough
    qvel = stepped.pipeline_state.qvel.at[0, 7].set(jnp.nan)
    s = step(stepped.replace(pipeline_state=stepped.pipeline_state.replace(qvel=qvel)),
             jnp.zeros((N, 19)))
    assert np.asarray(s.info["termination"])[0] == 1.0
    for key in ("state", "privileged_state"):
        assert np.all(np.isfinite(s.obs[key])), key
    assert np.all(np.isfinite(s.reward))
    for name, value in s.metrics.items():
        assert np.all(np.isfinite(value)), name


def test_light_autoreset_on_terrain_observes_like_a_placed_reset(rough, stepped):
    """On the height field the light auto-reset's observations equal the placed reset's, but
    for a foot contact that MJX's closest points find on a slope or a step edge where the
    ground straight under the foot's spheres is lower: rare, and never the other way."""
    env = rough[0]
    states = jax.tree.map(lambda x: jnp.repeat(x, 32, axis=0), stepped)  # 128 resets
    keys = jax.random.split(jax.random.PRNGKey(5), 128)
    light, placed = light_and_placed(env, states, keys)
    np.testing.assert_allclose(light.obs["state"], placed.obs["state"], atol=1e-4)
    start = env.observation_size["state"][0]
    feet = slice(start, start + env.robot.num_feet)
    lc = np.asarray(light.obs["privileged_state"])[:, feet]
    pc = np.asarray(placed.obs["privileged_state"])[:, feet]
    assert np.all(lc <= pc) and pc.sum() >= 10  # never an extra contact; some real ones
    assert (pc - lc).sum() <= 0.1 * pc.sum()  # misses few
    rest = np.ones(light.obs["privileged_state"].shape[1], bool)
    rest[feet] = False
    np.testing.assert_allclose(np.asarray(light.obs["privileged_state"])[:, rest],
                               np.asarray(placed.obs["privileged_state"])[:, rest], atol=1e-4)
