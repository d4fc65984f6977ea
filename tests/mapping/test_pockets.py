"""Pockets: free regions enclosed by obstacles are filled as the inside of furniture (mapper doc)."""

import numpy as np
import pytest
from scipy import ndimage

from dipp.categories import CH_OBSTACLE
from dipp.config import MapperConfig
from dipp.eval.map_quality import _to_scene, evaluate_map, map_scan, render_scan, scan_poses, scan_visibility
from dipp.geometry.grid import rasterize_polygon
from dipp.mapping.mapper import find_pockets, seal_cells
from dipp.sim.grid import scene_grids
from dipp.sim.scene import scene_from_dict
from tests.conftest import box_room_dict

SEAL = 5  # cells: seal_cells(0.25 m, 0.05 m)


def outline(shape=(80, 80), box=(20, 40, 20, 50), gap=0):
    """A one-cell obstacle outline of rows r0..r1 x cols c0..c1, with ``gap`` cells open in its lower
    side; and a trail cell far outside it."""
    obstacle = np.zeros(shape, dtype=bool)
    r0, r1, c0, c1 = box
    obstacle[[r0, r1], c0:c1 + 1] = True
    obstacle[r0:r1 + 1, [c0, c1]] = True
    mid = (c0 + c1) // 2 - gap // 2
    obstacle[r0, mid:mid + gap] = False
    trail = np.zeros(shape, dtype=bool)
    trail[5, 5] = True
    return obstacle, trail


def inside(shape=(80, 80), box=(20, 40, 20, 50)):
    r0, r1, c0, c1 = box
    out = np.zeros(shape, dtype=bool)
    out[r0 + 1:r1, c0 + 1:c1] = True
    return out


def test_seal_cells_is_the_odd_probe_side():
    assert seal_cells(0.25, 0.05) == SEAL and seal_cells(0.2, 0.05) == 5
    assert seal_cells(0.3, 0.05) == 7 and seal_cells(0.0, 0.05) == 1


def test_an_enclosed_region_is_a_pocket_and_nothing_else_is():
    obstacle, trail = outline()
    pockets = find_pockets(obstacle, np.zeros_like(obstacle), trail, SEAL, 1200)
    assert np.array_equal(pockets, inside())
    # Without a trail the window's edge is what reaches in: the same pocket.
    assert np.array_equal(find_pockets(obstacle, np.zeros_like(obstacle), np.zeros_like(obstacle), SEAL, 1200),
                          inside())


@pytest.mark.parametrize("gap, closed", [(1, True), (4, True), (5, False), (16, False)])
def test_openings_narrower_than_the_probe_count_as_closed_doorways_do_not(gap, closed):
    # 4 cells (0.2 m): a face seen with holes, the gap between a piece and a wall. 16 cells (0.8 m): a door.
    obstacle, trail = outline(gap=gap)
    pockets = find_pockets(obstacle, np.zeros_like(obstacle), trail, SEAL, 1200)
    if closed:
        opening = np.zeros_like(obstacle)
        opening[20, 20:51] = ~obstacle[20, 20:51]
        assert np.array_equal(pockets, inside() | opening)  # the opening's cells are filled too
    else:
        assert not pockets.any()


def test_no_pocket_where_it_is_too_large_seen_as_floor_visited_or_open_to_the_window_edge():
    obstacle, trail = outline()
    free = np.zeros_like(obstacle)
    size = int(inside().sum())  # 19 x 29 cells
    assert not find_pockets(obstacle, free, trail, SEAL, size - 1).any()
    assert find_pockets(obstacle, free, trail, SEAL, size).any()
    floor = np.zeros_like(obstacle)
    floor[25:27, 25:30] = True  # 10 floor cells, 1.8% of the region
    assert not find_pockets(obstacle, floor, trail, SEAL, 1200).any()
    assert np.array_equal(find_pockets(obstacle, floor, trail, SEAL, 1200, max_floor_fraction=0.05), inside())
    floor[25:30, 25:35] = True  # 50 cells, 9%: floor
    assert not find_pockets(obstacle, floor, trail, SEAL, 1200, max_floor_fraction=0.05).any()
    visited = trail.copy()
    visited[30, 35] = True
    assert not find_pockets(obstacle, free, visited, SEAL, 1200).any()
    # The same outline cut by the window's edge: what lies beyond the window is unknown.
    cut = outline(box=(0, 20, 20, 50))[0][1:]
    assert not find_pockets(cut, np.zeros_like(cut), np.zeros_like(cut), SEAL, 1200).any()


def test_bad_input_is_refused():
    obstacle, trail = outline()
    with pytest.raises(ValueError, match="equal 2-D shapes"):
        find_pockets(obstacle, obstacle[1:], trail, SEAL, 10)
    with pytest.raises(ValueError, match="odd"):
        find_pockets(obstacle, obstacle, trail, 4, 10)
    with pytest.raises(ValueError, match="pocket_max_floor_fraction"):
        MapperConfig(pocket_max_floor_fraction=1.5)
    with pytest.raises(ValueError, match="pocket_seal_width"):
        MapperConfig(pocket_seal_width=-0.1)


@pytest.mark.parametrize("obj", [
    {"category": "couch", "center": [2.95, 2.47], "size": [2.0, 0.9, 0.85]},  # top 3 cm under the camera
    {"category": "counter", "center": [3.12, 2.62], "size": [1.6, 0.6, 0.9]},  # top 2 cm over it
])
def test_furniture_in_a_corner_is_filled_from_its_seen_faces(obj):
    """A 4 x 3 m room scanned from its centre: the camera sees the piece's front and free side (and the
    walls over and beside it), never its inside; the fill makes the whole footprint obstacle."""
    scene = scene_from_dict(box_room_dict(4.0, 3.0, [obj]))
    grids = scene_grids(scene)
    frames = render_scan(scene, scan_poses(scene, grids))
    filled, plain = map_scan(scene, frames), map_scan(scene, frames, cfg=MapperConfig(fill_pockets=False))
    on, off = (_to_scene(m.data[CH_OBSTACLE], m, grids)[0] for m in (filled, plain))
    foot = rasterize_polygon(grids.spec, scene.objects[0].corners())
    assert (off & foot).sum() < 0.6 * foot.sum() and (on & foot).sum() >= 0.95 * foot.sum()
    new = on & ~off
    assert not (new & ~ndimage.binary_dilation(foot, np.ones((3, 3), bool))).any()  # only the piece's inside
    assert not (new & grids.navigable).any()
    visible = scan_visibility(scene, frames)
    better, worse = (evaluate_map(m, grids, scene, visible).obstacle_iou for m in (filled, plain))
    assert better > worse + 0.1
