import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dipp.config import SensorConfig
from dipp.mapping.projection import (
    camera_intrinsics,
    camera_to_world,
    depth_to_camera_points,
    depth_to_world_points,
    horizontal_range,
    normalised_rays,
    world_to_camera,
)
from tests.mapping.synthetic import floor_and_wall


def test_intrinsics_follow_the_hfov_and_centre():
    fx, fy, cx, cy = camera_intrinsics(160, 120, 90.0)
    assert fx == pytest.approx(80.0) and fy == fx  # tan(45°) = 1: half the width
    assert (cx, cy) == (79.5, 59.5)
    # The outermost pixel centres sit half a pixel inside the image edge, symmetric about the axis.
    xn, yn = normalised_rays(120, 160, (fx, fy, cx, cy))
    assert xn[0, 0] == pytest.approx(-79.5 / 80) and xn[0, -1] == pytest.approx(79.5 / 80)
    assert yn[0, 0] == pytest.approx(-59.5 / 80) and np.allclose(xn[:, ::-1], -xn)
    with pytest.raises(ValueError, match="hfov"):
        camera_intrinsics(160, 120, 180.0)
    with pytest.raises(ValueError, match="size"):
        camera_intrinsics(0, 120, 79.0)


def test_intrinsics_match_the_sensor():
    pytest.importorskip("embreex")
    from dipp.sim.mesh import scene_mesh
    from dipp.sim.scene import scene_from_dict
    from dipp.sim.sensor import Sensor
    from tests.conftest import box_room_dict

    cfg = SensorConfig(width=64, height=48, hfov_deg=70.0)
    sensor = Sensor(scene_mesh(scene_from_dict(box_room_dict())), cfg)
    assert np.allclose(sensor.intrinsics, camera_intrinsics(64, 48, 70.0))


def test_floor_pixels_land_on_the_floor_and_wall_pixels_on_the_wall():
    cfg = SensorConfig()
    depth, _ = floor_and_wall(3.0, cfg)
    pose = np.array([1.0, 2.0, math.pi / 2])  # facing north
    pts = depth_to_world_points(depth, pose, camera_intrinsics(cfg.width, cfg.height, cfg.hfov_deg), cfg.camera_height)
    assert pts.shape == (cfg.height, cfg.width, 3)
    wall = np.isclose(depth, 3.0)
    floor = ~wall & (depth < cfg.max_depth)
    assert wall.any() and floor.any()
    assert np.allclose(pts[wall][:, 1], 2.0 + 3.0, atol=1e-5)  # the wall is 3 m north of the camera
    assert np.allclose(pts[floor][:, 2], 0.0, atol=1e-5)
    # Left of the image is west when facing north.
    assert pts[wall][:, 0].min() < 1.0 < pts[wall][:, 0].max()
    assert wall[:, 0].any() and np.all(pts[:, 0][wall[:, 0]][:, 0] < 1.0)
    assert np.all(pts[:, -1][wall[:, -1]][:, 0] > 1.0)


@settings(max_examples=40, deadline=None)
@given(x=st.floats(-10, 10), y=st.floats(-10, 10), yaw=st.floats(-4, 4),
       p=st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(0.1, 6)))
def test_world_to_camera_inverts_camera_to_world(x, y, yaw, p):
    cam = np.array(p)
    world = camera_to_world(cam[None], np.array([x, y, yaw]), 0.88)
    back = world_to_camera(world, (x, y, yaw), 0.88)
    assert np.allclose(back[0], cam, atol=1e-9)
    # The optical axis points along the yaw, horizontally.
    ahead = camera_to_world(np.array([[0.0, 0.0, 2.0]]), np.array([x, y, yaw]), 0.88)[0]
    assert np.allclose(ahead, [x + 2 * math.cos(yaw), y + 2 * math.sin(yaw), 0.88], atol=1e-9)


def test_batched_projection_equals_one_by_one():
    cfg = SensorConfig(width=32, height=24)
    intr = camera_intrinsics(32, 24, cfg.hfov_deg)
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 5.0, (3, 24, 32)).astype(np.float32)
    poses = np.array([[0.0, 0.0, 0.0], [1.0, -2.0, 1.0], [3.0, 4.0, -2.5]])
    batch = depth_to_world_points(depth, poses, intr, 0.88)
    for b in range(3):
        assert np.allclose(batch[b], depth_to_world_points(depth[b], poses[b], intr, 0.88), atol=1e-5)
    with pytest.raises(ValueError, match="batch shape"):
        camera_to_world(depth_to_camera_points(depth, intr), poses[:2], 0.88)


def test_horizontal_range_is_the_floor_distance():
    cfg = SensorConfig()
    intr = camera_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
    depth, _ = floor_and_wall(4.0, cfg)
    pts = depth_to_camera_points(depth, intr)
    xn, _ = normalised_rays(cfg.height, cfg.width, intr)
    assert np.allclose(horizontal_range(depth, xn), np.hypot(pts[..., 0], pts[..., 2]), rtol=1e-5)
