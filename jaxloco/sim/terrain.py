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
    """Vertex spacing, m."""
    vertical_scale: float = 0.005
    """Height quantum, m (heights are rounded to it, as in Isaac Lab)."""
    seed: int = 0
    step_width: float = 0.3
    stairs_platform: float = 3.0
    box_size: float = 0.45
    box_platform: float = 2.0
    rough_noise: tuple[float, float] = (0.02, 0.10)
    rough_step: float = 0.02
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


def _tile(kind: str, difficulty: float, cfg: TerrainConfig, rng: np.random.Generator) -> np.ndarray:
    """[n, n] vertex heights of one tile (n = tile_size / horizontal_scale), m."""
    hs = cfg.horizontal_scale
    n = int(round(cfg.tile_size / hs))
    coords = (np.arange(n) + 0.5) * hs
    x, y = np.meshgrid(coords, coords, indexing="xy")  # [row=y, col=x]
    edge = np.minimum(np.minimum(x, cfg.tile_size - x), np.minimum(y, cfg.tile_size - y))
    centre = cfg.tile_size / 2
    if kind in ("pyramid_stairs", "inverted_pyramid_stairs"):
        step = 0.05 + 0.18 * difficulty
        top = centre - cfg.stairs_platform / 2  # distance from the edge where the platform starts
        # The outermost ring is at ground level; each step_width inwards climbs one step.
        h = np.floor(np.minimum(edge, top) / cfg.step_width) * step
        return h if kind == "pyramid_stairs" else -h
    if kind == "boxes":
        amp = 0.05 + 0.15 * difficulty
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
        return rng.choice(levels, size=(n, n))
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
    hs = cfg.horizontal_scale
    n = int(round(cfg.tile_size / hs))
    b = int(round(cfg.border / hs))
    types = column_types(cfg)
    heights = np.zeros((cfg.num_cols * n + 2 * b + 1, cfg.num_levels * n + 2 * b + 1))
    origins = np.zeros((cfg.num_levels, cfg.num_cols, 3))
    for i in range(cfg.num_levels):
        for j, t in enumerate(types):
            difficulty = (i + rng.uniform()) / cfg.num_levels
            tile = _tile(TYPES[t], difficulty, cfg, rng)
            heights[b + j * n: b + (j + 1) * n, b + i * n: b + (i + 1) * n] = tile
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
