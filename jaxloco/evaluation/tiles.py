"""Which terrain tiles evaluation episodes start on (numpy only: shared by the MJX evaluation
and native MuJoCo sim-to-sim)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from jaxloco.sim.terrain import BOX_TYPES, TYPES


class TileSelectionError(ValueError):
    """Terrain levels or types that the env cannot place episodes on."""


def tile_placement(n: int, num_levels: int, num_cols: int, levels: Sequence[int] | None = None,
                   columns: Sequence[int] | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(level, column) of each of n episodes over the chosen levels and terrain columns
    (default: all): episode i takes tile i mod (levels x columns), levels varying fastest, so
    every chosen tile gets an episode before any gets a second."""
    chosen = []
    for name, pick, size in (("levels", levels, num_levels), ("columns", columns, num_cols)):
        pick = np.arange(size) if pick is None else np.asarray(pick, np.int64)
        if pick.size == 0 or pick.min() < 0 or pick.max() >= size:
            raise TileSelectionError(f"terrain {name} {pick.tolist()} outside "
                                     f"0..{size - 1}")
        chosen.append(pick)
    lv, co = chosen
    tile = np.arange(n) % (len(lv) * len(co))
    return lv[tile % len(lv)], co[tile // len(lv)]


def column_types(terrain: Any) -> np.ndarray:
    """The sub-terrain name of each column of ``terrain``."""
    return np.asarray(TYPES)[terrain.types]


def terrain_columns(terrain: Any, types: Sequence[str] | None) -> np.ndarray | None:
    """The columns of ``terrain`` holding any of ``types`` (None: all columns)."""
    if types is None:
        return None
    unknown = sorted(set(types) - set(TYPES))
    if unknown:
        raise TileSelectionError(f"unknown terrain types {unknown}; known: "
                                 f"{', '.join(TYPES)}")
    columns = np.flatnonzero(np.isin(column_types(terrain), list(types)))
    if columns.size == 0:
        raise TileSelectionError(f"this terrain has no column of {list(types)}")
    return columns


def box_tiles(terrain: Any, levels: Sequence[int] | None, types: Sequence[str] | None
              ) -> tuple[list[str], list[tuple[int, int]]]:
    """(the types to place episodes on, [(level, column)] of the tiles to build from boxes)
    for native episodes on ``levels`` (default all) and ``types`` (default every one of
    ``BOX_TYPES``). Built: every tile of every ``BOX_TYPES`` column at every level, whatever
    the episodes start on, so that an episode that leaves its tile meets the grid's own
    neighbours (the other types' tiles are flat). Refuses a flat task, a type that boxes
    cannot build and a level outside the grid."""
    if terrain is None:
        raise TileSelectionError("tiles of boxes need a task with terrain; this one is flat")
    types = list(types or BOX_TYPES)
    if set(types) - set(BOX_TYPES):
        raise TileSelectionError(f"only {', '.join(BOX_TYPES)} tiles can be built from boxes, "
                                 f"not {sorted(set(types) - set(BOX_TYPES))}")
    cfg = terrain.config
    tile_placement(1, cfg.num_levels, cfg.num_cols, levels,  # refuses bad levels and types
                   terrain_columns(terrain, types))
    built = terrain_columns(terrain, BOX_TYPES)
    return types, [(i, int(j)) for i in range(cfg.num_levels) for j in built]
