from __future__ import annotations

from pathlib import Path

import networkx as nx
import numpy as np
import pytest
from skimage.draw import polygon as fill_polygon

import dipp
from dipp.config import PotentialsConfig
from dipp.geometry.grid import GridSpec
from dipp.potentials.nodes import KINDS, room_label_map, smooth_traversable, topo_nodes
from dipp.sim.grid import scene_grids
from dipp.sim.scene import load_scene

RES = 0.05
EXAMPLE_SCENE = Path(dipp.__file__).parent / "assets" / "scenes" / "flat-2bed.json"


def cells(m: float) -> int:
    return int(round(m / RES))


def box(a: np.ndarray, x0: float, y0: float, x1: float, y1: float) -> None:
    """Mark [x0, x1) x [y0, y1) metres traversable (row = y)."""
    a[cells(y0):cells(y1), cells(x0):cells(x1)] = True


def h_plan(stub: bool = False) -> np.ndarray:
    """Two 4 x 4 m rooms (centres (3, 3) and (10, 3)) joined by a 1.2 m wide, 3 m long corridor;
    with ``stub`` a 1 m wide dead-end corridor leaves the corridor's middle northward to y = 6.5."""
    a = np.zeros((cells(7.5), cells(13)), dtype=bool)
    box(a, 1, 1, 5, 5)
    box(a, 8, 1, 12, 5)
    box(a, 5, 2.4, 8, 3.6)
    if stub:
        box(a, 6, 3.6, 7, 6.5)
    return a


def xy(graph) -> np.ndarray:
    """Node positions in metres (x, y) of cell centres, for a grid with origin (0, 0)."""
    return (graph.nodes[:, ::-1] + 0.5) * RES


def nearest(points: np.ndarray, target) -> tuple[int, float]:
    d = np.linalg.norm(points - np.asarray(target), axis=1)
    return int(np.argmin(d)), float(d.min())


def assert_paths_valid(graph, traversable: np.ndarray) -> None:
    for (i, j), path in zip(graph.edges, graph.paths):
        assert i < j
        assert traversable[path[:, 0], path[:, 1]].all(), f"edge {i}-{j} leaves the traversable space"
        steps = np.abs(np.diff(path, axis=0)).max(axis=1)
        assert (steps == 1).all(), f"edge {i}-{j} path is not 8-connected"
        assert np.linalg.norm(path[0] - graph.nodes[i]) * RES < 0.3
        assert np.linalg.norm(path[-1] - graph.nodes[j]) * RES < 0.3


# --------------------------------------------------------------------------------- hand-built plans
def test_h_plan_nodes_are_the_two_room_centres():
    plan = h_plan()
    g = topo_nodes(plan, RES, PotentialsConfig(max_node_gap=0.0))
    pts = xy(g)
    assert len(g) == 2
    for centre in [(3, 3), (10, 3)]:
        _, d = nearest(pts, centre)
        assert d < 0.5
    assert g.edges == [(0, 1)]
    assert set(g.kinds) == {"room_centre"}
    path = g.paths[0]
    # The one edge runs through the corridor (x 5..8 at y 2.4..3.6).
    mid = path[(path[:, 1] * RES > 5.5) & (path[:, 1] * RES < 7.5)]
    assert len(mid) > 0 and ((mid[:, 0] * RES > 2.4) & (mid[:, 0] * RES < 3.6)).all()
    assert_paths_valid(g, plan)


def test_a_long_bare_stretch_gets_a_waypoint_in_its_middle():
    # The room centres lie 7 m apart along the skeleton: the corridor's middle is 3.5 m from both,
    # more than max_node_gap (3 m), so a waypoint splits the edge.
    g = topo_nodes(h_plan(), RES)
    pts = xy(g)
    assert len(g) == 3 and g.kinds.count("waypoint") == 1
    w = g.kinds.index("waypoint")
    assert np.linalg.norm(pts[w] - (6.5, 3.0)) < 0.3
    assert set(g.edges) == {tuple(sorted((w, k))) for k in range(3) if k != w}


def test_h_plan_with_a_side_corridor_has_a_junction_and_an_end():
    plan = h_plan(stub=True)
    g = topo_nodes(plan, RES)
    pts = xy(g)
    assert len(g) == 4
    a, da = nearest(pts, (3, 3))
    b, db = nearest(pts, (10, 3))
    j, dj = nearest(pts, (6.5, 3))  # where the side corridor meets the corridor
    e, de = nearest(pts, (6.5, 6.0))  # half a corridor width before its dead end
    assert max(da, db, dj, de) < 0.5
    assert (g.kinds[a], g.kinds[b], g.kinds[j], g.kinds[e]) == ("room_centre", "room_centre", "junction", "end")
    assert set(g.edges) == {tuple(sorted(p)) for p in [(a, j), (j, b), (j, e)]}
    assert_paths_valid(g, plan)


@pytest.mark.parametrize("side", [4.0, 10.0])
def test_a_square_room_has_one_node_at_its_centre(side):
    # Corner spurs: pruned by length in the small room, by their clearance slope in the big one.
    a = np.zeros((cells(side + 2), cells(side + 2)), dtype=bool)
    box(a, 1, 1, side + 1, side + 1)
    g = topo_nodes(a, RES)
    assert len(g) == 1 and g.edges == []
    assert np.linalg.norm(xy(g)[0] - (side / 2 + 1, side / 2 + 1)) < 0.3


def test_an_l_shaped_corridor_has_its_ends_as_nodes_and_a_waypoint_at_the_bend():
    a = np.zeros((cells(7), cells(7)), dtype=bool)
    box(a, 1, 1, 6, 2)
    box(a, 5, 1, 6, 6)
    # An even-width corridor (its bend is only a cell wider) has no centre: its dead ends remain.
    g = topo_nodes(a, RES, PotentialsConfig(max_node_gap=0.0))
    pts = xy(g)
    assert g.kinds == ["end", "end"] and g.edges == [(0, 1)]
    assert nearest(pts, (1.5, 1.5))[1] < 0.5 and nearest(pts, (5.5, 5.5))[1] < 0.5
    assert_paths_valid(g, a)
    # By default the bend, 4 m along the skeleton from both ends, gets a waypoint.
    g = topo_nodes(a, RES)
    assert sorted(g.kinds) == ["end", "end", "waypoint"]
    assert np.linalg.norm(xy(g)[g.kinds.index("waypoint")] - (5.5, 1.5)) < 0.5
    assert len(g.edges) == 2 and all(g.kinds.index("waypoint") in e for e in g.edges)


def rotated_room(w: float, h: float, angle: float, size: float = 10.0) -> np.ndarray:
    """A w x h room centred at (size/2, size/2), turned by ``angle``: its walls are jagged."""
    a = np.zeros((cells(size), cells(size)), dtype=bool)
    u = np.array([np.cos(angle), np.sin(angle)])
    v = np.array([-u[1], u[0]])
    corners = np.array([-u * w / 2 - v * h / 2, u * w / 2 - v * h / 2, u * w / 2 + v * h / 2,
                        -u * w / 2 + v * h / 2]) + size / 2
    rr, cc = fill_polygon(corners[:, 1] / RES, corners[:, 0] / RES, a.shape)
    a[rr, cc] = True
    return a


@pytest.mark.parametrize("angle", [0.3, 0.5])
def test_a_turned_room_has_one_node_at_its_centre_once_corner_spurs_go(angle):
    # Turned off the grid, the skeleton of a 5 x 4.5 m room sprouts a spur into each corner, and
    # its ridge wobbles into many equal tops; all of that must come down to one centre.
    a = rotated_room(5.0, 4.5, angle)
    g = topo_nodes(a, RES)
    assert g.kinds == ["room_centre"] and np.linalg.norm(xy(g)[0] - (5, 5)) < 0.3
    # Without the corner test the corner spurs survive (their length is far from short).
    assert len(topo_nodes(a, RES, PotentialsConfig(corner_slope=10.0))) > 1


def test_an_even_corridor_has_no_centre():
    a = np.zeros((cells(3), cells(8)), dtype=bool)
    box(a, 1, 1, 7, 2)
    g = topo_nodes(a, RES, PotentialsConfig(max_node_gap=0.0))
    assert g.kinds == ["end", "end"] and g.edges == [(0, 1)]
    assert nearest(xy(g), (1.5, 1.5))[1] < 0.3 and nearest(xy(g), (6.5, 1.5))[1] < 0.3


def test_a_chair_leg_is_filled_and_the_node_beside_it_stays_traversable():
    a = np.zeros((cells(6), cells(6)), dtype=bool)
    box(a, 1, 1, 5, 5)
    leg = (slice(cells(2.95), cells(3.05)), slice(cells(2.95), cells(3.05)))  # 10 cm at the centre
    a[leg] = False
    assert smooth_traversable(a, RES, PotentialsConfig())[leg].all()
    assert not smooth_traversable(a, RES, PotentialsConfig(hole_area=0.0))[leg].any()
    g = topo_nodes(a, RES)
    assert len(g) == 1 and g.kinds == ["room_centre"]
    assert np.linalg.norm(xy(g)[0] - (3, 3)) < 0.3
    assert a[int(g.nodes[0, 0]), int(g.nodes[0, 1])]  # moved off the filled leg


def test_separate_regions_get_nodes_but_no_edge_between_them():
    a = np.zeros((cells(6), cells(12)), dtype=bool)
    box(a, 1, 1, 5, 5)
    box(a, 6, 1, 11, 5)  # 5 x 4 m, 1 m of wall away
    g = topo_nodes(a, RES)
    assert len(g) == 2 and g.edges == []
    tiny = np.zeros((cells(4), cells(4)), dtype=bool)
    box(tiny, 1, 1, 1.6, 1.6)  # 0.36 m² < min_region_area
    assert len(topo_nodes(tiny, RES)) == 0
    assert len(topo_nodes(np.zeros((10, 10), dtype=bool), RES)) == 0


def test_bad_input_is_refused():
    a = h_plan()
    with pytest.raises(ValueError, match="bool"):
        topo_nodes(a.astype(np.uint8), RES)
    with pytest.raises(ValueError, match="2-D"):
        topo_nodes(a[None], RES)
    with pytest.raises(ValueError, match="resolution"):
        topo_nodes(a, 0.0)
    with pytest.raises(ValueError, match="rooms"):
        topo_nodes(a, RES, rooms=np.zeros((3, 3), dtype=int))
    with pytest.raises(ValueError, match="merge_radius"):
        PotentialsConfig(merge_radius=0.0)


# ------------------------------------------------------------------------------- the example house
@pytest.fixture(scope="module")
def house():
    scene = load_scene(EXAMPLE_SCENE)
    return scene, scene_grids(scene)


def room_id(scene, spec, rc) -> str | None:
    room = scene.room_of(tuple(spec.cell_to_world(rc)))
    return room.id if room else None


@pytest.mark.parametrize("mask", ["navigable", "free"])
def test_every_room_of_the_house_gets_a_node_and_edges_pass_doors(house, mask):
    scene, grids = house
    trav = getattr(grids, mask)
    g = topo_nodes(trav, grids.spec.resolution)
    spec = grids.spec
    rooms_with_nodes = {room_id(scene, spec, rc) for rc in g.nodes}
    assert rooms_with_nodes == {r.id for r in scene.rooms}
    assert all(k in KINDS for k in g.kinds) and len(g.kinds) == len(g)
    assert trav[g.nodes[:, 0].astype(int), g.nodes[:, 1].astype(int)].all()

    doors = {frozenset(d.rooms) for d in scene.doors}
    for (i, j), path in zip(g.edges, g.paths):
        assert trav[path[:, 0], path[:, 1]].all()
        ids = [room_id(scene, spec, rc) for rc in path]
        assert None not in ids
        for a, b in zip(ids[:-1], ids[1:]):
            assert a == b or frozenset((a, b)) in doors, f"edge {i}-{j} crosses the wall {a}|{b}"
    # The hallway is linked straight to each room it has a door to.
    graph = g.to_networkx(spec.resolution)
    for other in ("bed1", "bath", "bed2", "living"):
        linked = any({room_id(scene, spec, g.nodes[i]), room_id(scene, spec, g.nodes[j])} == {"hall", other}
                     for i, j in g.edges)
        assert linked, f"no edge between the hall and {other}"
    assert nx.is_connected(graph)


def test_house_nodes_are_deterministic_and_independent_of_grid_placement(house):
    scene, grids = house
    a = topo_nodes(grids.navigable, RES)
    b = topo_nodes(grids.navigable.copy(), RES)
    assert np.array_equal(a.nodes, b.nodes) and a.edges == b.edges and a.kinds == b.kinds
    assert all(np.array_equal(p, q) for p, q in zip(a.paths, b.paths))
    # The same house on a 480 x 480 global map: the same nodes in world coordinates.
    big = scene_grids(scene, spec=GridSpec.centred((4.5, 4.5), RES, 480))
    c = topo_nodes(big.navigable, RES)
    assert np.allclose(a.world(grids.spec), c.world(big.spec)) and a.edges == c.edges


def test_room_labels_put_one_centre_in_each_room(house):
    scene, grids = house
    labels = room_label_map(scene, grids.spec)
    assert set(np.unique(labels)) == set(range(-1, len(scene.rooms)))
    g = topo_nodes(grids.navigable, RES, rooms=labels)
    centres = [room_id(scene, grids.spec, rc) for rc, k in zip(g.nodes, g.kinds) if k == "room_centre"]
    assert sorted(centres) == sorted(r.id for r in scene.rooms)
    assert_paths_valid_in(g, grids.navigable)


def assert_paths_valid_in(g, trav):
    for path in g.paths:
        assert trav[path[:, 0], path[:, 1]].all()
