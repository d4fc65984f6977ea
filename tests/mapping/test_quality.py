"""The issue-3 figures: a 360° scan at the centre of every room, mapped and compared with the
simulator's complete map, on the example flat and on generated houses."""

import math
from dataclasses import replace

import numpy as np
import pytest
from scipy import ndimage
from shapely.geometry import LineString

from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.config import MapperConfig, TaskConfig
from dipp.eval.map_quality import (
    _to_scene,
    category_precision,
    category_recall,
    drifted_poses,
    evaluate_map,
    explored_iou,
    map_scan,
    recall_objects,
    render_scan,
    scan_poses,
    scan_visibility,
    tolerant_scores,
)
from dipp.geometry.grid import rasterize_polygon, transfer
from dipp.mapping import SemanticMap
from dipp.sim.grid import scene_grids
from dipp.sim.procgen import generate_house
from dipp.sim.scene import door_gap, load_scene
from tests.conftest import EXAMPLE_SCENE

HOUSE_SEEDS = (0, 1, 2)


def scan(scene):
    grids = scene_grids(scene)
    poses = scan_poses(scene, grids, n_yaws=12)
    frames = render_scan(scene, poses)
    visible = scan_visibility(scene, frames)
    return scene, grids, frames, visible, map_scan(scene, frames)


@pytest.fixture(scope="module")
def example():
    return scan(load_scene(EXAMPLE_SCENE))


@pytest.fixture(scope="module")
def houses():
    return [scan(generate_house(seed)) for seed in HOUSE_SEEDS]


def check_figures(q, min_obstacle_iou):
    assert q.explored_iou >= 0.9, q
    assert q.obstacle_iou >= min_obstacle_iou, q
    assert q.obstacle_precision >= 0.95, q  # what is mapped as obstacle is one
    assert q.wall_recall >= 0.85, q  # and the walls, which the camera sees whole, are found
    assert q.objects_in_view >= 5 and q.category_recall >= 0.9, q
    assert q.category_cells > 0 and q.category_precision >= 0.9, q


def test_example_flat_scan_meets_the_issue_figures(example):
    scene, grids, frames, visible, smap = example
    assert len(frames.poses) >= 12 * len(scene.rooms)
    check_figures(evaluate_map(smap, grids, scene, visible), min_obstacle_iou=0.75)


def test_generated_houses_scan_meets_the_issue_figures(houses):
    for scene, grids, _, visible, smap in houses:
        # A camera at 0.88 m never sees the inside of furniture taller than it or topped near its
        # height; the pocket fill (mapper doc) makes the enclosed ones obstacle, whole footprints.
        check_figures(evaluate_map(smap, grids, scene, visible), min_obstacle_iou=0.75)


def test_pocket_fill_closes_no_doorway_and_fills_no_navigable_space(example, houses):
    for scene, grids, frames, _, smap in [example, *houses]:
        plain = map_scan(scene, frames, cfg=MapperConfig(fill_pockets=False))
        on, off = (_to_scene(m.data[CH_OBSTACLE], m, grids)[0] for m in (smap, plain))
        filled = on & ~off
        assert filled.sum() > 300, scene.name  # the rule does something on every scan
        assert not (filled & grids.navigable).any(), scene.name
        for door in scene.doors:  # the gap's middle (0.15 m off either jamb), through the wall's thickness
            gap = door_gap(scene, door)
            middle = gap.interpolate(0.15).coords[0], gap.interpolate(gap.length - 0.15).coords[0]
            band = LineString(middle).buffer(scene.wall_thickness / 2 + 0.05, cap_style="flat")
            cells = rasterize_polygon(grids.spec, np.asarray(band.exterior.coords))
            assert cells.sum() > 20 and not (on & cells).any(), (scene.name, door)
    # With odometry drift, walls and faces are mapped twice, askew: a door can narrow below the seal,
    # and phantom lines enclose some real floor (here 0.74 m²), which the fill then takes for a pocket;
    # never a navigable area as large as the pocket limit.
    scene, grids, frames, _, _ = example
    drift = drifted_poses(frames.poses, np.random.default_rng(7))
    noisy, noisy_plain = (map_scan(scene, frames, drift, cfg=c) for c in (None, MapperConfig(fill_pockets=False)))
    filled = _to_scene(noisy.obstacle & ~noisy_plain.obstacle, noisy, grids)[0]
    sizes = np.bincount(ndimage.label(filled & grids.navigable, np.ones((3, 3), bool))[0].ravel())[1:]
    limit = MapperConfig().pocket_max_area / grids.spec.resolution ** 2
    assert sizes.max(initial=0) < limit


def test_odometry_drift_degrades_the_map(example):
    scene, grids, frames, visible, smap = example
    clean = evaluate_map(smap, grids, scene, visible)
    drift = drifted_poses(frames.poses, np.random.default_rng(7))
    assert np.abs(drift - frames.poses).max() > 0.05
    noisy = evaluate_map(map_scan(scene, frames, drift), grids, scene, visible)
    assert noisy.explored_iou < clean.explored_iou and noisy.obstacle_iou < clean.obstacle_iou - 0.05
    assert noisy.category_precision < clean.category_precision


def test_drifted_poses_are_seeded_and_vanish_without_noise():
    poses = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, math.pi / 6], [1.0, 0.5, math.pi / 6], [3.0, 0.5, 0.0]])
    a = drifted_poses(poses, np.random.default_rng(1))
    assert np.array_equal(a, drifted_poses(poses, np.random.default_rng(1)))
    assert not np.array_equal(a, drifted_poses(poses, np.random.default_rng(2)))
    assert np.array_equal(a[0], poses[0])
    quiet = replace(TaskConfig(), odom_trans_std=0.0, odom_rot_std_deg=0.0)
    exact = drifted_poses(poses, np.random.default_rng(1), quiet)
    assert np.allclose(exact, poses)
    # Heading drift accumulates: over many seeds the spread of the final heading error grows with
    # the number of turns (std about 1° per action, so about sqrt(n) degrees).
    turns = np.column_stack([np.zeros(25), np.zeros(25), np.arange(25) * math.pi / 6])
    err = np.array([drifted_poses(turns, np.random.default_rng(s))[:, 2] - np.arctan2(np.sin(turns[:, 2]),
                    np.cos(turns[:, 2])) for s in range(200)])
    err = np.degrees(np.arctan2(np.sin(err), np.cos(err)))
    assert err[:, 4].std() == pytest.approx(2.0, rel=0.25) and err[:, 24].std() == pytest.approx(4.9, rel=0.25)


def test_figures_of_the_complete_map_itself_are_perfect_and_shifts_are_penalised(example):
    scene, grids, _, visible, smap = example
    truth = SemanticMap(transfer(grids.semantic_map, grids.spec, smap.spec), smap.spec)
    q = evaluate_map(truth, grids, scene, visible)
    assert q.explored_iou == pytest.approx(1.0) and q.obstacle_iou == pytest.approx(1.0)
    assert q.category_recall == 1.0 and q.category_precision == 1.0
    walls = grids.walls  # thin structures show what a tolerance forgives
    shifted = np.roll(walls, 1, axis=1)
    assert tolerant_scores(shifted, walls, 1)[0] > 0.97  # a one-cell shift is tolerated
    assert tolerant_scores(shifted, walls, 0)[0] < 0.7  # ... but not without tolerance
    assert tolerant_scores(np.roll(walls, 4, axis=1), walls, 1)[0] < 0.5  # nor a 20 cm one
    assert tolerant_scores(walls, walls, 0) == (1.0, 1.0, 1.0)
    assert tolerant_scores(walls & False, walls, 1) == (0.0, 1.0, 0.0)
    # Explored cells off the house are false positives.
    leak = truth.copy()
    leak.data[CH_EXPLORED] = 1
    assert explored_iou(leak, grids) < 0.5


def test_recall_counts_tall_map_objects_in_view_and_precision_flags_misplaced_cells(example):
    scene, grids, _, visible, smap = example
    objects = recall_objects(scene, visible)
    cats = {scene.objects[i].category for i in objects}
    assert "bed" in cats and "toilet" in cats
    assert all(scene.objects[i].size[2] > 0.3 for i in objects)
    assert not any(scene.objects[i].category in ("nightstand", "desk", "bathtub") for i in objects)  # no channel
    assert not any(scene.objects[i].category == "book" for i in objects)  # 5 cm tall
    unseen = np.zeros_like(visible)
    assert recall_objects(scene, unseen) == []
    # Erase the bed channel: the beds are missed; paint a bed far from any bed: precision drops.
    ch = 4 + 3  # CH_FIRST_CATEGORY + bed
    broken = smap.copy()
    broken.data[ch] = 0
    recall, missed = category_recall(broken, grids, scene, objects)
    assert {scene.objects[i].category for i in missed} == {"bed"} and recall < 1.0
    r, c = broken.spec.world_to_cell((4.5, 7.0))  # the living room floor
    broken.data[ch, r - 20:r + 20, c - 20:c + 20] = 1
    assert category_precision(broken, grids)[0] < category_precision(smap, grids)[0] - 0.2
