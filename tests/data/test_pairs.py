from dataclasses import replace

import numpy as np
import pytest

from dipp.categories import (
    CH_EXPLORED,
    CH_OBSTACLE,
    GOAL_CATEGORIES,
    NUM_ROOM_CLASSES,
    ROOM_OUTSIDE,
    ROOM_TYPES,
    ROOM_UNKNOWN,
    goal_index,
)
from dipp.config import DataConfig
from dipp.data.pairs import (
    nodes_to_pair_grid,
    pair_spec,
    pool,
    pool_classes,
    scene_targets,
    select_goals,
    snapshot_pairs,
)
from dipp.data.trajectories import FRONTIER, run_trajectory
from dipp.geometry.grid import GridSpec
from dipp.sim.env import ObjectNavEnv
from dipp.sim.procgen import generate_house
from dipp.sim.scene import scene_from_dict
from dipp.sim.world import world_from_scene
from tests.data.conftest import SMALL_HOUSES, chair_room

CFG = DataConfig()


@pytest.fixture(scope="module")
def house():
    world = world_from_scene(generate_house(0, SMALL_HOUSES), CFG.sim)
    targets = scene_targets(world, CFG.potentials, CFG.sim.task)
    env = ObjectNavEnv(world, CFG.sim)
    (snap,) = run_trajectory(world, env, FRONTIER, [25], np.random.default_rng(5), CFG)
    return world, targets, snap


def test_pool_rules():
    a = np.zeros((1, 4, 6), np.uint8)
    a[0, 0, 0] = 1  # one marked cell in the first 2 x 2 block
    a[0, 2:4, 4:6] = 1  # a full block
    np.testing.assert_array_equal(pool(a, 2, "max")[0], [[1, 0, 0], [0, 0, 1]])
    np.testing.assert_allclose(pool(a, 2, "mean")[0], [[0.25, 0, 0], [0, 0, 1]])
    assert pool(a, 2, "max").dtype == np.float32
    with pytest.raises(ValueError, match="blocks"):
        pool(a, 4, "max")
    with pytest.raises(ValueError, match="rule"):
        pool(a, 2, "median")


def test_nodes_land_on_their_pair_cell():
    scene = GridSpec((0.0, 0.0), 0.05, (100, 100))
    pairs = GridSpec((-1.0, -2.0), 0.25, (16, 8))
    # Scene cell (30, 10) has its centre at world (0.525, 1.525): pair (row, col) =
    # ((1.525 + 2) / 0.25 - 0.5, (0.525 + 1) / 0.25 - 0.5) = (13.6, 5.6). Cell (10, 90) is at x = 4.525,
    # pair column 22.1: outside the 8 columns, dropped.
    rc = nodes_to_pair_grid(np.array([[30.0, 10.0], [2.0, 10.0], [10.0, 90.0]]), scene, pairs)
    np.testing.assert_allclose(rc, [[13.6, 5.6], [8.0, 5.6]], atol=1e-5)
    assert rc.dtype == np.float32


def test_scene_targets_skip_absent_goals():
    world = world_from_scene(scene_from_dict(chair_room(), "chair-room"), CFG.sim)
    t = scene_targets(world, CFG.potentials, CFG.sim.task)
    assert t.goals == (goal_index("chair"),)
    assert set(t.absent) == set(range(len(GOAL_CATEGORIES))) - {goal_index("chair")}
    assert t.unreachable == ()
    assert t.u_topo.max() == pytest.approx(1.0) and t.u_nav[0].max() == pytest.approx(1.0)


def test_select_goals(house):
    _, targets, _ = house
    assert select_goals(targets, CFG, np.random.default_rng(0)) == list(targets.goals)
    two = replace(CFG, goals_per_snapshot=2)
    picks = [tuple(select_goals(targets, two, np.random.default_rng(s))) for s in range(20)]
    assert all(len(p) == 2 and set(p) <= set(targets.goals) and list(p) == sorted(p) for p in picks)
    assert len(set(picks)) > 1  # random subsets, not always the same two
    assert picks == [tuple(select_goals(targets, two, np.random.default_rng(s))) for s in range(20)]


def test_snapshot_pairs_match_the_complete_map_targets(house):
    world, targets, snap = house
    goals = list(targets.goals)
    p = snapshot_pairs(snap, targets, goals, CFG)
    s = CFG.pair_size
    assert p.map.shape == (19, s, s) and p.u_topo.shape == (s, s) and p.u_nav.shape == (len(goals), s, s)
    assert 0 <= p.map.min() and p.map.max() <= 1 and 0 <= p.u_nav.min() and p.u_nav.max() <= 1
    # The map is the agent's 5 cm map max-pooled 5 x 5.
    f = CFG.pool_factor
    expect = snap.map.data[CH_OBSTACLE].reshape(s, f, s, f).max(axis=(1, 3))
    np.testing.assert_array_equal(p.map[CH_OBSTACLE], expect)
    # The targets cover the whole house, seen or not: that is what the model must learn to predict.
    unseen = p.map[CH_EXPLORED] == 0
    assert (p.u_topo[unseen] > 0.2).sum() > 50
    # U_topo is pooled from the scene grid into the agent frame: each node's pair cell is near 1.
    assert len(p.nodes) > 0
    rc = np.rint(p.nodes).astype(int)
    assert np.median(p.u_topo[rc[:, 0], rc[:, 1]]) > 0.85
    # U_nav of a goal peaks (1) at its success zone, which lies where the world says it does.
    g = goals[0]
    zone_xy = world.grids.spec.cell_to_world(np.argwhere(world.success_zone(GOAL_CATEGORIES[g])))
    spec = pair_spec(snap.map.spec, CFG)
    zone_rc = spec.world_to_cell(zone_xy)
    inside = spec.contains_cell(zone_rc)
    assert inside.any()
    assert np.median(p.u_nav[0][zone_rc[inside, 0], zone_rc[inside, 1]]) > 0.9
    assert p.step == 25 and p.kind == FRONTIER and p.map_origin == snap.map.spec.origin
    with pytest.raises(ValueError, match="no U_nav"):
        snapshot_pairs(snap, targets, [99], CFG)


def test_pool_classes_takes_each_block_s_most_common_class():
    a = np.array([[1, 1, 2, 2],
                  [1, 3, 2, 0],
                  [255, 255, 4, 4],
                  [255, 5, 4, 0]], dtype=np.uint8)
    out = pool_classes(a, 2)
    # a 2-2 tie goes to the lower class; unknown counts only where nothing else is
    np.testing.assert_array_equal(out, [[1, 2], [5, 4]])
    np.testing.assert_array_equal(pool_classes(np.full((2, 2), 255, np.uint8), 2), [[255]])
    with pytest.raises(ValueError, match="does not split"):
        pool_classes(a, 3)


def test_snapshot_rooms_are_the_scene_s_rooms_seen_or_not(house):
    world, targets, snap = house
    p = snapshot_pairs(snap, targets, list(targets.goals), CFG)
    spec = pair_spec(snap.map.spec, CFG)
    # every traversable cell of the targets lies in a room, and it is the room the scene puts there
    trav = (p.u_topo > 0) | (p.u_nav.max(axis=0) > 0)
    assert (p.rooms[trav] > 0).all() and (p.room_ids[trav] > 0).all()
    scene = world.scene
    rc = np.argwhere(trav & (p.map[CH_EXPLORED] == 0))[::7]  # unseen cells too: the layout is dense
    assert len(rc) > 20
    agree = 0
    for r, c in rc:
        room = scene.room_of(tuple(spec.cell_to_world(np.array([[r, c]]))[0]))
        if room is not None:
            k = scene.rooms.index(room)
            agree += p.room_ids[r, c] == k + 1 and p.rooms[r, c] == 1 + ROOM_TYPES.index(room.type)
    assert agree >= 0.9 * len(rc)  # cells on a room border may pool to the neighbour
    # outside the house: outside
    assert (p.rooms[~trav] == ROOM_OUTSIDE).mean() > 0.5 and p.rooms.max() < NUM_ROOM_CLASSES


def test_a_scene_without_rooms_gives_unknown_rooms(house):
    _, targets, snap = house
    bare = replace(targets, rooms=None, room_types=())
    p = snapshot_pairs(snap, bare, list(bare.goals), CFG)
    assert (p.rooms == ROOM_UNKNOWN).all() and (p.room_ids == ROOM_UNKNOWN).all()
