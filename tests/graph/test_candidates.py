import numpy as np
import pytest

from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.config import GraphConfig, TaskConfig
from dipp.geometry.grid import GridSpec
from dipp.graph import Traversability, extract_candidates, resample_field
from dipp.graph.candidates import SOURCE_SKELETON, SOURCE_TOPO, centrality_prior, dilate
from tests.graph.helpers import FLAT_NODES, agent_map, field_spec, gt_topo, load_example, on_map


@pytest.fixture(scope="module")
def flat():
    m, spec, grids, scene = agent_map(load_example())
    trav = Traversability.from_map(m, spec, TaskConfig().agent_radius)
    return m, spec, grids, scene, trav


def test_traversability_matches_the_navigable_grid(flat):
    m, spec, grids, _, trav = flat
    nav = on_map(grids.navigable, grids, spec)
    assert np.array_equal(trav.free, nav)  # same radius rule as scene_grids
    assert not (trav.free & trav.blocked).any()
    assert trav.coverage() == pytest.approx((m[CH_EXPLORED] | m[CH_OBSTACLE]).astype(bool).mean())
    with pytest.raises(ValueError, match="map"):
        Traversability.from_map(m[0], spec, 0.18)


def test_unexplored_space_is_neither_free_nor_blocked():
    spec = GridSpec((0.0, 0.0), 0.05, (40, 40))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[20, 20] = True
    explored = np.zeros(spec.shape, dtype=bool)
    explored[:, :25] = True
    trav = Traversability.from_masks(obstacle, spec, 0.18, explored)
    assert not trav.free[:, 25:].any() and not trav.blocked[:, 30:].any()
    assert trav.blocked[20, 16] and not trav.blocked[20, 15]  # 4 cells: the 0.18 m radius rule
    assert np.array_equal(dilate(obstacle, 0.18, 0.05), trav.blocked)


def test_resample_field_zoom_and_general_grids():
    spec = GridSpec((-12.0, -12.0), 0.05, (480, 480))
    fspec = field_spec(spec)
    ramp = np.tile(np.arange(64, dtype=np.float32), (64, 1))  # grows with x (columns)
    up = resample_field(ramp, fspec, spec)
    assert up.shape == (480, 480)
    assert np.allclose(up, up[:1])  # constant along y
    assert np.all(np.diff(up[0]) >= -1e-6) and up[0, 0] == pytest.approx(0) and up[0, -1] == pytest.approx(63)
    # a target cell centre at the centre of field cell k takes its value
    col = int(round((10 + 0.5) * fspec.resolution / spec.resolution - 0.5))
    assert up[0, col] == pytest.approx(10, abs=0.1)
    small = GridSpec(spec.origin, 0.05, (100, 150))  # a different extent: the general path
    part = resample_field(ramp, fspec, small)
    assert part.shape == (100, 150) and np.allclose(part, up[:100, :150], atol=1e-4)
    with pytest.raises(ValueError, match="origin"):
        resample_field(ramp, GridSpec((0.0, 0.0), fspec.resolution, (64, 64)), spec)
    with pytest.raises(ValueError, match="shape"):
        resample_field(ramp[:10], fspec, spec)


def test_centrality_prior_penalises_walls():
    w = centrality_prior(np.array([0.0, 0.25, 0.5, 2.0]), 1.0)
    assert w.tolist() == [0.0, 0.25, 0.5, 1.0]
    with pytest.raises(ValueError):
        centrality_prior(np.zeros(3), 0.0)


def test_flat_potential_gives_the_room_centre():
    # Û_topo flat: only the centrality prior speaks, so the one candidate is the middle of the room.
    spec = GridSpec((0.0, 0.0), 0.05, (80, 80))  # 4 x 4 m
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[[0, -1], :] = obstacle[:, [0, -1]] = True
    trav = Traversability.from_masks(obstacle, spec, 0.18)
    fs = GridSpec(spec.origin, 0.2, (20, 20))
    cands = extract_candidates(np.ones(fs.shape), fs, trav, GraphConfig(centrality_saturation_m=3.0), coverage=1.0)
    assert len(cands) == 1
    assert np.hypot(*(cands.xy[0] - 2.0)) < 0.2


def test_candidates_recover_the_structural_nodes(flat):
    m, spec, grids, _, trav = flat
    u, fs = gt_topo(trav.free, spec, FLAT_NODES)
    cfg = GraphConfig()
    c = extract_candidates(u, fs, trav, cfg, coverage=1.0)
    assert np.all(c.source == SOURCE_TOPO)
    d = np.hypot(*(c.xy[:, None, :] - FLAT_NODES[None]).transpose(2, 0, 1))
    # every structural node has a candidate near it (the centrality prior may pull one off a wall)
    assert np.all(d.min(axis=0) < 1.0) and np.median(d.min(axis=0)) < 0.25
    assert len(c) <= len(FLAT_NODES) + 2  # and there is little else
    # placed in free space, clear of obstacles, and spread out
    rc = spec.world_to_cell(c.xy)
    assert trav.free[rc[:, 0], rc[:, 1]].all()
    clear = np.hypot(*(c.xy[:, None] - c.xy[None]).transpose(2, 0, 1)) + np.eye(len(c)) * 99
    assert clear.min() >= cfg.peak_radius_m - 1e-9
    assert np.all(np.diff(c.score) <= 1e-9)  # best first


def test_skeleton_candidates_only_below_tau_exp(flat):
    m, spec, grids, _, trav = flat
    zero = np.zeros((64, 64), dtype=np.float32)
    fs = field_spec(spec)
    cfg = GraphConfig()
    assert len(extract_candidates(zero, fs, trav, cfg, coverage=cfg.tau_exp + 0.01)) == 0
    c = extract_candidates(zero, fs, trav, cfg, coverage=cfg.tau_exp - 0.01)
    assert len(c) >= 8 and np.all(c.source == SOURCE_SKELETON)
    rc = spec.world_to_cell(c.xy)
    assert trav.free[rc[:, 0], rc[:, 1]].all()
    gaps = np.hypot(*(c.xy[:, None] - c.xy[None]).transpose(2, 0, 1)) + np.eye(len(c)) * 99
    assert gaps.min() >= cfg.skeleton_spacing_m - 1e-9
    hall = (c.xy[:, 1] > 3.0) & (c.xy[:, 1] < 4.4)
    assert hall.sum() >= 3  # the skeleton runs along the hallway
    # existing nodes push skeleton candidates away
    again = extract_candidates(zero, fs, trav, cfg, coverage=0.0, existing_xy=c.xy)
    if len(again):
        near = np.hypot(*(again.xy[:, None] - c.xy[None]).transpose(2, 0, 1)).min(axis=1)
        assert near.min() >= cfg.skeleton_spacing_m - 1e-9


def test_candidates_need_explored_free_space():
    spec = GridSpec((0.0, 0.0), 0.05, (80, 80))
    obstacle = np.zeros(spec.shape, dtype=bool)
    explored = np.zeros(spec.shape, dtype=bool)
    explored[:, :40] = True
    trav = Traversability.from_masks(obstacle, spec, 0.18, explored)
    fs = GridSpec(spec.origin, 0.2, (20, 20))
    u = np.zeros(fs.shape)
    u[10, 15] = 1.0  # a peak in unexplored space ...
    u[10, 5] = 0.8  # ... and one in explored space
    c = extract_candidates(u, fs, trav, GraphConfig(), coverage=1.0)
    assert len(c) >= 1 and np.all(c.xy[:, 0] < 2.0)


def test_dilate_is_binary_dilation_by_the_disk():
    # dilate runs as running maxima over rectangles; the cells must be those of the disk's dilation
    from scipy import ndimage

    from dipp.graph.candidates import disk

    rng = np.random.default_rng(3)
    for _ in range(25):
        h, w = rng.integers(3, 120, size=2)
        mask = rng.random((h, w)) < rng.uniform(0.002, 0.3)
        for radius in (0.02, 0.05, 0.18, 0.23, 0.4, 1.0):
            want = ndimage.binary_dilation(mask, structure=disk(radius / 0.05 + 0.5)) if mask.any() else mask
            assert np.array_equal(dilate(mask, radius, 0.05), want), (h, w, radius)
    view = np.zeros((50, 50), dtype=bool)
    view[20, 30] = True
    assert np.array_equal(dilate(view[10:40, 15:45], 0.18, 0.05), dilate(view, 0.18, 0.05)[10:40, 15:45])
