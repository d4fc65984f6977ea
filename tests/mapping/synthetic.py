"""Analytic depth images for mapper tests: a camera over a flat floor facing a wall."""

from __future__ import annotations

import numpy as np

from dipp.config import SensorConfig
from dipp.mapping.projection import camera_intrinsics, normalised_rays


def floor_and_wall(wall_distance: float | None, sensor: SensorConfig | None = None,
                   wall_category: int = -1) -> tuple[np.ndarray, np.ndarray]:
    """(depth, semantic) of a camera at camera_height over an infinite floor (z = 0), facing a
    fronto-parallel wall ``wall_distance`` m ahead (None: no wall). The wall's pixels get
    ``wall_category``, the floor -1. Depth is z-depth clipped to the sensor's range."""
    sensor = sensor or SensorConfig()
    h, w = sensor.height, sensor.width
    xn, yn = normalised_rays(h, w, camera_intrinsics(w, h, sensor.hfov_deg), np.float64)
    with np.errstate(divide="ignore"):
        t_floor = np.where(yn > 0, sensor.camera_height / yn, np.inf)
    t_wall = np.full((h, w), np.inf) if wall_distance is None else np.full((h, w), float(wall_distance))
    depth = np.minimum(t_floor, t_wall)
    semantic = np.where(t_wall < t_floor, wall_category, -1).astype(np.int16)
    depth = np.clip(depth, sensor.min_depth, sensor.max_depth).astype(np.float32)
    return depth, semantic


def floor_and_slanted_wall(distance: float, angle_deg: float, sensor: SensorConfig | None = None) -> np.ndarray:
    """Depth of a camera over the floor facing a vertical wall whose normal is turned ``angle_deg``
    from the optical axis (towards the camera's right) and which passes ``distance`` m ahead on the
    axis: 0° is fronto-parallel, near 90° is grazing."""
    sensor = sensor or SensorConfig()
    h, w = sensor.height, sensor.width
    xn, yn = normalised_rays(h, w, camera_intrinsics(w, h, sensor.hfov_deg), np.float64)
    a = np.radians(angle_deg)
    # Wall: sin(a) x + cos(a) z = distance cos(a) in the camera's horizontal plane; a ray is t (xn, ., 1).
    denom = np.sin(a) * xn + np.cos(a)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_wall = np.where(denom > 1e-9, distance * np.cos(a) / denom, np.inf)
        t_floor = np.where(yn > 0, sensor.camera_height / yn, np.inf)
    return np.clip(np.minimum(t_wall, t_floor), sensor.min_depth, sensor.max_depth).astype(np.float32)
