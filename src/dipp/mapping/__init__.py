"""Egocentric observation -> allocentric top-down semantic map (SemExp-style projection, paper
Sec. IV-D-a), and the map helpers agents share: frontiers, coverage and quality figures."""

from dipp.mapping.frontier import Frontier, coverage, explored_area, free_explored, frontier_clusters, frontier_mask
from dipp.mapping.mapper import MapBoundsError, SemanticMap, SemanticMapper
from dipp.mapping.projection import (
    camera_intrinsics,
    camera_to_world,
    depth_to_camera_points,
    depth_to_world_points,
    world_to_camera,
)

__all__ = [
    "Frontier", "MapBoundsError", "SemanticMap", "SemanticMapper", "camera_intrinsics", "camera_to_world",
    "coverage", "depth_to_camera_points", "depth_to_world_points", "explored_area", "free_explored",
    "frontier_clusters", "frontier_mask", "world_to_camera",
]
