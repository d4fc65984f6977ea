"""ObjectNavEnv: the Habitat ObjectNav task (paper Sec. III) on the embedded simulator.

Actions (Habitat's order): 0 STOP, 1 MOVE_FORWARD (0.25 m), 2 TURN_LEFT (30°), 3 TURN_RIGHT (30°).
The episode ends at STOP or after 500 steps. A forward move that would enter non-navigable space
slides along the obstacle (the blocked axis is dropped) as Habitat does, and reports a collision.

Observations: ``rgb``, ``depth``, ``semantic``, ``instance`` (see dipp.sim.sensor), ``pose``
(world x, y, yaw; with odometry noise when enabled, drifting from the true pose) and
``objectgoal`` (goal index). ``info`` carries what the metrics need. With ``rgb=False`` there is no
``rgb`` (an evaluation: the agents read depth and semantics only); ``render()`` then draws the frame
of the moment on demand.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import gymnasium as gym
import numpy as np

from dipp.actions import ACTION_NAMES, MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT  # noqa: F401 (the env's actions)
from dipp.categories import GOAL_CATEGORIES, goal_index
from dipp.config import PerceptionConfig, SimConfig
from dipp.seeding import stable_hash
from dipp.sim.episodes import Episode
from dipp.sim.perception import Detector
from dipp.sim.sensor import Sensor
from dipp.sim.world import World

_SUBSTEPS = 5  # a forward move is checked in 5 cm pieces so it cannot jump through thin obstacles


def wrap_angle(a: float) -> float:
    return math.atan2(math.sin(a), math.cos(a))


class ObjectNavEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"]}

    def __init__(self, world: World, cfg: SimConfig | None = None, seed: int = 0,
                 perception: PerceptionConfig | None = None, rgb: bool = True):
        self.world = world
        self.rgb = bool(rgb)
        self.cfg = cfg or world.config
        # a detector's errors on the semantic image (dipp.sim.perception); None or disabled: ground truth
        self.perception = perception if perception is not None and perception.enabled else None
        self.detector: Detector | None = None
        self.sensor = Sensor(world.mesh, self.cfg.sensor)
        s = self.cfg.sensor
        self.action_space = gym.spaces.Discrete(4)
        self.observation_space = gym.spaces.Dict({
            **({"rgb": gym.spaces.Box(0, 255, (s.height, s.width, 3), np.uint8)} if self.rgb else {}),
            "depth": gym.spaces.Box(s.min_depth, s.max_depth, (s.height, s.width), np.float32),
            "semantic": gym.spaces.Box(-1, 127, (s.height, s.width), np.int16),
            "instance": gym.spaces.Box(-1, 2**31 - 1, (s.height, s.width), np.int32),
            "pose": gym.spaces.Box(-np.inf, np.inf, (3,), np.float64),
            "objectgoal": gym.spaces.Discrete(len(GOAL_CATEGORIES)),
        })
        self._seed = seed
        self.episode: Episode | None = None

    # ------------------------------------------------------------------------------------ gym API
    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        episode = options.get("episode")
        if not isinstance(episode, Episode):
            raise ValueError("ObjectNavEnv.reset needs options={'episode': Episode(...)}")
        if not self.world.is_navigable(*episode.start_position):
            raise ValueError(f"episode {episode.episode_id}: start {episode.start_position} is not navigable")
        if episode.object_category not in self.world.categories_present():
            raise ValueError(f"episode {episode.episode_id}: no {episode.object_category} in {self.world.name}")
        self.episode = episode
        # One noise stream per episode: the same seed and episode give the same run.
        base = self._seed if seed is None else seed
        ss = np.random.SeedSequence([base, stable_hash(episode.episode_id)])
        self._odom_rng, self._seg_rng = (np.random.default_rng(s) for s in ss.spawn(2))
        if self.perception is not None:  # a third stream (spawned after the two, so they do not change)
            self.detector = Detector(self.world.instance_categories, self.perception,
                                     np.random.default_rng(ss.spawn(1)[0]))
        self.pose = np.array([*episode.start_position, wrap_angle(episode.start_yaw)], dtype=np.float64)
        self.estimate = self.pose.copy()
        self.steps = 0
        self.path_length = 0.0
        self.called_stop = False
        self.collided = False
        self._distance = self.world.distance_to_goal(episode.object_category)
        self._zone = self.world.success_zone(episode.object_category)
        return self._observe(), self._info()

    def retarget(self, category: str, episode_id: str | None = None):
        """The next goal of a lifelong sequence, from where the agent stands: the pose, its estimate,
        the noise streams and the detector go on; the step count, path length and STOP start afresh.
        Returns the observation of the moment with the new goal in ``objectgoal`` (the frame is the
        last one: the agent has not moved) and the info. ``episode_id`` names the new subtask."""
        if self.episode is None:
            raise RuntimeError("call reset() before retarget()")
        if category not in self.world.categories_present():
            raise ValueError(f"retarget: no {category} in {self.world.name}")
        self._distance = self.world.distance_to_goal(category)
        self._zone = self.world.success_zone(category)
        self.episode = replace(self.episode, episode_id=episode_id or self.episode.episode_id,
                               start_position=(float(self.pose[0]), float(self.pose[1])),
                               start_yaw=float(self.pose[2]), object_category=category,
                               geodesic_distance=self.distance_to_success())
        self.steps = 0
        self.path_length = 0.0
        self.called_stop = False
        self.collided = False
        obs = dict(self._last_obs, objectgoal=goal_index(category))
        self._last_obs = obs
        return obs, self._info()

    def step(self, action: int):
        if self.episode is None:
            raise RuntimeError("call reset() before step()")
        if self.called_stop or self.steps >= self.cfg.task.max_steps:
            raise RuntimeError("episode is over: call reset()")
        action = int(action)
        if action not in (STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT):
            raise ValueError(f"unknown action {action}; expected 0 STOP, 1 MOVE_FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT")
        before = self.pose.copy()
        self.collided = False
        if action == STOP:
            self.called_stop = True
        elif action == MOVE_FORWARD:
            self._forward()
        else:
            turn = self.cfg.turn_angle if action == TURN_LEFT else -self.cfg.turn_angle
            self.pose[2] = wrap_angle(self.pose[2] + turn)
        self.steps += 1
        self.path_length += float(np.hypot(*(self.pose[:2] - before[:2])))
        if action != STOP:
            self._update_estimate(before)
        terminated = self.called_stop
        truncated = not terminated and self.steps >= self.cfg.task.max_steps
        info = self._info()
        reward = 1.0 if (terminated and info["success"]) else 0.0
        return self._observe(), reward, terminated, truncated, info

    def render(self):
        if self.episode is None:
            return None
        if self.rgb:
            return self._last_obs["rgb"]
        return self.sensor.picture(float(self.pose[0]), float(self.pose[1]), float(self.pose[2]))

    # ---------------------------------------------------------------------------------- internals
    def _forward(self) -> None:
        step = self.cfg.task.forward_step / _SUBSTEPS
        d = np.array([math.cos(self.pose[2]), math.sin(self.pose[2])]) * step
        p = self.pose[:2].copy()
        for _ in range(_SUBSTEPS):
            if self.world.is_navigable(*(p + d)):
                p = p + d
                continue
            self.collided = True
            # Slide: keep the component along the obstacle, whichever axis is free and longer.
            slides = [np.array([d[0], 0.0]), np.array([0.0, d[1]])]
            slides.sort(key=lambda v: -abs(v).sum())
            for s in slides:
                if abs(s).sum() > 1e-9 and self.world.is_navigable(*(p + s)):
                    p = p + s
                    break
            else:
                break
        self.pose[:2] = p

    def _update_estimate(self, before: np.ndarray) -> None:
        """Dead reckoning: the estimate follows the true relative motion plus Gaussian noise."""
        dxy = self.pose[:2] - before[:2]
        dyaw = wrap_angle(self.pose[2] - before[2])
        if not self.cfg.task.odometry_noise:
            self.estimate = self.pose.copy()
            return
        c, s = math.cos(-before[2]), math.sin(-before[2])
        fwd, lat = c * dxy[0] - s * dxy[1], s * dxy[0] + c * dxy[1]  # motion in the body frame
        t = self.cfg.task
        if abs(fwd) + abs(lat) > 1e-9:
            fwd += self._odom_rng.normal(0, t.odom_trans_std)
            lat += self._odom_rng.normal(0, t.odom_trans_std)
        dyaw += self._odom_rng.normal(0, math.radians(t.odom_rot_std_deg))
        c, s = math.cos(self.estimate[2]), math.sin(self.estimate[2])
        self.estimate[0] += c * fwd - s * lat
        self.estimate[1] += s * fwd + c * lat
        self.estimate[2] = wrap_angle(self.estimate[2] + dyaw)

    def _observe(self) -> dict[str, Any]:
        seg_rng = self._seg_rng if self.cfg.sensor.seg_noise else None
        obs = self.sensor.render(float(self.pose[0]), float(self.pose[1]), float(self.pose[2]), rng=seg_rng,
                                 rgb=self.rgb)
        if self.detector is not None:
            obs["semantic"] = self.detector.apply(obs["semantic"], obs["instance"], obs["depth"])
        assert self.episode is not None
        obs["pose"] = self.estimate.copy()
        obs["objectgoal"] = goal_index(self.episode.object_category)
        self._last_obs = obs
        return obs

    def distance_to_success(self) -> float:
        rc = self.world.grids.spec.world_to_cell(self.pose[:2])
        return float(self._distance[rc[0], rc[1]])

    def in_success_zone(self) -> bool:
        rc = self.world.grids.spec.world_to_cell(self.pose[:2])
        return bool(self._zone[rc[0], rc[1]])

    def _info(self) -> dict[str, Any]:
        return {
            "world_pose": self.pose.copy(),
            "geodesic_distance": self.distance_to_success(),
            "path_length": self.path_length,
            "collided": self.collided,
            "called_stop": self.called_stop,
            "success": self.called_stop and self.in_success_zone(),
            "steps": self.steps,
        }

