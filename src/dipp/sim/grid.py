"""Top-down grids of a scene: free space, the navigable grid and the complete semantic map, on
dipp.geometry's grid convention (GridSpec)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from dipp.categories import (
    CATEGORIES,
    CH_EXPLORED,
    CH_OBSTACLE,
    NUM_MAP_CHANNELS,
    category_channel,
    category_index,
)
from dipp.config import GridConfig, SensorConfig, TaskConfig
from dipp.geometry.grid import GridSpec, rasterize_polygon
from dipp.sim.scene import Scene, SceneObject


def wall_rectangles(scene: Scene) -> list[np.ndarray]:
    """Each straight wall piece as a (4, 2) rectangle, extended by half a wall at both ends so that
    corners close."""
    h = scene.wall_thickness / 2
    out = []
    for line in scene.walls():
        pts = np.asarray(line.coords)
        for a, b in zip(pts[:-1], pts[1:]):
            d = b - a
            n = np.linalg.norm(d)
            if n < 1e-9:
                continue
            u = d / n
            v = np.array([-u[1], u[0]])
            a2, b2 = a - u * h, b + u * h
            out.append(np.array([a2 - v * h, b2 - v * h, b2 + v * h, a2 + v * h]))
    return out


def blocks_agent(obj: SceneObject, agent_height: float = 1.5) -> bool:
    """Objects whose vertical extent reaches into the agent's body block its way."""
    return obj.elevation < agent_height


@dataclass(frozen=True)
class SceneGrids:
    """Ground truth top-down grids of one scene at one resolution."""

    spec: GridSpec
    floor: np.ndarray  # inside some room (walls excluded)
    walls: np.ndarray
    free: np.ndarray  # floor less walls and blocking objects: where the agent's centre could be if it were a point
    navigable: np.ndarray  # free cells at least the agent radius from any non-free cell
    semantic_map: np.ndarray  # (NUM_MAP_CHANNELS, rows, cols) uint8, the complete map in the mapper's layout
    instance_map: np.ndarray  # (rows, cols) int32, index of the object whose footprint covers the cell, or -1


def scene_grids(scene: Scene, grid: GridConfig | None = None, task: TaskConfig | None = None,
                sensor: SensorConfig | None = None, spec: GridSpec | None = None) -> SceneGrids:
    """Rasterise a scene: free space, the navigable grid for the agent radius and the complete map."""
    grid, task, sensor = grid or GridConfig(), task or TaskConfig(), sensor or SensorConfig()
    spec = spec or GridSpec.covering(scene.bounds(), grid.resolution)
    floor = np.zeros(spec.shape, dtype=bool)
    for room in scene.rooms:
        floor |= rasterize_polygon(spec, np.asarray(room.polygon))
    walls = np.zeros(spec.shape, dtype=bool)
    for rect in wall_rectangles(scene):
        walls |= rasterize_polygon(spec, rect)
    floor &= ~walls

    band_lo, band_hi = grid.obstacle_min_height, sensor.camera_height + grid.obstacle_max_height_margin
    blocked = walls.copy()
    obstacle = walls.copy()
    semantic = np.zeros((NUM_MAP_CHANNELS,) + spec.shape, dtype=np.uint8)
    instance = np.full(spec.shape, -1, dtype=np.int32)
    # Lower objects first so a cup on a table owns the cells it covers in the instance map.
    for i in sorted(range(len(scene.objects)), key=lambda k: scene.objects[k].elevation):
        obj = scene.objects[i]
        cells = rasterize_polygon(spec, obj.corners())
        if not cells.any():  # thinner than a cell: mark the cell under its centre
            rc = spec.world_to_cell(obj.center)
            if spec.contains_cell(rc):
                cells[rc[0], rc[1]] = True
        instance[cells] = i
        if blocks_agent(obj):
            blocked |= cells
        in_band = obj.elevation < band_hi and obj.top > band_lo
        if in_band:
            obstacle |= cells
            if obj.category in CATEGORIES:
                semantic[category_channel(category_index(obj.category))][cells] = 1
    free = floor & ~blocked
    # Distance (m) from each free cell centre to the nearest non-free cell edge.
    clearance = ndimage.distance_transform_edt(free) * spec.resolution - spec.resolution / 2
    navigable = free & (clearance >= task.agent_radius)
    semantic[CH_OBSTACLE] = obstacle
    semantic[CH_EXPLORED] = floor | walls
    return SceneGrids(spec, floor, walls, free, navigable, semantic, instance)
