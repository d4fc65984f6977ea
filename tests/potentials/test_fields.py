from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy import ndimage

import dipp
from dipp.config import PotentialsConfig
from dipp.geometry.geodesic import success_zone
from dipp.potentials.fields import (
    goal_success_zone,
    ground_truth_potentials,
    nav_potential,
    topo_potential,
    traversable_space,
)
from dipp.potentials.nodes import topo_nodes
from dipp.sim.grid import scene_grids
from dipp.sim.scene import load_scene

RES = 0.05
EXAMPLE_SCENE = Path(dipp.__file__).parent / "assets" / "scenes" / "flat-2bed.json"


def cells(m: float) -> int:
    return int(round(m / RES))


def open_room(side: float = 8.0) -> np.ndarray:
    a = np.zeros((cells(side), cells(side)), dtype=bool)
    a[1:-1, 1:-1] = True
    return a


def u_plan() -> np.ndarray:
    """Two 1 m wide, 8 m long corridors (south: y 1..2, north: y 2.2..3.2) split by a 20 cm wall and
    joined at their east end (x 8..9)."""
    a = np.zeros((cells(4.2), cells(10)), dtype=bool)
    a[cells(1):cells(2), cells(1):cells(9)] = True
    a[cells(2.2):cells(3.2), cells(1):cells(9)] = True
    a[cells(1):cells(3.2), cells(8):cells(9)] = True
    return a


# ------------------------------------------------------------------------------------------ U_topo
def test_topo_potential_is_one_at_nodes_and_falls_linearly_to_zero_at_the_cutoff():
    trav = open_room()
    node = np.array([[cells(4), cells(2)]])
    u = topo_potential(trav, node, RES, cutoff=3.0)
    assert u.dtype == np.float32 and u.shape == trav.shape
    assert u[cells(4), cells(2)] == 1.0
    # In the open, geodesic = Euclidean: 1.5 m east is half-way to the cutoff.
    assert u[cells(4), cells(3.5)] == pytest.approx(0.5, abs=0.02)
    rr, cc = np.indices(trav.shape)
    dist = np.hypot(rr - cells(4), cc - cells(2)) * RES
    assert (u[trav & (dist > 3.1)] == 0).all()  # FMM and the source's own cell: within a cell
    assert (u[trav & (dist < 2.9)] > 0).all()
    assert (u[~trav] == 0).all() and u.min() >= 0 and u.max() <= 1


def test_topo_potential_snaps_nodes_and_refuses_bad_ones():
    trav = open_room(4.0)
    trav[:, cells(2)] = False  # a wall across the room
    wall_node = np.array([[cells(1), cells(2)], [cells(3) + 0.3, cells(1) - 0.4]])
    u = topo_potential(trav, wall_node, RES, 3.0)
    assert (u[cells(1), [cells(2) - 1, cells(2) + 1]] == 1.0).any()  # seeded beside the wall
    assert u[cells(3), cells(1)] == 1.0  # fractional coordinates round to the nearest cell
    assert not topo_potential(trav, np.zeros((0, 2)), RES, 3.0).any()
    with pytest.raises(ValueError, match="outside"):
        topo_potential(trav, np.array([[-1.0, 5.0]]), RES, 3.0)
    with pytest.raises(ValueError, match=r"\(N, 2\)"):
        topo_potential(trav, np.array([[1.0, 2.0, 3.0]]), RES, 3.0)
    with pytest.raises(ValueError, match="cutoff"):
        topo_potential(trav, wall_node, RES, 0.0)
    with pytest.raises(ValueError, match="bool"):
        topo_potential(trav.astype(float), wall_node, RES, 3.0)


# ------------------------------------------------------------------------------------------- U_nav
def test_nav_potential_is_one_in_the_zone_and_falls_monotonically_along_a_corridor():
    trav = u_plan()
    zone = np.zeros_like(trav)
    zone[cells(1):cells(2), cells(1):cells(1.5)] = True
    u = nav_potential(trav, zone, RES, cutoff=10.0)
    assert (u[zone] == 1.0).all()
    centre = u[cells(1.5), cells(1.5):cells(8.5)]  # the south corridor's centre line, going east
    assert (np.diff(centre) <= 1e-6).all() and centre[-1] < centre[0] - 0.6
    # 1 m east costs 1 m of geodesic distance: a drop of 1/cutoff.
    assert u[cells(1.5), cells(3)] - u[cells(1.5), cells(4)] == pytest.approx(0.1, abs=0.01)


def test_nav_potential_is_zero_behind_a_wall_where_only_the_euclidean_distance_is_short():
    trav = u_plan()
    zone = np.zeros_like(trav)
    zone[cells(1):cells(2), cells(1):cells(1.5)] = True
    u = nav_potential(trav, zone, RES, cutoff=10.0)
    across = (cells(2.7), cells(1.3))  # north corridor, 0.9 m from the zone through the wall
    assert u[across] == 0.0  # around the east end it is ~16 m away
    # Closer to the joint it is reachable: the field follows the corridor, not the crow's flight.
    assert u[cells(2.7), cells(7)] > 0 and u[cells(2.7), cells(7)] < u[cells(1.5), cells(7)]
    # A caller's mask that also covers the wall does not open a shortcut through it.
    wall = ~trav & (np.indices(trav.shape)[0] >= cells(2)) & (np.indices(trav.shape)[0] < cells(2.2))
    u2 = nav_potential(trav, zone | wall, RES, cutoff=10.0)
    assert np.array_equal(u, u2)
    assert not nav_potential(trav, np.zeros_like(trav), RES, 10.0).any()
    with pytest.raises(ValueError, match="success_mask"):
        nav_potential(trav, zone[:-1], RES, 10.0)


# ------------------------------------------------------------------------------- the example house
@pytest.fixture(scope="module")
def house():
    scene = load_scene(EXAMPLE_SCENE)
    return scene, scene_grids(scene), [o.category for o in scene.objects]


def test_house_potentials_for_the_toilet(house):
    scene, grids, cats = house
    cfg = PotentialsConfig()
    out = ground_truth_potentials(grids, "toilet", cats, cfg)
    assert out is not None
    u_topo, u_nav = out
    nav = traversable_space(grids, cfg)
    for u in out:
        assert u.dtype == np.float32 and u.shape == nav.shape
        assert u.min() >= 0 and u.max() <= 1 and (u[~nav] == 0).all()
    zone = goal_success_zone(grids, "toilet", cats)
    assert zone.any() and (u_nav[zone] == 1.0).all()
    near = ndimage.binary_dilation(zone, structure=np.ones((3, 3), dtype=bool))
    assert (u_nav[nav & ~near] < 1.0).all()
    # Every zone cell lies within 1 m (Euclidean, so also geodesic) of the toilet's footprint, give
    # or take the footprint-border cell the zone measures from, the one-cell offset of
    # sim.geodesic.geodesic_distance and FMM error on diagonals (~1.12 m seen).
    toilet = np.argwhere(grids.instance_map == cats.index("toilet"))
    for rc in np.argwhere(zone)[::25]:
        assert np.hypot(*(toilet - rc).T).min() * RES <= 1.0 + 3 * RES
    # Along the hall east of the bathroom door, 1 m farther is 1/cutoff_nav less.
    spec = grids.spec
    a, b = spec.world_to_cell([6.5, 3.7]), spec.world_to_cell([7.5, 3.7])
    assert u_nav[tuple(a)] - u_nav[tuple(b)] == pytest.approx(1 / cfg.cutoff_nav, abs=0.01)
    graph = topo_nodes(nav, RES, cfg)
    assert (u_topo[graph.nodes[:, 0].astype(int), graph.nodes[:, 1].astype(int)] == 1.0).all()
    # Reusing the scene's nodes gives the same fields; so does a second run.
    again = ground_truth_potentials(grids, "toilet", cats, cfg, graph=graph)
    assert np.array_equal(again[0], u_topo) and np.array_equal(again[1], u_nav)
    bed = ground_truth_potentials(grids, "bed", cats, cfg, u_topo=u_topo)
    assert bed[0] is u_topo and not np.array_equal(bed[1], u_nav)
    with pytest.raises(ValueError, match="u_topo"):
        ground_truth_potentials(grids, "bed", cats, cfg, u_topo=u_topo[:-1])


def test_goal_zone_is_the_union_of_every_instance_zone(house):
    # Three chairs: each instance's zone is found on a window round it; together they must equal
    # the zone of all chairs marched over the whole house.
    scene, grids, cats = house
    chairs = np.isin(grids.instance_map, [i for i, c in enumerate(cats) if c == "chair"])
    whole = success_zone(grids.navigable, grids.floor, chairs, RES, 1.0)
    zone = goal_success_zone(grids, "chair", cats)
    assert zone.any() and np.array_equal(zone, whole)


def test_house_without_the_goal_gives_none_and_bad_input_is_refused(house):
    scene, grids, cats = house
    assert ground_truth_potentials(grids, "cup", cats) is None  # no cup in this flat
    with pytest.raises(ValueError, match="unknown goal category"):
        ground_truth_potentials(grids, "unicorn", cats)
    with pytest.raises(ValueError, match="instance categories"):
        ground_truth_potentials(grids, "toilet", cats[:3])
