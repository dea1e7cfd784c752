"""Terrain generator: layout, parameters per difficulty, determinism, and heights that agree
with MuJoCo's own ray cast on the same height field."""

import dataclasses
import re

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


def _stairs_row(tile):
    """A pyramid stairs tile's middle row, from its edge to its centre."""
    n = tile.shape[0]
    return tile[n // 2, : n // 2]


def _stair_step(tile):
    """Mean riser height along a pyramid stairs tile's middle row, from its edge inwards."""
    return np.diff(np.unique(np.round(_stairs_row(tile), 4))).mean()


def test_stairs_step_height_grows_with_difficulty(small):
    for level in range(4):
        tile = _tile(small, level, 0)  # pyramid stairs
        step = _stair_step(tile)
        # difficulty d in [level/4, (level+1)/4): step = 0.05 + 0.18 d
        assert 0.05 + 0.18 * level / 4 - 0.006 <= step <= 0.05 + 0.18 * (level + 1) / 4 + 0.006
        assert tile[0, 0] == 0.0 and tile[40, 40] == tile.max()
    assert _tile(small, 2, 1).min() < 0 and _tile(small, 2, 1)[0, 0] == 0.0  # inverted: a pit


def test_stairs_and_box_heights_follow_their_spans():
    """terrain.stairs_step and terrain.box_height set the parameter at difficulty 0 and 1."""
    cfg = dataclasses.replace(SMALL, stairs_step=(0.10, 0.30), box_height=(0.02, 0.06))
    terrain = T.generate(cfg)
    for level in range(4):
        step = _stair_step(_tile(terrain, level, 0))
        assert 0.10 + 0.2 * level / 4 - 0.006 <= step <= 0.10 + 0.2 * (level + 1) / 4 + 0.006
        assert np.abs(_tile(terrain, level, 2)).max() <= 0.02 + 0.04 * (level + 1) / 4 + 1e-6
    assert np.abs(_tile(terrain, 3, 2)).max() > 0.02 + 0.04 * 3 / 4 * 0.9  # the bound is used


def test_upsample_by_hand():
    samples = np.array([[0.0, 1.0], [2.0, 3.0]])  # [y, x] at 0 and 0.1 m
    got = T._upsample(samples, np.array([0.0, 0.1]), np.array([0.0, 0.025, 0.1, 0.2]))
    # h(x, y) = 10 x + 20 y on this square, held at its edge beyond 0.1 m
    np.testing.assert_allclose(got, [[0.0, 0.25, 1.0, 1.0], [0.5, 0.75, 1.5, 1.5],
                                     [2.0, 2.25, 3.0, 3.0], [2.0, 2.25, 3.0, 3.0]])


def test_finer_grid_steeper_risers_same_draws(small):
    """At horizontal_scale 0.05 a riser is a 0.05 m ramp; the random numbers are the default
    grid's, so the steps keep their heights and the random-rough heights sit on every second
    vertex, interpolated between (rough_spacing 0.1)."""
    fine = T.generate(dataclasses.replace(SMALL, horizontal_scale=0.05))
    for level in range(4):
        stairs = _tile(fine, level, 0)
        rises = np.flatnonzero(np.diff(_stairs_row(stairs)) > 1e-6)
        assert np.all(np.diff(rises) == 6)  # a 0.3 m tread is 6 cells; each rise is one cell
        # the same difficulty
        assert abs(_stair_step(stairs) - _stair_step(_tile(small, level, 0))) < 1e-5
    for level in range(4):
        coarse, rough = _tile(small, level, 3), _tile(fine, level, 3)
        np.testing.assert_array_equal(rough[::2, ::2], coarse)
        np.testing.assert_allclose(rough[::2, 1:-1:2], (coarse[:, :-1] + coarse[:, 1:]) / 2,
                                   atol=1e-6)
        np.testing.assert_allclose(rough[1:-1:2, ::2], (coarse[:-1] + coarse[1:]) / 2, atol=1e-6)
        np.testing.assert_array_equal(rough[:, -1], rough[:, -2])  # held past the last draw
    # a grid coarser than rough_spacing draws one height per vertex, as before the field
    coarse_grid = T.generate(dataclasses.replace(SMALL, horizontal_scale=0.2))
    rough = _tile(coarse_grid, 0, 3)
    assert rough.shape == (40, 40) and len(np.unique(rough)) == 5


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


def test_tiles_of_boxes_rebuild_the_grid(small):
    """tile_boxes: a ray down onto the boxes finds each vertex's height in the 0.1 m square
    around it on the tiles built, 0 everywhere else; the tops tile the plane exactly once."""
    cols = [j for j in range(SMALL.num_cols) if T.TYPES[small.types[j]] in T.BOX_TYPES]
    assert len(cols) == 3
    tiles = [(3, cols[0]), (3, cols[1]), (2, cols[2]), (3, cols[2])]  # two side by side
    boxes = T.tile_boxes(small, tiles)
    spec = mujoco.MjSpec()
    for x, y, z, hx, hy, hz in boxes:
        spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, pos=[x, y, z], size=[hx, hy, hz])
    model = spec.compile()
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    hs, n, b = SMALL.horizontal_scale, 80, 20
    rng = np.random.default_rng(1)
    built = set(tiles)
    geom = np.zeros(1, np.int32)
    for _ in range(600):
        r = rng.integers(1, small.heights.shape[0] - 1)
        c = rng.integers(1, small.heights.shape[1] - 1)
        x, y = small.x0 + (c + rng.uniform(-0.45, 0.45)) * hs, small.x0 + (r + rng.uniform(
            -0.45, 0.45)) * hs
        tile = ((c - b) // n, (r - b) // n)
        want = small.heights[r, c] if (c >= b and r >= b and tile in built) else 0.0
        top = 10.0 - mujoco.mj_ray(model, d, np.array([x, y, 10.0]), np.array([0, 0, -1.0]),
                                   None, 1, -1, geom)
        assert top == pytest.approx(want, abs=1e-6), (r, c)
    # the tops cover the height field's area once: no gaps, no overlaps
    sx, sy = small.extent
    assert np.sum(4 * boxes[:, 3] * boxes[:, 4]) == pytest.approx((2 * sx + hs) * (2 * sy + hs))
    # one bottom for all, 1 m under the lowest top
    bottoms, tops = boxes[:, 2] - boxes[:, 5], boxes[:, 2] + boxes[:, 5]
    np.testing.assert_allclose(bottoms, tops.min() - 1.0, atol=1e-9)
    slope = next(j for j in range(SMALL.num_cols) if T.TYPES[small.types[j]] == "pyramid_slope")
    with pytest.raises(ValueError, match="is pyramid_slope: only pyramid_stairs"):
        T.tile_boxes(small, [(0, slope)])
    with pytest.raises(ValueError, match="outside 4 levels"):
        T.tile_boxes(small, [(4, cols[0])])


def test_box_tiles_selection(small):
    """What --scene boxes builds: every level of every box-built type's columns, whatever
    the episodes start on."""
    from jaxloco.evaluation.tiles import TileSelectionError, box_tiles

    types, tiles = box_tiles(small, [3], None)
    assert types == list(T.BOX_TYPES)
    cols = [j for j in range(SMALL.num_cols) if T.TYPES[small.types[j]] in T.BOX_TYPES]
    assert tiles == [(i, j) for i in range(SMALL.num_levels) for j in cols]
    # episodes on one type: still every box-built tile
    types, only_boxes = box_tiles(small, None, ["boxes"])
    assert types == ["boxes"] and only_boxes == tiles
    for args, message in (((None, None, None), "need a task with terrain"),
                          ((small, None, ["wave"]), "not ['wave']"),
                          ((small, [4], None), "levels [4] outside 0..3")):
        with pytest.raises(TileSelectionError, match=re.escape(message)):
            box_tiles(*args)


def test_preview_png(tmp_path, small):
    path = T.preview(small, str(tmp_path / "terrain.png"))
    assert (tmp_path / "terrain.png").stat().st_size > 10_000
    assert path.endswith(".png")


def test_scan_grid_is_17_by_11():
    off = T.scan_offsets()
    assert off.shape == (187, 2)
    np.testing.assert_allclose(off.min(0), [-0.8, -0.5], atol=1e-6)
    np.testing.assert_allclose(off.max(0), [0.8, 0.5], atol=1e-6)
