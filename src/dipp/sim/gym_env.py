"""The simulator through gymnasium's conventions: ``gymnasium.make("dipp/ObjectNav-v0", ...)``.

``import dipp`` registers the id (the entry point is ``ObjectNavGymEnv`` below), so::

    import gymnasium, dipp
    env = gymnasium.make("dipp/ObjectNav-v0", episodes="src/dipp/assets/benchmarks/val-v1/episodes.json.gz")
    obs, info = env.reset(seed=0)

``ObjectNavGymEnv`` runs the ObjectNav task of ``dipp.sim.env.ObjectNavEnv`` (same actions, step
limit, success rule, observations and info) over many houses, as Habitat's ``Env`` does over a
dataset. Where its episodes come from:

- ``episodes=FILE`` (a dipp-episodes JSON.gz, or a list of ``Episode``): ``reset()`` without options
  takes the next episode, as Habitat's episode iterator does: in file order, or shuffled by the seed
  (``shuffle=True``), episodes of one scene kept together (``group_by_scene``), cycling forever (a
  shuffled iterator draws a new order each cycle; ``shuffle`` and ``group_by_scene`` apply to files).
  ``reset(seed=s)`` starts the iteration over: the same seed gives the same sequence of episodes and
  the same noise streams.
- ``scenes=DIR`` (dipp-scene JSON files): ``reset()`` samples a fresh episode: a house drawn from the
  folder, then a start and a goal drawn as ``dipp episodes generate`` draws them (goal reachable,
  geodesic distance 1-30 m, the whole house inside the agent's map window from the start).

``reset(options={"episode": Episode(...)})`` runs that episode, whichever the source.

Spaces (fixed for the env's life, whichever house an episode is in):

- actions: ``Discrete(4)``: 0 STOP, 1 MOVE_FORWARD (0.25 m), 2 TURN_LEFT (30°), 3 TURN_RIGHT (30°);
- ``rgb`` (H, W, 3) uint8; ``depth`` (H, W) float32 metres in [min_depth, max_depth]; ``semantic``
  (H, W) int16 category index or -1; ``instance`` (H, W) int32 object index or -1 (dipp.sim.sensor);
- ``pose`` (3,) float64: world x, y in metres inside the box covering every house the env can load
  (each house's grid extent: its footprint plus the grid margin), yaw in radians in [-pi, pi]. The
  true pose is always in the box; with odometry noise the dead-reckoned estimate could drift out of
  it, and is then clipped to it;
- ``objectgoal``: ``Discrete(6)``, the index of the goal in ``dipp.categories.GOAL_CATEGORIES``.

Reward: 1 for a successful STOP, else 0 (``ObjectNavEnv``'s); ``HabitatReward`` wraps it in Habitat's
dense ObjectNav reward for learning agents. ``render()`` returns the RGB frame (render_mode
``"rgb_array"``, and also without a render mode); render_mode ``"top_down"`` returns a north-up map
of the house with the goal's success zone and the agent.
"""

from __future__ import annotations

import functools
import math
import os
from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from dipp.categories import CATEGORIES, GOAL_CATEGORIES
from dipp.config import SimConfig
from dipp.geometry.grid import GridSpec
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode, generate_episodes, read_episode_file
from dipp.sim.world import World, load_world

ENV_ID = "dipp/ObjectNav-v0"  # registered by ``import dipp`` (dipp/__init__.py)
RENDER_MODES = ("rgb_array", "top_down")
_SAMPLE_TRIES = 100  # houses drawn before a scenes folder is declared to give no episode


class ObjectNavGymEnv(gym.Env):
    """ObjectNav over a dataset of episodes or a folder of houses (see the module's docstring)."""

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 5}

    def __init__(self, episodes: str | os.PathLike | Sequence[Episode] | None = None,
                 scenes: str | os.PathLike | None = None, *, shuffle: bool = False, group_by_scene: bool = True,
                 max_steps: int | None = None, config: SimConfig | None = None, render_mode: str | None = None,
                 scene_cache: int = 4):
        if (episodes is None) == (scenes is None):
            raise ValueError("ObjectNavGymEnv needs one of episodes=FILE or scenes=DIR")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode {render_mode!r}: expected one of {', '.join(RENDER_MODES)} or None")
        config = config or SimConfig()
        if max_steps is not None:
            if int(max_steps) < 1:
                raise ValueError(f"max_steps {max_steps}: must be at least 1")
            config = replace(config, task=replace(config.task, max_steps=int(max_steps)))
        self.config = config
        self.render_mode = render_mode
        self.shuffle, self.group_by_scene = bool(shuffle), bool(group_by_scene)
        self._scene_cache = max(1, int(scene_cache))
        self._worlds: OrderedDict[str, ObjectNavEnv] = OrderedDict()
        if episodes is not None:
            if isinstance(episodes, (str, os.PathLike)):
                episodes = read_episode_file(episodes)[0]
            self.episodes: list[Episode] = list(episodes)
            if not self.episodes:
                raise ValueError("ObjectNavGymEnv: the episode list is empty")
            missing = [e.episode_id for e in self.episodes if e.scene_path is None]
            if missing:
                raise ValueError(f"episodes {missing[:3]} carry no scene_path (read them with dipp.sim.episodes)")
            scene_paths = sorted({str(e.scene_path) for e in self.episodes})
            self.scenes: list[str] = []
        else:
            self.episodes = []
            self.scenes = sorted(str(p) for p in Path(scenes).glob("*.json"))
            if not self.scenes:
                raise ValueError(f"{scenes}: no scene files (*.json)")
            scene_paths = self.scenes
        lo, hi = _extent(scene_paths, config)
        s = config.sensor
        self.action_space = gym.spaces.Discrete(4)
        self.observation_space = gym.spaces.Dict({
            "rgb": gym.spaces.Box(0, 255, (s.height, s.width, 3), np.uint8),
            "depth": gym.spaces.Box(s.min_depth, s.max_depth, (s.height, s.width), np.float32),
            "semantic": gym.spaces.Box(-1, len(CATEGORIES) - 1, (s.height, s.width), np.int16),
            "instance": gym.spaces.Box(-1, 2**31 - 1, (s.height, s.width), np.int32),
            "pose": gym.spaces.Box(np.array([lo[0], lo[1], -math.pi]), np.array([hi[0], hi[1], math.pi]),
                                   (3,), np.float64),
            "objectgoal": gym.spaces.Discrete(len(GOAL_CATEGORIES)),
        })
        self._order: list[int] = []
        self._cursor = 0
        self._sampled = 0
        self._env: ObjectNavEnv | None = None
        self._map_cache: tuple[World, str, np.ndarray] | None = None

    # ------------------------------------------------------------------------------------ gym API
    @property
    def episode(self) -> Episode | None:
        """The episode running now."""
        return None if self._env is None else self._env.episode

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if seed is not None:  # a seed starts the episode sequence over
            self._order, self._cursor, self._sampled = [], 0, 0
        episode = options.get("episode")
        if episode is not None and not isinstance(episode, Episode):
            raise ValueError("options['episode'] must be a dipp.sim.episodes.Episode")
        if episode is None:
            episode = self._next_from_file() if self.episodes else self._sample_from_scenes()
        if episode.scene_path is None:
            raise ValueError(f"episode {episode.episode_id} carries no scene_path")
        if options.get("episode") is not None:  # a house from elsewhere must fit the pose space too
            lo, hi = _extent([str(episode.scene_path)], self.config)
            space = self.observation_space["pose"]
            if (lo < space.low[:2]).any() or (hi > space.high[:2]).any():
                raise ValueError(f"episode {episode.episode_id}: its house {episode.scene_id} reaches outside this "
                                 "env's pose space (make the env with the episodes or scenes it is to run)")
        self._env = self._inner(str(episode.scene_path))
        # The noise streams follow this env's generator, so the seed given to reset fixes them too.
        noise_seed = int(self.np_random.integers(2**31))
        obs, info = self._env.reset(seed=noise_seed, options={"episode": episode})
        return self._observation(obs), self._info(info)

    def step(self, action):
        # only an integer of the action space (numpy's too): int() would turn 1.5, "1" or True into an action.
        # The error is the one gymnasium's own environments raise for an action outside their space.
        if isinstance(action, bool) or not self.action_space.contains(action):
            raise AssertionError(f"{action!r} ({type(action)}) invalid")
        if self._env is None:
            raise RuntimeError("call reset() before step()")
        obs, reward, terminated, truncated, info = self._env.step(int(action))
        return self._observation(obs), float(reward), terminated, truncated, self._info(info)

    def render(self):
        if self._env is None:
            return None
        if self.render_mode == "top_down":
            return self._top_down()
        return self._env.render().copy()

    def close(self):
        self._worlds.clear()
        self._env = None

    # ---------------------------------------------------------------------------------- episodes
    def _next_from_file(self) -> Episode:
        if self._cursor >= len(self._order):  # a new cycle (the first after a seed, or the list ran out)
            self._order = self._draw_order()
            self._cursor = 0
        episode = self.episodes[self._order[self._cursor]]
        self._cursor += 1
        return episode

    def _draw_order(self) -> list[int]:
        n = len(self.episodes)
        order = [int(i) for i in self.np_random.permutation(n)] if self.shuffle else list(range(n))
        if self.group_by_scene:  # scenes in the order they first come, each one's episodes together
            first: dict[str, int] = {}
            for k, i in enumerate(order):
                first.setdefault(str(self.episodes[i].scene_path), k)
            order.sort(key=lambda i: first[str(self.episodes[i].scene_path)])  # stable: keeps the rest
        return order

    def _sample_from_scenes(self) -> Episode:
        for _ in range(_SAMPLE_TRIES):
            path = self.scenes[int(self.np_random.integers(len(self.scenes)))]
            world = self._inner(path).world
            name = Path(path).name
            eps = generate_episodes(world, name, 1, int(self.np_random.integers(2**31)),
                                    map_size_cells=self.config.grid.map_size_cells, first_index=self._sampled)
            if eps:
                self._sampled += 1
                return replace(eps[0], scene_path=path)
        raise RuntimeError(f"{_SAMPLE_TRIES} houses drawn from {Path(self.scenes[0]).parent} gave no episode (no "
                           "reachable goal, or no start from which the house fits the agent's map)")

    def _inner(self, path: str) -> ObjectNavEnv:
        """The single-house env of a scene, kept for the last ``scene_cache`` scenes used."""
        env = self._worlds.pop(path, None)
        if env is None:
            env = ObjectNavEnv(load_world(path, self.config), self.config)
            while len(self._worlds) >= self._scene_cache:
                self._worlds.popitem(last=False)
        self._worlds[path] = env
        return env

    # ------------------------------------------------------------------------------ observations
    def _observation(self, obs: dict[str, Any]) -> dict[str, Any]:
        space = self.observation_space["pose"]
        obs["pose"] = np.clip(obs["pose"], space.low, space.high)
        return obs

    def _info(self, info: dict[str, Any]) -> dict[str, Any]:
        ep = self.episode
        assert ep is not None
        return {**info, "episode_id": ep.episode_id, "scene_id": ep.scene_id, "object_category": ep.object_category}

    def _top_down(self) -> np.ndarray:
        env = self._env
        assert env is not None and env.episode is not None
        goal = env.episode.object_category
        if self._map_cache is None or self._map_cache[0] is not env.world or self._map_cache[1] != goal:
            self._map_cache = (env.world, goal, top_down_base(env.world, goal))
        from dipp.viz.episode_plot import _draw_agent, _Pixels

        img = self._map_cache[2].copy()
        spec = env.world.grids.spec
        # the episode pictures' arrowhead, on this picture's pixels (row 0 = the grid's north edge)
        to_px = _Pixels(top=spec.origin[1] / spec.resolution + spec.shape[0], left=spec.origin[0] / spec.resolution,
                        resolution=spec.resolution, scale=TOP_DOWN_SCALE)
        _draw_agent(img, to_px, env.pose)
        return img


# -------------------------------------------------------------------------------------- the reward
class HabitatReward(gym.Wrapper):
    """Habitat's ObjectNav reward for learning agents: each step, the decrease of the geodesic distance
    to the goal's success zone (metres), plus ``success_reward`` on a successful STOP, plus
    ``slack_reward`` (a small penalty per step, so dawdling costs). The defaults are habitat-baselines'
    RL defaults (success 2.5, slack -0.01)."""

    def __init__(self, env: gym.Env, success_reward: float = 2.5, slack_reward: float = -0.01):
        super().__init__(env)
        self.success_reward, self.slack_reward = float(success_reward), float(slack_reward)
        self._distance = 0.0

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        self._distance = float(info["geodesic_distance"])
        return obs, info

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        d = float(info["geodesic_distance"])
        # A cell cut off from the goal has no distance: the step then earns no progress term.
        progress = self._distance - d if math.isfinite(d) and math.isfinite(self._distance) else 0.0
        self._distance = d
        reward = progress + self.slack_reward + (self.success_reward if info["success"] else 0.0)
        return obs, reward, terminated, truncated, info


# ------------------------------------------------------------------------------------- the top view
TOP_DOWN_SCALE = 2  # pixels per 5 cm cell
_OUTSIDE, _WALL, _FLOOR, _NAVIGABLE = (235, 235, 235), (40, 40, 40), (200, 200, 200), (255, 255, 255)
_ZONE = np.array([60, 190, 90])


def top_down_base(world: World, goal: str, scale: int = TOP_DOWN_SCALE) -> np.ndarray:
    """North-up picture of a house: walls, navigable floor, objects in their category colours, the
    success zone of ``goal`` tinted green. (rows, cols) = the world grid's, times ``scale``."""
    from dipp.viz.palette import category_color

    g = world.grids
    img = np.empty((*g.spec.shape, 3), np.uint8)
    img[:] = _OUTSIDE
    img[g.floor] = _FLOOR
    img[g.navigable] = _NAVIGABLE
    img[g.walls] = _WALL
    colours = np.array([[round(255 * v) for v in category_color(c)] for c in world.instance_categories] or
                       np.zeros((0, 3)), np.uint8)
    objects = g.instance_map >= 0
    img[objects] = colours[g.instance_map[objects]]
    zone = world.success_zone(goal)
    img[zone] = (0.55 * img[zone] + 0.45 * _ZONE).astype(np.uint8)
    img = np.flipud(img)  # row = y grows north; pictures have north up
    return np.ascontiguousarray(np.repeat(np.repeat(img, scale, axis=0), scale, axis=1))


# ---------------------------------------------------------------------------------------- extents
def _extent(scene_paths: Sequence[str], config: SimConfig) -> tuple[np.ndarray, np.ndarray]:
    """(lo, hi) world x, y of the box covering every listed house's grid."""
    boxes = np.array([_scene_extent(p, os.path.getmtime(p) if os.path.isfile(p) else 0.0, config)
                      for p in scene_paths])
    return boxes[:, :2].min(axis=0), boxes[:, 2:].max(axis=0)


@functools.lru_cache(maxsize=4096)
def _scene_extent(path: str, mtime: float, config: SimConfig) -> tuple[float, float, float, float]:
    """One house's grid extent (xmin, ymin, xmax, ymax); cached per file version, as several envs of a
    process (a check, a vector of envs) read the same houses."""
    if path.endswith(".json"):  # a dipp scene: its grid covers its footprint (as scene_grids places it)
        from dipp.sim.scene import load_scene

        spec = GridSpec.covering(load_scene(path).bounds(), config.grid.resolution)
    else:  # a mesh scene: the grid its world was rasterised on
        spec = load_world(path, config).grids.spec
    return (spec.origin[0], spec.origin[1], spec.origin[0] + spec.shape[1] * spec.resolution,
            spec.origin[1] + spec.shape[0] * spec.resolution)
