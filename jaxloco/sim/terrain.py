"""Procedural terrain: one height field made of a grid of square tiles.

Tile row i (along world x) is difficulty level i, tile column j (along y) a terrain type,
with Isaac Lab's ROUGH_TERRAINS_CFG sub-terrains (REFERENCE.md section 2) plus a wave
terrain. Heights live on a vertex grid with spacing ``horizontal_scale``; world (0, 0) is
the corner of tile (0, 0), and a flat border surrounds the tiles.

``height_at`` evaluates the surface exactly as MuJoCo triangulates a height field (each cell
split along its (r, c)-(r+1, c+1) diagonal), so the height scan and the ground height agree
with what the feet collide with and with ``mj_ray``. The module imports numpy only (JAX
inside ``height_at``), so that native MuJoCo sim-to-sim can build the same terrain.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

TYPES = ("pyramid_stairs", "inverted_pyramid_stairs", "boxes", "random_rough",
         "pyramid_slope", "inverted_pyramid_slope", "wave")


@dataclasses.dataclass(frozen=True)
class TerrainConfig:
    """Layout and sub-terrain parameters (defaults: Isaac Lab's rough terrain + waves)."""

    tile_size: float = 8.0
    """Edge of a square tile, m."""
    num_levels: int = 10
    """Tile rows = difficulty levels; row i has difficulty in [i / n, (i + 1) / n)."""
    num_cols: int = 20
    """Tile columns, split between the types by ``proportions``."""
    proportions: tuple[float, ...] = (0.2, 0.2, 0.2, 0.15, 0.1, 0.1, 0.05)
    """Share of columns of each type, in the order of TYPES."""
    border: float = 20.0
    """Flat border around the tiles, m."""
    horizontal_scale: float = 0.1
    """Vertex spacing, m. A finer grid makes the stairs' risers steeper (each is one cell's
    ramp); with ``rough_spacing`` it draws the same random numbers, so the tiles' difficulties,
    boxes and random-rough heights stay those of the default grid."""
    vertical_scale: float = 0.005
    """Height quantum, m (heights are rounded to it, as in Isaac Lab)."""
    seed: int = 0
    stairs_step: tuple[float, float] = (0.05, 0.23)
    """Stair riser height at difficulty 0 and at difficulty 1, m (linear between; Isaac Lab's
    step_height_range). On this height field a riser is a ramp one cell wide (0.1 m at the
    default ``horizontal_scale``), not the vertical face of Isaac Lab's mesh."""
    step_width: float = 0.3
    stairs_platform: float = 3.0
    box_size: float = 0.45
    box_platform: float = 2.0
    box_height: tuple[float, float] = (0.05, 0.20)
    """Bound h of the boxes' height offsets U(-h, h) at difficulty 0 and at difficulty 1, m."""
    rough_noise: tuple[float, float] = (0.02, 0.10)
    rough_step: float = 0.02
    rough_spacing: float = 0.1
    """Spacing of the random-rough tiles' random heights, m (Isaac Lab's downsampled_scale,
    its horizontal scale by default; never finer than ``horizontal_scale``, which a coarser grid
    uses instead). On a finer grid the heights sit on every (rough_spacing / horizontal_scale)-th
    vertex from the tile's first, and the vertices between are interpolated linearly."""
    slope_platform: float = 2.0
    wave_length: float = 2.0
    """Wavelength of the wave terrain, m; its amplitude is 0.2 * difficulty."""


def column_types(cfg: TerrainConfig) -> np.ndarray:
    """[num_cols] type index of each tile column (largest-remainder split of proportions)."""
    if len(cfg.proportions) != len(TYPES):
        raise ValueError(f"terrain.proportions needs {len(TYPES)} shares ({', '.join(TYPES)})")
    p = np.asarray(cfg.proportions, float)
    if p.min() < 0 or p.sum() <= 0:
        raise ValueError(f"terrain.proportions must be non-negative with a positive sum: {p}")
    quota = p / p.sum() * cfg.num_cols
    counts = np.floor(quota).astype(int)
    for k in np.argsort(-(quota - counts))[: cfg.num_cols - counts.sum()]:
        counts[k] += 1
    return np.repeat(np.arange(len(TYPES)), counts)


def _cells(cfg: TerrainConfig) -> tuple[int, int]:
    """(vertices along a tile's edge, vertices of border on each side of the tiles)."""
    hs = cfg.horizontal_scale
    return int(round(cfg.tile_size / hs)), int(round(cfg.border / hs))


def _tile_window(cfg: TerrainConfig, level: int, column: int) -> tuple[slice, slice]:
    """(rows, columns) of the height grid that hold tile (level, column)."""
    n, b = _cells(cfg)
    return slice(b + column * n, b + (column + 1) * n), slice(b + level * n, b + (level + 1) * n)


def _between(span: tuple[float, float], difficulty: float) -> float:
    """The parameter at ``difficulty`` of a (difficulty 0, difficulty 1) span."""
    return span[0] + (span[1] - span[0]) * difficulty


def _upsample(samples: np.ndarray, at: np.ndarray, coords: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of ``samples`` [rows=y, cols=x], taken at ``at`` x ``at`` (m),
    at the points ``coords`` x ``coords`` (held at the edge samples beyond them):
    [len(coords), len(coords)], [row=y, col=x]."""
    along_x = np.stack([np.interp(coords, at, row) for row in samples])
    return np.stack([np.interp(coords, at, col) for col in along_x.T], axis=1)


def _tile(kind: str, difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> np.ndarray:
    """[n, n] vertex heights of one tile (n = tile_size / horizontal_scale), m."""
    hs = cfg.horizontal_scale
    n = _cells(cfg)[0]
    coords = (np.arange(n) + 0.5) * hs
    x, y = np.meshgrid(coords, coords, indexing="xy")  # [row=y, col=x]
    edge = np.minimum(np.minimum(x, cfg.tile_size - x), np.minimum(y, cfg.tile_size - y))
    centre = cfg.tile_size / 2
    if kind in ("pyramid_stairs", "inverted_pyramid_stairs"):
        step = _between(cfg.stairs_step, difficulty)
        top = centre - cfg.stairs_platform / 2  # distance from the edge where the platform starts
        # The outermost ring is at ground level; each step_width inwards climbs one step.
        h = np.floor(np.minimum(edge, top) / cfg.step_width) * step
        return h if kind == "pyramid_stairs" else -h
    if kind == "boxes":
        amp = _between(cfg.box_height, difficulty)
        cells = int(math.ceil(cfg.tile_size / cfg.box_size))
        grid = rng.uniform(-amp, amp, (cells, cells))
        idx_y = np.minimum((y / cfg.box_size).astype(int), cells - 1)
        idx_x = np.minimum((x / cfg.box_size).astype(int), cells - 1)
        h = grid[idx_y, idx_x]
        flat = np.maximum(np.abs(x - centre), np.abs(y - centre)) < cfg.box_platform / 2
        return np.where(flat, 0.0, h)
    if kind == "random_rough":
        lo, hi = cfg.rough_noise
        levels = np.arange(lo, hi + 1e-9, cfg.rough_step)
        spacing = max(cfg.rough_spacing, hs)
        if math.isclose(spacing, hs):
            return rng.choice(levels, size=(n, n))
        # as many draws as the grid of this spacing has vertices, on the first one's vertex
        samples = int(round(cfg.tile_size / spacing))
        return _upsample(rng.choice(levels, size=(samples, samples)),
                         coords[0] + np.arange(samples) * spacing, coords)
    if kind in ("pyramid_slope", "inverted_pyramid_slope"):
        slope = 0.4 * difficulty
        top = centre - cfg.slope_platform / 2
        h = slope * np.minimum(edge, top)
        return h if kind == "pyramid_slope" else -h
    if kind == "wave":
        amp = 0.2 * difficulty
        k = 2 * math.pi / cfg.wave_length
        return amp * 0.5 * (np.sin(k * x) + np.cos(k * y))
    raise ValueError(f"unknown terrain type {kind!r}")


@dataclasses.dataclass(frozen=True)
class Terrain:
    """A generated terrain: heights, tile origins and the layout needed to look heights up."""

    heights: np.ndarray      # [rows(y), cols(x)] vertex heights, m
    origins: np.ndarray      # [num_levels, num_cols, 3] spawn point at each tile's centre
    types: np.ndarray        # [num_cols] type index per tile column
    config: TerrainConfig

    @property
    def x0(self) -> float:
        """World x (and y) of vertex (0, 0)."""
        return -self.config.border

    @property
    def extent(self) -> tuple[float, float]:
        """Half-sizes (x, y) of the height field, m."""
        rows, cols = self.heights.shape
        hs = self.config.horizontal_scale
        return (cols - 1) * hs / 2, (rows - 1) * hs / 2

    def mujoco_hfield(self) -> tuple[np.ndarray, list[float], list[float]]:
        """(normalised data [rows, cols] in [0, 1], hfield size, geom pos) for MjSpec."""
        lo, hi = float(self.heights.min()), float(self.heights.max())
        span = max(hi - lo, 1e-3)
        sx, sy = self.extent
        return ((self.heights - lo) / span, [sx, sy, span, 1.0],
                [self.x0 + sx, self.x0 + sy, lo])


def generate(cfg: TerrainConfig) -> Terrain:
    """Deterministic for a seed: the same config always gives the same heights."""
    rng = np.random.default_rng(cfg.seed)
    n, b = _cells(cfg)
    types = column_types(cfg)
    heights = np.zeros((cfg.num_cols * n + 2 * b + 1, cfg.num_levels * n + 2 * b + 1))
    origins = np.zeros((cfg.num_levels, cfg.num_cols, 3))
    for i in range(cfg.num_levels):
        for j, t in enumerate(types):
            difficulty = (i + rng.uniform()) / cfg.num_levels
            tile = _tile(TYPES[t], difficulty, cfg, rng)
            heights[_tile_window(cfg, i, j)] = tile
            origins[i, j] = [(i + 0.5) * cfg.tile_size, (j + 0.5) * cfg.tile_size,
                             tile[n // 2, n // 2]]
    heights = np.round(heights / cfg.vertical_scale) * cfg.vertical_scale
    origins[..., 2] = np.round(origins[..., 2] / cfg.vertical_scale) * cfg.vertical_scale
    return Terrain(heights=heights.astype(np.float32), origins=origins.astype(np.float32),
                   types=types, config=cfg)


def of_config(config) -> Terrain | None:
    """The terrain of an env config (one with ``terrain`` and ``terrain_enabled``), or None
    for a flat one."""
    return generate(config.terrain) if config.terrain_enabled else None


def height_at(heights, x0: float, spacing: float, xy):
    """Surface height under [..., 2] world points (JAX arrays), MuJoCo's triangulation;
    clamped at the edges."""
    import jax.numpy as jnp

    rows, cols = heights.shape
    c = jnp.clip((xy[..., 0] - x0) / spacing, 0.0, cols - 1 - 1e-4)
    r = jnp.clip((xy[..., 1] - x0) / spacing, 0.0, rows - 1 - 1e-4)
    c0, r0 = jnp.floor(c).astype(jnp.int32), jnp.floor(r).astype(jnp.int32)
    u, v = c - c0, r - r0
    h00, h01 = heights[r0, c0], heights[r0, c0 + 1]
    h10, h11 = heights[r0 + 1, c0], heights[r0 + 1, c0 + 1]
    upper = h00 + v * (h10 - h00) + u * (h11 - h10)  # triangle (0,0), (1,1), (0,1)
    lower = h00 + u * (h01 - h00) + v * (h11 - h01)  # triangle (0,0), (1,1), (1,0)
    return jnp.where(v > u, upper, lower)


BOX_TYPES = ("pyramid_stairs", "inverted_pyramid_stairs", "boxes")
"""The sub-terrains whose tiles ``tile_boxes`` can build from boxes: piecewise-flat ones."""


def _rectangles(cells: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Cover a [R, C] array with rectangles of equal values, greedily (each grows along the
    columns, then down the rows while the whole run matches): [(r0, c0, r1, c1)], ends
    exclusive."""
    rows, cols = cells.shape
    done = np.zeros(cells.shape, bool)
    out = []
    for r in range(rows):
        for c in range(cols):
            if done[r, c]:
                continue
            v = cells[r, c]
            c1 = c + 1
            while c1 < cols and not done[r, c1] and cells[r, c1] == v:
                c1 += 1
            r1 = r + 1
            while r1 < rows and not done[r1, c:c1].any() and np.all(cells[r1, c:c1] == v):
                r1 += 1
            done[r:r1, c:c1] = True
            out.append((r, c, r1, c1))
    return out


def tile_boxes(terrain: Terrain, tiles) -> np.ndarray:
    """[B, 6] boxes (centre xyz, half sizes xyz) that build ``tiles`` ([(level, column)], of
    ``BOX_TYPES`` only) of ``terrain`` exactly, and flat ground at 0 around them (in place of
    every other tile and the border), with no height field.

    Each vertex of the height grid becomes the top of the square cell around it, so a riser
    stands where the height field's one-cell ramp has its middle: the same treads, with vertical
    risers instead of MuJoCo's sloped triangles. Runs of equal height merge into one box; every
    box reaches down to 1 m below the lowest top."""
    cfg = terrain.config
    hs, (n, b) = cfg.horizontal_scale, _cells(cfg)
    tiles = sorted({(int(i), int(j)) for i, j in tiles})
    for i, j in tiles:
        if not (0 <= i < cfg.num_levels and 0 <= j < cfg.num_cols):
            raise ValueError(f"tile ({i}, {j}) is outside {cfg.num_levels} levels x "
                             f"{cfg.num_cols} columns")
        if TYPES[terrain.types[j]] not in BOX_TYPES:
            raise ValueError(f"column {j} is {TYPES[terrain.types[j]]}: only "
                             f"{', '.join(BOX_TYPES)} tiles can be built from boxes")
    bottom = min([0.0] + [float(terrain.heights[_tile_window(cfg, i, j)].min())
                          for i, j in tiles]) - 1.0
    boxes = []

    def add(x0, y0, x1, y1, top):  # world extents of the top face
        boxes.append([(x0 + x1) / 2, (y0 + y1) / 2, (top + bottom) / 2,
                      (x1 - x0) / 2, (y1 - y0) / 2, (top - bottom) / 2])

    # the tiles: vertex (r, c) of the grid sits at world (x0 + c hs, x0 + r hs)
    for i, j in tiles:
        rows, cols = _tile_window(cfg, i, j)
        r0, c0 = rows.start, cols.start
        cells = terrain.heights[rows, cols]
        for ra, ca, rb, cb in _rectangles(cells):
            add(terrain.x0 + (c0 + ca - 0.5) * hs, terrain.x0 + (r0 + ra - 0.5) * hs,
                terrain.x0 + (c0 + cb - 0.5) * hs, terrain.x0 + (r0 + rb - 0.5) * hs,
                float(cells[ra, ca]))
    # flat ground elsewhere: per strip of tile columns along x, the gaps between the tiles
    # built; beyond the columns (and below them), a strip over the whole length
    sx, sy = terrain.extent
    lo_x, hi_x = terrain.x0 - 0.5 * hs, terrain.x0 + 2 * sx + 0.5 * hs
    lo_y, hi_y = terrain.x0 - 0.5 * hs, terrain.x0 + 2 * sy + 0.5 * hs
    edge = lambda k: terrain.x0 + (b + k * n - 0.5) * hs  # noqa: E731  (tile k's low side)
    add(lo_x, lo_y, hi_x, edge(0), 0.0)
    add(lo_x, edge(cfg.num_cols), hi_x, hi_y, 0.0)
    for j in range(cfg.num_cols):
        x = lo_x
        for i in sorted(i for i, jj in tiles if jj == j):
            if edge(i) > x:
                add(x, edge(j), edge(i), edge(j + 1), 0.0)
            x = edge(i + 1)
        add(x, edge(j), hi_x, edge(j + 1), 0.0)
    return np.asarray(boxes, np.float64)


def scan_offsets(size: tuple[float, float] = (1.6, 1.0), resolution: float = 0.1) -> np.ndarray:
    """[P, 2] base-frame (x, y) offsets of the height-scan grid (17 x 11 for the defaults)."""
    nx = int(round(size[0] / resolution)) + 1
    ny = int(round(size[1] / resolution)) + 1
    xs = np.linspace(-size[0] / 2, size[0] / 2, nx)
    ys = np.linspace(-size[1] / 2, size[1] / 2, ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], -1).astype(np.float32)


def preview(terrain: Terrain, path: str) -> str:
    """Write a PNG of the height map with tile levels and types labelled."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cfg = terrain.config
    sx, sy = terrain.extent
    fig, ax = plt.subplots(figsize=(8, 2 + 0.5 * cfg.num_cols))
    im = ax.imshow(terrain.heights, origin="lower", cmap="terrain",
                   extent=[terrain.x0, terrain.x0 + 2 * sx, terrain.x0, terrain.x0 + 2 * sy])
    ax.set_xlim(-1, cfg.num_levels * cfg.tile_size + 1)
    ax.set_ylim(-1, cfg.num_cols * cfg.tile_size + 1)
    ax.set_xlabel("x (m): difficulty level 0 .. %d" % (cfg.num_levels - 1))
    ax.set_ylabel("y (m): terrain type")
    ticks = (np.arange(cfg.num_cols) + 0.5) * cfg.tile_size
    ax.set_yticks(ticks, [TYPES[t].replace("_", " ") for t in terrain.types], fontsize=7)
    ax.set_xticks((np.arange(cfg.num_levels) + 0.5) * cfg.tile_size,
                  [str(i) for i in range(cfg.num_levels)])
    fig.colorbar(im, ax=ax, label="height (m)")
    ax.set_title(f"{cfg.num_levels} levels x {cfg.num_cols} columns, {cfg.tile_size:g} m tiles",
                 fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")
    plt.close(fig)
    return path
