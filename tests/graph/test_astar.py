import math

import numpy as np
import pytest

from dipp.geometry.grid import GridSpec
from dipp.graph.astar import (
    astar,
    block_fraction,
    bounded_paths,
    coarse_spec,
    coarsen,
    grid_graph,
    grid_path,
    nearest_free,
    octile,
    pairs_clear,
    polyline_cells,
    segment_clear,
    segments_clear,
)


def _assert_valid_path(free, path, start, goal):
    cells = path.cells
    assert tuple(cells[0]) == tuple(start) and tuple(cells[-1]) == tuple(goal)
    assert free[cells[:, 0], cells[:, 1]].all()
    steps = np.abs(np.diff(cells, axis=0))
    assert steps.max() <= 1 and (steps.sum(axis=1) > 0).all()
    cost = sum(math.sqrt(2) if s.sum() == 2 else 1.0 for s in steps)
    assert path.cost == pytest.approx(cost)


def test_open_grid_path_is_octile_distance():
    free = np.ones((30, 40), dtype=bool)
    for start, goal in [((0, 0), (29, 39)), ((5, 30), (20, 2)), ((7, 7), (7, 8))]:
        path = astar(free, start, goal)
        _assert_valid_path(free, path, start, goal)
        assert path.cost == pytest.approx(octile(start, goal))


def test_wall_with_a_gap_is_passed_through_the_gap():
    free = np.ones((40, 40), dtype=bool)
    free[:, 20] = False
    free[30:33, 20] = True  # the gap
    path = astar(free, (5, 5), (5, 35))
    _assert_valid_path(free, path, (5, 5), (5, 35))
    crossing = path.cells[path.cells[:, 1] == 20]
    assert len(crossing) and np.all((crossing[:, 0] >= 30) & (crossing[:, 0] < 33))
    assert path.cost > octile((5, 5), (5, 35)) + 30


def test_no_corner_cutting_between_diagonal_blocks():
    free = np.ones((3, 3), dtype=bool)
    free[0, 1] = free[1, 0] = False  # (0, 0) touches the rest only at a corner
    assert astar(free, (0, 0), (1, 1)) is None
    free[1, 0] = True
    path = astar(free, (0, 0), (1, 1))
    assert path.cost == pytest.approx(2.0)  # round the corner, not across it


def test_max_cost_gives_up_early_and_exactly():
    free = np.ones((40, 40), dtype=bool)
    free[:35, 20] = False
    full = astar(free, (5, 5), (5, 35))
    assert full is not None
    assert astar(free, (5, 5), (5, 35), max_cost=full.cost - 0.5) is None
    again = astar(free, (5, 5), (5, 35), max_cost=full.cost + 1e-6)
    assert again is not None and again.cost == pytest.approx(full.cost)
    assert astar(free, (5, 5), (5, 35), max_cost=10.0) is None  # below the straight line: no search


def test_unreachable_blocked_and_bad_cells():
    free = np.ones((10, 10), dtype=bool)
    free[:, 5] = False
    assert astar(free, (0, 0), (0, 9)) is None
    assert astar(free, (0, 5), (0, 0)) is None  # start blocked
    assert astar(free, (3, 3), (3, 3)).cost == 0.0
    with pytest.raises(ValueError, match="outside"):
        astar(free, (0, 0), (10, 0))
    with pytest.raises(ValueError, match="2-D"):
        astar(np.ones(5, dtype=bool), (0,), (1,))


def test_block_fraction_and_coarsen():
    mask = np.zeros((6, 7), dtype=bool)
    mask[0:2, 0:2] = True
    mask[2, 2] = True
    frac = block_fraction(mask, 2)
    assert frac.shape == (3, 4)
    assert frac[0, 0] == 1.0 and frac[1, 1] == 0.25 and frac[2, 3] == 0.0
    assert coarsen(mask, 2, 1.0)[0, 0] and not coarsen(mask, 2, 1.0)[1, 1]
    assert coarsen(mask, 2, 0.25)[1, 1]
    spec = GridSpec((-1.0, 2.0), 0.05, (6, 7))
    cs = coarse_spec(spec, 2)
    assert cs.origin == spec.origin and cs.resolution == pytest.approx(0.1) and cs.shape == (3, 4)
    with pytest.raises(ValueError):
        coarsen(mask, 2, 0.0)


def test_nearest_free_and_segments():
    free = np.zeros((10, 10), dtype=bool)
    free[4, 7] = True
    assert nearest_free(free, (4, 5), 2) == (4, 7)
    assert nearest_free(free, (4, 5), 1) is None
    spec = GridSpec((0.0, 0.0), 0.1, (10, 10))
    open_ = np.ones((10, 10), dtype=bool)
    open_[:, 5] = False
    assert segment_clear(open_, spec, (0.05, 0.05), (0.45, 0.95))
    assert not segment_clear(open_, spec, (0.05, 0.05), (0.95, 0.05))
    assert not segment_clear(open_, spec, (0.05, 0.05), (-0.5, 0.05))
    assert segment_clear(open_, spec, (0.05, 0.05), (-0.5, 0.05), outside=True)
    many = segments_clear(open_, spec, (0.05, 0.05), np.array([[0.45, 0.95], [0.95, 0.05], [0.35, 0.35]]))
    assert many.tolist() == [True, False, True]
    cells = polyline_cells(spec, np.array([[0.05, 0.05], [0.95, 0.05], [0.95, 0.95]]))
    assert {(0, c) for c in range(10)} <= set(map(tuple, cells)) and (9, 9) in set(map(tuple, cells))


def test_multi_source_search_matches_astar():
    rng = np.random.default_rng(9)
    free = rng.random((40, 50)) > 0.3
    graph = grid_graph(free)
    cells = np.argwhere(free)
    sources = cells[rng.choice(len(cells), 6, replace=False)]
    dist, pred = bounded_paths(graph, sources, limit=25.0)
    for k, s in enumerate(sources):
        for t in cells[rng.choice(len(cells), 15, replace=False)]:
            ref = astar(free, s, t, max_cost=25.0)
            got = dist[k, graph.index[t[0], t[1]]]
            if ref is None:
                assert not got <= 25.0
            else:
                assert got == pytest.approx(ref.cost)
                path = grid_path(graph, pred[k], t)
                assert tuple(path[0]) == tuple(s) and tuple(path[-1]) == tuple(t)
                assert free[path[:, 0], path[:, 1]].all()
    with pytest.raises(ValueError, match="free cell"):
        bounded_paths(graph, np.argwhere(~free)[:1], 5.0)


def test_batch_segments_match_single_segments():
    rng = np.random.default_rng(4)
    spec = GridSpec((-1.0, 2.0), 0.05, (100, 120))
    mask = rng.random(spec.shape) > 0.002
    a = rng.uniform(-1.5, 5.5, (200, 2)) + [0, 2]
    b = rng.uniform(-1.5, 5.5, (200, 2)) + [0, 2]
    batch = pairs_clear(mask, spec, a, b)
    assert batch.tolist() == [segment_clear(mask, spec, p, q) for p, q in zip(a, b)]
    assert 0 < batch.mean() < 1


def test_block_fraction_is_the_mean_over_each_block():
    rng = np.random.default_rng(5)
    for factor in (2, 3, 4, 7):
        mask = rng.random((int(rng.integers(5, 60)), int(rng.integers(5, 60)))) < 0.4
        rows, cols = -(-mask.shape[0] // factor), -(-mask.shape[1] // factor)
        padded = np.zeros((rows * factor, cols * factor))
        padded[:mask.shape[0], :mask.shape[1]] = mask
        want = padded.reshape(rows, factor, cols, factor).mean(axis=(1, 3))
        assert np.allclose(block_fraction(mask, factor), want, atol=1e-6)
