import numpy as np
import pytest

from dipp.geometry.grid import GridSpec
from dipp.mapping.frontier import coverage, explored_area, free_explored, frontier_clusters, frontier_mask


def room_grids():
    """A 20 x 30 grid: explored rows 5..14 x cols 5..19, walls on three sides, open to the east."""
    explored = np.zeros((20, 30), bool)
    explored[5:15, 5:20] = True
    obstacle = np.zeros_like(explored)
    obstacle[5, 5:20] = obstacle[14, 5:20] = True  # south and north walls
    obstacle[5:15, 5] = True  # west wall
    return explored, obstacle


def test_frontier_is_the_open_edge_of_the_explored_free_space():
    explored, obstacle = room_grids()
    f = frontier_mask(explored, obstacle)
    rows, cols = np.nonzero(f)
    assert set(cols) == {19} and set(rows) == set(range(6, 14))  # the open east edge, less the wall ends
    assert not (f & obstacle).any() and not (f & ~explored).any()
    four = frontier_mask(explored, obstacle, connectivity=4)
    assert np.array_equal(four, f)  # a straight edge: the same cells either way
    # Growing obstacles by one cell drops the frontier cells next to the walls.
    grown = frontier_mask(explored, obstacle, obstacle_dilation=1)
    assert set(np.nonzero(grown)[0]) == set(range(7, 13))


def test_map_border_counts_as_unexplored_and_a_closed_room_has_no_frontier():
    explored = np.ones((10, 10), bool)
    obstacle = np.zeros_like(explored)
    f = frontier_mask(explored, obstacle)
    assert f[0].all() and f[-1].all() and f[:, 0].all() and not f[1:-1, 1:-1].any()
    obstacle[0, :] = obstacle[-1, :] = obstacle[:, 0] = obstacle[:, -1] = True
    assert not frontier_mask(explored, obstacle).any()
    assert not frontier_mask(np.zeros((5, 5), bool), np.zeros((5, 5), bool)).any()


def test_clusters_group_frontier_cells_largest_first():
    mask = np.zeros((20, 20), bool)
    mask[2, 2:10] = True  # 8 cells
    mask[15:18, 15] = True  # 3 cells
    mask[10, 10] = True  # 1 cell
    clusters = frontier_clusters(mask)
    assert [c.size for c in clusters] == [8, 3, 1]
    assert clusters[0].centroid == (2.0, 5.5)
    assert clusters[1].nearest_cell((20, 20)) == (17, 15)
    assert [c.size for c in frontier_clusters(mask, min_size=2)] == [8, 3]
    assert len(frontier_clusters(mask, connectivity=4)) == 3
    diag = np.eye(4, dtype=bool)
    assert len(frontier_clusters(diag, connectivity=8)) == 1 and len(frontier_clusters(diag, connectivity=4)) == 4
    with pytest.raises(ValueError, match="connectivity"):
        frontier_clusters(mask, connectivity=6)


def test_coverage_counts_explored_navigable_cells_across_grid_placements():
    nav_spec = GridSpec((0.0, 0.0), 0.05, (40, 40))
    navigable = np.zeros((40, 40), bool)
    navigable[10:30, 10:30] = True  # 400 cells
    map_spec = GridSpec((-1.0, -1.0), 0.05, (100, 100))  # offset by 20 cells
    explored = np.zeros((100, 100), bool)
    explored[30:40, 30:50] = True  # nav cells 10..19 x 10..29 = 200 of them
    explored[0:5, 0:5] = True  # off the house: no effect
    assert coverage(explored, map_spec, navigable, nav_spec) == pytest.approx(0.5)
    assert explored_area(explored, 0.05) == pytest.approx(225 * 0.0025)
    with pytest.raises(ValueError, match="empty"):
        coverage(explored, map_spec, np.zeros_like(navigable), nav_spec)
    with pytest.raises(ValueError, match="GridSpec"):
        coverage(explored[:50], map_spec, navigable, nav_spec)


def test_free_explored_and_shape_checks():
    explored, obstacle = room_grids()
    free = free_explored(explored, obstacle)
    assert free.sum() == explored.sum() - obstacle.sum()
    with pytest.raises(ValueError, match="equal 2-D"):
        frontier_mask(explored, obstacle[:5])
    with pytest.raises(ValueError, match="obstacle_dilation"):
        free_explored(explored, obstacle, -1)
