"""Frontier-Based Exploration (Yamauchi 1997), the paper's FBE baseline (Table I): go to the nearest
frontier of the agent's own map until the goal category appears on it, then go to the goal and stop.
Same mapper, local planner and stop rule as DIPP, so the comparison isolates the choice of where to go.

The nearest frontier is chosen by geodesic distance over the space the agent's centre can occupy,
among frontier cells that are
- part of a frontier group of at least ``min_frontier_cells`` cells (single cells beside furniture
  are mapping specks: the floor behind them is never seen, so they never go away);
- farther than the local planner's reach (``subgoal_reach_m``, with a margin): a target that is
  "reached" the moment it is chosen would be dropped and chosen again, and the agent would spin;
- not near a target given up before. A target is given up when the agent reached it but the
  frontier there remained (it cannot be observed from where the agent can stand), when the local
  planner finds it unreachable or makes no progress towards it, or when the agent has not come
  closer to it in ``stall_steps`` steps (Yamauchi's inaccessible-frontier list). When every frontier
  is excluded the list is cleared once, so the agent retries rather than stands still.

A search on the same map from the same cell with the same arguments as an earlier one is answered
again without marching (``FrontierMemo``): the same frontier, at no cost.

Those rules fix episodes in which the agent spun in place for hundreds of steps: the old rule took
frontier cells 0.5 m away, which the local planner counted as reached at once (a goal cell inside the
obstacles' dilation ring is grown to the agent), so the same frontier was dropped and re-chosen every
step while the agent turned on the spot.
"""

from __future__ import annotations

import math
from dataclasses import asdict, replace
from typing import Any

import numpy as np
from scipy import ndimage

from dipp.agents.base import AgentConfig, MapAgent
from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.config import FrontierConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import GridSpec
from dipp.graph.candidates import dilate
from dipp.mapping.frontier import frontier_mask
from dipp.mapping.mapper import SemanticMap

_EIGHT = np.ones((3, 3), dtype=bool)
# The nearest frontier is looked for within this distance first (the march costs the cells it reaches)
# and over the whole map only when none is there: the same frontier either way.
NEAR_SEARCH_M = 5.0
FRONTIER_REACH_MARGIN_M = 0.25  # frontier cells nearer than the planner's reach plus this do not count
BACK_OFF_M = 0.5  # with nothing left to explore, a goal given up while blocked is retried this far from there


class FrontierAgent(MapAgent):
    name = "fbe"

    def __init__(self, cfg: AgentConfig | None = None, frontier_cfg: FrontierConfig | None = None, **overrides):
        """``overrides``: FrontierConfig fields, each replacing ``frontier_cfg``'s (a wrong name is an error)."""
        super().__init__(cfg)
        self.frontier_cfg = f = replace(frontier_cfg or FrontierConfig(), **overrides)
        self.min_frontier_m = (self.cfg.planner.subgoal_reach_m + FRONTIER_REACH_MARGIN_M if f.min_frontier_m is None
                               else float(f.min_frontier_m))  # resolved: the one field that depends on the planner

    def settings(self) -> dict[str, Any]:
        """The FrontierConfig in effect, min_frontier_m resolved."""
        return {**asdict(self.frontier_cfg), "min_frontier_m": self.min_frontier_m}

    def on_reset(self) -> None:
        self.frontier_memo = FrontierMemo()
        self.target: tuple[float, float] | None = None
        self.since_target = 0
        self.given_up: list[tuple[float, float]] = []
        self._stuck_at: tuple[float, float] | None = None  # where a blocked approach to the goal ended

    def on_retarget(self, keep_memory: bool) -> None:
        """A new goal: the target afresh; the frontiers given up (ones it could not observe or reach,
        whatever the goal) kept with ``keep_memory``."""
        self.target = None
        self.since_target = 0
        self._stuck_at = None
        if not keep_memory:
            self.given_up = []

    def choose_target(self, smap: SemanticMap, pose: np.ndarray, observation):
        self.since_target += 1
        if self.target is None or self.since_target >= self.frontier_cfg.retarget_every:
            if self.target is not None:
                self.count_replan("cadence")  # a target given up was counted by its cause
            self._set_target(self.pick_frontier(smap, pose))
            if self.note_target(self.target):
                # two frontiers chosen in turn (A B A B): give this one up, take the next nearest
                self._give_up("oscillation")
                self._set_target(self.pick_frontier(smap, pose))
        if self.target is None:
            # nothing left to explore: a goal given up on the map is tried again, else look around
            # (a point to the side turns the agent on the spot; one ahead would drive it into
            # whatever it faces). Given up while blocked, it is retried only once the agent has
            # backed off BACK_OFF_M (a point behind it): pushed again from where it stuck, the
            # approach would press on against what the map does not show.
            if self._stuck_at is None and self.blocked_run > 0 and self.goal_given_up():
                self._stuck_at = (float(pose[0]), float(pose[1]))
            if self._stuck_at is not None:
                if math.hypot(pose[0] - self._stuck_at[0], pose[1] - self._stuck_at[1]) < BACK_OFF_M:
                    return (float(pose[0]) - np.cos(pose[2]), float(pose[1]) - np.sin(pose[2]))
                self._stuck_at = None
            self.retry_given_up_goal()
            return (float(pose[0]) + np.cos(pose[2] + np.pi / 2), float(pose[1]) + np.sin(pose[2] + np.pi / 2))
        return self.target

    def pick_frontier(self, smap: SemanticMap, pose: np.ndarray) -> tuple[float, float] | None:
        """The frontier target now (the list of given-up targets is cleared once when it hides all)."""
        with self.stage("frontiers"):
            return self._pick_frontier(smap, pose)

    def _pick_frontier(self, smap: SemanticMap, pose: np.ndarray) -> tuple[float, float] | None:
        kw = dict(agent_radius=self.cfg.sim.task.agent_radius, min_distance=self.min_frontier_m,
                  min_cells=self.frontier_cfg.min_frontier_cells, clear_radius_m=self.cfg.planner.agent_clear_radius_m)
        target = self.frontier_memo.nearest(smap, pose, exclude=self.given_up,
                                        exclude_radius=self.frontier_cfg.give_up_radius_m, **kw)
        if target is None and self.given_up:
            self.given_up.clear()
            target = self.frontier_memo.nearest(smap, pose, **kw)
        return target

    def _set_target(self, target: tuple[float, float] | None) -> None:
        self.restart_progress_if_new(self.target, target)
        self.target, self.since_target = target, 0

    def after_plan(self, plan) -> None:
        if self.target is None:
            return
        since_progress = self.note_progress(plan.distance_to_goal)
        # reached, unreachable, no heading makes progress, or no progress for a while: give it up,
        # so the frontier there is not chosen again (a reached one that remains is unobservable)
        if plan.reached:
            self._give_up("reached")
        elif plan.reason in ("unreachable", "at_goal"):
            self._give_up(plan.reason)
        elif since_progress >= self.frontier_cfg.stall_steps:
            self._give_up("no_progress")

    def give_up_target(self, cause: str) -> None:
        if self.target is not None:
            self._give_up(cause)

    def _give_up(self, cause: str) -> None:
        assert self.target is not None
        self.given_up.append(self.target)
        self.note_given_up(cause)
        self._set_target(None)


class FrontierMemo:
    """``nearest_frontier`` answered again without a march where its inputs are those of an earlier call on
    the same map: it is a pure function of the map's obstacle and explored channels, its grid, the agent's
    cell and the other arguments. With nothing left to explore the agent looks around on the spot and
    searches every step over a map that no longer changes (on val-v2, 285 of one 500-step episode's 319
    searches, 24 ms each)."""

    def __init__(self):
        self._maps: tuple[np.ndarray, np.ndarray] | None = None  # the channels the answers were found on
        self._answers: dict[tuple, tuple[float, float] | None] = {}

    def nearest(self, smap: SemanticMap, pose: np.ndarray, **kw: Any) -> tuple[float, float] | None:
        obstacle, explored = smap.data[CH_OBSTACLE], smap.data[CH_EXPLORED]
        last = self._maps
        if last is None or not (np.array_equal(last[0], obstacle) and np.array_equal(last[1], explored)):
            self._maps, self._answers = (obstacle.copy(), explored.copy()), {}
        spec = smap.spec
        key = (tuple(map(float, spec.origin)), tuple(spec.shape), float(spec.resolution),
               tuple(int(v) for v in spec.world_to_cell(np.asarray(pose)[:2])),
               tuple(sorted((k, _hashable(v)) for k, v in kw.items())))
        if key not in self._answers:
            self._answers[key] = nearest_frontier(smap, pose, **kw)
        return self._answers[key]


def _hashable(value: Any) -> Any:
    """A keyword argument of nearest_frontier as a dict key (the exclude list: a tuple of (x, y))."""
    if isinstance(value, list | tuple | np.ndarray):
        return tuple(map(tuple, np.asarray(value, dtype=float).reshape(-1, 2)))
    return value


def nearest_frontier(smap: SemanticMap, pose: np.ndarray, agent_radius: float, min_distance: float = 1.0,
                     min_cells: int = 1, exclude=(), exclude_radius: float = 0.0,
                     clear_radius_m: float = 0.1) -> tuple[float, float] | None:
    """World (x, y) of the frontier cell nearest to the agent by geodesic distance over the explored
    space its centre can occupy (obstacles grown by the agent radius; the cells within
    ``clear_radius_m`` of the agent always count, as for the local planner), among frontier cells of
    groups (8-connected) of at least ``min_cells``, at least ``min_distance`` away and farther than
    ``exclude_radius`` from every point of ``exclude`` (world (x, y)); None when none is reachable."""
    spec = smap.spec
    agent = spec.world_to_cell(pose[:2])
    if not spec.contains_cell(agent):
        raise ValueError(f"nearest_frontier: the agent at {tuple(np.round(pose[:2], 2))} is outside the map")
    obstacle = smap.data[CH_OBSTACLE] > 0
    explored = smap.data[CH_EXPLORED] > 0
    # Work on the box of what is mapped (and the agent), with a margin: frontiers, free space and
    # distances all lie inside it, so the answer is the whole map's, at the cost of the mapped area.
    seen = explored | obstacle
    rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
    if len(rows):
        pad = 6
        r0, r1 = max(min(rows[0], agent[0]) - pad, 0), min(max(rows[-1], agent[0]) + pad + 1, spec.shape[0])
        c0, c1 = max(min(cols[0], agent[1]) - pad, 0), min(max(cols[-1], agent[1]) + pad + 1, spec.shape[1])
        if (r1 - r0, c1 - c0) != tuple(spec.shape):
            obstacle, explored = obstacle[r0:r1, c0:c1], explored[r0:r1, c0:c1]
            spec = GridSpec((spec.origin[0] + c0 * spec.resolution, spec.origin[1] + r0 * spec.resolution),
                            spec.resolution, (r1 - r0, c1 - c0))
            agent = np.array([agent[0] - r0, agent[1] - c0])
    frontier = frontier_mask(explored, obstacle)
    if min_cells > 1 and frontier.any():
        labels, n = ndimage.label(frontier, structure=_EIGHT)
        sizes = np.bincount(labels.ravel(), minlength=n + 1)
        frontier &= sizes[labels] >= min_cells
    if not frontier.any():
        return None
    free = explored & ~dilate(obstacle, agent_radius, spec.resolution)
    # the agent's own surroundings are passable even where a mapping artefact grows an obstacle onto it
    r = int(math.ceil(clear_radius_m / spec.resolution))
    rr, cc = np.mgrid[-r:r + 1, -r:r + 1]
    near = (rr ** 2 + cc ** 2) * spec.resolution ** 2 <= clear_radius_m ** 2
    rr, cc = rr[near] + agent[0], cc[near] + agent[1]
    ok = spec.contains_cell(np.stack([rr, cc], axis=-1))
    free[rr[ok], cc[ok]] = True
    src = np.zeros(spec.shape, bool)
    src[agent[0], agent[1]] = True
    exclude = np.asarray(exclude, dtype=float).reshape(-1, 2)
    for limit in (NEAR_SEARCH_M, None):
        d = geodesic_distance(free | frontier, src, spec.resolution, max_distance=limit)
        allowed = frontier & (d >= min_distance)
        if len(exclude) and exclude_radius > 0 and allowed.any():
            cells = np.argwhere(allowed)
            xy = spec.cell_to_world(cells)
            gone = np.zeros(len(cells), dtype=bool)
            for p in exclude:
                gone |= np.hypot(xy[:, 0] - p[0], xy[:, 1] - p[1]) <= exclude_radius
            allowed[cells[gone, 0], cells[gone, 1]] = False
        d = np.where(allowed, d, np.inf)
        best = np.unravel_index(int(np.argmin(d)), d.shape)
        # within the limit (less a cell, the march's own edge), no cell beyond it can be nearer
        if limit is None or d[best] < limit - spec.resolution:
            break
    if not np.isfinite(d[best]):
        return None
    x, y = spec.cell_to_world(best)
    return float(x), float(y)
