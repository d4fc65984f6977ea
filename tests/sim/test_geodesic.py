import heapq

import numpy as np

from dipp.geometry.geodesic import geodesic_distance, success_zone
from dipp.sim.grid import scene_grids
from dipp.sim.scene import load_scene


def dijkstra(free: np.ndarray, sources: np.ndarray, res: float) -> np.ndarray:
    """8-connected Dijkstra on the same grid."""
    d = np.full(free.shape, np.inf)
    heap = [(0.0, r, c) for r, c in np.argwhere(sources)]
    for _, r, c in heap:
        d[r, c] = 0.0
    heapq.heapify(heap)
    steps = [(dr, dc, res * np.hypot(dr, dc)) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if dr or dc]
    while heap:
        dist, r, c = heapq.heappop(heap)
        if dist > d[r, c]:
            continue
        for dr, dc, w in steps:
            rr, cc = r + dr, c + dc
            if 0 <= rr < free.shape[0] and 0 <= cc < free.shape[1] and free[rr, cc] and dist + w < d[rr, cc]:
                d[rr, cc] = dist + w
                heapq.heappush(heap, (dist + w, rr, cc))
    return d


def test_fmm_matches_dijkstra_on_the_example_house(example_scene_path):
    g = scene_grids(load_scene(example_scene_path))
    nav = g.navigable
    src = np.zeros_like(nav)
    r, c = np.argwhere(nav)[len(np.argwhere(nav)) // 3]
    src[r, c] = True
    fmm = geodesic_distance(nav, src, g.spec.resolution)
    dij = dijkstra(nav, src, g.spec.resolution)
    reach = np.isfinite(dij)
    assert (np.isfinite(fmm) == reach).all()
    # 8-connected paths overestimate Euclidean lengths by up to ~8%; FMM lies between the straight
    # line and that, so the two agree within 8% plus two cells.
    diff = np.abs(fmm[reach] - dij[reach])
    assert (diff <= 0.08 * dij[reach] + 0.1).all(), diff.max()
    assert (fmm[reach] <= dij[reach] + 0.02).all()  # first-order FMM overshoots diagonals ~0.5%


def test_straight_corridor_distance_is_exact():
    free = np.zeros((20, 200), bool)
    free[5:15, :] = True
    src = np.zeros_like(free)
    src[10, 0] = True
    d = geodesic_distance(free, src, 0.05)
    assert abs(d[10, 100] - 100 * 0.05) < 0.01
    assert abs(d[10, 1] - 0.05) < 1e-6
    assert np.isinf(d[0, 0])


def test_wall_makes_geodesic_longer_than_euclidean():
    free = np.ones((60, 60), bool)
    free[30, :55] = False  # a wall with a gap at the right end
    src = np.zeros_like(free)
    src[25, 10] = True
    d = geodesic_distance(free, src, 0.05)
    assert d[35, 10] > 2 * 45 * 0.05  # around the wall's end, not 0.5 m through it


def test_success_zone_stops_at_walls():
    passable = np.ones((60, 60), bool)
    passable[30, :] = False  # a solid wall
    goal = np.zeros_like(passable)
    goal[27, 30] = True
    zone = success_zone(passable, passable, goal, 0.05, 1.0)
    assert zone[10, 30] and not zone[34, 30]  # 0.35 m away but behind the wall
    assert not zone[27, 55] and zone[27, 45]


def test_a_march_to_a_distance_gives_the_whole_march_there():
    rng = np.random.default_rng(3)
    free = rng.random((120, 120)) > 0.25
    src = np.zeros_like(free)
    src[60, 60] = free[60, 60] = True
    whole = geodesic_distance(free, src, 0.05)
    near = geodesic_distance(free, src, 0.05, max_distance=1.5)
    inside = whole < 1.5 - 0.05
    assert inside.sum() > 100
    assert np.array_equal(near[inside], whole[inside])
    assert np.all(np.isinf(near[whole > 1.5 + 0.05]))


def test_the_march_is_skfmm_s_own_numbers_without_its_masked_arrays():
    import skfmm

    from dipp.geometry import geodesic

    rng = np.random.default_rng(5)
    for k in range(40):
        n = int(rng.integers(8, 60))
        phi = np.where(rng.random((n, n)) < 0.02, -1.0, 1.0)
        phi[n // 2, n // 2] = -1.0
        masked = rng.random((n, n)) < rng.uniform(0.0, 0.4)
        masked[phi < 0] = False
        narrow = 0.0 if k % 2 else float(rng.uniform(0.1, 1.0))
        want = np.ma.filled(skfmm.distance(np.ma.MaskedArray(phi, masked), dx=0.05, narrow=narrow), np.inf)
        got = geodesic._march(phi, masked, 0.05, narrow)
        assert np.array_equal(got[~masked], want[~masked]), k
