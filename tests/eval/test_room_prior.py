"""The privileged room-prior references: rates over houses, the room raster, the picks."""

import numpy as np
import pytest

from dipp.categories import GOAL_CATEGORIES, ROOM_TYPES
from dipp.eval.room_prior import (
    goal_room_pick,
    goal_rooms,
    room_middle,
    room_raster,
    room_type_field,
    room_type_pick,
    room_type_rates,
)
from dipp.geometry.grid import GridSpec
from dipp.sim.scene import scene_from_dict

BED, TOILET, TV = (GOAL_CATEGORIES.index(n) for n in ("bed", "toilet", "tv"))


def three_rooms() -> object:
    """Two 4 x 3 m bedrooms side by side (a bed in the first only) and a 4 x 3 m bathroom with a toilet."""
    def room(i, kind):
        return {"id": f"r{i}", "type": kind, "polygon": [[4 * i, 0], [4 * i + 4, 0], [4 * i + 4, 3], [4 * i, 3]]}

    return scene_from_dict({
        "format": "dipp-scene/1", "name": "three",
        "rooms": [room(0, "bedroom"), room(1, "bedroom"), room(2, "bathroom")],
        "doors": [{"rooms": ["r0", "r1"], "center": [4, 1.5], "width": 0.9},
                  {"rooms": ["r1", "r2"], "center": [8, 1.5], "width": 0.9}],
        "objects": [{"category": "bed", "center": [1.5, 1.5], "size": [1.6, 2.0, 0.5]},
                    {"category": "toilet", "center": [11.5, 0.5], "size": [0.4, 0.7, 0.75]}]})


def test_room_type_rates_count_the_rooms_of_each_type_that_hold_the_goal():
    rates = room_type_rates([three_rooms()])
    bedroom, bathroom, kitchen = (ROOM_TYPES.index(t) for t in ("bedroom", "bathroom", "kitchen"))
    assert rates[BED, bedroom] == 0.5  # one bedroom of two
    assert rates[TOILET, bathroom] == 1.0 and rates[TOILET, bedroom] == 0.0
    assert rates[BED, kitchen] == 0.0  # a type never seen reads 0, not NaN
    assert rates[TV].sum() == 0.0


def test_room_raster_places_the_rooms_on_the_grid():
    spec = GridSpec((-1.0, 0.0), 0.5, (6, 28))  # 14 m wide from x = -1: one metre outside each end
    rooms = room_raster(three_rooms(), spec)
    assert rooms.shape == (6, 28)
    assert (rooms[:, :2] == -1).all() and (rooms[:, -2:] == -1).all()
    assert (rooms[:, 2:10] == 0).all() and (rooms[:, 10:18] == 1).all() and (rooms[:, 18:26] == 2).all()


def test_picks_follow_the_room_type_then_the_nearest_room():
    scene = three_rooms()
    spec = GridSpec((0.0, 0.0), 0.5, (6, 24))
    rooms, types = room_raster(scene, spec), [r.type for r in scene.rooms]
    rates = room_type_rates([scene])
    everywhere = np.ones(rooms.shape, bool)
    r, c = room_type_pick(rooms, types, rates[TOILET], everywhere, agent_cell=(3, 1))
    assert rooms[r, c] == 2 and 2 <= r <= 3  # the bathroom's middle row
    # both bedrooms rate 0.5 for a bed: the nearer one to the agent wins
    assert rooms[room_type_pick(rooms, types, rates[BED], everywhere, agent_cell=(3, 13))] == 1
    assert rooms[room_type_pick(rooms, types, rates[BED], everywhere, agent_cell=(3, 1))] == 0
    # the goal-room oracle knows the bed is in room 0 wherever the agent stands
    assert goal_rooms(scene, BED) == {0}
    assert rooms[goal_room_pick(rooms, {0}, everywhere, agent_cell=(3, 22))] == 0
    # a room with no candidate cell is not picked; none at all gives None
    not_r0 = rooms != 0
    assert goal_room_pick(rooms, {0}, not_r0, agent_cell=(3, 1)) is None
    assert room_type_pick(rooms, types, rates[BED], np.zeros(rooms.shape, bool), agent_cell=(3, 1)) is None


def test_room_middle_is_the_candidate_deepest_in_the_room():
    rooms = np.zeros((7, 9), int)
    rooms[:, 7:] = 1
    all_cells = np.ones(rooms.shape, bool)
    assert room_middle(rooms, 0, all_cells) == (3, 3)
    left_only = all_cells.copy()
    left_only[:, 2:] = False  # only the two left columns may be guessed
    r, c = room_middle(rooms, 0, left_only)
    assert c == 1 and r == 3


def test_room_type_field_paints_each_room_with_its_type_rate_and_zero_outside():
    scene = three_rooms()
    spec = GridSpec((-1.0, 0.0), 0.5, (6, 28))
    rooms = room_raster(scene, spec)
    field = room_type_field(rooms, [r.type for r in scene.rooms], room_type_rates([scene])[BED])
    assert field[0, 0] == 0.0 and field[3, 5] == pytest.approx(0.5) and field[3, 22] == 0.0
    assert field[3, 12] == pytest.approx(0.5)  # the other bedroom: the type's rate, not its contents


def _pair_in_three_rooms(explored_cols: int) -> tuple[dict, dict]:
    """A pair on a 0.5 m grid over the three rooms: the first ``explored_cols`` columns explored, the toilet
    the goal, its success zone (U_nav = 1) the bathroom's right half, U_nav 0.5 on every other room cell."""
    from dipp.categories import CH_EXPLORED, NUM_MAP_CHANNELS

    m = np.zeros((NUM_MAP_CHANNELS, 6, 24), np.float32)
    m[CH_EXPLORED, :, :explored_cols] = 1
    nav = np.full((6, 24), 0.5, np.float32)
    nav[:, 20:] = 1.0
    item = {"map": m, "goal": TOILET, "target": np.stack([np.zeros_like(nav), nav])}
    info = {"map_origin": (0.0, 0.0), "cell_size": 0.5, "pose": np.array([1.0, 1.5, 0.0])}
    return item, info


def test_scored_guesses_read_the_zone_at_the_guess_and_over_its_room():
    from dipp.eval.room_prior import room_guesses, score_guesses

    scene = three_rooms()
    item, info = _pair_in_three_rooms(8)  # the first bedroom explored
    g = room_guesses(item, info, scene, room_type_rates([scene]), cutoff_nav=10.0)
    assert g.picks["room_type"] == g.picks["goal_room"] == (2, 19)  # the bathroom's middle, left of the zone
    assert g.goal_room_unseen and not g.unseen[:, :8].any()
    row = score_guesses(g, fallback=0.1)
    assert row["room_type_hit"] == 0.0 and row["goal_room_hit"] == 0.0
    assert row["room_type_room_mean"] == pytest.approx(0.5)  # half the bathroom is in the zone
    # the zone (score 1) against the other unseen cells: the second bedroom scores 0, the bathroom's left half ties
    assert row["room_type_auc"] == pytest.approx((48 + 0.5 * 24) / 72)
    assert not row["room_type_no_room"]

    item, info = _pair_in_three_rooms(24)  # everything explored: no room to guess in, the fallback is scored
    row = score_guesses(room_guesses(item, info, scene, room_type_rates([scene]), 10.0), fallback=0.1)
    assert row["room_type_no_room"] and row["goal_room_no_room"]
    assert row["room_type_hit"] == row["goal_room_room_mean"] == 0.1


def test_a_scene_that_does_not_lie_under_the_pair_is_refused():
    from dipp.eval.room_prior import check_scene_matches, room_guesses

    scene = three_rooms()
    item, info = _pair_in_three_rooms(8)
    check_scene_matches(room_guesses(item, info, scene, room_type_rates([scene]), 10.0), "three", "pair 0")
    info = {**info, "map_origin": (-3.0, 0.0)}  # the same pair placed 3 m off: a quarter of it outside the house
    g = room_guesses(item, info, scene, room_type_rates([scene]), 10.0)
    assert g.in_rooms == pytest.approx(0.75)
    with pytest.raises(ValueError, match="scene three does not match the pair: 75%"):
        check_scene_matches(g, "three", "pair 0")
