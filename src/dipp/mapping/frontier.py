"""Helpers both agents need on a top-down map: frontier cells and exploration coverage.

Pure functions over boolean grids (row = y, col = x). A frontier cell is an explored free cell
(explored and not an obstacle) with an unexplored neighbour; cells beyond the grid's edge count as
unexplored, so an explored free cell on the border is a frontier (the map ends, the world may not).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from dipp.geometry.grid import GridSpec, transfer

_STRUCTURES = {4: ndimage.generate_binary_structure(2, 1), 8: np.ones((3, 3), dtype=bool)}


def _as_masks(explored: np.ndarray, obstacle: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    explored, obstacle = np.asarray(explored).astype(bool), np.asarray(obstacle).astype(bool)
    if explored.ndim != 2 or explored.shape != obstacle.shape:
        raise ValueError(f"explored {explored.shape} and obstacle {obstacle.shape} must be equal 2-D shapes")
    return explored, obstacle


def free_explored(explored: np.ndarray, obstacle: np.ndarray, obstacle_dilation: int = 0) -> np.ndarray:
    """Explored cells that are not obstacles, nor within ``obstacle_dilation`` cells (Chebyshev) of one."""
    explored, obstacle = _as_masks(explored, obstacle)
    if obstacle_dilation < 0:
        raise ValueError(f"obstacle_dilation must be >= 0, got {obstacle_dilation}")
    if obstacle_dilation:
        obstacle = ndimage.binary_dilation(obstacle, structure=_STRUCTURES[8], iterations=obstacle_dilation)
    return explored & ~obstacle


def frontier_mask(explored: np.ndarray, obstacle: np.ndarray, connectivity: int = 8,
                  obstacle_dilation: int = 0) -> np.ndarray:
    """Boolean mask of frontier cells: explored free cells with an unexplored neighbour (4- or
    8-connected). ``obstacle_dilation`` first grows obstacles, so frontiers hugging walls drop out."""
    if connectivity not in _STRUCTURES:
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    explored, obstacle = _as_masks(explored, obstacle)
    free = free_explored(explored, obstacle, obstacle_dilation)
    out = np.zeros_like(free)
    if not free.any():
        return out
    # Work on the bounding box of the free cells plus one cell: the rest of a 480 x 480 map is idle.
    rows, cols = np.nonzero(free)
    r0, r1 = max(rows.min() - 1, 0), min(rows.max() + 2, free.shape[0])
    c0, c1 = max(cols.min() - 1, 0), min(cols.max() + 2, free.shape[1])
    unknown = ~explored[r0:r1, c0:c1]
    near_unknown = ndimage.binary_dilation(unknown, structure=_STRUCTURES[connectivity], border_value=1)
    out[r0:r1, c0:c1] = free[r0:r1, c0:c1] & near_unknown
    return out


@dataclass(frozen=True)
class Frontier:
    """One connected group of frontier cells."""

    cells: np.ndarray  # (N, 2) int (row, col)
    centroid: tuple[float, float]  # mean (row, col) of the cells
    size: int

    def nearest_cell(self, rc: tuple[float, float]) -> tuple[int, int]:
        """The frontier cell nearest (Euclidean, in cells) to a cell; a reachable target for a planner
        (the centroid of a curved frontier may lie off it)."""
        d = np.sum((self.cells - np.asarray(rc, dtype=float)) ** 2, axis=1)
        r, c = self.cells[int(np.argmin(d))]
        return int(r), int(c)


def frontier_clusters(mask: np.ndarray, min_size: int = 1, connectivity: int = 8) -> list[Frontier]:
    """The connected groups of a frontier mask with at least ``min_size`` cells, largest first
    (ties by centroid, so the order is deterministic)."""
    if connectivity not in _STRUCTURES:
        raise ValueError(f"connectivity must be 4 or 8, got {connectivity}")
    if min_size < 1:
        raise ValueError(f"min_size must be >= 1, got {min_size}")
    labels, n = ndimage.label(np.asarray(mask, dtype=bool), structure=_STRUCTURES[connectivity])
    if n == 0:
        return []
    rows, cols = np.nonzero(labels)
    lab = labels[rows, cols]
    order = np.argsort(lab, kind="stable")
    rows, cols, lab = rows[order], cols[order], lab[order]
    bounds = np.searchsorted(lab, np.arange(1, n + 2))
    out = []
    for k in range(n):
        a, b = bounds[k], bounds[k + 1]
        if b - a < min_size:
            continue
        cells = np.stack([rows[a:b], cols[a:b]], axis=1)
        out.append(Frontier(cells, (float(rows[a:b].mean()), float(cols[a:b].mean())), int(b - a)))
    out.sort(key=lambda f: (-f.size, f.centroid))
    return out


def coverage(explored: np.ndarray, explored_spec: GridSpec, navigable: np.ndarray, navigable_spec: GridSpec) -> float:
    """Explored navigable area over the house's navigable area, in [0, 1] (the paper's map coverage,
    compared with τ_exp). The grids may be placed differently but must share a resolution."""
    explored, navigable = np.asarray(explored).astype(bool), np.asarray(navigable).astype(bool)
    if explored.shape != tuple(explored_spec.shape) or navigable.shape != tuple(navigable_spec.shape):
        raise ValueError("grid shapes differ from their GridSpecs")
    total = int(navigable.sum())
    if total == 0:
        raise ValueError("the navigable grid is empty: coverage is undefined")
    seen = transfer(explored, explored_spec, navigable_spec, fill=False)
    return float((seen & navigable).sum()) / total


def explored_area(explored: np.ndarray, resolution: float) -> float:
    """Explored area in m², for a coverage measure that needs no ground truth."""
    return float(np.count_nonzero(explored)) * resolution * resolution
