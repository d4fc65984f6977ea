"""The agent interface and what every map-based agent shares.

An agent sees only what Habitat's ObjectNav agent sees: the observation dict of ObjectNavEnv
(rgb, depth, semantic, instance, pose, objectgoal) and, at reset, the episode's start position (to
place its map) and goal. ``reset(episode)`` then ``act(observation) -> action`` each step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from dipp.categories import GOAL_CATEGORIES, category_index
from dipp.config import MapperConfig, PlannerConfig, SimConfig
from dipp.mapping.mapper import SemanticMap, SemanticMapper
from dipp.planning.fmm_local import MOVE_FORWARD, FMMLocalPlanner
from dipp.sim.episodes import Episode
from dipp.sim.grid import GridSpec


class Agent(Protocol):
    name: str

    def reset(self, episode: Episode) -> None: ...

    def act(self, observation: dict[str, Any]) -> int: ...

    def diagnostics(self) -> dict[str, Any]:
        """What the evaluation records beside the metrics (e.g. the graph's nodes for Node Recall)."""
        ...


@dataclass
class AgentConfig:
    sim: SimConfig = field(default_factory=SimConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    collision_move_m: float = 0.05  # a forward move that advanced less than this collided (SemExp)


class MapAgent:
    """Mapper + FMM local planner + collision detection from the pose: the part of every agent here
    that is not the choice of where to go. Subclasses implement ``choose_target``."""

    name = "map-agent"

    def __init__(self, cfg: AgentConfig | None = None):
        self.cfg = cfg or AgentConfig()
        s = self.cfg.sim
        self.mapper = SemanticMapper(s.sensor, s.grid, self.cfg.mapper)
        self.local: FMMLocalPlanner | None = None
        self.episode: Episode | None = None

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
        self.last_action: int | None = None
        self.last_pose: np.ndarray | None = None
        self.trajectory: list[tuple[float, float]] = []
        self.last_plan = None
        self.on_reset()

    def act(self, observation: dict[str, Any]) -> int:
        if self.episode is None or self.local is None:
            raise RuntimeError("call reset(episode) before act()")
        pose = np.asarray(observation["pose"], dtype=float)
        self._detect_collision(pose)
        smap = self.mapper.update(observation["depth"], observation["semantic"], pose)
        self.trajectory.append((float(pose[0]), float(pose[1])))
        goal_cells = smap.category(self.goal_category).astype(bool)
        if goal_cells.any():
            # The goal is on the map: go to it and stop in its success zone (every agent alike).
            action, plan = self.local.plan(smap.data, pose, goal_cells, stop_allowed=True)
        else:
            target = self.choose_target(smap, pose, observation)
            action, plan = self.local.plan(smap.data, pose, target)
            self.after_plan(plan)
        self.last_plan = plan
        self.last_action, self.last_pose = int(action), pose
        self.steps += 1
        return int(action)

    def diagnostics(self) -> dict[str, Any]:
        return {"steps": self.steps}

    # ---------------------------------------------------------------------------------- for subclasses
    def on_reset(self) -> None:
        pass

    def choose_target(self, smap: SemanticMap, pose: np.ndarray, observation: dict[str, Any]):
        """Where to go while the goal is not on the map: world (x, y) or a bool mask on the map grid."""
        raise NotImplementedError

    def after_plan(self, plan) -> None:
        pass

    # --------------------------------------------------------------------------------------- internal
    def _detect_collision(self, pose: np.ndarray) -> None:
        if self.last_action == MOVE_FORWARD and self.last_pose is not None:
            moved = math.hypot(pose[0] - self.last_pose[0], pose[1] - self.last_pose[1])
            if moved < self.cfg.collision_move_m:
                assert self.local is not None
                self.local.record_collision(pose)
