"""A loaded world: what the environment needs of a scene, whatever file it came from.

``load_world`` reads a ``dipp-scene/1`` JSON, or a triangle mesh (PLY with per-face object ids
plus a JSON of categories, or a GLB whose node names carry categories), and returns the triangle
mesh for the sensor, the ground-truth grids and the instances' categories.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dipp.config import SimConfig
from dipp.geometry.geodesic import geodesic_distance, instances_success_zone
from dipp.sim.grid import SceneGrids, scene_grids
from dipp.sim.mesh import SceneMesh, scene_mesh
from dipp.sim.scene import MAX_EXTENT_M, Scene, SceneError, load_scene


@dataclass(eq=False)
class World:
    name: str
    mesh: SceneMesh
    grids: SceneGrids
    instance_categories: tuple[str, ...]  # category (or obstacle kind) of each object index
    scene: Scene | None = None  # the source scene when the world came from dipp-scene JSON
    config: SimConfig = field(default_factory=SimConfig)

    def categories_present(self) -> set[str]:
        return set(self.instance_categories)

    def instance_ids(self, category: str) -> list[int]:
        return [i for i, c in enumerate(self.instance_categories) if c == category]

    @functools.lru_cache(maxsize=32)
    def success_zone(self, category: str) -> np.ndarray:
        """Navigable cells within the success distance (geodesic, through the floor) of the footprint
        of any instance of ``category`` (cells of the instance map, as the potentials use)."""
        return instances_success_zone(self.grids.navigable, self.grids.floor, self.grids.instance_map,
                                      self.instance_ids(category), self.grids.spec.resolution,
                                      self.config.task.success_distance)

    @functools.lru_cache(maxsize=32)
    def distance_to_goal(self, category: str) -> np.ndarray:
        """Geodesic distance (m) over the navigable grid to the success zone; inf where unreachable."""
        return geodesic_distance(self.grids.navigable, self.success_zone(category), self.grids.spec.resolution)

    def is_navigable(self, x: float, y: float) -> bool:
        r, c = self.grids.spec.world_to_cell((x, y))
        return bool(self.grids.spec.contains_cell((r, c)) and self.grids.navigable[r, c])

    def geodesic_between(self, a: tuple[float, float], b: tuple[float, float]) -> float:
        """Geodesic distance (m) between two world points over the navigable grid."""
        spec = self.grids.spec
        src = np.zeros(spec.shape, dtype=bool)
        rc = spec.world_to_cell(b)
        src[rc[0], rc[1]] = True
        d = geodesic_distance(self.grids.navigable, src, spec.resolution)
        ra, ca = spec.world_to_cell(a)
        return float(d[ra, ca])


def world_from_scene(scene: Scene, config: SimConfig | None = None) -> World:
    config = config or SimConfig()
    grids = scene_grids(scene, config.grid, config.task, config.sensor)
    return World(scene.name, scene_mesh(scene), grids, tuple(o.category for o in scene.objects), scene, config)


def load_world(path: str | Path, config: SimConfig | None = None) -> World:
    """Load a scene file of any supported kind (.json, .ply, .glb) as a World."""
    path = Path(path)
    config = config or SimConfig()
    suffix = path.suffix.lower()
    if suffix == ".json":
        return world_from_scene(load_scene(path), config)
    if suffix in (".ply", ".glb", ".gltf"):
        from dipp.sim.mesh_import import load_mesh_scene, mesh_grids

        imported = load_mesh_scene(path)
        lo, hi = (np.asarray(b, dtype=float) for b in imported.mesh.bounds())
        if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
            raise SceneError(str(path), "vertices", "not all finite")
        if (hi - lo)[:2].max() > MAX_EXTENT_M:  # the same limit as a dipp scene's (its grids stay small)
            raise SceneError(str(path), "vertices", f"the mesh spans {(hi - lo)[:2].max():.6g} m, more than the "
                             f"{MAX_EXTENT_M:g} m a house may span")
        grids = mesh_grids(imported.mesh, imported.instance_categories, config.grid, config.task, config.sensor)
        return World(path.stem, imported.mesh, grids, tuple(imported.instance_categories), None, config)
    raise SceneError(str(path), "<file>", f"unknown scene file type {suffix!r} (expected .json, .ply or .glb)")
