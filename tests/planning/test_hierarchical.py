import numpy as np
import pytest
from shapely.geometry import Point, Polygon

from dipp.categories import category_channel, category_index
from dipp.config import GraphConfig, PlannerConfig, TaskConfig
from dipp.geometry.grid import GridSpec
from dipp.graph import TopoGraph, Traversability, extract_candidates
from dipp.graph.astar import segment_clear
from dipp.planning import FMMLocalPlanner, GoalEstimate, HierarchicalPlanner, goal_location, should_replan
from tests.graph.helpers import FLAT_NODES, agent_map, empty_map, gt_nav, gt_topo, load_example, on_map
from tests.planning.kinematic import step

BED = category_index("bed")


@pytest.fixture(scope="module")
def flat():
    m, spec, grids, scene = agent_map(load_example())
    trav = Traversability.from_map(m, spec, TaskConfig().agent_radius)
    u, fs = gt_topo(trav.free, spec, FLAT_NODES)
    graph = TopoGraph(GraphConfig(), scene="flat-2bed")
    graph.update(extract_candidates(u, fs, trav, GraphConfig(), coverage=1.0), trav)
    return m, spec, grids, scene, trav, graph


def _room(scene, xy):
    for room in scene.rooms:
        if Polygon(room.polygon).buffer(0.06).contains(Point(*xy)):
            return room.id
    return None


def test_subgoals_follow_the_corridor(flat):
    m, spec, grids, scene, trav, graph = flat
    planner = HierarchicalPlanner(PlannerConfig())
    agent, goal = np.array([3.0, 1.0]), np.array([8.0, 2.6])  # bed1 to bed2, rooms 2 m apart
    no_wall = ~on_map(grids.walls, grids, spec)
    subgoals = []
    for _ in range(12):
        sg = planner.plan(graph, agent, goal, trav)
        if subgoals and subgoals[-1].kind == "node" and sg.kind == "node":
            assert graph.graph.has_edge(subgoals[-1].node_id, sg.node_id)  # node to node along edges
        assert segment_clear(no_wall, spec, agent, sg.xy)  # no leg crosses a wall
        subgoals.append(sg)
        agent = sg.xy  # the local planner gets there
        if sg.kind == "goal":
            break
    assert subgoals[-1].kind == "goal" and np.allclose(subgoals[-1].xy, goal)
    rooms = [_room(scene, s.xy) for s in subgoals]
    assert "bath" not in rooms
    hall = [s.xy for s, r in zip(subgoals, rooms) if r == "hall"]
    assert len(hall) >= 2  # it walks the hallway node by node ...
    assert np.all(np.diff([p[0] for p in hall]) > 0)  # ... eastwards, never back
    assert rooms.index("hall") < rooms.index("bed2")
    assert all(s.reason in ("graph", "goal_within_reach") for s in subgoals)


def test_hierarchical_and_fmm_drive_from_bed1_to_bed2_through_the_hall(flat):
    m, spec, grids, scene, trav, graph = flat
    nav = on_map(grids.navigable, grids, spec)
    planner, local = HierarchicalPlanner(PlannerConfig()), FMMLocalPlanner(PlannerConfig(), spec)
    pose, goal = np.array([3.0, 1.0, np.pi]), np.array([8.0, 2.6])
    sg, since, visited = None, 0, []
    for _ in range(120):
        if sg is None or should_replan(since, np.hypot(*(pose[:2] - sg.xy)) <= planner.cfg.subgoal_reach_m,
                                       planner.cfg):
            sg, since = planner.plan(graph, pose[:2], goal, trav), 0
        action, info = local.plan(m, pose, sg.xy, stop_allowed=False)
        pose, collided = step(pose, action, nav, spec)
        since += 1
        visited.append(_room(scene, pose[:2]))
        if sg.kind == "goal" and np.hypot(*(pose[:2] - goal)) < 0.5:
            break
    assert np.hypot(*(pose[:2] - goal)) < 0.5
    assert "bath" not in visited and "hall" in visited


def test_no_graph_path_or_empty_graph_falls_back_to_the_goal():
    spec = GridSpec((0.0, 0.0), 0.05, (60, 120))
    trav = Traversability.from_masks(np.zeros(spec.shape, dtype=bool), spec, 0.0)
    planner = HierarchicalPlanner()
    goal = np.array([5.5, 1.5])
    assert planner.plan(TopoGraph(), [0.5, 0.5], goal, trav).reason == "empty_graph"
    g = TopoGraph(GraphConfig(edge_max_length_m=2.0))
    g.update(np.array([[0.5, 1.5], [5.0, 1.5]]), trav)  # too far apart to be joined
    assert g.num_edges == 0
    sg = planner.plan(g, [0.6, 1.4], goal, trav)
    assert sg.kind == "goal" and sg.reason == "no_graph_path" and np.allclose(sg.xy, goal)
    g2 = TopoGraph(GraphConfig())
    g2.update(np.array([[0.5, 1.5], [2.5, 1.5], [4.5, 1.5]]), trav)
    sg = planner.plan(g2, [0.55, 1.5], goal)
    assert sg.kind == "node" and sg.node_id == 1  # node 0 is within reach: skipped
    sg = planner.plan(g2, [4.4, 1.5], goal)
    assert sg.kind == "goal" and sg.reason == "goal_within_reach"


def test_goal_location_seen_or_from_the_navigation_potential(flat):
    m, spec, grids, scene, trav, graph = flat
    agent = np.array([4.5, 3.7])
    seen = goal_location(m, spec, BED, agent)
    assert seen.seen and _room(scene, seen.xy) in ("bed1", "bed2")
    bed_cells = spec.cell_to_world(np.argwhere(m[category_channel(BED)] > 0))
    assert np.hypot(*(seen.xy - agent)) == pytest.approx(np.hypot(*(bed_cells - agent).T).min())
    unseen = m.copy()
    unseen[category_channel(BED)] = 0
    u_nav, fs = gt_nav(grids, scene, spec, "bed")
    est = goal_location(unseen, spec, BED, agent, u_nav, fs)
    assert est.source == "potential" and not est.seen
    # the flat top of U_nav is the success zone: its point nearest the agent is chosen
    assert _room(scene, est.xy) in ("bed1", "bed2", "hall")
    assert np.hypot(*(est.xy - agent)) < 2.5
    with pytest.raises(ValueError, match="nav"):
        goal_location(unseen, spec, BED, agent)
    with pytest.raises(ValueError, match="category"):
        goal_location(m, spec, 99, agent)


def test_goal_location_ties_go_to_the_nearest():
    spec = GridSpec((0.0, 0.0), 0.05, (80, 80))
    fs = GridSpec(spec.origin, 0.5, (8, 8))
    u = np.zeros(fs.shape)
    u[1, 1] = u[6, 6] = 1.0
    m = empty_map(spec)
    near_low = goal_location(m, spec, 0, [0.5, 0.5], u, fs)
    near_high = goal_location(m, spec, 0, [3.5, 3.5], u, fs)
    assert near_low.xy[0] < 1.5 and near_high.xy[0] > 2.5
    assert isinstance(near_low, GoalEstimate)


def test_replanning_cadence():
    cfg = PlannerConfig(replan_every_steps=10)
    assert should_replan(0, False, cfg, has_subgoal=False)
    assert not should_replan(9, False, cfg)
    assert should_replan(10, False, cfg)
    assert should_replan(3, True, cfg)
    assert not should_replan(3, True, PlannerConfig(replan_every_steps=10, replan_on_subgoal_reached=False))
    with pytest.raises(ValueError):
        should_replan(-1, False, cfg)
    with pytest.raises(ValueError, match="replan_every_steps"):
        PlannerConfig(replan_every_steps=0)


def test_peak_contrast_tells_a_true_peak_from_a_flat_field():
    from dipp.planning.hierarchical import peak_contrast

    spec = GridSpec((0.0, 0.0), 0.25, (64, 64))  # 16 m
    xy = spec.cell_to_world(np.indices(spec.shape).transpose(1, 2, 0))
    peak = spec.cell_to_world((32, 32))
    d = np.hypot(xy[..., 0] - peak[0], xy[..., 1] - peak[1])
    cone = np.clip(1.0 - d / 10.0, 0.0, 1.0)  # U_nav's shape round a goal (Eq. 4, cutoff 10 m)
    c = peak_contrast(cone, spec, peak, radius_m=3.0)
    assert c == pytest.approx(0.2, abs=0.02)  # 2/3 of the radius of slope: the docs' figure
    flat = np.full(spec.shape, 0.4)
    assert peak_contrast(flat, spec, peak) == pytest.approx(0.0)
    # cells below the floor (outside the house) do not make a peak by a wall look sharp
    walled = np.where(xy[..., 0] > peak[0] + 0.2, 0.0, 0.4)
    walled[32, 32] = 0.42
    assert peak_contrast(walled, spec, peak) == pytest.approx(0.02, abs=1e-6)
    # nothing around it: a lone spike says nothing
    spike = np.zeros(spec.shape)
    spike[32, 32] = 1.0
    assert peak_contrast(spike, spec, peak) == 0.0
