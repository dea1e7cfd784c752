"""Terrain generator: layout, parameters per difficulty, determinism, and heights that agree
with MuJoCo's own ray cast on the same height field."""

import dataclasses

import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from jaxloco.sim import terrain as T

SMALL = T.TerrainConfig(num_levels=4, num_cols=7, proportions=(1, 1, 1, 1, 1, 1, 1),
                        border=2.0, seed=3)


@pytest.fixture(scope="module")
def small():
    return T.generate(SMALL)


def test_layout_and_determinism(small):
    n = int(SMALL.tile_size / SMALL.horizontal_scale)
    b = int(SMALL.border / SMALL.horizontal_scale)
    assert small.heights.shape == (7 * n + 2 * b + 1, 4 * n + 2 * b + 1)
    assert list(small.types) == list(range(7))
    again = T.generate(SMALL)
    np.testing.assert_array_equal(small.heights, again.heights)
    other = T.generate(dataclasses.replace(SMALL, seed=4))
    assert not np.array_equal(small.heights, other.heights)
    # flat border, heights quantised to the vertical scale
    np.testing.assert_array_equal(small.heights[:b], 0.0)
    np.testing.assert_allclose(small.heights / SMALL.vertical_scale,
                               np.round(small.heights / SMALL.vertical_scale), atol=1e-3)


def test_column_split_follows_proportions():
    types = T.column_types(T.TerrainConfig())  # 20 columns
    counts = np.bincount(types, minlength=len(T.TYPES))
    assert counts.sum() == 20
    np.testing.assert_array_equal(counts, [4, 4, 4, 3, 2, 2, 1])


def _tile(terrain, level, col):
    cfg = terrain.config
    n = int(cfg.tile_size / cfg.horizontal_scale)
    b = int(cfg.border / cfg.horizontal_scale)
    return terrain.heights[b + col * n: b + (col + 1) * n, b + level * n: b + (level + 1) * n]


def test_stairs_step_height_grows_with_difficulty(small):
    for level in range(4):
        tile = _tile(small, level, 0)  # pyramid stairs
        steps = np.unique(np.round(tile[40, :40], 4))
        step = np.diff(steps).mean()
        # difficulty d in [level/4, (level+1)/4): step = 0.05 + 0.18 d
        assert 0.05 + 0.18 * level / 4 - 0.006 <= step <= 0.05 + 0.18 * (level + 1) / 4 + 0.006
        assert tile[0, 0] == 0.0 and tile[40, 40] == tile.max()
    assert _tile(small, 2, 1).min() < 0 and _tile(small, 2, 1)[0, 0] == 0.0  # inverted: a pit


def test_slopes_and_platforms(small):
    tile = _tile(small, 3, 4)  # pyramid slope, d in [0.75, 1)
    grad = np.diff(tile[40, :25]).mean() / SMALL.horizontal_scale
    assert 0.4 * 0.75 - 0.02 <= grad <= 0.4 + 0.02
    assert np.ptp(tile[35:45, 35:45]) < 1e-6  # flat platform in the centre
    box = _tile(small, 3, 2)
    assert np.all(box[36:44, 36:44] == 0.0)
    assert np.abs(box).max() <= 0.05 + 0.15 + 1e-6
    rough = _tile(small, 0, 3)
    assert 0.02 - 1e-6 <= rough.min() and rough.max() <= 0.10 + 1e-6


def test_origins_are_tile_centres(small):
    assert small.origins.shape == (4, 7, 3)
    np.testing.assert_allclose(small.origins[2, 5, :2], [2.5 * 8.0, 5.5 * 8.0])
    h = T.height_at(jnp.asarray(small.heights), small.x0, SMALL.horizontal_scale,
                    jnp.asarray(small.origins[..., :2]))
    np.testing.assert_allclose(h, small.origins[..., 2], atol=1e-5)


def test_height_at_matches_mujoco_ray(small):
    data, size, pos = small.mujoco_hfield()
    spec = mujoco.MjSpec()
    spec.add_hfield(name="terrain", size=size, nrow=data.shape[0], ncol=data.shape[1],
                    userdata=data.ravel().tolist())
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="terrain", pos=pos)
    model = spec.compile()
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-1.0, -1.0], [4 * 8.0 + 1, 7 * 8.0 + 1], (300, 2))
    geom = np.zeros(1, np.int32)
    hits = []
    for x, y in pts:
        dist = mujoco.mj_ray(model, d, np.array([x, y, 10.0]), np.array([0, 0, -1.0]), None,
                             1, -1, geom)
        hits.append(10.0 - dist)
    ours = T.height_at(jnp.asarray(small.heights), small.x0, SMALL.horizontal_scale,
                       jnp.asarray(pts, jnp.float32))
    # MuJoCo stores the field as float32 normalised to [0, 1]: ~1e-6 of the height span
    np.testing.assert_allclose(ours, hits, atol=2e-4)


def test_preview_png(tmp_path, small):
    path = T.preview(small, str(tmp_path / "terrain.png"))
    assert (tmp_path / "terrain.png").stat().st_size > 10_000
    assert path.endswith(".png")


def test_scan_grid_is_17_by_11():
    off = T.scan_offsets()
    assert off.shape == (187, 2)
    np.testing.assert_allclose(off.min(0), [-0.8, -0.5], atol=1e-6)
    np.testing.assert_allclose(off.max(0), [0.8, 0.5], atol=1e-6)
