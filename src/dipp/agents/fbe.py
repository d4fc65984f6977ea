"""Frontier-Based Exploration (Yamauchi 1997), the paper's FBE baseline (Table I): go to the nearest
frontier of the agent's own map until the goal category appears on it, then go to the goal and stop.
Same mapper, local planner and stop rule as DIPP, so the comparison isolates the choice of where to go.
"""

from __future__ import annotations

import numpy as np

from dipp.agents.base import AgentConfig, MapAgent
from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.graph.candidates import dilate
from dipp.mapping.frontier import frontier_mask
from dipp.mapping.mapper import SemanticMap
from dipp.sim.geodesic import geodesic_distance


class FrontierAgent(MapAgent):
    name = "fbe"

    def __init__(self, cfg: AgentConfig | None = None, retarget_every: int = 10, min_frontier_m: float = 0.5):
        super().__init__(cfg)
        self.retarget_every = retarget_every  # the nearest frontier is re-chosen this often (steps) ...
        self.min_frontier_m = min_frontier_m  # ... among frontier cells at least this far from the agent

    def on_reset(self) -> None:
        self.target: tuple[float, float] | None = None
        self.since_target = 0

    def choose_target(self, smap: SemanticMap, pose: np.ndarray, observation):
        self.since_target += 1
        if self.target is None or self.since_target >= self.retarget_every:
            self.target = nearest_frontier(smap, pose, self.cfg.sim.task.agent_radius, self.min_frontier_m)
            self.since_target = 0
        if self.target is None:  # nothing left to explore: look around
            return (float(pose[0]) + np.cos(pose[2]), float(pose[1]) + np.sin(pose[2]))
        return self.target

    def after_plan(self, plan) -> None:
        if plan.reached or plan.reason == "unreachable":
            self.target = None


def nearest_frontier(smap: SemanticMap, pose: np.ndarray, agent_radius: float,
                     min_distance: float = 0.5) -> tuple[float, float] | None:
    """World (x, y) of the frontier cell nearest to the agent by geodesic distance over the explored
    free space (obstacles grown by the agent radius); None when no frontier is reachable."""
    spec = smap.spec
    obstacle = smap.data[CH_OBSTACLE] > 0
    explored = smap.data[CH_EXPLORED] > 0
    frontier = frontier_mask(explored, obstacle)
    if not frontier.any():
        return None
    free = explored & ~dilate(obstacle, agent_radius, spec.resolution)
    agent = spec.world_to_cell(pose[:2])
    src = np.zeros(spec.shape, bool)
    src[agent[0], agent[1]] = True
    d = geodesic_distance(free | frontier, src, spec.resolution)
    d = np.where(frontier & (d >= min_distance), d, np.inf)
    best = np.unravel_index(int(np.argmin(d)), d.shape)
    if not np.isfinite(d[best]):
        return None
    x, y = spec.cell_to_world(best)
    return float(x), float(y)
