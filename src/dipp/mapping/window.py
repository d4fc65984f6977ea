"""The model's window onto a larger agent map (SemExp's local map inside its global map).

Topo-Diff reads a 24 m map (``ModelConfig.map_extent_m``; 480 cells at 5 cm, the window). A house
larger than that needs a larger agent map (the episode file's ``map`` names its size), and the model
is handed a 24 m window of it; the fields it predicts live on the window's grid, which the agent maps
back onto its own map by world coordinates.

Placement: the window starts centred on the episode start (where the agent's map is centred too),
so on a map of the window's own size it is the whole map, and on a larger one it is exactly the
map the agent would have had at the window's size. It moves only when the agent's map holds
something (explored or obstacle cells) outside it and the agent has come within ``margin_m`` of
its edge: it is then recentred on the agent, in whole steps of ``STEP_CELLS`` from the start's
placement (1 m: whole cells of the training pairs' 25 cm grid and of the graph's 20 cm grids), and
kept inside the map. A house that fits the start-centred window therefore never moves it: nothing
is mapped beyond the house's walls.
"""

from __future__ import annotations

import numpy as np

from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.config import GridConfig
from dipp.geometry.grid import GridSpec

WINDOW_CELLS = GridConfig().map_size_cells  # the model's 24 m map
STEP_CELLS = 20  # the window moves in 1 m steps
MARGIN_M = 6.0  # a quarter of the window: the agent walks at most 25 steps (6.25 m) between replans


def check_map_size(size_cells: int, window_cells: int = WINDOW_CELLS) -> None:
    """An agent map the window can sit in centred on the start: at least the window, larger by whole
    steps on each side."""
    if size_cells < window_cells or (size_cells - window_cells) % (2 * STEP_CELLS):
        raise ValueError(f"an agent map of {size_cells} cells cannot hold the {window_cells}-cell model window "
                         f"centred on the start: use {window_cells} + a multiple of {2 * STEP_CELLS} cells")


class MapWindow:
    """A ``size_cells`` square window onto an agent map placed by ``map_spec`` (see the module
    docstring). ``offset`` is the window's (row, col) in the map."""

    def __init__(self, map_spec: GridSpec, size_cells: int = WINDOW_CELLS, margin_m: float = MARGIN_M):
        rows, cols = map_spec.shape
        if rows != cols:
            raise ValueError(f"MapWindow: the agent map must be square, got {map_spec.shape}")
        check_map_size(rows, size_cells)
        self.map_spec, self.size, self.margin_m = map_spec, int(size_cells), float(margin_m)
        self.home = (rows - self.size) // 2  # the start-centred placement (the map is centred on the start)
        self.offset = (self.home, self.home)
        self.moves = 0

    @property
    def spec(self) -> GridSpec:
        """The window's grid: the map's resolution, ``size`` x ``size`` cells."""
        res = self.map_spec.resolution
        x0 = round(self.map_spec.origin[0] + self.offset[1] * res, 9)
        y0 = round(self.map_spec.origin[1] + self.offset[0] * res, 9)
        return GridSpec((x0, y0), res, (self.size, self.size))

    @property
    def whole(self) -> bool:
        """Whether the window is the whole map."""
        return self.size == self.map_spec.shape[0]

    def crop(self, a: np.ndarray) -> np.ndarray:
        """The window of a map-shaped array (..., rows, cols): a view."""
        r, c = self.offset
        return a[..., r:r + self.size, c:c + self.size]

    def _mapped_outside(self, data: np.ndarray) -> bool:
        r, c = self.offset
        n = self.size
        for ch in (CH_EXPLORED, CH_OBSTACLE):
            m = data[ch]
            if m[:r].any() or m[r + n:].any() or m[r:r + n, :c].any() or m[r:r + n, c + n:].any():
                return True
        return False

    def update(self, data: np.ndarray, agent_xy) -> bool:
        """Move the window if the rule says so (see the module docstring); returns whether it moved."""
        if self.whole:
            return False
        rc = self.map_spec.world_to_cell(np.asarray(agent_xy, dtype=float))
        r, c = self.offset
        m = int(round(self.margin_m / self.map_spec.resolution))
        near_edge = min(rc[0] - r, r + self.size - 1 - rc[0], rc[1] - c, c + self.size - 1 - rc[1]) < m
        if not near_edge or not self._mapped_outside(data):
            return False
        top = self.map_spec.shape[0] - self.size  # = 2 * home, a whole number of steps (check_map_size)
        new = []
        for k in (0, 1):
            steps = round((int(rc[k]) - self.size // 2 - self.home) / STEP_CELLS)
            new.append(int(np.clip(self.home + steps * STEP_CELLS, 0, top)))
        new_offset = (new[0], new[1])
        if new_offset == self.offset:
            return False
        self.offset = new_offset
        self.moves += 1
        return True
