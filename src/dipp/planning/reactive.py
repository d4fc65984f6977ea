"""The reactive planner, the paper's ablation (Sec. IV-D-c, Table II): no graph, one pixel-wise fusion

    U_final = (1 - alpha) Û_nav + alpha Û_topo

and the waypoint at its argmax, away from the agent's own surroundings (cells within
``reactive_exclude_radius_m`` of the agent do not count, nor cells known to be blocked). alpha = 0
uses Û_nav alone; Table II sweeps 0, 0.3, 0.5, 0.7.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dipp.config import PlannerConfig
from dipp.geometry.grid import GridSpec
from dipp.graph.candidates import Traversability


def fuse_potentials(u_nav: np.ndarray, u_topo: np.ndarray, alpha: float) -> np.ndarray:
    """(1 - alpha) u_nav + alpha u_topo, for two fields on one grid."""
    u_nav, u_topo = np.asarray(u_nav, dtype=np.float32), np.asarray(u_topo, dtype=np.float32)
    if u_nav.shape != u_topo.shape:
        raise ValueError(f"fuse_potentials: U_nav {u_nav.shape} and U_topo {u_topo.shape} differ in shape")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"fuse_potentials: alpha must be in [0, 1], got {alpha}")
    return (1.0 - alpha) * u_nav + alpha * u_topo


@dataclass(frozen=True)
class Waypoint:
    xy: np.ndarray  # world (x, y)
    value: float  # U_final there
    alpha: float


class ReactivePlanner:
    def __init__(self, cfg: PlannerConfig | None = None):
        self.cfg = cfg or PlannerConfig()

    def plan(self, u_nav: np.ndarray, u_topo: np.ndarray, field_spec: GridSpec, agent_xy,
             trav: Traversability | None = None, alpha: float | None = None) -> Waypoint:
        """The waypoint: the centre of the fields' cell with the largest U_final outside the agent's
        surroundings (and, with ``trav``, not on a known-blocked map cell). Equal maxima go to the one
        nearest the agent."""
        alpha = self.cfg.alpha if alpha is None else float(alpha)
        fused = fuse_potentials(u_nav, u_topo, alpha)
        if fused.shape != tuple(field_spec.shape):
            raise ValueError(f"ReactivePlanner: fields {fused.shape} do not match their grid {field_spec.shape}")
        # On the fields' own grid (their maxima are at its cell centres; no 480 x 480 resampling).
        agent_xy = np.asarray(agent_xy, dtype=float)
        rc = np.indices(field_spec.shape).reshape(2, -1).T
        xy = field_spec.cell_to_world(rc)
        d = np.hypot(*(xy - agent_xy).T)
        score = fused.reshape(-1).astype(np.float64)
        allowed = d > self.cfg.reactive_exclude_radius_m
        if trav is not None:
            # a cell whose centre is known to be blocked on the map is no waypoint
            at = trav.spec.world_to_cell(xy)
            inside = trav.spec.contains_cell(at)
            blocked = np.zeros(len(xy), dtype=bool)
            blocked[inside] = trav.blocked[at[inside, 0], at[inside, 1]]
            allowed &= ~blocked
        if not allowed.any():
            raise ValueError("ReactivePlanner: no cell is left outside the agent's surroundings")
        score = np.where(allowed, score, -np.inf)
        best = score.max()
        ties = np.nonzero(score >= best - 1e-6)[0]
        k = ties[int(np.argmin(d[ties]))]
        return Waypoint(xy[k], float(best), alpha)
