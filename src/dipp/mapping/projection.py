"""Pure geometry of the egocentric camera: depth image -> camera-frame points -> world points.

Frames (README, Conventions):
- camera: x right, y down, z forward (optical axis), metres. Pixel (row v, column u) has its centre
  at image coordinates (u, v) and looks along ((u - cx) / fx, (v - cy) / fy, 1), with the principal
  point at the image centre, (cx, cy) = ((W - 1) / 2, (H - 1) / 2): the convention of
  dipp.sim.sensor, so ``Sensor.intrinsics`` can be passed here. Depth is z-depth (distance along the
  optical axis), as Habitat gives it.
- world: x east, y north, z up. The camera stands at (x, y, camera_height) and looks along the
  agent's yaw (CCW from +x) with no pitch or roll, so the camera's z axis is (cos yaw, sin yaw, 0),
  its x axis (sin yaw, -cos yaw, 0) and its y axis (0, 0, -1).

Every function here is pure and vectorised over any leading batch dimensions.
"""

from __future__ import annotations

import math

import numpy as np


def camera_intrinsics(width: int, height: int, hfov_deg: float) -> tuple[float, float, float, float]:
    """(fx, fy, cx, cy) in pixels of a pinhole camera with square pixels, the principal point at the
    image centre and a horizontal field of view of ``hfov_deg`` across the full image width."""
    if width <= 0 or height <= 0:
        raise ValueError(f"image size must be positive, got {width} x {height}")
    if not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"hfov_deg must be in (0, 180), got {hfov_deg}")
    fx = (width / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
    return fx, fx, (width - 1) / 2.0, (height - 1) / 2.0


def normalised_rays(height: int, width: int, intrinsics: tuple[float, float, float, float],
                    dtype=np.float32) -> tuple[np.ndarray, np.ndarray]:
    """Per-pixel (x / z, y / z) of the camera rays: two (H, W) arrays. A camera point is
    (xn * d, yn * d, d) for z-depth d."""
    fx, fy, cx, cy = intrinsics
    u = (np.arange(width, dtype=np.float64) - cx) / fx
    v = (np.arange(height, dtype=np.float64) - cy) / fy
    xn = np.broadcast_to(u[None, :], (height, width)).astype(dtype)
    yn = np.broadcast_to(v[:, None], (height, width)).astype(dtype)
    return xn, yn


def depth_to_camera_points(depth: np.ndarray, intrinsics: tuple[float, float, float, float]) -> np.ndarray:
    """Camera-frame points (..., H, W, 3) of a z-depth image (..., H, W)."""
    depth = np.asarray(depth)
    if depth.ndim < 2:
        raise ValueError(f"depth must have shape (..., H, W), got {depth.shape}")
    h, w = depth.shape[-2:]
    dtype = depth.dtype if np.issubdtype(depth.dtype, np.floating) else np.float64
    xn, yn = normalised_rays(h, w, intrinsics, dtype)
    return np.stack([xn * depth, yn * depth, depth.astype(dtype, copy=False)], axis=-1)


def camera_to_world(points: np.ndarray, poses: np.ndarray, camera_height: float) -> np.ndarray:
    """World points (..., N..., 3) of camera-frame points, for agent poses (..., 3) = (x, y, yaw).

    ``points`` has the pose's leading dimensions followed by any point dimensions, e.g. points
    (B, H, W, 3) with poses (B, 3), or points (H, W, 3) with a pose (3,).
    """
    points = np.asarray(points)
    poses = np.asarray(poses, dtype=np.float64)
    if poses.shape[-1:] != (3,):
        raise ValueError(f"poses must have shape (..., 3) = (x, y, yaw), got {poses.shape}")
    if points.shape[:poses.ndim - 1] != poses.shape[:-1]:
        raise ValueError(f"points {points.shape} do not start with the poses' batch shape {poses.shape[:-1]}")
    extra = points.ndim - 1 - (poses.ndim - 1)  # point dimensions after the batch dimensions
    shape = poses.shape[:-1] + (1,) * extra

    def col(k: int) -> np.ndarray:
        return poses[..., k].reshape(shape).astype(points.dtype)

    x0, y0, yaw = col(0), col(1), poses[..., 2].reshape(shape)
    c, s = np.cos(yaw).astype(points.dtype), np.sin(yaw).astype(points.dtype)
    px, py, pz = points[..., 0], points[..., 1], points[..., 2]
    wx = x0 + pz * c + px * s
    wy = y0 + pz * s - px * c
    wz = camera_height - py
    return np.stack([wx, wy, wz], axis=-1)


def world_to_camera(points: np.ndarray, pose, camera_height: float) -> np.ndarray:
    """Inverse of camera_to_world for one pose: world points (..., 3) -> camera-frame points."""
    points = np.asarray(points, dtype=np.float64)
    x0, y0, yaw = (float(v) for v in pose)
    c, s = math.cos(yaw), math.sin(yaw)
    dx, dy = points[..., 0] - x0, points[..., 1] - y0
    return np.stack([dx * s - dy * c, camera_height - points[..., 2], dx * c + dy * s], axis=-1)


def depth_to_world_points(depth: np.ndarray, poses: np.ndarray, intrinsics: tuple[float, float, float, float],
                          camera_height: float) -> np.ndarray:
    """World points (..., H, W, 3) of depth images (..., H, W) taken at poses (..., 3)."""
    return camera_to_world(depth_to_camera_points(depth, intrinsics), poses, camera_height)


def horizontal_range(depth: np.ndarray, xn: np.ndarray) -> np.ndarray:
    """Distance on the floor plane from the camera to each pixel's point: d * sqrt(1 + xn²).

    With no pitch every image column is a vertical plane through the camera, so this distance and
    the column's azimuth place the point in the agent's horizontal frame."""
    return depth * np.sqrt(1.0 + xn * xn)
