import json

import networkx as nx
import numpy as np
import pytest
from shapely.geometry import Point, Polygon
from sklearn.cluster import DBSCAN

from dipp.config import GraphConfig, TaskConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import GridSpec
from dipp.graph import (
    EdgeValidator,
    GraphFormatError,
    TopoGraph,
    Traversability,
    dbscan_labels,
    extract_candidates,
    relative_neighbourhood_from_lengths,
    relative_neighbourhood_graph,
)
from dipp.graph.astar import polyline_cells
from tests.graph.helpers import FLAT_NODES, agent_map, gt_topo, load_example, on_map

R = TaskConfig().agent_radius


@pytest.fixture(scope="module")
def flat():
    m, spec, grids, scene = agent_map(load_example())
    trav = Traversability.from_map(m, spec, R)
    u, fs = gt_topo(trav.free, spec, FLAT_NODES)
    cands = extract_candidates(u, fs, trav, GraphConfig(), coverage=1.0)
    return spec, grids, scene, trav, cands


def _built(flat) -> TopoGraph:
    spec, grids, scene, trav, cands = flat
    g = TopoGraph(GraphConfig(), scene="flat-2bed")
    g.update(cands, trav)
    return g


def _room_of(scene, xy) -> str | None:
    for room in scene.rooms:
        if Polygon(room.polygon).buffer(0.06).contains(Point(*xy)):
            return room.id
    return None


# ------------------------------------------------------------------------------------ pure steps
def test_dbscan_labels_match_scikit_learn():
    rng = np.random.default_rng(3)
    for _ in range(30):
        xy = rng.random((int(rng.integers(1, 60)), 2)) * 6
        for min_samples in (1, 2, 3):
            ours = dbscan_labels(xy, 0.6, min_samples)
            ref = DBSCAN(eps=0.6, min_samples=min_samples).fit(xy).labels_
            assert np.array_equal(ours, ref)
    assert dbscan_labels(np.zeros((0, 2)), 0.6, 2).shape == (0,)


def test_rng_drops_the_long_side_of_a_triangle():
    tri = np.array([[0.0, 0.0], [3.0, 0.0], [1.2, 1.0]])
    assert relative_neighbourhood_graph(tri).tolist() == [[0, 2], [1, 2]]
    equilateral = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, np.sqrt(3) / 2]])
    assert len(relative_neighbourhood_graph(equilateral)) == 3  # no unique longest side: all stay
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])
    assert relative_neighbourhood_graph(square).tolist() == [[0, 1], [0, 3], [1, 2], [2, 3]]


def test_rng_from_lengths_and_delaunay_path_agree_with_the_definition():
    rng = np.random.default_rng(5)
    for n in (10, 40, 90):  # 90 > 64 goes through the Delaunay prefilter
        xy = rng.random((n, 2)) * 10
        d = np.hypot(*(xy[:, None] - xy[None]).transpose(2, 0, 1))
        ref = relative_neighbourhood_from_lengths(d)
        assert np.array_equal(relative_neighbourhood_graph(xy), ref)
        assert nx.is_connected(nx.Graph(ref.tolist()))  # the RNG holds the minimum spanning tree
    # an infinite length (no path) is no edge, and a node only blocks where it is reachable
    L = np.array([[0, 3, 1, np.inf], [3, 0, 1, 2], [1, 1, 0, np.inf], [np.inf, 2, np.inf, 0]], dtype=float)
    assert relative_neighbourhood_from_lengths(L).tolist() == [[0, 2], [1, 2], [1, 3]]


# ---------------------------------------------------------------------------- graph on the flat
def test_graph_connects_rooms_through_doors_never_through_walls(flat):
    spec, grids, scene, trav, cands = flat
    g = _built(flat)
    assert nx.is_connected(g.graph)
    walls = on_map(grids.walls, grids, spec)
    doors = {frozenset(d.rooms) for d in scene.doors}
    joined = set()
    for u, v, data in g.graph.edges(data=True):
        ru, rv = _room_of(scene, g.position(u)), _room_of(scene, g.position(v))
        assert ru is not None and rv is not None
        assert ru == rv or frozenset((ru, rv)) in doors, (ru, rv)
        joined.add(frozenset((ru, rv)))
        path = g.edge_path(u, v)
        cells = polyline_cells(spec, path)
        assert not walls[cells[:, 0], cells[:, 1]].any()
        straight = np.hypot(*(g.position(u) - g.position(v)))
        assert straight - 1e-9 <= data["length"] <= g.cfg.edge_max_detour * straight + g.cfg.edge_slack_m
    assert doors <= joined  # every door carries an edge between its two rooms


def test_graph_paths_are_close_to_geodesic(flat):
    spec, grids, scene, trav, cands = flat
    g = _built(flat)
    ids, pos = g.ids, g.positions
    src = np.zeros(spec.shape, dtype=bool)
    a = int(np.argmin(np.hypot(*(pos - [2.9, 1.9]).T)))  # bed1
    rc = spec.world_to_cell(pos[a])
    src[rc[0], rc[1]] = True
    geo = geodesic_distance(trav.free, src, spec.resolution)
    for b in range(len(ids)):
        if b == a:
            continue
        path = g.shortest_path(int(ids[a]), int(ids[b]))
        length = nx.path_weight(g.graph, path, "length")
        rcb = spec.world_to_cell(pos[b])
        # never shorter than the way round the walls; the RNG is sparse, so it may be somewhat longer
        assert geo[rcb[0], rcb[1]] - 0.1 <= length <= 1.6 * geo[rcb[0], rcb[1]]


def test_lazy_traversable_rng_equals_the_full_one(flat):
    spec, grids, scene, trav, cands = flat
    g = _built(flat)
    pos = g.positions
    n = len(pos)
    validator = EdgeValidator(trav, g.cfg)
    L = np.full((n, n), np.inf)
    for i in range(n):
        for j in range(i + 1, n):
            if np.hypot(*(pos[i] - pos[j])) <= g.cfg.edge_max_length_m:
                res = validator.check(pos[i], pos[j])
                if res.ok:
                    L[i, j] = L[j, i] = res.length
    full = {tuple(sorted((int(g.ids[i]), int(g.ids[j])))) for i, j in relative_neighbourhood_from_lengths(L)}
    assert {tuple(sorted(e)) for e in g.graph.edges} == full
    # and it is not the Euclidean RNG, which would leave the kitchen cut off behind the hall wall
    euclid = nx.Graph([(int(g.ids[i]), int(g.ids[j])) for i, j in relative_neighbourhood_graph(pos)
                       if np.isfinite(L[i, j])])
    euclid.add_nodes_from(int(i) for i in g.ids)
    assert not nx.is_connected(euclid)


def _two_rooms():
    """Two 4 x 5 m rooms side by side; the 10 cm wall between them has a door at y in [0.5, 1.3]."""
    spec = GridSpec((0.0, 0.0), 0.05, (100, 162))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[[0, -1], :] = obstacle[:, [0, -1]] = True
    obstacle[:, 80:82] = True
    obstacle[10:26, 80:82] = False  # the door
    return spec, Traversability.from_masks(obstacle, spec, R)


def test_no_edge_through_a_wall_and_the_door_node_links_the_rooms():
    spec, trav = _two_rooms()
    a, b, door = [2.0, 3.5], [6.1, 3.5], [4.05, 0.9]
    g = TopoGraph(GraphConfig())
    g.update(np.array([a, b]), trav)
    assert g.num_nodes == 2 and g.num_edges == 0  # the way round is > k times the straight line
    g = TopoGraph(GraphConfig())
    g.update(np.array([a, b, door]), trav)
    assert sorted(tuple(sorted(e)) for e in g.graph.edges) == [(0, 2), (1, 2)]
    lenient = TopoGraph(GraphConfig(edge_max_detour=3.0))
    lenient.update(np.array([a, b]), trav)
    assert lenient.num_edges == 1
    length = lenient.graph.edges[0, 1]["length"]
    assert length > 6.0  # the path through the door, not the 4.1 m straight line
    path = lenient.edge_path(0, 1)
    assert np.all(path[(path[:, 0] > 3.9) & (path[:, 0] < 4.2), 1] < 1.4)


def test_ids_persist_nodes_merge_and_move(flat):
    spec, grids, scene, trav, cands = flat
    g = TopoGraph(GraphConfig())
    first = g.update(cands, trav)
    ids, pos = g.ids.copy(), g.positions.copy()
    assert first.added == tuple(range(len(cands)))
    rng = np.random.default_rng(11)
    again = g.update(cands.xy + rng.uniform(-0.05, 0.05, cands.xy.shape), trav)
    assert again.added == () and again.moved == ()
    assert np.array_equal(g.ids, ids) and np.array_equal(g.positions, pos)
    assert all(g.graph.nodes[int(i)]["weight"] == 2.0 for i in ids)
    # a candidate 0.4 m off a node pulls it by 0.4 / 3 (its support is 2): beyond the 0.1 m tolerance
    target = pos[0] + [0.0, 0.4]
    moved = g.update(target[None], trav)
    assert moved.moved == (int(ids[0]),) and moved.added == ()
    assert np.hypot(*(g.position(int(ids[0])) - pos[0])) == pytest.approx(0.4 / 3, abs=1e-9)
    # a lone far candidate is a new node with the next id
    new = g.update(np.array([[8.4, 8.0]]), trav)
    assert new.added == (int(ids.max()) + 1,)


def test_a_candidate_between_two_nodes_merges_them():
    spec = GridSpec((0.0, 0.0), 0.05, (60, 60))
    trav = Traversability.from_masks(np.zeros(spec.shape, dtype=bool), spec, 0.0)
    g = TopoGraph(GraphConfig())
    g.update(np.array([[1.0, 1.0], [2.0, 1.0]]), trav)
    up = g.update(np.array([[1.5, 1.0]]), trav)
    assert up.merged == (1,) and g.ids.tolist() == [0]
    assert np.allclose(g.position(0), [1.5, 1.0])  # centroid of three equal-weight points
    assert g.graph.nodes[0]["weight"] == 3.0


def test_nodes_on_new_obstacles_are_removed_and_edges_rechecked():
    spec, trav = _two_rooms()
    g = TopoGraph(GraphConfig())
    g.update(np.array([[1.0, 3.0], [3.0, 3.0], [2.0, 1.0]]), trav)
    assert g.num_edges == 3
    second = g.update(np.zeros((0, 2)), trav)
    assert second.edges_checked == 0 and second.searches == 0 and g.num_edges == 3
    obstacle = trav.obstacle.copy()
    obstacle[50:70, 10:30] = True  # a cabinet where node 0 stands
    obstacle[20:100, 48:50] = True  # and a partition between nodes 1 and 2 ... and 0
    up = g.update(np.zeros((0, 2)), Traversability.from_masks(obstacle, spec, R))
    assert up.removed == (0,)
    assert g.ids.tolist() == [1, 2] and g.num_edges == 1  # 1-2 still joins round the partition's end
    assert g.graph.edges[1, 2]["length"] > np.hypot(1.0, 2.0) + 0.3


# ----------------------------------------------------------------------------------- persistence
def test_saved_graph_loads_back_identical(flat, tmp_path):
    g = _built(flat)
    path = tmp_path / "graphs" / "flat-2bed.json"
    g.save(path)
    assert json.loads(path.read_text())["format"] == "dipp-topograph/1"
    h = TopoGraph.load(path)
    assert h.to_json() == g.to_json()
    assert np.array_equal(h.ids, g.ids) and np.array_equal(h.positions, g.positions)
    assert nx.utils.graphs_equal(h.graph, g.graph)
    for u, v in g.graph.edges:
        assert np.array_equal(h.edge_path(u, v), g.edge_path(u, v))
    assert h.scene == "flat-2bed" and h.cfg == g.cfg


def test_a_new_episode_starts_from_the_saved_graph(flat, tmp_path):
    spec, grids, scene, trav, cands = flat
    g = _built(flat)
    g.save(tmp_path / "g.json")
    h = TopoGraph.load(tmp_path / "g.json")
    # the next episode's map is centred on its own start and has seen almost nothing yet
    m2, spec2, grids2, _ = agent_map(load_example(), center=(7.0, 2.0))
    seen = np.zeros(spec2.shape, dtype=bool)
    rc = spec2.world_to_cell(np.array([7.0, 2.0]))
    seen[rc[0] - 10:rc[0] + 10, rc[1] - 10:rc[1] + 10] = True
    obstacle = m2[0].astype(bool) & seen
    up = h.update(np.zeros((0, 2)), Traversability.from_masks(obstacle, spec2, R, seen))
    assert up.removed == () and h.num_nodes == g.num_nodes
    assert {tuple(sorted(e)) for e in h.graph.edges} == {tuple(sorted(e)) for e in g.graph.edges}
    assert up.edges_from_cache > 0 and up.searches == 0
    # once the new map shows a 3 m wall across an edge, that edge goes (its nodes stay)
    u, v = max(g.graph.edges, key=lambda e: g.graph.edges[e]["length"])
    pu, pv = g.position(u), g.position(v)
    along = (pv - pu) / np.hypot(*(pv - pu))
    across = np.array([-along[1], along[0]])
    wall_xy = (pu + pv) / 2 + np.linspace(-1.5, 1.5, 121)[:, None] * across
    wall = np.zeros(spec2.shape, dtype=bool)
    rc = spec2.world_to_cell(wall_xy)
    wall[rc[:, 0], rc[:, 1]] = True
    up = h.update(np.zeros((0, 2)), Traversability.from_masks(obstacle | wall, spec2, R, seen | wall))
    assert h.graph.has_node(u) and h.graph.has_node(v)
    assert not h.graph.has_edge(u, v)
    assert h.num_edges == g.num_edges - 1


def test_bad_graph_files_are_refused(tmp_path):
    good = TopoGraph().to_json()
    with pytest.raises(GraphFormatError, match="format"):
        TopoGraph.from_json({**good, "format": "nope"})
    with pytest.raises(GraphFormatError, match=r"nodes\[0\]"):
        TopoGraph.from_json({**good, "nodes": [{"id": 0, "x": "a", "y": 1.0}]})
    with pytest.raises(GraphFormatError, match=r"edges\[0\]"):
        TopoGraph.from_json({**good, "nodes": [{"id": 0, "x": 0.0, "y": 0.0}],
                             "edges": [{"u": 0, "v": 5, "length": 1.0, "path": [[0, 0], [1, 1]]}]})
    with pytest.raises(GraphFormatError, match="config"):
        TopoGraph.from_json({**good, "config": {"bogus": 1}})
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    with pytest.raises(GraphFormatError, match="bad.json"):
        TopoGraph.load(bad)


def test_nearest_node_prefers_nodes_in_sight():
    spec, trav = _two_rooms()
    g = TopoGraph(GraphConfig())
    g.update(np.array([[3.5, 3.0], [4.6, 3.0], [4.05, 0.9]]), trav)
    assert g.nearest_node([4.4, 3.0]) == 1
    assert g.nearest_node([3.9, 3.0]) == 0
    # from the right-hand room, the left node 0.45 m away is behind the wall: the nearest in sight wins
    assert g.nearest_node([4.35, 3.0], ~trav.blocked, spec) == 1
    assert g.nearest_node([3.75, 3.0], ~trav.blocked, spec) == 0
    assert TopoGraph().nearest_node([0, 0]) is None
    with pytest.raises(KeyError):
        g.position(99)


def test_candidates_and_nodes_crowded_by_obstacles_move_or_go():
    spec, trav = _two_rooms()
    g = TopoGraph(GraphConfig())
    # (4.05, 3.0) is inside the partition and (1.0, 0.02) inside the outer wall: the free space the
    # agent's radius leaves starts about 0.25 m away, within node_snap_m, so both candidates move there
    up = g.update(np.array([[2.0, 3.0], [4.05, 3.0], [1.0, 0.02]]), trav)
    assert up.added == (0, 1, 2)
    for i in (1, 2):
        rc = spec.world_to_cell(g.position(i))
        assert trav.free[rc[0], rc[1]]
    assert np.hypot(*(g.position(1) - [4.05, 3.0])) <= g.cfg.node_snap_m + 1e-9
    # a cabinet seen next to node 0 pushes it aside (moved), one on top of it removes it
    obstacle = trav.obstacle.copy()
    obstacle[58:63, 43:46] = True  # 0.15 m east of node 0
    up = g.update(np.zeros((0, 2)), Traversability.from_masks(obstacle, spec, R))
    assert up.moved == (0,) and up.removed == ()
    rc = spec.world_to_cell(g.position(0))
    assert Traversability.from_masks(obstacle, spec, R).free[rc[0], rc[1]]
    obstacle[40:80, 20:60] = True
    up = g.update(np.zeros((0, 2)), Traversability.from_masks(obstacle, spec, R))
    assert up.removed == (0,)


def test_graph_from_the_potentials_stage_recalls_its_nodes(flat):
    # Ground truth from dipp.potentials (skeleton nodes and U_topo, Eq. 3) in place of the model.
    from dipp.config import PotentialsConfig
    from dipp.geometry.grid import transfer
    from dipp.potentials import room_label_map, topo_nodes, topo_potential, traversable_space
    from tests.graph.helpers import field_spec, sample_field

    spec, grids, scene, trav, _ = flat
    cfg = PotentialsConfig()
    free = traversable_space(grids, cfg)
    gt = topo_nodes(free, grids.spec.resolution, cfg, rooms=room_label_map(scene, grids.spec))
    u = topo_potential(free, gt.nodes, grids.spec.resolution, cfg.cutoff_topo)
    fs = field_spec(spec)
    u64 = sample_field(transfer(u, grids.spec, spec, fill=0.0), spec, fs)
    g = TopoGraph(GraphConfig())
    g.update(extract_candidates(u64, fs, trav, GraphConfig(), coverage=1.0), trav)
    d = np.hypot(*(gt.world(grids.spec)[:, None] - g.positions[None]).transpose(2, 0, 1)).min(axis=1)
    assert (d <= 1.5).mean() >= 0.8  # Node Recall at 1.5 m
    assert nx.is_connected(g.graph)
    doors = {frozenset(dr.rooms) for dr in scene.doors}
    for u_, v_ in g.graph.edges:
        ru, rv = _room_of(scene, g.position(u_)), _room_of(scene, g.position(v_))
        assert ru == rv or frozenset((ru, rv)) in doors
