"""Shared test fixtures for the graph and planning tests: the example scene as an agent's map, and
ground-truth potentials computed from geodesic distances (Eq. 3 and Eq. 4 of the paper)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, NUM_MAP_CHANNELS, category_channel, category_index
from dipp.geometry.geodesic import geodesic_distance, success_zone
from dipp.geometry.grid import GridSpec, transfer
from dipp.sim.grid import SceneGrids, scene_grids
from dipp.sim.scene import scene_from_dict

EXAMPLE = Path(__file__).resolve().parents[2] / "src" / "dipp" / "assets" / "scenes" / "flat-2bed.json"
RES = 0.05
FIELD_CELLS = 64  # the model's 64 x 64 grid over the map's 24 m

# Structural nodes of flat-2bed picked by hand in free space: room centres and the hallway in front
# of each door (what the GT skeleton-and-cluster nodes of the potentials stage stand for).
FLAT_NODES = np.array([
    [2.9, 1.9],   # bed1, beside the bed
    [4.3, 2.0],   # bath, between the toilet and the tub
    [6.6, 1.9],   # bed2, beside the bed
    [1.0, 3.7],   # hall, west end
    [2.6, 3.7],   # hall, at bed1's and the living room's doors
    [4.6, 3.7],   # hall, at the bath door
    [6.6, 3.7],   # hall, at bed2's door
    [8.3, 3.7],   # hall, east end
    [2.5, 5.5],   # living, by the hall door
    [2.8, 7.0],   # living, centre
    [6.3, 5.2],   # kitchen, south
    [8.4, 6.0],   # kitchen, east
])


def load_example() -> dict:
    return json.loads(EXAMPLE.read_text())


def box_room(w: float = 4.0, h: float = 3.0, objects: list | None = None) -> dict:
    return {"format": "dipp-scene/1", "name": "box", "rooms": [
        {"id": "r", "type": "living_room", "polygon": [[0, 0], [w, 0], [w, h], [0, h]]}],
        "doors": [], "objects": objects or []}


def agent_map(scene_dict: dict, center=None, size_cells: int = 480):
    """The complete semantic map of a scene, placed on an agent's map grid centred on ``center``
    (default: the scene's centre): (map (C, H, W) uint8, map spec, SceneGrids, scene)."""
    scene = scene_from_dict(scene_dict)
    grids = scene_grids(scene)
    xmin, ymin, xmax, ymax = scene.bounds()
    center = ((xmin + xmax) / 2, (ymin + ymax) / 2) if center is None else center
    spec = GridSpec.centred(center, RES, size_cells)
    m = transfer(grids.semantic_map, grids.spec, spec, fill=0)
    return m, spec, grids, scene


def on_map(mask: np.ndarray, grids: SceneGrids, spec: GridSpec, fill=False) -> np.ndarray:
    return transfer(mask, grids.spec, spec, fill=fill)


def field_spec(spec: GridSpec, cells: int = FIELD_CELLS) -> GridSpec:
    return GridSpec(spec.origin, spec.shape[0] * spec.resolution / cells, (cells, cells))


def sample_field(u_map: np.ndarray, spec: GridSpec, fspec: GridSpec) -> np.ndarray:
    """A map-grid field sampled at the centres of a coarser grid's cells (the model's output grid)."""
    centres = fspec.cell_to_world(np.indices(fspec.shape).transpose(1, 2, 0))
    rc = np.clip(spec.world_to_cell(centres), 0, np.array(spec.shape) - 1)
    return u_map[rc[..., 0], rc[..., 1]].astype(np.float32)


def gt_topo(navigable: np.ndarray, spec: GridSpec, nodes_xy: np.ndarray, cutoff: float = 2.5):
    """U_topo (Eq. 3) from geodesic distances to ``nodes_xy`` over ``navigable`` (map grid), on the
    64 x 64 model grid: (field, field spec)."""
    src = np.zeros(spec.shape, dtype=bool)
    rc = spec.world_to_cell(nodes_xy)
    src[rc[:, 0], rc[:, 1]] = True
    d = geodesic_distance(navigable, src, spec.resolution)
    u = np.where(np.isfinite(d), np.maximum(1 - d / cutoff, 0), 0)
    fspec = field_spec(spec)
    return sample_field(u, spec, fspec), fspec


def gt_nav(grids: SceneGrids, scene, spec: GridSpec, category: str, cutoff: float = 8.0):
    """U_nav (Eq. 4) to the success zone of ``category`` on the 64 x 64 model grid."""
    goal = np.zeros(grids.spec.shape, dtype=bool)
    k = category_channel(category_index(category))
    goal |= grids.semantic_map[k].astype(bool)
    passable = grids.floor & ~grids.walls
    zone = success_zone(grids.navigable, passable, goal, grids.spec.resolution, 1.0)
    d = geodesic_distance(grids.navigable, zone, grids.spec.resolution)
    u = np.where(np.isfinite(d), np.maximum(1 - d / cutoff, 0), 0)
    fspec = field_spec(spec)
    return sample_field(transfer(u, grids.spec, spec, fill=0.0), spec, fspec), fspec


def empty_map(spec: GridSpec) -> np.ndarray:
    return np.zeros((NUM_MAP_CHANNELS,) + tuple(spec.shape), dtype=np.uint8)


def map_from_masks(obstacle: np.ndarray, explored: np.ndarray | None = None) -> np.ndarray:
    m = np.zeros((NUM_MAP_CHANNELS,) + obstacle.shape, dtype=np.uint8)
    m[CH_OBSTACLE] = obstacle
    m[CH_EXPLORED] = np.ones_like(obstacle) if explored is None else explored
    return m
