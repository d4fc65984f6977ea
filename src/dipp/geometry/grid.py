"""Grid placements in world metres and the moves between them: pure geometry that the simulator,
the mapper, the graph, the planners and the agents share.

Convention (README, Conventions): cell (row, col) covers x in [x0 + col*res, x0 + (col+1)*res) and y in
[y0 + row*res, y0 + (row+1)*res); row grows with y (north), so plots use ``origin="lower"``.
Origins are snapped to multiples of the resolution so that any two grids of one resolution differ
by a whole number of cells.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.draw import polygon as fill_polygon


@dataclass(frozen=True)
class GridSpec:
    """Placement of a 2-D grid in the world frame."""

    origin: tuple[float, float]  # world (x, y) of the lower-left corner of cell (0, 0)
    resolution: float  # metres per cell
    shape: tuple[int, int]  # (rows, cols)

    @staticmethod
    def covering(bounds: tuple[float, float, float, float], resolution: float, margin: float = 0.5) -> GridSpec:
        xmin, ymin, xmax, ymax = bounds
        x0 = math.floor((xmin - margin) / resolution) * resolution
        y0 = math.floor((ymin - margin) / resolution) * resolution
        cols = int(math.ceil((xmax + margin - x0) / resolution))
        rows = int(math.ceil((ymax + margin - y0) / resolution))
        return GridSpec((round(x0, 9), round(y0, 9)), resolution, (rows, cols))

    @staticmethod
    def centred(center: tuple[float, float], resolution: float, size_cells: int) -> GridSpec:
        """A square grid of ``size_cells`` whose centre is the (snapped) ``center``."""
        half = size_cells * resolution / 2
        x0 = round((center[0] - half) / resolution) * resolution
        y0 = round((center[1] - half) / resolution) * resolution
        return GridSpec((round(x0, 9), round(y0, 9)), resolution, (size_cells, size_cells))

    def world_to_cell(self, xy) -> np.ndarray:
        """Integer (row, col) of world points (..., 2); may lie outside the grid."""
        xy = np.asarray(xy, dtype=float)
        # The tiny offset keeps points on a cell border (0.05 m steps in floating point) in one cell.
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution + 1e-9).astype(int)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution + 1e-9).astype(int)
        return np.stack([row, col], axis=-1)

    def cell_to_world(self, rc) -> np.ndarray:
        """World (x, y) of cell centres (..., 2) given (row, col)."""
        rc = np.asarray(rc, dtype=float)
        x = self.origin[0] + (rc[..., 1] + 0.5) * self.resolution
        y = self.origin[1] + (rc[..., 0] + 0.5) * self.resolution
        return np.stack([x, y], axis=-1)

    def contains_cell(self, rc) -> np.ndarray:
        rc = np.asarray(rc)
        return (rc[..., 0] >= 0) & (rc[..., 0] < self.shape[0]) & (rc[..., 1] >= 0) & (rc[..., 1] < self.shape[1])

    def offset_to(self, other: GridSpec) -> tuple[int, int]:
        """(drow, dcol) such that cell (r, c) of self is cell (r + drow, c + dcol) of other."""
        if not math.isclose(self.resolution, other.resolution):
            raise ValueError("grids of different resolution")
        dc = (self.origin[0] - other.origin[0]) / self.resolution
        dr = (self.origin[1] - other.origin[1]) / self.resolution
        return int(round(dr)), int(round(dc))

    def to_dict(self) -> dict:
        return {"origin": list(self.origin), "resolution": self.resolution, "shape": list(self.shape)}

    @staticmethod
    def from_dict(d: dict) -> GridSpec:
        return GridSpec(tuple(d["origin"]), float(d["resolution"]), tuple(d["shape"]))  # type: ignore[arg-type]


def transfer(values: np.ndarray, src: GridSpec, dst: GridSpec, fill=0) -> np.ndarray:
    """Copy a grid (..., rows, cols) from one placement into another of the same resolution."""
    dr, dc = src.offset_to(dst)
    out = np.full(values.shape[:-2] + dst.shape, fill, dtype=values.dtype)
    r0, c0 = max(0, dr), max(0, dc)
    r1, c1 = min(dst.shape[0], dr + src.shape[0]), min(dst.shape[1], dc + src.shape[1])
    if r1 > r0 and c1 > c0:
        out[..., r0:r1, c0:c1] = values[..., r0 - dr:r1 - dr, c0 - dc:c1 - dc]
    return out


# ------------------------------------------------------------------------------------ rasterising
def rasterize_polygon(spec: GridSpec, xy: np.ndarray) -> np.ndarray:
    """Boolean mask of the cells whose centre lies inside a polygon (N, 2) in world metres."""
    xy = np.asarray(xy, dtype=float)
    c = (xy[:, 0] - spec.origin[0]) / spec.resolution - 0.5
    r = (xy[:, 1] - spec.origin[1]) / spec.resolution - 0.5
    mask = np.zeros(spec.shape, dtype=bool)
    rr, cc = fill_polygon(r, c, shape=spec.shape)
    mask[rr, cc] = True
    return mask


def largest_component(mask: np.ndarray) -> np.ndarray:
    """The largest 8-connected component of a boolean mask."""
    labels, n = ndimage.label(mask, structure=np.ones((3, 3)))
    if n == 0:
        return mask.copy()
    sizes = np.bincount(labels.ravel())
    sizes[0] = 0
    return labels == int(np.argmax(sizes))
