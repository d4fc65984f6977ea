"""The agent interface and what every map-based agent shares.

An agent sees only what Habitat's ObjectNav agent sees: the observation dict of ObjectNavEnv
(rgb, depth, semantic, instance, pose, objectgoal) and, at reset, the episode's start position (to
place its map) and goal. ``reset(episode)`` then ``act(observation) -> action`` each step;
``diagnostics()`` returns what the evaluation records beside the metrics. In a lifelong sequence
(several goals in one house, docs/lifelong.md) ``retarget(episode)`` gives a map agent its next goal
without a reset: the map stays, the goal's own state starts afresh.

``MapAgent`` is the part of every agent here that is not the choice of where to go: the semantic
mapper, the FMM local planner, collision detection from the pose and the stop rule. Once the goal
category is on the map every agent goes to it alike. It STOPs when the local planner finds it
within the stop distance of the goal's map cells, or when the goal is in view closer than that
(``visible_goal_distance``): the map-based distance cannot cross the furniture a goal stands on (a
tv on a cabinet is ringed by the cabinet's obstacle cells), while success is measured through
furniture; a goal pixel in view is joined to the camera by a free straight line at camera height,
which no wall crosses, so its horizontal distance bounds the geodesic one from above.

Stalls and loops are caught here for every agent (docs/agents.md; thresholds in PlannerConfig):
- a forward move that does not move the agent (``collision_move_m``) is a blocked forward: the local
  planner marks the place ahead in its collision map, which it routes round; ``blocked_run_limit``
  of them in a row give the current target up (``give_up_target``) and the agent replans;
- the goal on the map is tracked like any target: neither approached nor new ground covered for
  ``goal_stall_steps`` steps (``_goal_stalled``), blocked as above, or blocked
  ``goal_blocked_limit`` times on one approach, it is given up: the goal cells seen then, grown by
  ``GOAL_GIVE_UP_RADIUS_M``, are ignored for ``goal_retry_steps`` steps, during which the agent
  explores (FBE with nothing left to explore tries the goal again at once);
- ``note_target`` keeps the targets chosen in turn; a target chosen again with one other in between
  ``oscillation_returns`` times running (A B A B) is an oscillation, and the subclass gives it up.
A subclass may ask for a look round (``look_around``): the agent turns in place through a full
circle before it chooses its next target, unless the goal comes on the map meanwhile.
``diagnostics()`` reports them: blocked forwards (total and longest run), replans by cause, targets
given up, and the longest run of steps without progress towards the target of the moment.

Time per stage (seconds) is kept for every step: ``mapping`` (the mapper update), ``local`` (the
local planner), and whatever stages a subclass times with ``self.stage(name)``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from enum import StrEnum
from typing import Any, Protocol

import numpy as np

from dipp.categories import GOAL_CATEGORIES, category_index
from dipp.config import AgentConfig, SensorConfig  # noqa: F401 (AgentConfig: the agents' config, here for them)
from dipp.geometry.grid import GridSpec
from dipp.graph.candidates import dilate
from dipp.mapping.mapper import SemanticMap, SemanticMapper
from dipp.mapping.projection import camera_intrinsics
from dipp.planning.fmm_local import MOVE_FORWARD, STOP, TURN_LEFT, FMMLocalPlanner, LocalPlan
from dipp.sim.episodes import Episode


class StopReason(StrEnum):
    """Why an agent called STOP (``diagnostics()["stop_reason"]``; None: it did not)."""

    MAP = "map"  # in the goal's success zone on the map
    VIEW = "view"  # a goal pixel in view within the success distance


GOAL_GIVE_UP_RADIUS_M = 1.0  # a given-up goal on the map is ignored this far round its cells (the object as it grows)
GOAL_PROGRESS_CELL_M = 0.25  # on the way to the goal, entering a square of this side not entered before is progress


class Agent(Protocol):
    name: str

    def reset(self, episode: Episode) -> None: ...

    def act(self, observation: dict[str, Any]) -> int: ...

    def diagnostics(self) -> dict[str, Any]:
        """What the evaluation records beside the metrics (e.g. the graph's nodes for Node Recall)."""
        ...


class StageTimes:
    """Wall time per stage: totals over the episode, and the stages of the current step."""

    def __init__(self) -> None:
        self.total: dict[str, float] = {}
        self.count: dict[str, int] = {}
        self.step: dict[str, float] = {}

    def add(self, name: str, seconds: float) -> None:
        self.total[name] = self.total.get(name, 0.0) + seconds
        self.count[name] = self.count.get(name, 0) + 1
        self.step[name] = self.step.get(name, 0.0) + seconds

    def summary(self) -> dict[str, dict[str, float]]:
        """{stage: {"total_s", "calls", "mean_ms"}}, JSON-ready."""
        return {k: {"total_s": round(v, 6), "calls": self.count[k], "mean_ms": round(1000 * v / self.count[k], 3)}
                for k, v in sorted(self.total.items())}


def visible_goal_distance(depth: np.ndarray, semantic: np.ndarray, goal_category: int, sensor: SensorConfig,
                          min_pixels: int = 1) -> float:
    """Horizontal distance (m) from the camera to the ``min_pixels``-th nearest pixel of the goal
    category in view with a depth reading (depth < max_depth; a clipped near reading counts at
    min_depth, which errs on the far side only if the surface is nearer still); inf when fewer
    pixels show it."""
    depth, semantic = np.asarray(depth), np.asarray(semantic)
    if depth.shape != semantic.shape or depth.ndim != 2:
        raise ValueError(f"depth {depth.shape} and semantic {semantic.shape} must be equal (H, W) images")
    if min_pixels < 1:
        raise ValueError(f"min_pixels must be >= 1, got {min_pixels}")
    hit = (semantic == goal_category) & (depth < sensor.max_depth)
    if np.count_nonzero(hit) < min_pixels:
        return math.inf
    h, w = depth.shape
    fx, _, cx, _ = camera_intrinsics(w, h, sensor.hfov_deg)
    xn = (np.arange(w) - cx) / fx  # x / z of each column: horizontal range = z * sqrt(1 + xn²)
    rows, cols = np.nonzero(hit)
    ranges = depth[rows, cols] * np.sqrt(1.0 + xn[cols] ** 2)
    return float(np.partition(ranges, min_pixels - 1)[min_pixels - 1])


class MapAgent:
    """Mapper + FMM local planner + collision detection from the pose + the stop rule. Subclasses
    implement ``choose_target``."""

    name = "map-agent"

    def __init__(self, cfg: AgentConfig | None = None):
        self.cfg = cfg or AgentConfig()
        s = self.cfg.sim
        self.mapper = SemanticMapper(s.sensor, s.grid, self.cfg.mapper)
        self.local: FMMLocalPlanner | None = None
        self.episode: Episode | None = None
        self.times = StageTimes()
        self.step_log: list[dict[str, float]] = []
        self._reset_stall_state()

    def _reset_stall_state(self) -> None:
        """The stall and loop tracking of an episode (see the module docstring), all at zero."""
        self._goal_best, self._goal_since = math.inf, 0  # progress towards the goal on the map
        self._goal_blocked = 0  # blocked forwards on the way to it
        self._goal_visited: set[tuple[int, int]] = set()  # the squares the agent has been in on the way
        self._on_goal = False
        self._goal_ignored: np.ndarray | None = None  # goal cells given up, and until which step
        self._goal_ignored_until = 0
        self.blocked_forwards = self.blocked_run = self.longest_blocked_run = 0
        self._just_blocked = False
        self.longest_no_progress = 0
        self.replan_causes: dict[str, int] = {}
        self.targets_given_up = 0
        self._target_history: list[tuple[float, float]] = []
        self.oscillations = 0
        self._turns_left = 0  # of a look round in progress
        self.look_arounds = 0

    # --------------------------------------------------------------------------------------- API
    def reset(self, episode: Episode) -> None:
        if episode.object_category not in GOAL_CATEGORIES:
            raise ValueError(f"{episode.episode_id}: {episode.object_category!r} is not a goal category")
        self.episode = episode
        self.goal_category = category_index(episode.object_category)
        self.mapper.reset(episode.start_position)
        self.spec: GridSpec = self.mapper.map.spec
        self.local = FMMLocalPlanner(self.cfg.planner, self.spec, self.cfg.sim.task)
        self.steps = 0
        self._best_d, self._since_progress = math.inf, 0  # progress towards the current target
        self._reset_stall_state()
        self.last_action: int | None = None
        self.last_pose: np.ndarray | None = None
        self.trajectory: list[tuple[float, float]] = []
        self.last_plan: LocalPlan | None = None
        self.stop_reason: StopReason | None = None
        self.times = StageTimes()
        self.step_log = []
        self.on_reset()

    def retarget(self, episode: Episode, keep_memory: bool = True) -> None:
        """The next goal of a lifelong sequence (``episode``: its goal, from where the agent stands),
        without a reset: the map and the local planner's collision marks are kept; what concerns the
        old goal (its stall tracking, targets, the steps and timings of the subtask) starts afresh.
        ``keep_memory`` False drops whatever else the agent has learnt beyond the map (the graph), as
        ``on_retarget`` says per agent."""
        if self.episode is None or self.local is None:
            raise RuntimeError("call reset(episode) before retarget()")
        if episode.object_category not in GOAL_CATEGORIES:
            raise ValueError(f"{episode.episode_id}: {episode.object_category!r} is not a goal category")
        self.episode = episode
        self.goal_category = category_index(episode.object_category)
        self.steps = 0
        self._best_d, self._since_progress = math.inf, 0
        self._reset_stall_state()
        self.last_action = None
        self.last_pose = None
        self.trajectory = []
        self.last_plan = None
        self.stop_reason = None
        self.times = StageTimes()
        self.step_log = []
        self.on_retarget(keep_memory)

    def act(self, observation: dict[str, Any]) -> int:
        if self.episode is None or self.local is None:
            raise RuntimeError("call reset(episode) before act()")
        self.times.step = {}
        pose = np.asarray(observation["pose"], dtype=float)
        self._detect_collision(pose)
        with self.stage("mapping"):
            smap = self.mapper.update(observation["depth"], observation["semantic"], pose)
        self.trajectory.append((float(pose[0]), float(pose[1])))
        self.after_mapping(smap, pose)
        blocked = self._just_blocked and self.blocked_run % self.cfg.planner.blocked_run_limit == 0
        goal_cells = self._goal_cells(smap)
        action = plan = None
        if goal_cells.any():
            # The goal is on the map: go to it and stop in its success zone (every agent alike).
            self._turns_left = 0  # a look round has found it
            if not self._on_goal:
                self._goal_best, self._goal_since, self._goal_blocked = math.inf, 0, 0
                self._goal_visited.clear()
            self._goal_blocked += self._just_blocked
            self._on_goal = True
            with self.stage("local"):
                action, plan = self.local.plan(smap.data, pose, goal_cells, stop_allowed=True)
            if action == STOP:
                self.stop_reason = StopReason.MAP
            elif blocked or self._goal_stalled(plan, pose) or self._goal_blocked >= self.cfg.planner.goal_blocked_limit:
                self._give_up_goal(smap, "goal_blocked" if blocked else "goal_no_progress")
                action = plan = None
                blocked = False  # the goal took the blame; the exploration target starts afresh
        if action is None:
            self._on_goal = False
            if blocked:
                self.give_up_target("blocked")
            if self._turns_left > 0:
                self._turns_left -= 1
                action, plan = TURN_LEFT, LocalPlan(TURN_LEFT, None, math.inf, None, False, "look_around",
                                                    (0, 0, 0, 0))
            else:
                target = self.choose_target(smap, pose, observation)
                with self.stage("local"):
                    action, plan = self.local.plan(smap.data, pose, target)
                self.after_plan(plan)
        if action != STOP and self._goal_in_reach(observation):
            action, plan = STOP, _stopped(plan)
            self.stop_reason = StopReason.VIEW
        self.last_plan = plan
        self.last_action, self.last_pose = int(action), pose
        self.steps += 1
        self.step_log.append({"step": self.steps, **self.times.step})
        return int(action)

    def settings(self) -> dict[str, Any]:
        """This agent's own rules in effect (its config class's fields, defaults resolved), which an
        evaluation records and compares on resume; the shared configs are recorded whole beside them."""
        return {}

    def diagnostics(self) -> dict[str, Any]:
        """steps, the node set for Node Recall (None: this agent places none), time per stage, and
        the stall and loop counts (see the module docstring)."""
        return {"agent": self.name, "steps": self.steps, "nodes": None, "num_nodes": 0,
                "stop_reason": self.stop_reason, "timing": self.times.summary(),
                "blocked_forwards": self.blocked_forwards, "longest_blocked_run": self.longest_blocked_run,
                "replan_causes": dict(sorted(self.replan_causes.items())),
                "targets_given_up": self.targets_given_up, "oscillations": self.oscillations,
                "longest_no_progress": self.longest_no_progress, "look_arounds": self.look_arounds}

    # ------------------------------------------------------------------ progress towards a target
    def restart_progress_if_new(self, old, new, same_target_m: float | None = None) -> None:
        """A target more than ``same_target_m`` (default PlannerConfig.same_target_m) from the old one
        starts its progress count afresh; re-choosing (nearly) the same one continues it, so a target
        the agent cannot reach is found out even when it is re-chosen more often than the stall limit."""
        same = self.cfg.planner.same_target_m if same_target_m is None else same_target_m
        if new is None or old is None or math.hypot(new[0] - old[0], new[1] - old[1]) > same:
            self._best_d, self._since_progress = math.inf, 0

    def note_progress(self, distance: float, min_gain_m: float = 0.05) -> int:
        """Record the local planner's distance to the target; returns the steps since it last shrank."""
        if distance < self._best_d - min_gain_m:
            self._best_d, self._since_progress = distance, 0
        else:
            self._since_progress += 1
            self.longest_no_progress = max(self.longest_no_progress, self._since_progress)
        return self._since_progress

    def count_replan(self, cause: str) -> None:
        """Count a change of target by its cause (reported in the diagnostics)."""
        self.replan_causes[cause] = self.replan_causes.get(cause, 0) + 1

    def note_given_up(self, cause: str) -> None:
        """Count a target given up (and the replan it causes)."""
        self.targets_given_up += 1
        self.count_replan(cause)

    def note_target(self, xy) -> bool:
        """Record a newly chosen target; True when the agent oscillates: the last
        2 x ``oscillation_returns`` distinct targets alternate between two places (A B A B). The
        history is then cleared, so the subclass gives the target up once."""
        if xy is None:
            return False
        xy = (float(xy[0]), float(xy[1]))
        same = self.cfg.planner.same_target_m
        h = self._target_history
        if h and math.hypot(xy[0] - h[-1][0], xy[1] - h[-1][1]) <= same:
            return False  # the same target again: no change of mind
        h.append(xy)
        del h[:-16]
        k = 2 * self.cfg.planner.oscillation_returns
        if len(h) < k:
            return False
        last = h[-k:]

        def near(p, q) -> bool:
            return math.hypot(p[0] - q[0], p[1] - q[1]) <= same

        if not all(near(last[i], last[k - 2 + i % 2]) for i in range(k)):
            return False
        h.clear()
        self.oscillations += 1
        return True

    # ---------------------------------------------------------------------------------- for subclasses
    def on_reset(self) -> None:
        pass

    def on_retarget(self, keep_memory: bool) -> None:
        """A subclass's own state for a new goal (``retarget``): its targets always afresh, what it
        has learnt beyond the map kept only with ``keep_memory``."""

    def after_mapping(self, smap: SemanticMap, pose: np.ndarray) -> None:
        """Called every step after the map update."""

    def choose_target(self, smap: SemanticMap, pose: np.ndarray, observation: dict[str, Any]):
        """Where to go while the goal is not on the map: world (x, y) or a bool mask on the map grid."""
        raise NotImplementedError

    def after_plan(self, plan: LocalPlan) -> None:
        pass

    def look_around(self) -> None:
        """Turn in place through a full circle (TURN_LEFT steps) before the next target is chosen:
        the detector finds small goals only from close by (docs/perception.md), so a place the agent
        came to for the goal is looked at from every side before it is given up."""
        self._turns_left = max(1, round(360.0 / self.cfg.sim.task.turn_angle_deg))
        self.look_arounds += 1

    def give_up_target(self, cause: str) -> None:
        """Drop the current exploration target (the forward moves towards it were blocked, ``cause``
        "blocked"): a subclass marks it given up and chooses another on this step's choose_target."""

    @contextmanager
    def stage(self, name: str) -> Iterator[None]:
        """Time a block as stage ``name`` (adds to the step's and the episode's totals)."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            self.times.add(name, time.perf_counter() - t0)

    # --------------------------------------------------------------------------------------- internal
    def _goal_in_reach(self, observation: dict[str, Any]) -> bool:
        n = self.cfg.visible_stop_pixels
        if n <= 0:
            return False
        reach = self.cfg.sim.task.success_distance - self.cfg.planner.stop_margin_m
        d = visible_goal_distance(observation["depth"], observation["semantic"], self.goal_category,
                                  self.cfg.sim.sensor, n)
        return d <= reach

    def _detect_collision(self, pose: np.ndarray) -> None:
        self._just_blocked = False
        if self.last_action == MOVE_FORWARD and self.last_pose is not None:
            moved = math.hypot(pose[0] - self.last_pose[0], pose[1] - self.last_pose[1])
            if moved < self.cfg.collision_move_m:
                assert self.local is not None
                self.local.record_collision(pose)
                self.blocked_forwards += 1
                self.blocked_run += 1
                self.longest_blocked_run = max(self.longest_blocked_run, self.blocked_run)
                self._just_blocked = True
            else:
                self.blocked_run = 0

    def _goal_cells(self, smap: SemanticMap) -> np.ndarray:
        """The goal category's map cells, less those given up (until it is time to retry them)."""
        cells = smap.category(self.goal_category).astype(bool)
        if self._goal_ignored is not None:
            if self.steps >= self._goal_ignored_until:
                self._goal_ignored = None
            else:
                cells &= ~self._goal_ignored
        return cells

    def goal_given_up(self) -> bool:
        """Whether a goal on the map is given up now (ignored until it is time to retry it)."""
        return self._goal_ignored is not None

    def retry_given_up_goal(self) -> bool:
        """Head for a given-up goal on the map again now (for an agent with nothing left to explore);
        False when none is given up."""
        if self._goal_ignored is None:
            return False
        self._goal_ignored = None
        return True

    def _goal_stalled(self, plan: LocalPlan, pose: np.ndarray) -> bool:
        """Progress towards the goal on the map: True when for ``goal_stall_steps`` steps it has been
        neither approached (by 0.05 m) nor has the agent entered a GOAL_PROGRESS_CELL_M square it had
        not been in on this approach: sliding along an obstacle the mapper cannot see does not
        shorten the distance until the agent is past it, but it covers new ground; walking up and
        down in front of it does not."""
        d = plan.distance_to_goal
        cell = (int(math.floor(pose[0] / GOAL_PROGRESS_CELL_M)), int(math.floor(pose[1] / GOAL_PROGRESS_CELL_M)))
        new_ground = cell not in self._goal_visited
        self._goal_visited.add(cell)
        if d < self._goal_best - 0.05 or new_ground:
            self._goal_best, self._goal_since = min(d, self._goal_best), 0
        else:
            self._goal_since += 1
            self.longest_no_progress = max(self.longest_no_progress, self._goal_since)
        return self._goal_since >= self.cfg.planner.goal_stall_steps

    def _give_up_goal(self, smap: SemanticMap, cause: str) -> None:
        cells = smap.category(self.goal_category).astype(bool)
        grown = dilate(cells, GOAL_GIVE_UP_RADIUS_M, self.spec.resolution)
        self._goal_ignored = grown if self._goal_ignored is None else self._goal_ignored | grown
        self._goal_ignored_until = self.steps + self.cfg.planner.goal_retry_steps
        self._goal_best, self._goal_since, self._goal_blocked = math.inf, 0, 0
        self._goal_visited.clear()
        self.note_given_up(cause)


def _stopped(plan: LocalPlan) -> LocalPlan:
    """The local plan of a step on which the agent stopped because the goal was in view and near."""
    return LocalPlan(STOP, None, plan.distance_to_goal, plan.stop_distance, True, "stop_in_view", plan.window)
