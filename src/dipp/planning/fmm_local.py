"""The FMM local planner (paper Sec. IV-D-c, in the style of SemExp's): turns a waypoint or a goal mask
into one discrete action.

Each step:
1. traversable = not the obstacle channel dilated by the agent radius, less the collision map (cells
   the agent's centre was found unable to enter); unknown space is traversable (optimistic, as
   SemExp), and the cells right around the agent always are;
2. the target: the goal cell(s); with ``stop_allowed``, the stop zone instead (cells within
   success_distance - stop_margin of the goal), so the agent heads for the near edge of the band in
   which it may stop, not for the object itself;
3. fast marching (skfmm) from the target over a window around the agent and the goal (the whole map
   when the target cannot be reached inside it; when it cannot be reached at all, the cell nearest
   the goal of the space the agent is known to reach: explored, joined to it through explored cells);
4. the short-term goal is the point of most progress along the best of the 12 headings the agent
   can turn to (rays of ``lookahead_m`` from its true position over traversable cells, each turn
   costing ``turn_penalty_m``, no heading whose next forward move is blocked): the fast-marching
   gradient as the agent can drive it;
5. turn (30° actions) when it is more than ``turn_threshold_deg`` off the heading, else move forward;
6. with ``stop_allowed``, STOP as soon as the agent is within success_distance - stop_margin of the
   goal, measured by fast marching from the goal cells over the undilated free space (walls count,
   as for success; the goal cells lie inside the object, so this never underestimates by more than
   the marching's small error and the agent's offset in its cell, which the margin covers). Given a
   (C, H, W) map, that distance and the growth of a goal's sources run over explored free cells
   only: the wall behind a goal is hidden by it, and an unmapped gap there is no way through.

``record_collision(pose)`` marks a strip ahead of the agent in the collision map when the environment
reports that a forward move collided (SemExp's collision map). The marks are positions of the agent's
centre, so unlike obstacles they are not dilated again: a mark never swallows the agent's own
surroundings and shuts it in. Marks are evidence of one failed move, not of a wall: when the target
can be reached only without them (a few marks in a narrow door seal it), the collision map is
cleared, except for the cells the agent failed to enter ``collision_confirm_hits`` times: a place it
ran into again after its marks were forgotten is no way through, and forgetting it once more would
send the agent into it again and again (an obstacle the mapper cannot see, e.g. one below the
obstacle band, stalls it there for the rest of the episode).

A target farther than ``coarse_beyond_m`` (3 m, straight line) is marched coarse-to-fine, as large
houses need (fast marching costs about half a microsecond per cell here, and a goal estimate 25 m
away makes a window of some 200 000 cells): the window is marched on blocks of ``coarse_factor`` x
``coarse_factor`` cells (20 cm) that are wholly traversable, so a coarse path is always one the agent
can drive; at full resolution only the square within ``fine_radius_m`` (2 m) of the agent is, from
the agent, and the way out of that square is the border cell with the least distance from the agent
plus coarse distance to the target. The field the short-term goal reads (step 4, within
``lookahead_m`` of the agent) is the fine march inside the square from that cell, plus its coarse
distance. When no wholly traversable blocks join the agent to the target (a gap narrower than a
block is the only way), blocks half as large are tried, then the window is marched finely. On the
largest val-v2 house this cuts the local planner's mean step to about a third
(benchmarks/bench_large_house.py); distances differ from the fine march by a few per cent.

Step 3's window is only a speed-up: when the target cannot be reached inside it (the way round
leaves the window, e.g. through a door behind the agent) the whole map is planned on; only when the
target cannot be reached there either does the agent settle for the window's cell nearest the goal.
On a map larger than 24 m (houses wider than the model's window), "the whole map" is the part that
holds what is mapped, with a margin (``_whole``).

The field is kept (``keep_field_steps``, 8): a step towards the same target (the same goal cells and
stop zone) reads the distance field marched for it before, for up to that many steps, as long as the
collision map has not changed, the agent's lookahead stays inside where the field holds (the window;
the fine square of a coarse-to-fine march) and no obstacle mapped since lies within
``keep_field_reach_m`` (0.5 m) of the path the field planned (steepest descent from where the agent
was). Step 1's traversable cells are always those of the map of the moment round the agent, so a
heading whose next move is newly blocked is never chosen; a kept field that would give the target up
(unreachable, no progress) is marched afresh instead. Marching costs most of a step on large houses,
and between two marches the agent mostly sees what lies off its path: newly seen free space (a
shorter way) waits for the next march. 0 marches afresh every step.

A march towards the target of the step before is banded (``march_band_m``): it stops at the agent's
distance then plus what a step reads beyond its own distance plus that slack. Fast marching accepts
cells in order of distance, so every cell it reaches holds the whole march's value. A step reads
nothing farther than its own distance plus the largest turn penalty: a heading whose best progress
lies at a value beyond that scores below every heading that makes progress, and with none making
progress the step takes the nearest cell nearer the target. So it chooses the very action the whole
field gives. When new obstacles have put the agent beyond the band, the window is marched whole. Near
a target most of the window lies farther from it than the agent. A first march (a new target, the
fallback's nearest cell, the whole map) is banded by a guess from the straight line, doubled when it
falls short (``dipp.planning.fields.first_march_band``).

By the same order, a field marched at full resolution is exact where nothing nearer the target has
changed (``reuse_exact_field``): a step towards the same target, from the same sources, reads it again
when every cell whose traversability changed since the march (newly mapped obstacles, the window's edge
as the agent moves, the cells cleared round the agent), and each neighbour of one, lay farther from the
target in that field than the agent's distance now plus what the step reads beyond it. A cell's value
comes from cells accepted before it, all nearer the target, so no value the step reads can differ from
a new march's; the action is the one a new march gives. The step's traversable cells and sources are
computed as always; the component labelling and the march are what it saves. Those traversable cells
come from the window's obstacles dilated by the agent's radius, which are kept from the step before on
the same window and dilated again only round the cells that changed (the same cells as dilating the
whole window).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from dipp.actions import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT  # noqa: F401 (the planner's actions)
from dipp.categories import CH_EXPLORED, CH_OBSTACLE
from dipp.config import PlannerConfig, TaskConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import GridSpec
from dipp.graph.astar import block_fraction
from dipp.graph.candidates import MAP_THRESHOLD, dilate
from dipp.mapping.window import WINDOW_CELLS  # maps up to the model's 24 m are planned on whole
from dipp.planning import fields
from dipp.planning.fields import KeptField, Marched, path_reach, reused_field

WHOLE_MARGIN_M = 3.0  # on a larger map, "whole" is the mapped box grown by this much


@dataclass(frozen=True)
class LocalPlan:
    """Diagnostics of one local-planner step."""

    action: int
    short_term_goal: np.ndarray | None  # world (x, y) the agent heads for, None when it stops or is stuck
    distance_to_goal: float  # m, fast-marching distance to the target (the stop zone with stop_allowed); inf: none
    stop_distance: float | None  # m, distance to the goal's surface used for STOP (only with stop_allowed)
    reached: bool  # the agent is within subgoal_reach_m of the target
    reason: str  # "stop", "forward", "turn", "at_goal", "unreachable", "fallback_nearest"
    window: tuple[int, int, int, int]  # (row0, row1, col0, col1) of the map that was planned on


class FMMLocalPlanner:
    """FMM local planner on one map grid ``spec`` (the agent's map)."""

    def __init__(self, cfg: PlannerConfig | None = None, spec: GridSpec | None = None, task: TaskConfig | None = None):
        if spec is None:
            raise ValueError("FMMLocalPlanner needs the map's GridSpec")
        self.cfg = cfg or PlannerConfig()
        self.spec = spec
        self.task = task or TaskConfig()
        self.collision_map = np.zeros(spec.shape, dtype=bool)
        self.collision_hits = np.zeros(spec.shape, dtype=np.uint16)  # failed moves per cell, never forgotten
        self.collisions_cleared = 0  # times the collision map was dropped because it alone cut the agent off
        self._collision_version = 0  # changes with every change of the collision map (a kept field then goes)
        self._kept: KeptField | None = None
        self._last: tuple[tuple, float] | None = None  # the last march's target and the agent's distance then
        self._banded: float | None = None  # how far the last march reached (m); None: everywhere
        self._marched: Marched | None = None  # the last full-resolution march, for reuse_exact_field
        self._dilated: tuple | None = None  # (window, its obstacles, them dilated): see _grown

    def reset(self) -> None:
        """Forget the collisions (a new episode)."""
        self.collision_map[:] = False
        self.collision_hits[:] = 0
        self.collisions_cleared = 0
        self._collision_version += 1
        self._kept = None
        self._last = None
        self._marched = None
        self._dilated = None

    @property
    def confirmed_collisions(self) -> np.ndarray:
        """Cells the agent failed to enter at least ``collision_confirm_hits`` times (kept when the
        collision map is cleared)."""
        return self.collision_hits >= self.cfg.collision_confirm_hits

    # -------------------------------------------------------------------------------- collisions
    def record_collision(self, pose) -> None:
        """Mark the strip just ahead of ``pose`` (x, y, yaw: where the agent ended up after the forward
        move that collided) as closed to the agent's centre."""
        x, y, yaw = (float(v) for v in pose)
        c = self.cfg
        step = self.spec.resolution / 2
        start = self.task.forward_step / 5  # one 5 cm piece of a move ahead: where the centre failed to go
        fwd = np.arange(start, start + c.collision_depth_m + 1e-9, step)
        lat = np.arange(-c.collision_width_m / 2, c.collision_width_m / 2 + 1e-9, step)
        f, s = np.meshgrid(fwd, lat, indexing="ij")
        ux, uy = math.cos(yaw), math.sin(yaw)
        pts = np.stack([x + f * ux - s * uy, y + f * uy + s * ux], axis=-1).reshape(-1, 2)
        rc = self.spec.world_to_cell(pts)
        rc = np.unique(rc[self.spec.contains_cell(rc)], axis=0)
        self.collision_map[rc[:, 0], rc[:, 1]] = True
        self._collision_version += 1
        hits = self.collision_hits[rc[:, 0], rc[:, 1]]
        self.collision_hits[rc[:, 0], rc[:, 1]] = np.minimum(hits.astype(np.int64) + 1, np.iinfo(np.uint16).max)

    # ---------------------------------------------------------------------------------- planning
    def plan(self, semantic_map: np.ndarray, pose, goal, stop_allowed: bool = False) -> tuple[int, LocalPlan]:
        """One action towards ``goal``: world (x, y) or a (H, W) bool mask on the map grid (e.g. the
        goal category's channel). ``semantic_map`` is the (C, H, W) map in MAP_CHANNELS layout or a
        (H, W) obstacle mask. Returns (action, LocalPlan)."""
        view = _MapView(semantic_map, self.spec.shape)
        spec, cfg = self.spec, self.cfg
        x, y, yaw = (float(v) for v in pose)
        agent = spec.world_to_cell((x, y))
        if not spec.contains_cell(agent):
            raise ValueError(f"FMMLocalPlanner.plan: the agent at ({x:.2f}, {y:.2f}) is outside the map")
        goal_cells = self._goal_cells(goal)
        agent = (int(agent[0]), int(agent[1]))

        stop_d, zone = None, None
        if stop_allowed:
            zone, stop_d = self._stop_zone(view, goal_cells, agent)
            if stop_d <= self.task.success_distance - cfg.stop_margin_m:
                self._kept = None
                return STOP, LocalPlan(STOP, None, stop_d, stop_d, True, "stop",
                                       (agent[0], agent[0] + 1, agent[1], agent[1] + 1))
            # Head for the nearest place STOP is allowed, not for the object itself: the success
            # zone is a band around it, and its near edge is what a shortest approach reaches.
            if len(zone) == 0:
                zone = None
        exact = ((y - spec.origin[1]) / spec.resolution - 0.5, (x - spec.origin[0]) / spec.resolution - 0.5)
        key = (stop_allowed, goal_cells.tobytes(), None if zone is None else zone.tobytes())
        kept = self._from_kept(view, key, agent, (x, y, yaw), exact, stop_d)
        if kept is not None:
            return kept

        band = None
        if cfg.march_band_m is not None and self._last is not None and self._last[0] == key:
            band = self._last[1] + self._read_margin + cfg.march_band_m
        self._last = None
        window = self._window(agent, goal_cells, cfg.fmm_window_margin_m)
        dist, trav, reason, valid = self._distance(view, goal_cells, agent, window, zone, band=band, key=key)
        whole = self._whole(view, agent, goal_cells) if reason != "goal" else None
        if reason != "goal" and window != whole:
            # Not reachable inside the window: the way round may leave it (e.g. through a door
            # behind the agent), so plan on the whole map. If the goal cannot be reached there
            # either, keep the window's nearest cell: on the whole map the cell nearest the goal in
            # straight line can lie behind a wall, far away.
            full = self._distance(view, goal_cells, agent, whole, zone, reach_only=reason != "unreachable", band=band)
            if full[2] == "goal" or reason == "unreachable":
                window = whole
                dist, trav, reason, valid = full
        if reason != "goal" and self.collision_map.any():
            # Collision marks are where the centre failed to go once, not walls: a few of them in a
            # narrow door can seal it for good. If they alone cut the agent off, forget them, all
            # but the places it has failed at again and again (see the module docstring).
            marks = self.collision_map.copy()
            self.collision_map[:] = self.confirmed_collisions
            retry = self._distance(view, goal_cells, agent, window, zone, reach_only=True)
            if retry[2] == "goal":
                dist, trav, reason, valid = retry
                self.collisions_cleared += 1
                self._collision_version += 1
            else:
                self.collision_map[:] = marks
        r0, _, c0, _ = window
        a = (agent[0] - r0, agent[1] - c0)
        self._kept = None
        if reason == "goal" and np.isfinite(dist[a]):
            self._last = (key, float(dist[a]))
        if reason == "goal" and cfg.keep_field_steps > 0 and np.isfinite(dist[a]):
            self._kept = KeptField(key, window, dist, view.obstacle(window), self._collision_version,
                                   path_reach(dist, a, math.ceil(cfg.keep_field_reach_m / spec.resolution)),
                                   (valid[0] + r0, valid[1] + r0, valid[2] + c0, valid[3] + c0),
                                   self._banded)
        return self._act(dist, trav, a, (x, y, yaw), (exact[0] - r0, exact[1] - c0), stop_d, reason, window)

    def _act(self, dist: np.ndarray, trav: np.ndarray, a, pose, exact, stop_d, reason: str,
             window) -> tuple[int, LocalPlan]:
        """Steps 4 and 5 on a distance field (and the traversable cells) of ``window`` (map cells;
        ``a`` and ``exact``: the agent in the field's frame; ``pose``: its world x, y, yaw)."""
        cfg, spec = self.cfg, self.spec
        r0, _, c0, _ = window
        x, y, yaw = pose
        d_agent = float(dist[a])
        if not np.isfinite(d_agent):
            # Walled in (or the goal is): look around; the agent replans or the map changes.
            return TURN_LEFT, LocalPlan(TURN_LEFT, None, math.inf, stop_d, False, "unreachable", window)
        reached = d_agent <= cfg.subgoal_reach_m
        stg = self._short_term_goal(dist, trav, a, yaw, exact)
        if stg is None:
            return TURN_LEFT, LocalPlan(TURN_LEFT, None, d_agent, stop_d, reached, "at_goal", window)
        stg_xy = spec.cell_to_world((stg[0] + r0, stg[1] + c0))
        off = math.atan2(stg_xy[1] - y, stg_xy[0] - x) - yaw
        off = math.atan2(math.sin(off), math.cos(off))
        if abs(off) > math.radians(cfg.turn_threshold_deg):
            action = TURN_LEFT if off > 0 else TURN_RIGHT
            why = "turn"
        else:
            action, why = MOVE_FORWARD, "forward"
        return action, LocalPlan(action, stg_xy, d_agent, stop_d, reached,
                                 why if reason == "goal" else reason, window)

    def _from_kept(self, view: _MapView, key, agent, pose, exact, stop_d) -> tuple[int, LocalPlan] | None:
        """The step on the kept field (see the module docstring), or None when it must be marched
        afresh: another target, too old, the agent near the edge of where the field holds, new
        collision marks, or a newly mapped obstacle within reach of the path it planned."""
        k, cfg, res = self._kept, self.cfg, self.spec.resolution
        if k is None or k.key != key or k.age >= cfg.keep_field_steps or k.collisions != self._collision_version:
            return None
        n = int(math.ceil(cfg.lookahead_m / res)) + 2  # the cells step 4 reads, and a margin
        v0, v1, w0, w1 = k.valid
        if not (v0 <= agent[0] - n and agent[0] + n < v1 and w0 <= agent[1] - n and agent[1] + n < w1):
            return None
        r0, r1, c0, c1 = k.window
        new = view.obstacle(k.window) & ~k.obstacle
        p0, p1, q0, q1 = k.near_box
        if new[p0:p1, q0:q1][k.near].any():
            return None
        # Step 4 on the kept field, over the traversable cells as they are now round the agent.
        box = (agent[0] - n, agent[0] + n + 1, agent[1] - n, agent[1] + n + 1)
        trav = self._traversable(view, box, agent, k.window)
        dist = k.dist[box[0] - r0:box[1] - r0, box[2] - c0:box[3] - c0]
        a = (n, n)
        if k.band is not None and not float(dist[a]) + self._read_margin <= k.band:
            return None  # beyond where the banded march reached
        self._last = (key, float(dist[a]))
        action, plan = self._act(dist, trav, a, pose, (exact[0] - box[0], exact[1] - box[2]), stop_d, "goal", box)
        if plan.reason not in ("forward", "turn"):
            return None  # march afresh rather than give the target up on an old field
        k.age += 1
        return action, replace(plan, window=k.window)

    # --------------------------------------------------------------------------------- internals
    def _full(self) -> tuple[int, int, int, int]:
        return 0, self.spec.shape[0], 0, self.spec.shape[1]

    def _whole(self, view: _MapView, agent, goal_cells: np.ndarray) -> tuple[int, int, int, int]:
        """What "the whole map" is planned on: all of a map up to the model's 24 m; on a larger one
        (a house wider than that), the box of what is mapped, the agent and the goal, grown by
        WHOLE_MARGIN_M and never smaller than the start-centred 24 m square, so a plan costs what the
        mapped part of the house does (the rest of the map is unknown, which a path can cross only
        round the outside of the house)."""
        h, w = self.spec.shape
        if h <= WINDOW_CELLS and w <= WINDOW_CELLS:
            return self._full()
        seen = view.seen()
        rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
        hr, hc = (h - WINDOW_CELLS) // 2, (w - WINDOW_CELLS) // 2
        lo_r = min([hr, agent[0], int(goal_cells[:, 0].min())] + ([rows[0]] if len(rows) else []))
        hi_r = max([hr + WINDOW_CELLS - 1, agent[0], int(goal_cells[:, 0].max())] + ([rows[-1]] if len(rows) else []))
        lo_c = min([hc, agent[1], int(goal_cells[:, 1].min())] + ([cols[0]] if len(cols) else []))
        hi_c = max([hc + WINDOW_CELLS - 1, agent[1], int(goal_cells[:, 1].max())] + ([cols[-1]] if len(cols) else []))
        g = int(math.ceil(WHOLE_MARGIN_M / self.spec.resolution))
        return max(0, lo_r - g), min(h, hi_r + g + 1), max(0, lo_c - g), min(w, hi_c + g + 1)

    def _goal_cells(self, goal) -> np.ndarray:
        """(K, 2) goal cells on the map."""
        g = np.asarray(goal)
        if g.ndim == 2 and g.shape == tuple(self.spec.shape):
            cells = np.argwhere(g.astype(bool) if g.dtype == bool else g > MAP_THRESHOLD)
            if len(cells) == 0:
                raise ValueError("FMMLocalPlanner.plan: the goal mask is empty")
            return cells
        if g.shape == (2,):
            rc = self.spec.world_to_cell(g.astype(float))
            if not self.spec.contains_cell(rc):
                raise ValueError(f"FMMLocalPlanner.plan: goal {tuple(g)} is outside the map")
            return rc[None, :]
        raise ValueError(f"FMMLocalPlanner.plan: goal must be world (x, y) or a {self.spec.shape} mask, got {g.shape}")

    def _window(self, agent, goal_cells: np.ndarray, margin_m: float | None) -> tuple[int, int, int, int]:
        if margin_m is None:
            return self._full()
        m = int(math.ceil(margin_m / self.spec.resolution))
        h, w = self.spec.shape
        r0 = max(0, min(agent[0], int(goal_cells[:, 0].min())) - m)
        r1 = min(h, max(agent[0], int(goal_cells[:, 0].max())) + m + 1)
        c0 = max(0, min(agent[1], int(goal_cells[:, 1].min())) - m)
        c1 = min(w, max(agent[1], int(goal_cells[:, 1].max())) + m + 1)
        return r0, r1, c0, c1

    def _traversable(self, view: _MapView, box, agent, window=None) -> np.ndarray:
        """Step 1 on ``box`` (map cells), as it is on the part of ``window`` (default ``box``) that
        the box covers: the obstacles of the window only are dilated, so a box inside a window gets
        the window's cells. Cells of the box outside the window are not traversable."""
        r0, r1, c0, c1 = box
        wr0, wr1, wc0, wc1 = box if window is None else window
        res = self.spec.resolution
        g = int(math.ceil(self._radius / res + 0.5)) + 1  # how far dilation reaches
        i0, i1, j0, j1 = max(r0, wr0), min(r1, wr1), max(c0, wc0), min(c1, wc1)  # the box inside the window
        b0, b1, d0, d1 = max(wr0, i0 - g), min(wr1, i1 + g), max(wc0, j0 - g), min(wc1, j1 + g)
        if (b0, b1, d0, d1) == tuple(box) == (wr0, wr1, wc0, wc1):
            grown = self._grown(view, box, g)
        else:
            grown = dilate(view.obstacle((b0, b1, d0, d1)), self._radius, res)
        trav = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        trav[i0 - r0:i1 - r0, j0 - c0:j1 - c0] = (~grown[i0 - b0:i1 - b0, j0 - d0:j1 - d0]
                                                  & ~self.collision_map[i0:i1, j0:j1])
        _clear_around(trav, (agent[0] - r0, agent[1] - c0), self.cfg.agent_clear_radius_m / res)
        return trav

    def _grown(self, view: _MapView, window, reach: int) -> np.ndarray:
        """The window's obstacles dilated by the agent's radius. Kept from the last call and redone only
        round the cells that changed since and, for a window moved, round its edges and the last one's
        (dilation reaches ``reach`` cells; ``dipp.planning.fields.kept_dilation``): the same cells as
        dilating the whole window, at the cost of what changed."""
        obstacle = view.obstacle(window)
        last = self._dilated
        res, radius = self.spec.resolution, self._radius
        grown = None if last is None else fields.kept_dilation(last, tuple(window), obstacle, reach,
                                                        lambda m: dilate(m, radius, res))
        if grown is None:
            grown = dilate(obstacle, radius, res)
        self._dilated = (tuple(window), obstacle, grown)
        return grown

    @property
    def _radius(self) -> float:
        return self.task.agent_radius + self.cfg.obstacle_inflation_m

    @property
    def _read_margin(self) -> float:
        """How far beyond the agent's distance a banded field must reach for a step to read it as it
        reads the whole field (the module docstring): the largest turn penalty, and a few cells more."""
        n_head = max(1, int(round(360.0 / self.task.turn_angle_deg)))
        return (n_head // 2) * self.cfg.turn_penalty_m + 4 * self.spec.resolution

    def _distance(self, view: _MapView, goal_cells, agent, window, zone=None, reach_only=False, band=None,
                  key=None):
        """Fast-marching distance (window-sized) over the traversable window from the goal, or from
        the stop zone's cells (K, 2) where the agent can stand in any. When the goal cannot be reached,
        from the agent's component's cell nearest to it (straight line); with the map's explored
        channel, of the part of that component joined to the agent through explored cells. With
        ``reach_only`` an unreachable goal returns (None, trav, "fallback_nearest", None) without
        marching. ``band`` (m) as ``_march``'s. With the target's ``key``, the last march's field is read
        again where it is exact (``reuse_exact_field``, the module docstring), and a march at full
        resolution is kept for that. Returns (distance, traversable, reason, the box of the window (its
        own cells) where the distance holds)."""
        r0, r1, c0, c1 = window
        res = self.spec.resolution
        radius = self._radius
        obstacle, explored = view.obstacle(window), view.explored(window)
        trav = self._traversable(view, window, agent)
        a = (agent[0] - r0, agent[1] - c0)
        goal = np.zeros_like(trav)
        g = goal_cells - [r0, c0]
        inside = (g[:, 0] >= 0) & (g[:, 0] < trav.shape[0]) & (g[:, 1] >= 0) & (g[:, 1] < trav.shape[1])
        goal[g[inside, 0], g[inside, 1]] = True
        # A goal inside an obstacle (an object's own cells) is ringed by its dilation: grow those
        # sources through the ring, over free cells only (never through a wall), until they touch
        # the space the agent can stand in.
        sources = goal & trav
        standing = np.zeros_like(trav)
        if zone is not None:
            z = zone - [r0, c0]
            z = z[(z[:, 0] >= 0) & (z[:, 0] < trav.shape[0]) & (z[:, 1] >= 0) & (z[:, 1] < trav.shape[1])]
            standing[z[:, 0], z[:, 1]] = True
            standing &= trav
        if standing.any():
            sources = goal = standing  # the fallback below then aims at the zone too
        elif (goal & ~trav).any():
            grow = int(math.ceil(radius / res)) + 2
            passable = ~obstacle | goal
            if explored is not None:
                # only through space seen to be free: the wall behind a goal is hidden by it, and
                # growing through that unmapped gap would join the goal to the outside of the house
                passable &= explored | goal
            sources |= ndimage.binary_dilation(goal & ~trav, structure=np.ones((3, 3), dtype=bool),
                                               iterations=grow, mask=passable)
        reuse = key is not None and self.cfg.reuse_exact_field
        if reuse:
            dist = self._reused(key, window, trav, sources, a)
            if dist is not None:
                return dist, trav, "goal", (0, trav.shape[0], 0, trav.shape[1])
            self._marched = None
        reason = "goal"
        # 4-connected, as fast marching propagates: a diagonal touch does not carry a distance.
        labels, _ = ndimage.label(trav | sources)
        if labels[a] == 0 or not np.any(labels[sources] == labels[a]):
            # The goal is not reachable from the agent's component: head for the cell of that
            # component nearest (straight line) to the goal instead.
            if reach_only and labels[a] != 0 and goal.any():
                return None, trav, "fallback_nearest", None
            own = labels == labels[a]
            if explored is not None:
                # Optimistic unknown space joins the agent to the far side of every wall: the cell
                # nearest the goal there is often behind the wall the goal stands against, round
                # the house. Prefer the space the agent is known to reach: explored cells joined to
                # it through explored cells.
                seen = trav & explored
                seen[a] = True
                seen_labels, _ = ndimage.label(seen)
                known = seen_labels == seen_labels[a]
                if known.sum() > 1:
                    own = known
            if not goal.any() or not own.any():
                return np.full(trav.shape, np.inf), trav, "unreachable", (0, 0, 0, 0)
            to_goal = ndimage.distance_transform_edt(~goal)
            k = np.argmin(np.where(own, to_goal, np.inf))
            sources = np.zeros_like(trav)
            sources[np.unravel_index(k, trav.shape)] = True
            reason = "fallback_nearest"
        dist, valid = self._march(trav, sources, a, band if reason == "goal" else None,
                                  labels if reason == "goal" else None)
        if reuse and reason == "goal" and valid == (0, trav.shape[0], 0, trav.shape[1]):
            self._marched = Marched(key, window, trav, sources, dist, self._banded)
        return dist, trav, reason, valid

    def _reused(self, key, window, trav: np.ndarray, sources: np.ndarray, a) -> np.ndarray | None:
        """The last march's field on ``window`` where a new march would give the same values a step
        from ``a`` reads (``dipp.planning.fields.reused_field``), else None."""
        m = self._marched
        if m is None or m.key != key or self._far(fields.straight_line(sources, a, self.spec.resolution)):
            return None  # another target, or one a new march would take coarse-to-fine
        dist = reused_field(m, window, trav, sources, a, self._read_margin)
        if dist is not None:
            self._banded = m.band
        return dist

    def _march(self, trav: np.ndarray, sources: np.ndarray, a, band: float | None = None,
               labels: np.ndarray | None = None) -> tuple[np.ndarray, tuple[int, int, int, int]]:
        """Fast-marching distance (m) from ``sources`` over ``trav``, where the agent (cell ``a``)
        needs it: everywhere at full resolution, or, for a target farther than ``coarse_beyond_m``,
        coarse-to-fine (the module docstring): within ``fine_radius_m`` of the agent only, inf beyond.
        At full resolution with a ``band`` (m), only as far as that, unless the agent's distance plus
        what a step reads beyond it (``_read_margin``) lies farther: then everywhere. Returns it and the
        box (r0, r1, c0, c1) of ``trav`` where it holds; ``self._banded`` says how far it reached.
        ``labels``: the components of ``trav | sources``, when they are known already. Without a
        ``band``, one is guessed (``fields.first_march_band``)."""
        self._banded = None
        line = fields.straight_line(sources, a, self.spec.resolution)
        if self._far(line):
            out = self._coarse_to_fine(trav, sources, a)
            if out is not None:
                return out
        whole = (0, trav.shape[0], 0, trav.shape[1])
        if band is not None:
            bands = [band]
        elif self.cfg.march_band_m is not None and sources.any():
            b = fields.first_march_band(line, self._read_margin + self.cfg.march_band_m)
            bands = [b * 2 ** k for k in range(fields.FIRST_BAND_TRIES)]  # a way far round: twice as far, and so on
        else:
            bands = []
        for b in bands:
            dist = geodesic_distance(trav, sources, self.spec.resolution, max_distance=b, labels=labels)
            if float(dist[a]) + self._read_margin <= b:
                self._banded = b
                return dist, whole
        return geodesic_distance(trav, sources, self.spec.resolution, labels=labels), whole

    def _far(self, line: float) -> bool:
        """Whether a target ``line`` metres away (straight line) lies farther than ``coarse_beyond_m``:
        marched coarse-to-fine."""
        beyond = self.cfg.coarse_beyond_m
        return beyond is not None and np.isfinite(line) and line > beyond

    def _coarse_to_fine(self, trav: np.ndarray, sources: np.ndarray, a) -> tuple[np.ndarray, tuple] | None:
        """The coarse-to-fine field of ``_march`` and its fine square; None when no coarse grid joins
        the agent to the target or no border cell of the fine square leads on to it."""
        cfg, res = self.cfg, self.spec.resolution
        coarse, f = None, cfg.coarse_factor
        while coarse is None and f >= 2:
            coarse = self._coarse_distance(trav, sources, a, f)
            if coarse is None:
                f //= 2  # blocks this large close a narrow way: try finer ones
        if coarse is None:
            return None
        n = int(math.ceil(cfg.fine_radius_m / res))
        r0, r1 = max(0, a[0] - n), min(trav.shape[0], a[0] + n + 1)
        c0, c1 = max(0, a[1] - n), min(trav.shape[1], a[1] + n + 1)
        near = trav[r0:r1, c0:c1]
        la = np.zeros_like(near)
        la[a[0] - r0, a[1] - c0] = True
        from_agent = geodesic_distance(near, la, res)
        # The way out of the fine square: the border cell with the least distance from the agent
        # (fine) plus to the target (coarse, from its block).
        ring = np.zeros_like(near)
        ring[[0, -1], :] = ring[:, [0, -1]] = True
        rr, cc = np.nonzero(ring & np.isfinite(from_agent))
        cost = from_agent[rr, cc] + coarse[(rr + r0) // f, (cc + c0) // f]
        if len(cost) == 0 or not np.isfinite(cost.min()):
            return None
        k = int(np.argmin(cost))
        exit_ = np.zeros_like(near)
        exit_[rr[k], cc[k]] = True
        out = np.full(trav.shape, np.inf)
        out[r0:r1, c0:c1] = geodesic_distance(near, exit_, res) + coarse[(rr[k] + r0) // f, (cc[k] + c0) // f]
        return out, (r0, r1, c0, c1)

    def _coarse_distance(self, trav: np.ndarray, sources: np.ndarray, a, f: int) -> np.ndarray | None:
        """Fast-marching distance (m) from ``sources`` over the blocks of f x f cells that are wholly
        traversable (so a coarse path is a fine one too, never a way through a gap the agent cannot
        pass); None when such blocks do not join the agent's block to the target."""
        # past the window's edge counts as traversable: an edge block is one whose cells in the window all are
        domain = np.pad(trav | sources, ((0, -trav.shape[0] % f), (0, -trav.shape[1] % f)), constant_values=True)
        blocks = block_fraction(domain, f) >= 1.0 - 1e-6
        ab = (a[0] // f, a[1] // f)
        blocks[ab] = True
        coarse = geodesic_distance(blocks, block_fraction(sources, f) > 0, self.spec.resolution * f)
        return coarse if np.isfinite(coarse[ab]) else None

    def _short_term_goal(self, dist: np.ndarray, trav: np.ndarray, a, yaw: float,
                         exact: tuple[float, float]) -> tuple[int, int] | None:
        """The short-term goal: the point of most progress (drop of the fast-marching distance) along
        the ray, within ``lookahead_m`` and over traversable cells, of the best of the 12 headings the
        agent can turn to, where each turn costs ``turn_penalty_m`` of progress. The goal therefore
        lies on a heading the agent can drive exactly, and turning one step towards it leaves the same
        heading best, so the turn-or-forward rule cannot oscillate between two headings."""
        res = self.spec.resolution
        turn = math.radians(self.task.turn_angle_deg)
        n_head = max(1, int(round(2 * math.pi / turn)))
        ks = np.array(sorted(range(-(n_head - 1) // 2, n_head // 2 + 1), key=lambda k: (abs(k), -k)))
        t = np.arange(1, int(math.ceil(2 * self.cfg.lookahead_m / res)) + 1) * 0.5  # half-cell steps
        heading = yaw + ks * turn
        # rays from the agent's true position (a fraction of a cell off its cell's centre)
        rr = np.floor(exact[0] + np.sin(heading)[:, None] * t[None, :] + 0.5).astype(int)
        cc = np.floor(exact[1] + np.cos(heading)[:, None] * t[None, :] + 0.5).astype(int)
        inside = (rr >= 0) & (rr < dist.shape[0]) & (cc >= 0) & (cc < dist.shape[1])
        rr, cc = np.clip(rr, 0, dist.shape[0] - 1), np.clip(cc, 0, dist.shape[1] - 1)
        open_ = np.logical_and.accumulate(inside & trav[rr, cc], axis=1)  # up to the first blocked sample
        # a heading whose next forward move would run into something is no choice (it would only
        # collide again and again)
        step = t <= self.task.forward_step / res + 1e-9
        movable = open_[:, step].all(axis=1)
        progress = np.where(open_ & movable[:, None], float(dist[a]) - dist[rr, cc], -np.inf)
        progress = np.where(np.isfinite(progress), progress, -np.inf)
        best_on_ray = progress.max(axis=1)
        score = best_on_ray - np.abs(ks) * self.cfg.turn_penalty_m
        h = int(np.argmax(score))  # ks is ordered so that ties go to fewer turns, then to the left
        if best_on_ray[h] > 1e-9:
            j = int(np.argmax(progress[h]))
            return int(rr[h, j]), int(cc[h, j])
        return self._nearest_progress(dist, trav, a)

    def _nearest_progress(self, dist: np.ndarray, trav: np.ndarray, a) -> tuple[int, int] | None:
        """Fallback when no heading's ray makes progress (a gap narrower than the rays can thread):
        the cell within lookahead, in straight sight, with the smallest distance; None at the goal."""
        rad = self.cfg.lookahead_m / self.spec.resolution
        r = int(math.ceil(rad))
        rr, cc = np.mgrid[-r:r + 1, -r:r + 1]
        ok = (rr ** 2 + cc ** 2) <= rad * rad
        rr, cc = rr[ok] + a[0], cc[ok] + a[1]
        inside = (rr >= 0) & (rr < dist.shape[0]) & (cc >= 0) & (cc < dist.shape[1])
        rr, cc = rr[inside], cc[inside]
        t = np.linspace(0.0, 1.0, 2 * r + 2)[None, :]
        sr = np.rint(a[0] + t * (rr[:, None] - a[0])).astype(int)
        sc = np.rint(a[1] + t * (cc[:, None] - a[1])).astype(int)
        seen = trav[sr, sc].all(axis=1)
        d = np.where(seen, dist[rr, cc], np.inf)
        k = int(np.argmin(d))
        if not d[k] < float(dist[a]) - 1e-9:
            return None  # nothing nearer the goal in reach: the agent is at the goal
        return int(rr[k]), int(cc[k])

    def _stop_zone(self, view: _MapView, goal_cells: np.ndarray, agent) -> tuple[np.ndarray, float]:
        """The cells (K, 2) within success_distance - stop_margin of the goal's surface, and the agent's
        distance (m) to that surface (inf when farther than the zone's box). Distances run by fast
        marching over the free cells, undilated: walls count, as they do for success; on a (C, H, W)
        map, only over cells seen to be free (an unseen wall is no passage)."""
        res = self.spec.resolution
        thr = self.task.success_distance - self.cfg.stop_margin_m
        m = int(math.ceil(thr / res)) + 3
        h, w = self.spec.shape
        r0, r1 = max(0, int(goal_cells[:, 0].min()) - m), min(h, int(goal_cells[:, 0].max()) + m + 1)
        c0, c1 = max(0, int(goal_cells[:, 1].min()) - m), min(w, int(goal_cells[:, 1].max()) + m + 1)
        goal = np.zeros((r1 - r0, c1 - c0), dtype=bool)
        goal[goal_cells[:, 0] - r0, goal_cells[:, 1] - c0] = True
        passable = ~view.obstacle((r0, r1, c0, c1)) | goal
        explored = view.explored((r0, r1, c0, c1))
        if explored is not None:
            passable &= explored | goal  # not through the unseen wall behind a goal
        a = (agent[0] - r0, agent[1] - c0)
        inside = 0 <= a[0] < goal.shape[0] and 0 <= a[1] < goal.shape[1]
        if inside:
            passable[a] = True  # the agent's own cell may be marked (a mapping artefact at its feet)
        # From the centres of the goal cells: they all lie inside the object, so this never measures
        # less than the distance to its surface (beyond the marching's own small error).
        d = geodesic_distance(passable, goal, res)
        zone = np.argwhere(d <= thr) + [r0, c0]
        return zone, (float(d[a]) if inside else math.inf)


def _clear_around(trav: np.ndarray, a, radius_cells: float) -> None:
    r = int(math.ceil(radius_cells))
    r0, r1 = max(0, a[0] - r), min(trav.shape[0], a[0] + r + 1)
    c0, c1 = max(0, a[1] - r), min(trav.shape[1], a[1] + r + 1)
    rr, cc = np.mgrid[r0:r1, c0:c1]
    trav[r0:r1, c0:c1] |= (rr - a[0]) ** 2 + (cc - a[1]) ** 2 <= radius_cells * radius_cells


class _MapView:
    """The map as the planner reads it: the obstacle and explored cells of any box, thresholded only
    there (a 60 m map has 1.4 million cells, and a step reads a few boxes of it)."""

    def __init__(self, semantic_map: np.ndarray, shape):
        m = np.asarray(semantic_map)
        if m.ndim not in (2, 3):
            raise ValueError(f"FMMLocalPlanner.plan: expected a (C, H, W) map or (H, W) obstacle mask, got {m.shape}")
        if m.shape[-2:] != tuple(shape):
            raise ValueError(f"FMMLocalPlanner.plan: map of shape {m.shape[-2:]} does not match the grid "
                             f"{tuple(shape)}")
        self.m = m

    def obstacle(self, box) -> np.ndarray:
        r0, r1, c0, c1 = box
        if self.m.ndim == 2:
            return self.m[r0:r1, c0:c1].astype(bool)
        return self.m[CH_OBSTACLE, r0:r1, c0:c1] > MAP_THRESHOLD

    def explored(self, box) -> np.ndarray | None:
        """None for a bare obstacle mask (no explored channel)."""
        r0, r1, c0, c1 = box
        return None if self.m.ndim == 2 else self.m[CH_EXPLORED, r0:r1, c0:c1] > MAP_THRESHOLD

    def seen(self) -> np.ndarray:
        """Every cell mapped, obstacle or explored."""
        if self.m.ndim == 2:
            return self.m > 0
        return (self.m[CH_OBSTACLE] > MAP_THRESHOLD) | (self.m[CH_EXPLORED] > MAP_THRESHOLD)
