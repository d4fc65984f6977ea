"""The hierarchical planner (paper Sec. IV-D-c) and what both waypoint planners share.

``goal_location``: the goal object on the map if it has been seen (its cell nearest the agent), else
the argmax of Û_nav on its own grid (among equal maxima, the one nearest the agent; ``nav_estimate``).
``peak_contrast``: how far that peak stands above its surroundings, the agents' measure of how much
the field says (docs/agents.md).

``HierarchicalPlanner.plan``: the graph nodes nearest the agent and the goal (preferring nodes in
straight sight, with no known obstacle on the line), A* over the graph, and the first node on the
path that is not already within reach (nor behind the agent: it is nearer to the next waypoint, in
sight, than that node is) as the subgoal; past the last node, the goal itself.

``should_replan``: the replanning cadence (every N steps, or when the subgoal is reached); the model
runs only when it says so.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dipp.categories import NUM_CATEGORIES, category_channel
from dipp.config import PlannerConfig
from dipp.geometry.grid import GridSpec
from dipp.graph.astar import segment_clear
from dipp.graph.candidates import MAP_THRESHOLD, Traversability
from dipp.graph.topograph import TopoGraph


@dataclass(frozen=True)
class GoalEstimate:
    """Where the planner believes the goal is: world (x, y), and whether it was "seen" (the goal
    category is on the map) or read off the navigation "potential"."""

    xy: np.ndarray
    source: str

    @property
    def seen(self) -> bool:
        return self.source == "seen"


def goal_mask(semantic_map: np.ndarray, goal_category: int) -> np.ndarray:
    """The map cells of a category (by CATEGORIES index), as bool (H, W)."""
    if not 0 <= int(goal_category) < NUM_CATEGORIES:
        raise ValueError(f"goal_category {goal_category} is not a category index (0..{NUM_CATEGORIES - 1})")
    m = np.asarray(semantic_map)
    ch = category_channel(int(goal_category))
    if m.ndim != 3 or m.shape[0] <= ch:
        raise ValueError(f"goal_mask: expected a (C, H, W) map in MAP_CHANNELS layout, got shape {m.shape}")
    return m[ch] > MAP_THRESHOLD


def goal_location(semantic_map: np.ndarray, spec: GridSpec, goal_category: int, agent_xy,
                  u_nav: np.ndarray | None = None, u_nav_spec: GridSpec | None = None,
                  tie_tolerance: float = 1e-3) -> GoalEstimate:
    """The goal object's cell nearest the agent if the category is on the map, else the argmax of
    Û_nav (given on its own grid ``u_nav_spec``; the centre of its best cell); maxima within
    ``tie_tolerance`` of the best count as equal and the one nearest the agent wins, so a flat top
    (a whole success zone at 1) gives its nearest point rather than an arbitrary one."""
    agent_xy = np.asarray(agent_xy, dtype=float)
    mask = goal_mask(semantic_map, goal_category)
    if mask.any():
        cells = np.argwhere(mask)
        xy = spec.cell_to_world(cells)
        return GoalEstimate(xy[int(np.argmin(np.hypot(*(xy - agent_xy).T)))], "seen")
    if u_nav is None or u_nav_spec is None:
        raise ValueError("goal_location: the goal is not on the map, so Û_nav and its GridSpec are needed")
    return nav_estimate(u_nav, u_nav_spec, agent_xy, tie_tolerance)


def nav_estimate(u_nav: np.ndarray, u_nav_spec: GridSpec, agent_xy, tie_tolerance: float = 1e-3) -> GoalEstimate:
    """The argmax of Û_nav on its own grid (the centre of its best cell; among maxima within
    ``tie_tolerance``, the one nearest the agent), whatever the map holds."""
    u = np.asarray(u_nav, dtype=np.float32)
    if u.shape != tuple(u_nav_spec.shape):
        raise ValueError(f"nav_estimate: Û_nav of shape {u.shape} does not match its grid {u_nav_spec.shape}")
    # On Û_nav's own grid: bilinear resampling keeps the maxima at its cell centres, so the argmax
    # is the same without resampling 64 x 64 to 480 x 480.
    return GoalEstimate(_nearest_of_best(u, u_nav_spec, np.asarray(agent_xy, dtype=float), tie_tolerance),
                        "potential")


def peak_contrast(u_nav: np.ndarray, spec: GridSpec, peak_xy, allowed: np.ndarray | None = None,
                  radius_m: float = 3.0, floor: float = 0.05) -> float:
    """How far Û_nav's value at ``peak_xy`` stands above the mean of the cells around it: those
    within ``radius_m``, in ``allowed`` (default all) and at least ``floor`` (cells below it lie
    outside the house, where U_nav is 0, and would make any peak by a wall look sharp). 0 when no
    other cell qualifies: a lone spike says nothing about where the goal is."""
    u = np.asarray(u_nav, dtype=np.float64)
    if u.shape != tuple(spec.shape):
        raise ValueError(f"peak_contrast: Û_nav of shape {u.shape} does not match its grid {spec.shape}")
    rc = spec.world_to_cell(np.asarray(peak_xy, dtype=float))
    if not spec.contains_cell(rc):
        raise ValueError(f"peak_contrast: the peak {tuple(np.round(peak_xy, 2))} is off the field's grid")
    xy = spec.cell_to_world(np.indices(spec.shape).transpose(1, 2, 0))
    near = np.hypot(xy[..., 0] - peak_xy[0], xy[..., 1] - peak_xy[1]) <= radius_m
    near &= np.isfinite(u) & (u >= floor)
    if allowed is not None:
        near &= np.asarray(allowed, dtype=bool)
    near[rc[0], rc[1]] = False
    if not near.any():
        return 0.0
    return float(u[rc[0], rc[1]] - u[near].mean())


def _nearest_of_best(u: np.ndarray, spec: GridSpec, agent_xy: np.ndarray, tol: float) -> np.ndarray:
    finite = np.isfinite(u)
    if not finite.any():
        raise ValueError("potential has no finite value")
    best = np.max(u[finite])
    cells = np.argwhere(finite & (u >= best - tol))
    xy = spec.cell_to_world(cells)
    return xy[int(np.argmin(np.hypot(*(xy - agent_xy).T)))]


@dataclass(frozen=True)
class Subgoal:
    """A waypoint for the local planner."""

    xy: np.ndarray  # world (x, y)
    kind: str  # "node" (a graph node) or "goal" (the goal estimate itself)
    node_id: int | None
    path: tuple[int, ...]  # graph path from the agent's node to the goal's node (empty without one)
    goal: GoalEstimate
    reason: str  # "graph", "goal_within_reach", "no_graph_path", "empty_graph"


class HierarchicalPlanner:
    """Subgoals from the persistent graph (paper Sec. IV-D-c)."""

    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg or PlannerConfig()

    def plan(self, graph: TopoGraph, agent_xy, goal: GoalEstimate | np.ndarray,
             trav: Traversability | None = None) -> Subgoal:
        """The next subgoal from ``agent_xy`` towards ``goal`` (a GoalEstimate or world (x, y)).
        ``trav`` (optional) lets the nearest-node choice prefer nodes in straight sight."""
        goal = goal if isinstance(goal, GoalEstimate) else GoalEstimate(np.asarray(goal, dtype=float), "given")
        agent_xy = np.asarray(agent_xy, dtype=float)
        reach = self.cfg.subgoal_reach_m
        to_goal = Subgoal(goal.xy.copy(), "goal", None, (), goal, "empty_graph")
        if graph.num_nodes == 0:
            return to_goal
        # in sight: no known obstacle on the straight line (unknown space does not hide a node, and a
        # goal estimate right beside furniture still sees the nodes around it)
        sight = None if trav is None else ~trav.obstacle
        spec = None if trav is None else trav.spec
        start = graph.nearest_node(agent_xy, sight, spec)
        end = graph.nearest_node(goal.xy, sight, spec)
        path = graph.shortest_path(start, end)
        if path is None:
            return Subgoal(goal.xy.copy(), "goal", None, (), goal, "no_graph_path")
        # The waypoints in order: the path's nodes, then the goal. Skip those within reach, and those
        # the agent is already past: nearer (and in sight of) the next waypoint than they are.
        seq = [graph.position(i) for i in path] + [goal.xy]
        i = 0
        while i < len(path):
            here, nxt = seq[i], seq[i + 1]
            past = _dist(agent_xy, nxt) <= _dist(here, nxt) and (
                sight is None or segment_clear(sight, spec, agent_xy, nxt, outside=True))
            if _dist(agent_xy, here) > reach and not past:
                break
            i += 1
        if i == len(path):  # every node of the path is within reach or behind: head for the goal itself
            return Subgoal(goal.xy.copy(), "goal", None, tuple(path), goal, "goal_within_reach")
        return Subgoal(seq[i].copy(), "node", int(path[i]), tuple(path), goal, "graph")


def _dist(a, b) -> float:
    return float(np.hypot(*(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))))


def should_replan(steps_since_replan: int, subgoal_reached: bool, cfg: PlannerConfig | None = None,
                  has_subgoal: bool = True) -> bool:
    """The replanning cadence: replan when there is no subgoal yet, every ``replan_every_steps``
    steps, or (with ``replan_on_subgoal_reached``) as soon as the subgoal is reached."""
    cfg = cfg or PlannerConfig()
    if steps_since_replan < 0:
        raise ValueError(f"steps_since_replan must be >= 0, got {steps_since_replan}")
    return (not has_subgoal or steps_since_replan >= cfg.replan_every_steps
            or (cfg.replan_on_subgoal_reached and subgoal_reached))
