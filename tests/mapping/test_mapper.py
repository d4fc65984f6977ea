import math
from dataclasses import replace

import numpy as np
import pytest

from dipp.categories import (
    CH_CURRENT,
    CH_EXPLORED,
    CH_OBSTACLE,
    CH_PAST,
    MAP_CHANNELS,
    NUM_MAP_CHANNELS,
    category_channel,
    category_index,
)
from dipp.config import GridConfig, MapperConfig, SensorConfig
from dipp.mapping import MapBoundsError, SemanticMap, SemanticMapper
from tests.mapping.synthetic import floor_and_slanted_wall, floor_and_wall

SENSOR = SensorConfig()
TV = category_index("tv")


def world_xy(smap: SemanticMap, mask: np.ndarray) -> np.ndarray:
    """World (x, y) centres of a mask's cells."""
    return smap.spec.cell_to_world(np.argwhere(mask))


def test_wall_ahead_is_an_obstacle_line_with_explored_floor_before_it():
    depth, sem = floor_and_wall(3.0, SENSOR, wall_category=TV)
    mapper = SemanticMapper(SENSOR)
    smap = mapper.update(depth, sem, (0.0, 0.0, 0.0))
    assert smap.data.shape == (NUM_MAP_CHANNELS, 480, 480) and smap.data.dtype == np.uint8
    assert smap.spec.resolution == 0.05 and smap.spec.origin == (-12.0, -12.0)
    obs = world_xy(smap, smap.obstacle)
    # Every obstacle cell is the wall's: its face, x in [3.0, 3.05), |y| within the field of view, and
    # behind it the solid the face belongs to (MapperConfig.obstacle_depth: 5 cm further along the ray,
    # the next cell where the ray meets the wall steeply enough).
    face = np.isclose(obs[:, 0], 3.025)
    assert face.sum() > 80 and np.all(face | np.isclose(obs[:, 0], 3.075))
    assert np.isclose(obs[:, 0], 3.075).sum() > 40
    half = 3.0 * math.tan(math.radians(SENSOR.hfov_deg / 2))
    assert obs[face, 1].min() == pytest.approx(-half, abs=0.1) and obs[face, 1].max() == pytest.approx(half, abs=0.1)
    thin = SemanticMapper(SENSOR, cfg=MapperConfig(obstacle_depth=0.0)).update(depth, sem, (0.0, 0.0, 0.0))
    assert np.allclose(world_xy(thin, thin.obstacle)[:, 0], 3.025)  # without it: the face only
    # The tv channel is exactly the wall's face cells; no other category is marked.
    assert np.array_equal(smap.category("tv"), thin.obstacle)
    cats = smap.data[category_channel(0):]
    assert cats.sum() == smap.category("tv").sum()
    # Explored: the wedge before the wall, including the blind zone at the agent's feet, the wall (its
    # face and the solid behind it), nothing behind.
    ex = world_xy(smap, smap.explored)
    assert ex[:, 0].max() < 3.1 and ex[:, 0].min() > -0.1
    assert np.all(world_xy(smap, smap.explored & ~smap.obstacle)[:, 0] < 3.05)
    r, c = smap.spec.world_to_cell((0.5, 0.0))
    assert smap.explored[r, c]  # 0.5 m ahead: below the camera's lowest ray, explored by carving
    r, c = smap.spec.world_to_cell((2.5, 1.5))
    assert smap.explored[r, c] and not smap.obstacle[r, c]


def test_yaw_rotates_the_observation():
    depth, sem = floor_and_wall(2.0, SENSOR)
    smap = SemanticMapper(SENSOR).update(depth, sem, (1.0, -1.0, math.pi / 2))
    obs = world_xy(smap, smap.obstacle)
    assert np.all(np.isclose(obs[:, 1], 1.025) | np.isclose(obs[:, 1], 1.075))  # 2 m north of y = -1, and behind
    assert np.isclose(obs[:, 1], 1.025).sum() > 60


def test_carving_explores_the_blind_zone_and_open_floor_to_max_depth():
    depth, sem = floor_and_wall(None, SENSOR)  # open floor to the horizon
    carved = SemanticMapper(SENSOR).update(depth, sem, (0.0, 0.0, 0.0))
    plain = SemanticMapper(SENSOR, cfg=MapperConfig(carve_free_space=False)).update(depth, sem, (0.0, 0.0, 0.0))
    assert not carved.obstacle.any()
    near = carved.spec.world_to_cell((0.6, 0.0))
    assert carved.explored[near[0], near[1]] and not plain.explored[near[0], near[1]]
    assert (plain.explored & ~carved.explored).sum() == 0  # carving only adds
    # Rays below the horizon that read max_depth (no hit in range) carve out to about max_depth.
    far = world_xy(carved, carved.explored)
    assert far[:, 0].max() == pytest.approx(SENSOR.max_depth, abs=0.15)
    assert np.hypot(far[:, 0], far[:, 1]).max() < SENSOR.max_depth / math.cos(math.radians(SENSOR.hfov_deg / 2)) + 0.1
    assert far[:, 0].min() > -0.1  # nothing behind the agent


def test_category_point_threshold_gates_stray_pixels():
    depth, sem = floor_and_wall(2.0, SENSOR)
    row = 55  # just above the horizon: a wall point at about camera height, in the band
    assert np.isclose(depth[row, 80], 2.0)
    sem[row, 80] = category_index("chair")  # one stray pixel
    one = SemanticMapper(SENSOR).update(depth, sem, (0.0, 0.0, 0.0))
    three = SemanticMapper(SENSOR, GridConfig(category_min_points=3)).update(depth, sem, (0.0, 0.0, 0.0))
    assert one.category("chair").sum() == 1 and three.category("chair").sum() == 0
    sem[row - 1:row + 2, 78:83] = category_index("chair")  # a 3 x 5 blob: 2 m away it spans 2-3 cells
    three = SemanticMapper(SENSOR, GridConfig(category_min_points=3)).update(depth, sem, (0.0, 0.0, 0.0))
    assert three.category("chair").sum() >= 1


def test_updates_fuse_with_a_max_and_track_the_agent():
    mapper = SemanticMapper(SENSOR)
    d1, s1 = floor_and_wall(3.0, SENSOR)
    first = mapper.update(d1, s1, (0.0, 0.0, 0.0)).data.copy()
    d2, s2 = floor_and_wall(None, SENSOR)
    smap = mapper.update(d2, s2, (0.5, 0.0, math.pi))
    keep = [CH_OBSTACLE, CH_EXPLORED, CH_PAST]
    assert np.all(smap.data[keep] >= first[keep])  # nothing seen is forgotten
    assert smap.obstacle.sum() == (first[CH_OBSTACLE] > 0).sum()  # the open view adds no obstacle
    cur = world_xy(smap, smap.channel("current_location").astype(bool))
    assert len(cur) == 9 and np.allclose(cur.mean(axis=0), [0.525, 0.025])  # a 3 x 3 square on the agent
    # The trail joins the two poses (0.5 m apart) with a line of cells.
    past = world_xy(smap, smap.past_locations)
    assert past[:, 0].min() < 0.05 and past[:, 0].max() > 0.5
    assert np.all(np.abs(past[:, 1]) < 0.1)
    assert smap.trail == [(0.0, 0.0, 0.0), (0.5, 0.0, math.pi)]
    # A jump longer than trail_max_gap is not drawn as a line.
    smap = mapper.update(d2, s2, (3.0, 2.0, 0.0))
    between = smap.spec.world_to_cell((1.7, 1.0))
    assert not smap.past_locations[between[0], between[1]]


def test_batch_update_equals_single_updates_and_can_update_a_subset():
    rng = np.random.default_rng(3)
    frames = [floor_and_wall(d, SENSOR, wall_category=k) for d, k in ((2.0, 0), (3.5, 3), (None, -1))]
    depth = np.stack([f[0] for f in frames])
    sem = np.stack([f[1] for f in frames])
    poses = np.column_stack([rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3), rng.uniform(-3, 3, 3)])
    batch = SemanticMapper(SENSOR, batch_size=3)
    maps = batch.update_batch(depth, sem, poses)
    for b in range(3):
        single = SemanticMapper(SENSOR).update(depth[b], sem[b], poses[b])
        assert np.array_equal(maps[b].data, single.data)
        assert maps[b].spec == single.spec
    before = [m.data.copy() for m in batch.maps]
    batch.update_batch(depth[:1], sem[:1], poses[2:3] + [0.2, 0.0, 0.0], envs=[2])
    assert np.array_equal(batch.maps[0].data, before[0]) and np.array_equal(batch.maps[1].data, before[1])
    assert not np.array_equal(batch.maps[2].data, before[2])
    with pytest.raises(ValueError, match="distinct"):
        batch.update_batch(depth[:2], sem[:2], poses[:2], envs=[1, 1])


def test_zero_depth_means_no_reading():
    depth, sem = floor_and_wall(3.0, SENSOR)
    depth[:, :80] = 0.0
    smap = SemanticMapper(SENSOR).update(depth, sem, (0.0, 0.0, 0.0))
    obs = world_xy(smap, smap.obstacle)
    assert len(obs) > 0 and np.all(obs[:, 1] <= 0.05)  # only the right half (south, y < 0) was seen


@pytest.mark.parametrize("change, match", [
    (lambda d, s, p: (d[:, :-1], s, p), "differs from depth"),
    (lambda d, s, p: (np.where(d > 2.5, np.nan, d).astype(np.float32), s, p), "NaN"),
    (lambda d, s, p: (np.where(d > 2.5, np.inf, d).astype(np.float32), s, p), "NaN or infinite"),
    (lambda d, s, p: (d - 3.0, s, p), "negative"),
    (lambda d, s, p: (d, np.where(s < 0, 15, s).astype(np.int16), p), "unknown category id 15"),
    (lambda d, s, p: (d, np.where(s < 0, -2, s).astype(np.int16), p), "unknown category id -2"),
    (lambda d, s, p: (d, s.astype(np.float32), p), "integer"),
    (lambda d, s, p: (d.astype(np.int32), s, p), "float"),
    (lambda d, s, p: (d, s, (0.0, float("nan"), 0.0)), "NaN"),
    (lambda d, s, p: (d, s, (0.0, 0.0)), "poses must be"),
])
def test_bad_input_is_refused(change, match):
    depth, sem = floor_and_wall(3.0, SENSOR)
    mapper = SemanticMapper(SENSOR)
    mapper.reset((0.0, 0.0))
    d, s, p = change(depth, sem, (0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match=match):
        mapper.update(d, s, p)
    assert not mapper.map.data.any()  # a refused update leaves the map untouched


def test_pose_leaving_the_map_is_an_error_or_a_recentring():
    depth, sem = floor_and_wall(1.0, SENSOR)
    grid = GridConfig(map_size_cells=100)  # 5 m
    mapper = SemanticMapper(SENSOR, grid)
    mapper.update(depth, sem, (0.0, 0.0, 0.0))
    with pytest.raises(MapBoundsError, match=r"outside the map x \[-2.50, 2.50\)"):
        mapper.update(depth, sem, (2.6, 0.0, 0.0))
    mover = SemanticMapper(SENSOR, grid, MapperConfig(on_exit="recentre"))
    smap = mover.update(depth, sem, (0.0, 0.0, 0.0))
    wall_before = world_xy(smap, smap.obstacle)
    smap = mover.update(np.full_like(depth, SENSOR.max_depth), sem, (2.6, 0.0, math.pi / 2))
    assert smap.spec.origin == (0.1, -2.5)  # re-centred on the new pose
    wall_after = world_xy(smap, smap.obstacle)
    kept = wall_before[wall_before[:, 0] >= 0.1]
    assert len(kept) and {tuple(p) for p in np.round(kept, 3)} == {tuple(p) for p in np.round(wall_after, 3)}


def test_points_beyond_the_map_are_dropped_and_counted():
    depth, sem = floor_and_wall(4.0, SENSOR)
    smap = SemanticMapper(SENSOR, GridConfig(map_size_cells=60)).update(depth, sem, (0.0, 0.0, 0.0))
    assert smap.dropped_points > 0 and not smap.obstacle.any()
    assert smap.explored[:, -1].any()  # the floor up to the map's edge is still mapped


def test_reset_and_save_load_roundtrip(tmp_path):
    mapper = SemanticMapper(SENSOR, batch_size=2)
    mapper.reset((5.0, 5.0))
    assert mapper.maps[1].spec.origin == (-7.0, -7.0)
    depth, sem = floor_and_wall(2.0, SENSOR, wall_category=category_index("bed"))
    mapper.update(depth, sem, (5.0, 5.0, 1.0), env=1)
    smap = mapper.maps[1]
    smap.save(tmp_path / "m.npz")
    back = SemanticMap.load(tmp_path / "m.npz")
    assert np.array_equal(back.data, smap.data) and back.spec == smap.spec and back.trail == smap.trail
    assert back.as_float().dtype == np.float32 and back.as_float().max() == 1.0
    assert MAP_CHANNELS[CH_CURRENT] == "current_location"
    mapper.reset(env=1)
    with pytest.raises(ValueError, match="no map yet"):
        _ = mapper.maps
    mapper.update(depth, sem, (1.0, 2.0, 0.0), env=1)  # no start given: centred on the first pose
    assert mapper.maps[1].spec.origin == (-11.0, -10.0)


def test_config_is_checked():
    with pytest.raises(ValueError, match="on_exit"):
        MapperConfig(on_exit="wrap")
    with pytest.raises(ValueError, match="category_min_points"):
        SemanticMapper(SENSOR, replace(GridConfig(), category_min_points=0))


def test_maps_of_different_placement_agree_where_they_overlap():
    # A small map off to one side takes the bounds-checked path; a large centred one does not.
    depth, sem = floor_and_wall(4.0, SENSOR, wall_category=TV)
    pose = (0.0, 0.0, 0.4)
    big = SemanticMapper(SENSOR).update(depth, sem, pose)
    small_mapper = SemanticMapper(SENSOR, GridConfig(map_size_cells=80))
    small_mapper.reset((2.0, 1.5))
    small = small_mapper.update(depth, sem, pose)
    assert small.dropped_points > 0
    from dipp.geometry.grid import transfer

    cut = transfer(big.data, big.spec, small.spec)
    keep = [c for c in range(NUM_MAP_CHANNELS) if c not in (CH_CURRENT, CH_PAST)]
    assert cut[CH_EXPLORED].sum() > 1000
    assert np.array_equal(cut[keep], small.data[keep])


def test_bridging_closes_dotted_far_walls_but_not_doorways():
    from scipy import ndimage

    # A wall at a grazing angle: neighbouring columns hit it several cells apart, leaving dots.
    depth = floor_and_slanted_wall(2.0, 70.0, SENSOR)
    sem = np.full(depth.shape, -1, np.int16)
    pose = (0.0, 0.0, 0.0)
    plain = SemanticMapper(SENSOR, cfg=MapperConfig(obstacle_bridge=0.0)).update(depth, sem, pose)
    bridged = SemanticMapper(SENSOR).update(depth, sem, pose)
    assert np.all(bridged.data[CH_OBSTACLE] >= plain.data[CH_OBSTACLE])
    eight = np.ones((3, 3), bool)
    near = np.zeros_like(plain.obstacle)
    near[:, :bridged.spec.world_to_cell((4.0, 0.0))[1]] = True  # x < 4 m: points < 0.25 m apart
    assert ndimage.label(plain.obstacle & near, eight)[1] > 3  # dotted
    assert ndimage.label(bridged.obstacle & near, eight)[1] == 1  # one line
    assert ndimage.label(bridged.obstacle, eight)[1] > 1  # farther out the gaps are too wide to bridge
    # Every cell lies on the wall plane (camera x is world -y and camera z world x at yaw 0).
    a = math.radians(70.0)
    xy = world_xy(bridged, bridged.obstacle)
    dist = np.abs(np.sin(a) * (-xy[:, 1]) + np.cos(a) * xy[:, 0] - 2.0 * np.cos(a))
    assert dist.max() < 0.08
    # A 0.8 m doorway in a fronto-parallel wall stays open: no bridge spans more than 0.25 m.
    door, sem = floor_and_wall(4.5, SENSOR)
    fx = SENSOR.width / 2 / math.tan(math.radians(SENSOR.hfov_deg / 2))
    xn = (np.arange(SENSOR.width) - (SENSOR.width - 1) / 2) / fx
    gap_cols = np.abs(xn * 4.5) < 0.4
    door[:, gap_cols] = np.where(np.isclose(door[:, gap_cols], 4.5), SENSOR.max_depth, door[:, gap_cols])
    smap = SemanticMapper(SENSOR).update(door, sem, pose)
    ys = world_xy(smap, smap.obstacle)[:, 1]
    assert not np.any(np.abs(ys) < 0.3) and np.any(ys > 0.45) and np.any(ys < -0.45)


def test_depth_clipped_at_min_depth_gives_no_point_behind_a_near_wall():
    depth, sem = floor_and_wall(0.3, SENSOR)  # the wall is nearer than min_depth: reads 0.5 everywhere
    assert np.all(depth == np.float32(SENSOR.min_depth))
    smap = SemanticMapper(SENSOR).update(depth, sem, (0.0, 0.0, 0.0))
    assert not smap.obstacle.any()  # binned at 0.5 m the wall would sit 0.2 m behind itself
    assert not smap.explored.any()  # and nothing counts as seen
