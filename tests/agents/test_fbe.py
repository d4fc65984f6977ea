"""FBE (nearest frontier) and the stop rule every map agent shares."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dipp.agents.base import AgentConfig, visible_goal_distance
from dipp.agents.fbe import FrontierAgent, nearest_frontier
from dipp.categories import CH_EXPLORED, CH_OBSTACLE, NUM_MAP_CHANNELS, category_index
from dipp.config import SensorConfig
from dipp.geometry.grid import GridSpec
from dipp.mapping.mapper import SemanticMap
from dipp.planning import STOP
from tests.agents.helpers import episode, run, spl_of


def test_fbe_finds_a_visible_goal(flat):
    # in the living room, facing the couch 2.6 m away
    ep = episode(flat, (3.0, 6.0), math.atan2(2.4, -1.0), "couch")
    agent = FrontierAgent()
    info, actions = run(flat, agent, ep, max_steps=60)
    assert info["success"] and actions[-1] == STOP
    assert spl_of(info, ep) > 0.6
    d = agent.diagnostics()
    assert d["steps"] == len(actions) and d["nodes"] is None
    assert d["timing"]["mapping"]["calls"] == len(actions)


def test_fbe_explores_to_a_goal_in_another_room(flat):
    # from bed2, facing its wall: the toilet is in the bathroom, reached through the hall
    ep = episode(flat, (6.6, 2.4), -math.pi / 2, "toilet")
    info, _ = run(flat, FrontierAgent(), ep, max_steps=250)
    assert info["success"], info


def test_stop_in_view_for_a_goal_standing_on_furniture(flat):
    # the tv stands on a cabinet, whose obstacle cells ring it on the map: the map-based distance
    # cannot reach it, success (measured through furniture) can; the agent stops on the view
    ep = episode(flat, (1.6, 6.7), math.pi, "tv")
    agent = FrontierAgent()
    info, _ = run(flat, agent, ep, max_steps=80)
    assert info["success"], info
    assert agent.stop_reason in ("view", "map")


def test_visible_goal_distance_is_the_horizontal_range():
    cfg = SensorConfig(width=9, height=5, hfov_deg=90.0)
    depth = np.full((5, 9), cfg.max_depth, dtype=np.float32)
    sem = np.full((5, 9), -1, dtype=np.int16)
    sem[2, 4], depth[2, 4] = 3, 2.0  # centre column: range = depth
    assert visible_goal_distance(depth, sem, 3, cfg) == pytest.approx(2.0)
    sem[2, 8], depth[2, 8] = 3, 1.0  # the last column's centre is 4 px off axis, fx = 4.5 px
    assert visible_goal_distance(depth, sem, 3, cfg) == pytest.approx(math.hypot(1.0, 4 / 4.5), rel=1e-6)
    assert visible_goal_distance(depth, sem, 3, cfg, min_pixels=2) == pytest.approx(2.0)
    assert visible_goal_distance(depth, sem, 3, cfg, min_pixels=3) == math.inf
    sem[0, 0] = 3  # no depth reading there (max_depth): not a point
    assert visible_goal_distance(depth, sem, 3, cfg, min_pixels=3) == math.inf
    with pytest.raises(ValueError, match="equal"):
        visible_goal_distance(depth, sem[:, :3], 3, cfg)


def _room_map(spec: GridSpec) -> SemanticMap:
    """A 4 x 4 m explored room with walls, open to the east through a gap (frontier there)."""
    data = np.zeros((NUM_MAP_CHANNELS,) + spec.shape, dtype=np.uint8)
    data[CH_EXPLORED, 20:100, 20:100] = 1
    wall = np.zeros(spec.shape, dtype=bool)
    wall[20:100, 20] = wall[20:100, 99] = wall[20, 20:100] = wall[99, 20:100] = True
    wall[50:70, 99] = False  # the gap: explored free cells beside unexplored ones
    data[CH_OBSTACLE][wall] = 1
    return SemanticMap(data, spec, [(2.0, 3.0, 0.0)])


def test_nearest_frontier_keeps_away_from_given_up_targets():
    spec = GridSpec((0.0, 0.0), 0.05, (120, 120))
    smap = _room_map(spec)
    pose = np.array([2.0, 3.0, 0.0])
    xy = nearest_frontier(smap, pose, 0.18, min_distance=1.0, min_cells=4)
    assert xy is not None and xy[0] > 4.8 and 2.4 < xy[1] < 3.6  # in the gap, east wall
    assert nearest_frontier(smap, pose, 0.18, min_distance=1.0, min_cells=4, exclude=[xy],
                            exclude_radius=2.0) is None
    # a frontier nearer than min_distance does not count
    assert nearest_frontier(smap, np.array([4.6, 3.0, 0.0]), 0.18, min_distance=3.0) is None


def test_a_frontier_that_stays_is_given_up_not_chased_forever():
    # the old agent re-chose a frontier it had "reached" every step and turned on the spot
    spec = GridSpec((0.0, 0.0), 0.05, (120, 120))
    smap = _room_map(spec)
    agent = FrontierAgent(AgentConfig())
    agent.on_reset()
    pose = np.array([2.0, 3.0, 0.0])
    first = agent.pick_frontier(smap, pose)
    agent._set_target(first)

    class Reached:  # what the local planner reports once the agent stands at it
        reached, reason, distance_to_goal = True, "at_goal", 0.0

    agent.after_plan(Reached())
    assert agent.target is None and agent.given_up == [first]
    # every frontier of this map is in that one gap: with all of it given up, the list is cleared
    # and the agent tries again rather than standing still
    again = agent.pick_frontier(smap, pose)
    assert again == first and agent.given_up == []


def test_fbe_refuses_bad_settings():
    with pytest.raises(ValueError, match="retarget_every"):
        FrontierAgent(retarget_every=0)
    with pytest.raises(ValueError, match="give_up_radius_m"):
        FrontierAgent(give_up_radius_m=-1)


def test_act_before_reset_is_refused():
    with pytest.raises(RuntimeError, match="reset"):
        FrontierAgent().act({"pose": np.zeros(3)})


def test_goal_must_be_a_goal_category(flat):
    ep = episode(flat, (3.0, 6.0), 0.0, "couch")
    bad = type(ep)(ep.episode_id, ep.scene_id, ep.start_position, ep.start_yaw, "sink", 1.0)
    with pytest.raises(ValueError, match="not a goal category"):
        FrontierAgent().reset(bad)
    assert category_index("sink") >= 6


def test_the_near_search_finds_the_frontier_the_whole_search_does(monkeypatch):
    # the frontier search marches only so far from the agent first: the same target as the whole
    # march, whether the nearest frontier lies within that distance or beyond it
    import dipp.agents.fbe as fbe

    spec = GridSpec((0.0, 0.0), 0.05, (120, 120))
    smap = _room_map(spec)
    for pose in (np.array([2.0, 3.0, 0.0]), np.array([4.2, 1.2, 0.0]), np.array([1.2, 1.2, 0.0])):
        for near_m in (1.5, 3.0):
            monkeypatch.setattr(fbe, "NEAR_SEARCH_M", near_m)
            near = nearest_frontier(smap, pose, 0.18, min_distance=1.0, min_cells=4)
            monkeypatch.setattr(fbe, "NEAR_SEARCH_M", None)
            assert near == nearest_frontier(smap, pose, 0.18, min_distance=1.0, min_cells=4)


def test_the_frontier_memo_marches_again_only_for_new_inputs(monkeypatch):
    import dipp.agents.fbe as fbe

    spec = GridSpec((0.0, 0.0), 0.05, (120, 120))
    smap = _room_map(spec)
    marches = []
    real = fbe.nearest_frontier
    monkeypatch.setattr(fbe, "nearest_frontier", lambda *a, **k: marches.append(1) or real(*a, **k))
    memo = fbe.FrontierMemo()
    kw = dict(agent_radius=0.18, min_distance=1.0, min_cells=4)
    pose = np.array([2.0, 3.0, 0.0])
    first = memo.nearest(smap, pose, **kw)
    assert first == real(smap, pose, **kw) and first is not None
    # the same map, the same cell (another spot and heading inside it), the same arguments: no march
    assert memo.nearest(smap, np.array([2.01, 3.01, 1.0]), **kw) == first and len(marches) == 1
    excluded = memo.nearest(smap, pose, exclude=[first], exclude_radius=0.5, **kw)
    assert excluded == real(smap, pose, exclude=[first], exclude_radius=0.5, **kw) and len(marches) == 2
    assert memo.nearest(smap, pose, **kw) == first and len(marches) == 2  # both answers are kept
    other_cell = np.array([3.0, 3.0, 0.0])
    assert memo.nearest(smap, other_cell, **kw) == real(smap, other_cell, **kw) and len(marches) == 3
    smap.data[CH_EXPLORED, 50:70, 100:110] = 1  # the map changes: everything is found again
    assert memo.nearest(smap, pose, **kw) == real(smap, pose, **kw) and len(marches) == 4
