"""Which room each cell of a grid lies in: the scene's layout as rasters (the dense layout targets of
the training pairs, ``dipp.data.pairs``, and the room-level references, ``dipp.eval.room_prior``)."""

from __future__ import annotations

import numpy as np
import shapely

from dipp.geometry.grid import GridSpec
from dipp.sim.scene import Scene


def room_raster(scene: Scene, spec: GridSpec) -> np.ndarray:
    """(rows, cols) int32: the index into ``scene.rooms`` of the room each cell centre lies in, -1 outside
    every room (a centre on a wall line, which the 0.05 m layout units make rare, counts to neither)."""
    rows, cols = spec.shape
    x = spec.origin[0] + (np.arange(cols) + 0.5) * spec.resolution
    y = spec.origin[1] + (np.arange(rows) + 0.5) * spec.resolution
    xx, yy = np.meshgrid(x, y)
    out = np.full(spec.shape, -1, dtype=np.int32)
    for i, room in enumerate(scene.rooms):
        inside = shapely.contains_xy(room.shape, xx, yy) & (out < 0)
        out[inside] = i
    return out

