import math

import numpy as np
import pytest

from dipp.categories import CH_OBSTACLE, category_channel, category_index
from dipp.config import PlannerConfig, TaskConfig
from dipp.geometry.geodesic import geodesic_distance, success_zone
from dipp.geometry.grid import GridSpec
from dipp.graph.candidates import dilate
from dipp.planning import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, FMMLocalPlanner
from tests.graph.helpers import agent_map, box_room, load_example, on_map
from tests.planning.kinematic import drive, fewest_steps, step

CHAIR = category_channel(category_index("chair"))
TOILET = category_channel(category_index("toilet"))


def _box_room_with_chair(center=(5.0, 4.0)):
    scene = box_room(6.0, 5.0, [{"category": "chair", "center": list(center), "size": [0.45, 0.45, 0.9]}])
    m, spec, grids, sc = agent_map(scene, center=(1.0, 1.0))
    return m, spec, on_map(grids.navigable, grids, spec), sc.objects[0]


def test_fmm_distance_measures_from_source_centres():
    free = np.ones((21, 21), dtype=bool)
    src = np.zeros_like(free)
    src[10, 10] = True
    d = geodesic_distance(free, src, 0.05)
    assert d[10, 10] == 0.0
    assert d[10, 11] == pytest.approx(0.05)  # a neighbour is one cell away, not zero
    assert d[10, 20] == pytest.approx(0.5, abs=0.05)
    free[:, 15] = False
    d = geodesic_distance(free, src, 0.05)
    assert np.isinf(d[10, 18])  # walled off


def test_fmm_distance_takes_the_callers_components():
    from scipy import ndimage

    rng = np.random.default_rng(3)
    free = rng.random((40, 50)) > 0.3
    src = np.zeros_like(free)
    src[[5, 30], [7, 40]] = True
    labels, _ = ndimage.label(free | src)
    for band in (None, 0.6):
        np.testing.assert_array_equal(geodesic_distance(free, src, 0.05, band, labels=labels),
                                      geodesic_distance(free, src, 0.05, band))
    with pytest.raises(ValueError, match="labels"):
        geodesic_distance(free, src, 0.05, labels=labels[:-1])


def test_empty_room_reaches_visible_goal_in_optimal_steps_within_two():
    m, spec, nav, chair = _box_room_with_chair()
    lo, hi = chair.corners().min(axis=0), chair.corners().max(axis=0)  # axis-aligned chair
    r = TaskConfig().agent_radius
    cfg = PlannerConfig()
    stop_at = TaskConfig().success_distance - cfg.stop_margin_m

    def zone(radius):
        def inside(x, y):
            dx = np.maximum(np.maximum(lo[0] - x, x - hi[0]), 0)
            dy = np.maximum(np.maximum(lo[1] - y, y - hi[1]), 0)
            return np.hypot(dx, dy) <= radius
        return inside

    def in_room(x, y):
        return (x >= r) & (x <= 6 - r) & (y >= r) & (y <= 5 - r)

    rng = np.random.default_rng(7)
    planner = FMMLocalPlanner(cfg, spec)
    goal = m[CHAIR] > 0
    excess = []
    while len(excess) < 10:
        start = np.array([rng.uniform(0.4, 5.6), rng.uniform(0.4, 4.6)])
        yaw = rng.uniform(-math.pi, math.pi)
        if zone(1.3)(*start):
            continue
        planner.reset()
        poses, actions, collisions = drive(planner, m, nav, (*start, yaw), goal, max_steps=80)
        assert actions[-1] == STOP and collisions == 0
        assert zone(1.0)(*poses[-1][:2])
        steps = len(actions) - 1
        # Optimal for the planner's own STOP rule (success distance less the margin), within 2 ...
        assert abs(steps - fewest_steps(start, yaw, zone(stop_at), in_room)) <= 2, (start, yaw, actions)
        # ... and the margin costs at most one more step against the task's 1 m.
        best = fewest_steps(start, yaw, zone(1.0), in_room)
        assert 0 <= steps - best <= 3, (start, yaw, actions, best)
        excess.append(steps - best)
    assert np.mean(np.abs(excess)) <= 2.0


def test_stop_only_inside_the_success_zone_behind_a_wall():
    # The toilet is 0.6 m from bed1 through the wall: in view on the map, close in a straight line,
    # but the way round is through two doors. STOP must wait for the bathroom.
    m, spec, grids, scene = agent_map(load_example())
    nav = on_map(grids.navigable, grids, spec)
    goal_cells = grids.semantic_map[TOILET].astype(bool)
    zone = on_map(success_zone(grids.navigable, grids.floor & ~grids.walls, goal_cells, 0.05, 1.0), grids, spec)
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    goal = m[TOILET] > 0
    stops = []

    def check(pose, action, info):
        if action == STOP:
            rc = spec.world_to_cell(pose[:2])
            stops.append(bool(zone[rc[0], rc[1]]))

    for start in [(3.3, 0.6, 0.0), (3.3, 1.2, math.pi / 2), (2.6, 3.7, 0.0), (5.0, 3.6, -math.pi / 2)]:
        planner.reset()
        poses, actions, _ = drive(planner, m, nav, start, goal, max_steps=150, on_step=check)
        assert actions[-1] == STOP, start
        if start[0] == 3.3:  # the walk went round through the doors, not through the wall
            assert len(actions) > 25
            assert any(p[1] > 3.0 for p in poses)
    assert stops and all(stops)


def test_stop_not_issued_without_permission_or_when_far():
    m, spec, nav, _ = _box_room_with_chair(center=(3.0, 2.5))
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    goal = m[CHAIR] > 0
    near = (3.0, 1.8, 0.0)  # 0.475 m from the chair's south face
    action, info = planner.plan(m, near, goal, stop_allowed=True)
    assert action == STOP and info.stop_distance <= 0.9
    action, info = planner.plan(m, near, goal, stop_allowed=False)
    assert action != STOP and info.stop_distance is None
    action, info = planner.plan(m, (0.5, 0.5, 0.0), goal, stop_allowed=True)
    assert action != STOP and info.stop_distance > 1.0


def test_turns_when_goal_is_off_heading_and_moves_when_ahead():
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 2.5))
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    goal = np.array([4.0, 2.5])
    assert planner.plan(m, (1.0, 2.5, 0.0), goal)[0] == MOVE_FORWARD
    assert planner.plan(m, (1.0, 2.5, math.radians(-60)), goal)[0] == TURN_LEFT
    assert planner.plan(m, (1.0, 2.5, math.radians(60)), goal)[0] == TURN_RIGHT
    action, info = planner.plan(m, (1.0, 2.5, 0.0), goal)
    assert info.short_term_goal is not None and info.short_term_goal[0] > 1.0
    assert info.distance_to_goal == pytest.approx(3.0, abs=0.1)
    assert not info.reached
    assert planner.plan(m, (3.5, 2.5, 0.0), goal)[1].reached


def test_window_gives_the_same_plan_as_the_whole_map():
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    goal = m[CHAIR] > 0
    small = FMMLocalPlanner(PlannerConfig(fmm_window_margin_m=2.0), spec)
    whole = FMMLocalPlanner(PlannerConfig(fmm_window_margin_m=None), spec)
    for pose in [(1.0, 1.0, 0.0), (1.0, 4.0, -1.0), (4.0, 1.0, 2.0)]:
        a1, i1 = small.plan(m, pose, goal, True)
        a2, i2 = whole.plan(m, pose, goal, True)
        assert a1 == a2
        assert i1.distance_to_goal == pytest.approx(i2.distance_to_goal, abs=1e-6)
        assert (i1.window[1] - i1.window[0]) * (i1.window[3] - i1.window[2]) < 480 * 480 / 4


def test_collision_map_gets_the_agent_round_an_unmapped_obstacle():
    # A box stands between the agent and the goal but is missing from the map: forward moves fail,
    # the collision map fills in, and the agent goes round.
    scene = box_room(6.0, 3.0, [{"category": "chair", "center": [5.3, 1.5], "size": [0.45, 0.45, 0.9]},
                                {"category": "cabinet", "center": [3.0, 1.5], "size": [0.4, 1.0, 1.0]}])
    m, spec, grids, sc = agent_map(scene, center=(1.0, 1.5))
    nav = on_map(grids.navigable, grids, spec)
    blind = m.copy()
    cab = sc.objects[1].corners()
    rc = spec.world_to_cell(np.array([[x, y] for x in np.arange(cab[:, 0].min() - 0.05, cab[:, 0].max() + 0.05, 0.02)
                                      for y in np.arange(cab[:, 1].min() - 0.05, cab[:, 1].max() + 0.05, 0.02)]))
    blind[CH_OBSTACLE][rc[:, 0], rc[:, 1]] = 0
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    poses, actions, collisions = drive(planner, blind, nav, (1.0, 1.5, 0.0), blind[CHAIR] > 0, max_steps=150)
    assert collisions >= 1
    assert planner.collision_map.any()
    assert actions[-1] == STOP
    final = poses[-1]
    assert np.hypot(final[0] - 5.3, final[1] - 1.5) < 1.3
    planner.reset()
    assert not planner.collision_map.any()


def test_record_collision_marks_the_strip_ahead():
    spec = GridSpec((0.0, 0.0), 0.05, (100, 100))
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    planner.record_collision((2.5, 2.5, 0.0))
    rows, cols = np.nonzero(planner.collision_map)
    xy = spec.cell_to_world(np.stack([rows, cols], axis=1))
    assert xy[:, 0].min() >= 2.5 + 0.05 - 0.026 and xy[:, 0].max() <= 2.5 + 0.05 + 0.1 + 0.026
    assert np.all(np.abs(xy[:, 1] - 2.5) <= 0.15 + 0.05)


def test_unreachable_goal_is_reported_not_crashed():
    spec = GridSpec((0.0, 0.0), 0.05, (80, 80))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[:, 40] = True  # a full wall
    planner = FMMLocalPlanner(PlannerConfig(fmm_window_margin_m=None), spec)
    action, info = planner.plan(obstacle, (1.0, 2.0, 0.0), np.array([3.0, 2.0]))
    assert info.reason == "fallback_nearest"  # it heads for the wall nearest the goal
    assert action in (MOVE_FORWARD, TURN_LEFT, TURN_RIGHT)
    assert info.short_term_goal[0] > 1.0


def test_bad_inputs_are_refused():
    spec = GridSpec((0.0, 0.0), 0.05, (40, 40))
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    free = np.zeros(spec.shape, dtype=bool)
    with pytest.raises(ValueError, match="outside the map"):
        planner.plan(free, (5.0, 5.0, 0.0), np.array([1.0, 1.0]))
    with pytest.raises(ValueError, match="empty"):
        planner.plan(free, (1.0, 1.0, 0.0), np.zeros(spec.shape, dtype=bool))
    with pytest.raises(ValueError, match="goal"):
        planner.plan(free, (1.0, 1.0, 0.0), np.array([9.0, 9.0]))
    with pytest.raises(ValueError, match="does not match"):
        planner.plan(np.zeros((10, 10), dtype=bool), (1.0, 1.0, 0.0), np.array([1.5, 1.0]))
    with pytest.raises(ValueError, match="GridSpec"):
        FMMLocalPlanner(PlannerConfig())


def test_kinematic_step_stops_at_walls():
    spec = GridSpec((0.0, 0.0), 0.05, (20, 20))
    nav = np.ones(spec.shape, dtype=bool)
    nav[:, 10:] = False  # x >= 0.5 m is blocked
    pose, hit = step(np.array([0.3, 0.5, 0.0]), MOVE_FORWARD, nav, spec)
    assert hit and pose[0] == pytest.approx(0.45)  # three 5 cm pieces, the fourth would enter the wall


def _two_rooms(gap_m: float, size=(24.0, 10.0)):
    """An obstacle mask (H, W) of ``size`` m at 5 cm: a wall across x = 12 m with one gap of ``gap_m``
    centred at y = 7 m."""
    spec = GridSpec((0.0, 0.0), 0.05, (int(size[1] / 0.05), int(size[0] / 0.05)))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[[0, -1], :] = obstacle[:, [0, -1]] = True
    wall = spec.world_to_cell((12.0, 0.0))[1]
    obstacle[:, wall:wall + 3] = True
    lo, hi = spec.world_to_cell((12.0, 7.0 - gap_m / 2))[0], spec.world_to_cell((12.0, 7.0 + gap_m / 2))[0]
    obstacle[lo:hi, wall:wall + 3] = False
    return obstacle, spec


def test_far_targets_are_marched_coarse_to_fine_close_to_the_fine_march():
    obstacle, spec = _two_rooms(gap_m=1.0)
    goal = np.array([20.0, 2.0])  # beyond the wall: the way leads up through the door at y = 7 m
    c2f = FMMLocalPlanner(PlannerConfig(), spec)
    fine = FMMLocalPlanner(PlannerConfig(coarse_beyond_m=None), spec)
    for pose in [(2.0, 2.0, 0.0), (6.0, 8.0, math.pi / 2), (10.0, 3.0, -2.0), (14.0, 8.0, 0.0)]:
        a1, i1 = c2f.plan(obstacle, pose, goal)
        a2, i2 = fine.plan(obstacle, pose, goal)
        assert i1.reason == i2.reason
        assert i1.distance_to_goal == pytest.approx(i2.distance_to_goal, rel=0.05), pose
        assert a1 == a2, pose
    # driven all the way, the coarse-to-fine agent takes as many steps as the fine one, within 3 %
    nav = ~dilate(obstacle, TaskConfig().agent_radius, 0.05)
    arrive = []
    for planner in (c2f, fine):
        poses, actions, collisions = drive(planner, obstacle, nav, (2.0, 2.0, 0.0), goal, stop_allowed=False,
                                           max_steps=300)
        near = np.flatnonzero(np.hypot(*(np.array(poses)[:, :2] - goal).T) < 0.5)
        assert collisions == 0 and len(near)
        arrive.append(int(near[0]))
    assert abs(arrive[0] - arrive[1]) <= 0.03 * arrive[1], arrive


def test_a_gap_too_narrow_for_coarse_blocks_is_marched_finely():
    # The gap leaves the agent's centre a path one or two cells wide: no block of 2 x 2 cells, let
    # alone 4 x 4, is wholly traversable in it, so the coarse grids see no way and the planner
    # marches the window finely, exactly as with coarse-to-fine off.
    obstacle, spec = _two_rooms(gap_m=0.5)
    goal = np.array([20.0, 2.0])
    c2f = FMMLocalPlanner(PlannerConfig(), spec)
    fine = FMMLocalPlanner(PlannerConfig(coarse_beyond_m=None), spec)
    a1, i1 = c2f.plan(obstacle, (2.0, 2.0, 0.0), goal)
    a2, i2 = fine.plan(obstacle, (2.0, 2.0, 0.0), goal)
    assert i2.reason in ("forward", "turn") and np.isfinite(i2.distance_to_goal)
    assert (a1, i1.distance_to_goal) == (a2, i2.distance_to_goal)


def test_coarse_to_fine_settings_are_checked():
    with pytest.raises(ValueError, match="coarse_factor"):
        PlannerConfig(coarse_factor=1)
    with pytest.raises(ValueError, match="fine_radius_m"):
        PlannerConfig(fine_radius_m=0.5)
    with pytest.raises(ValueError, match="coarse_beyond_m"):
        PlannerConfig(coarse_beyond_m=1.0)


def _marches(monkeypatch) -> list[int]:
    """Counts the planner's fast marches (one entry per call)."""
    import dipp.planning.fmm_local as fmm

    calls: list[int] = []

    def counted(*args, **kwargs):
        calls.append(1)
        return geodesic_distance(*args, **kwargs)

    monkeypatch.setattr(fmm, "geodesic_distance", counted)
    return calls


def test_a_kept_field_gives_the_fresh_plans_on_an_unchanging_map(monkeypatch):
    # in an empty room nothing changes between steps: the kept field is the field the planner
    # would march afresh, so every action is the same, at a fraction of the marches
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    goal = np.array([4.5, 3.5])
    runs = {}
    for keep in (0, 8):
        calls = _marches(monkeypatch)
        planner = FMMLocalPlanner(PlannerConfig(keep_field_steps=keep), spec)
        _, actions, _ = drive(planner, m[CH_OBSTACLE] > 0, nav, (1.0, 1.0, 0.0), goal, stop_allowed=False,
                              max_steps=25)
        runs[keep] = actions, len(calls)
    assert runs[8][0] == runs[0][0]
    assert runs[8][1] <= runs[0][1] / 3


def test_a_kept_field_goes_when_an_obstacle_is_mapped_on_its_path():
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    obstacle = m[CH_OBSTACLE] > 0
    planner = FMMLocalPlanner(PlannerConfig(keep_field_steps=8), spec)
    goal, pose = np.array([3.5, 1.0]), (1.0, 1.0, 0.0)
    _, first = planner.plan(obstacle, pose, goal)
    # a new obstacle far off the path (in the room's far corner) keeps the field ...
    corner = obstacle.copy()
    corner[spec.world_to_cell((1.0, 4.5))[0], spec.world_to_cell((1.0, 4.5))[1]] = True
    planner.plan(corner, pose, goal)
    assert planner._kept.age == 1
    # ... a wall across the path does not: the distance is marched afresh, round it
    wall = corner.copy()
    c = spec.world_to_cell((2.5, 0.0))[1]
    r0, r1 = spec.world_to_cell((0.0, 0.0))[0], spec.world_to_cell((0.0, 2.0))[0]
    wall[r0:r1, c] = True
    _, after = planner.plan(wall, pose, goal)
    assert planner._kept.age == 0
    assert after.distance_to_goal > first.distance_to_goal + 0.5


def test_the_traversable_cells_of_a_box_are_those_of_its_window():
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    from dipp.planning.fmm_local import _MapView

    planner = FMMLocalPlanner(PlannerConfig(), spec)
    view = _MapView(m, spec.shape)
    a = tuple(int(v) for v in spec.world_to_cell((4.7, 3.6)))  # beside the chair
    window = (a[0] - 40, a[0] + 30, a[1] - 50, a[1] + 20)
    whole = planner._traversable(view, window, a)
    for box in [(a[0] - 22, a[0] + 23, a[1] - 30, a[1] + 15), (a[0] - 5, a[0] + 5, window[2], window[3])]:
        part = planner._traversable(view, box, a, window)
        assert np.array_equal(part, whole[box[0] - window[0]:box[1] - window[0], box[2] - window[2]:box[3] - window[2]])


def test_descent_path_falls_to_the_source():
    from dipp.planning.fields import descent_path

    free = np.ones((30, 30), dtype=bool)
    free[5:25, 15] = False
    src = np.zeros_like(free)
    src[10, 25] = True
    d = geodesic_distance(free, src, 0.05)
    path = descent_path(d, (12, 5))
    assert tuple(path[0]) == (12, 5) and tuple(path[-1]) == (10, 25)
    assert np.all(np.diff(d[path[:, 0], path[:, 1]]) < 0)
    assert free[path[:, 0], path[:, 1]].all()



def _revealing_drive(cfg: PlannerConfig, monkeypatch, goal_xy, start, steps: int = 120):
    """Drive through the example flat with its walls and furniture coming on the map as the agent
    nears them (within 2.5 m of a pose it has stood at): (actions, banded marches, whole marches)."""
    import dipp.planning.fmm_local as fmm

    m, spec, grids, _ = agent_map(load_example())
    nav = on_map(grids.navigable, grids, spec)
    truth = m[CH_OBSTACLE] > 0
    seen = np.zeros_like(truth)
    rr, cc = np.indices(truth.shape)
    marches = {"banded": 0, "whole": 0}

    def counted(*args, max_distance=None, **kwargs):
        marches["whole" if max_distance is None else "banded"] += 1
        return geodesic_distance(*args, max_distance=max_distance, **kwargs)

    monkeypatch.setattr(fmm, "geodesic_distance", counted)
    obstacle = np.zeros_like(truth)

    def reveal(pose, *_):
        r, c = spec.world_to_cell(np.asarray(pose[:2]))
        seen[(rr - r) ** 2 + (cc - c) ** 2 <= (2.5 / spec.resolution) ** 2] = True
        obstacle[:] = truth & seen  # in place: the planner reads this array every step

    reveal(start)
    planner = FMMLocalPlanner(cfg, spec)
    _, actions, _ = drive(planner, obstacle, nav, start, np.asarray(goal_xy), stop_allowed=False,
                          max_steps=steps, on_step=reveal)
    return actions, marches


@pytest.mark.parametrize("keep", [0, 8])
def test_a_banded_march_gives_every_action_of_the_whole_one_as_walls_come_on_the_map(monkeypatch, keep):
    # the example flat from one bedroom to the far side of the living room, its walls mapped as the
    # agent comes near them: a longer way round them puts the agent beyond a band now and then
    start, goal = (2.5, 1.0, 0.0), (8.0, 8.0)
    runs = {}
    for band in (None, 1.0):
        cfg = PlannerConfig(march_band_m=band, keep_field_steps=keep, coarse_beyond_m=None)
        runs[band] = _revealing_drive(cfg, monkeypatch, goal, start)
    (whole_actions, whole_marches), (banded_actions, banded_marches) = runs[None], runs[1.0]
    assert banded_actions == whole_actions and len(whole_actions) > 40
    assert whole_marches["banded"] == 0 and banded_marches["banded"] > 10


def test_an_agent_put_beyond_the_band_is_marched_whole():
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    obstacle = m[CH_OBSTACLE] > 0
    cfg = PlannerConfig(march_band_m=0.2, coarse_beyond_m=None, reuse_exact_field=False)
    planner = FMMLocalPlanner(cfg, spec)
    goal, pose = np.array([3.5, 1.0]), (1.0, 1.0, 0.0)
    _, first = planner.plan(obstacle, pose, goal)
    # the first march to a target is banded by the straight line to it, the next by the agent's distance
    assert planner._banded == pytest.approx(1.5 * 2.5 + planner._read_margin + 0.2, abs=0.06)
    _, again = planner.plan(obstacle, pose, goal)
    assert planner._banded == pytest.approx(first.distance_to_goal + planner._read_margin + 0.2)
    assert again.distance_to_goal == pytest.approx(first.distance_to_goal)
    # a wall across the way makes it far longer than the band: marched whole, as a fresh planner does
    wall = obstacle.copy()
    c = spec.world_to_cell((2.5, 0.0))[1]
    r0, r1 = spec.world_to_cell((0.0, 0.0))[0], spec.world_to_cell((0.0, 3.5))[0]
    wall[r0:r1, c] = True
    action, after = planner.plan(wall, pose, goal)
    fresh_action, fresh = FMMLocalPlanner(cfg, spec).plan(wall, pose, goal)
    assert planner._banded is None and after.distance_to_goal > first.distance_to_goal + 1.0
    assert (action, after.distance_to_goal) == (fresh_action, fresh.distance_to_goal)
    with pytest.raises(ValueError, match="march_band_m"):
        PlannerConfig(march_band_m=-1.0)


@pytest.mark.parametrize("tries", [3, 1])
def test_a_first_march_round_a_long_wall_is_marched_again_farther_with_the_same_plan(monkeypatch, tries):
    import dipp.planning.fields as fields

    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    obstacle = m[CH_OBSTACLE] > 0
    c = spec.world_to_cell((2.5, 0.0))[1]
    r0, r1 = spec.world_to_cell((0.0, 0.0))[0], spec.world_to_cell((0.0, 3.5))[0]
    obstacle[r0:r1, c] = True  # the way from (1, 1) to (3.5, 1) leads round it, beyond 1.5 x 2.5 m
    goal, pose = np.array([3.5, 1.0]), (1.0, 1.0, 0.0)
    monkeypatch.setattr(fields, "FIRST_BAND_TRIES", tries)
    plans = {}
    for band in (None, 0.2):
        planner = FMMLocalPlanner(PlannerConfig(march_band_m=band, coarse_beyond_m=None), spec)
        plans[band] = planner.plan(obstacle, pose, goal)
        first = 1.5 * 2.5 + planner._read_margin + 0.2
        # the first band is too short; the second, twice as far, reaches the agent; with one try: whole
        if band is None or tries == 1:
            assert planner._banded is None
        else:
            assert planner._banded == pytest.approx(2 * first, abs=0.1)
    assert plans[0.2][1].distance_to_goal > 1.5 * 2.5 + 0.2
    assert (plans[0.2][0], plans[0.2][1].distance_to_goal) == (plans[None][0], plans[None][1].distance_to_goal)


def test_a_field_is_reused_only_where_it_is_exact(monkeypatch):
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    obstacle = m[CH_OBSTACLE] > 0
    cfg = PlannerConfig(coarse_beyond_m=None)
    planner = FMMLocalPlanner(cfg, spec)
    marches = []
    march = FMMLocalPlanner._march
    monkeypatch.setattr(FMMLocalPlanner, "_march", lambda self, *a, **k: marches.append(1) or march(self, *a, **k))
    goal, pose = np.array([4.5, 1.0]), (2.5, 1.0, 0.0)
    planner.plan(obstacle, pose, goal)
    planner.plan(obstacle, pose, goal)
    assert len(marches) == 1  # nothing changed: the field is read again
    # a wall behind the agent, farther from the goal than anything the step reads: still exact
    behind = obstacle.copy()
    r0, r1 = spec.world_to_cell((0.0, 1.5))[0], spec.world_to_cell((0.0, 4.5))[0]
    behind[r0:r1, spec.world_to_cell((0.5, 0.0))[1]] = True
    fresh = FMMLocalPlanner(PlannerConfig(coarse_beyond_m=None, reuse_exact_field=False), spec).plan(behind, pose, goal)
    action, plan = planner.plan(behind, pose, goal)
    assert len(marches) == 2 and (action, plan.distance_to_goal) == (fresh[0], fresh[1].distance_to_goal)
    # a wall across the way: marched again
    wall = behind.copy()
    r0, r1 = spec.world_to_cell((0.0, 0.0))[0], spec.world_to_cell((0.0, 3.5))[0]
    wall[r0:r1, spec.world_to_cell((3.5, 0.0))[1]] = True
    planner.plan(wall, pose, goal)
    assert len(marches) == 3


def test_reusing_exact_fields_takes_every_action_a_fresh_march_takes():
    """Obstacles appear round a driven agent, near and far: with reuse and without, step for step the
    same actions and distances, and some steps reuse."""
    m, spec, nav, _ = _box_room_with_chair(center=(5.0, 4.0))
    rng = np.random.default_rng(0)
    obstacle = m[CH_OBSTACLE] > 0
    goal = np.array([4.2, 3.6])
    planners = [FMMLocalPlanner(PlannerConfig(coarse_beyond_m=None, reuse_exact_field=r), spec) for r in (True, False)]
    pose, reused = (0.8, 0.8, 0.0), 0
    for _ in range(60):
        if rng.random() < 0.5:  # a few obstacle cells, anywhere in the room
            cells = rng.integers(0, spec.shape, size=(3, 2))
            obstacle[cells[:, 0], cells[:, 1]] = True
        marched = planners[0]._marched
        (a1, p1), (a2, p2) = (p.plan(obstacle, pose, goal) for p in planners)
        assert (a1, p1.distance_to_goal, p1.reason) == (a2, p2.distance_to_goal, p2.reason)
        reused += marched is not None and planners[0]._marched is marched
        pose, _ = step(pose, a1, nav & ~obstacle, spec)
    assert reused >= 5


def test_the_kept_dilation_matches_dilating_the_whole_window():
    from dipp.planning.fmm_local import _MapView

    spec = GridSpec(shape=(120, 140), resolution=0.05, origin=(0.0, 0.0))
    rng = np.random.default_rng(1)
    obstacle = rng.random(spec.shape) > 0.97
    kept = FMMLocalPlanner(PlannerConfig(), spec)
    window, agent = (10, 110, 5, 130), (60, 60)
    for i in range(12):
        if i % 3:  # obstacles appear and vanish in a patch, or nowhere
            r, c = rng.integers(10, 100), rng.integers(5, 120)
            obstacle[r:r + 6, c:c + 9] = rng.random((6, 9)) > 0.5
        got = kept._traversable(_MapView(obstacle, spec.shape), window, agent)
        fresh = FMMLocalPlanner(PlannerConfig(), spec)._traversable(_MapView(obstacle, spec.shape), window, agent)
        np.testing.assert_array_equal(got, fresh)


def test_the_kept_dilation_of_a_moving_window_matches_dilating_it_whole(monkeypatch):
    import dipp.planning.fields as fields
    from dipp.planning.fmm_local import _MapView

    spec = GridSpec(shape=(160, 180), resolution=0.05, origin=(0.0, 0.0))
    rng = np.random.default_rng(2)
    obstacle = rng.random(spec.shape) > 0.97
    kept = FMMLocalPlanner(PlannerConfig(), spec)
    reused = []
    keep = fields.kept_dilation
    monkeypatch.setattr(fields, "kept_dilation", lambda *a: (lambda g: reused.append(g is not None) or g)(keep(*a)))
    window, agent = [20, 120, 10, 130], (70, 70)
    for i in range(30):
        # the window moves by up to 3 cells a side, or jumps; it may touch the map's edge
        if i % 7 == 6:
            window = [int(rng.integers(0, 60)), 0, int(rng.integers(0, 50)), 0]
            window[1], window[3] = window[0] + 100, window[2] + 120
        else:
            window = [int(np.clip(v + rng.integers(-3, 4), lo, hi)) for v, lo, hi in
                      zip(window, (0, 60, 0, 70), (60, 160, 50, 180))]
        if i % 3:  # obstacles appear and vanish in a patch, or nowhere
            r, c = rng.integers(0, 150), rng.integers(0, 170)
            obstacle[r:r + 6, c:c + 9] = rng.random(obstacle[r:r + 6, c:c + 9].shape) > 0.5
        a = (int(np.clip(agent[0], window[0], window[1] - 1)), int(np.clip(agent[1], window[2], window[3] - 1)))
        got = kept._traversable(_MapView(obstacle, spec.shape), tuple(window), a)
        fresh = FMMLocalPlanner(PlannerConfig(), spec)._traversable(_MapView(obstacle, spec.shape), tuple(window), a)
        np.testing.assert_array_equal(got, fresh)
    assert len(reused) == 29 and sum(reused) == 29  # every window overlapped the last enough to keep its part
    box = (0, 40, 0, 40)  # one that does not: dilated whole
    assert keep(((100, 140, 100, 140), obstacle[100:140, 100:140], obstacle[100:140, 100:140]), box,
                obstacle[:40, :40], 7, lambda m: m) is None
