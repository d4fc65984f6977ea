"""Exploration trajectories for training pairs: the agent's semantic map as it
would hold it mid-episode, made by the real ObjectNavEnv (sensor, motion model, odometry and
segmentation noise as configured) and the real SemanticMapper.

The driver is privileged: it steers with the ground-truth navigable grid and geodesic distances
(fast marching), choosing where to go in one of two ways:

- ``"frontier"``: the nearest frontier of the agent's OWN map (``dipp.mapping.frontier``, clusters
  of at least ``DataConfig.frontier_min_cells``), by geodesic distance over the true navigable grid,
  re-chosen every ``replan_every`` steps as the map grows. A reached frontier's surroundings are
  dropped; when the map stops growing for ``stuck_steps`` the driver walks to one random place and
  comes back to frontiers; when no frontier is left it walks between random places.
- ``"random_goals"``: shortest paths between random navigable places, one after another.

Both use ``dipp.sim.scripted.greedy_action`` (the env's discrete actions descending a distance field).
Starts are drawn, as ``dipp.sim.episodes`` draws episode starts, where the whole reachable house
fits in the agent's map centred on the start (when such a start exists); the driver never leaves
that map. In a house that fits from no start (one wider than the 24 m map), the agent's map is
made larger, just enough to hold the house from the start (``map_size_for``), and a snapshot is
the model's 24 m window of it, placed as a DIPP agent places it (``dipp.mapping.window``): the
pair is what the model would be handed at that moment, and no trajectory leaves its map.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy import ndimage

from dipp.categories import CH_EXPLORED, GOAL_CATEGORIES
from dipp.config import DataConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import GridSpec, largest_component, transfer
from dipp.mapping import SemanticMap, SemanticMapper, frontier_clusters, frontier_mask
from dipp.mapping.window import STEP_CELLS, MapWindow
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode
from dipp.sim.scripted import greedy_action
from dipp.sim.world import World

FRONTIER, RANDOM_GOALS = "frontier", "random_goals"
KINDS = (FRONTIER, RANDOM_GOALS)
_WINDOW_MARGIN = 0.5  # metres the driver keeps inside the agent map's edge
_PROGRESS = 0.1  # metres (geodesic) or m² (map growth) that count as progress for the stuck check


@dataclass(frozen=True)
class Snapshot:
    """The agent's map after ``step`` actions of one trajectory."""

    step: int
    map: SemanticMap  # a copy: (19, 480, 480) uint8 in its GridSpec (centred on the start, or the model's window)
    pose: np.ndarray  # (3,) true world pose (x, y, yaw)
    pose_estimate: np.ndarray  # (3,) the pose the agent (and its mapper) believes; = pose without odometry noise
    kind: str  # FRONTIER or RANDOM_GOALS


# ------------------------------------------------------------------------------------- public
def snapshot_schedule(rng: np.random.Generator, cfg: DataConfig) -> list[int]:
    """Sorted distinct snapshot steps, uniform in ``cfg.snapshot_steps`` (inclusive)."""
    lo, hi = cfg.snapshot_steps
    steps = rng.choice(np.arange(lo, hi + 1), size=cfg.snapshots_per_trajectory, replace=False)
    return sorted(int(s) for s in steps)


def trajectory_kind(rng: np.random.Generator, cfg: DataConfig) -> str:
    return FRONTIER if rng.random() < cfg.frontier_fraction else RANDOM_GOALS


def choose_start(world: World, rng: np.random.Generator, map_size_cells: int) -> tuple[float, float, float]:
    """A random start (x, y, yaw) on the largest navigable component; where possible one from which
    that whole component fits, two cells inside, in the agent's map centred on it."""
    reach = largest_component(world.grids.navigable)
    cells = np.argwhere(reach)
    if len(cells) == 0:
        raise ValueError(f"{world.name}: the navigable grid is empty; no start for a trajectory")
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    half = map_size_cells // 2 - 2
    fits = np.all((cells - lo <= half) & (hi - cells <= half - 1), axis=1)
    pool = cells[fits] if fits.any() else cells
    rc = pool[rng.integers(len(pool))]
    x, y = world.grids.spec.cell_to_world(rc)
    return float(x), float(y), float(rng.uniform(-math.pi, math.pi))


def map_size_for(world: World, start_xy: tuple[float, float], size_cells: int) -> int:
    """The agent map for a trajectory from ``start_xy``: ``size_cells`` when the largest navigable
    component fits in it centred on the start (as ``choose_start`` checks), else the smallest size
    the model window can sit in (``check_map_size``) that holds the component with the driver's
    margin to spare."""
    reach = largest_component(world.grids.navigable)
    cells = np.argwhere(reach)
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    rc = world.grids.spec.world_to_cell(start_xy)
    half = size_cells // 2 - 2
    if np.all(rc - lo <= half) and np.all(hi - rc <= half - 1):
        return size_cells
    need = int(max(np.max(rc - lo), np.max(hi - rc))) + 3 + int(math.ceil(_WINDOW_MARGIN / world.grids.spec.resolution))
    step = 2 * STEP_CELLS
    return size_cells + step * max(1, -(-(2 * need - size_cells) // step))


def drivable_region(world: World, map_spec: GridSpec, start_xy: tuple[float, float]) -> np.ndarray:
    """Navigable cells of the scene grid that the driver may use: inside the agent's map (less a
    margin) and connected to the start within it."""
    spec = world.grids.spec
    if not math.isclose(spec.resolution, map_spec.resolution):
        raise ValueError(f"{world.name}: scene grid at {spec.resolution} m but agent map at {map_spec.resolution} m")
    m = int(round(_WINDOW_MARGIN / map_spec.resolution))
    window = np.zeros(map_spec.shape, dtype=bool)
    window[m:map_spec.shape[0] - m, m:map_spec.shape[1] - m] = True
    ok = world.grids.navigable & transfer(window, map_spec, spec, fill=False)
    labels, _ = ndimage.label(ok, structure=np.ones((3, 3)))
    r, c = spec.world_to_cell(start_xy)
    if not (spec.contains_cell((r, c)) and labels[r, c]):
        raise ValueError(f"{world.name}: start {start_xy} is not navigable")
    return labels == labels[r, c]


def run_trajectory(world: World, env: ObjectNavEnv, kind: str, steps: Sequence[int], rng: np.random.Generator,
                   cfg: DataConfig, episode_id: str = "traj") -> Iterator[Snapshot]:
    """Drive one trajectory from a random start and yield a Snapshot after each step in ``steps``
    (sorted, 1..max_steps); the trajectory ends at the last of them. ``env`` must be an
    ObjectNavEnv over ``world`` (one per scene: its sensor is reused); ``rng`` drives every random
    choice (start, places, and the env's noise seed)."""
    if kind not in KINDS:
        raise ValueError(f"unknown trajectory kind {kind!r}; expected one of {KINDS}")
    steps = sorted(int(s) for s in steps)
    if not steps or steps[0] < 1 or steps[-1] > cfg.sim.task.max_steps or len(set(steps)) != len(steps):
        raise ValueError(f"snapshot steps must be distinct and in 1..{cfg.sim.task.max_steps}, got {steps}")
    if env.world is not world:
        raise ValueError("env must be an ObjectNavEnv over the same world")
    x, y, yaw = choose_start(world, rng, cfg.sim.grid.map_size_cells)
    size = map_size_for(world, (x, y), cfg.sim.grid.map_size_cells)
    grid = cfg.sim.grid if size == cfg.sim.grid.map_size_cells else replace(cfg.sim.grid, map_size_cells=size)
    mapper = SemanticMapper(cfg.sim.sensor, grid, cfg.mapper)
    mapper.reset((x, y))
    smap = mapper.map
    window = MapWindow(smap.spec, cfg.sim.grid.map_size_cells)
    region = drivable_region(world, smap.spec, (x, y))
    episode = Episode(episode_id, world.name, (x, y), yaw, _any_category(world), 0.0)
    obs, info = env.reset(seed=int(rng.integers(2**31)), options={"episode": episode})
    mapper.update(obs["depth"], obs["semantic"], obs["pose"])
    driver = _Driver(world, smap, region, kind, rng, cfg)
    wanted = set(steps)
    for step in range(1, steps[-1] + 1):
        action = driver.action(env.pose)
        obs, _, _, _, info = env.step(action)
        mapper.update(obs["depth"], obs["semantic"], obs["pose"])
        if step in wanted:
            if window.whole:
                snap = smap.copy()
            else:
                window.update(smap.data, obs["pose"][:2])
                snap = SemanticMap(window.crop(smap.data).copy(), window.spec, list(smap.trail), smap.dropped_points)
            yield Snapshot(step, snap, info["world_pose"].copy(), np.asarray(obs["pose"], dtype=np.float64), kind)


# ----------------------------------------------------------------------------------- internals
def _any_category(world: World) -> str:
    """The env needs an ObjectNav goal to reset; the driver ignores it."""
    present = world.categories_present()
    for name in GOAL_CATEGORIES:
        if name in present:
            return name
    if world.instance_categories:
        return world.instance_categories[0]
    raise ValueError(f"{world.name}: the scene has no objects, so the env cannot start an episode")


def _disk(radius_cells: float) -> np.ndarray:
    r = int(math.ceil(radius_cells))
    yy, xx = np.mgrid[-r:r + 1, -r:r + 1]
    return yy * yy + xx * xx <= radius_cells * radius_cells


def _stamp(mask: np.ndarray, rc: Sequence[int], disk: np.ndarray) -> None:
    """Set a disk of cells around rc (clipped at the edges)."""
    r = disk.shape[0] // 2
    r0, c0 = int(rc[0]) - r, int(rc[1]) - r
    rr0, cc0 = max(r0, 0), max(c0, 0)
    rr1, cc1 = min(r0 + disk.shape[0], mask.shape[0]), min(c0 + disk.shape[1], mask.shape[1])
    if rr1 > rr0 and cc1 > cc0:
        mask[rr0:rr1, cc0:cc1] |= disk[rr0 - r0:rr1 - r0, cc0 - c0:cc1 - c0]


class _Driver:
    """Chooses each action; holds the current distance field and what is done."""

    def __init__(self, world: World, smap: SemanticMap, region: np.ndarray, kind: str,
                 rng: np.random.Generator, cfg: DataConfig):
        self.world, self.smap, self.region, self.rng, self.cfg = world, smap, region, rng, cfg
        self.spec = world.grids.spec
        self.res = self.spec.resolution
        self.mode = kind  # current mode; a frontier driver walks to one random place when stuck
        self.frontier = kind == FRONTIER
        self.region_cells = np.argwhere(region)
        self.visited = np.zeros(region.shape, dtype=bool)
        self.visited_disk = _disk(cfg.visited_radius / self.res)
        # Frontier cells touch walls and furniture (unknown lies behind them): a target is any
        # navigable cell this close to one (Chebyshev), so the agent can stand there.
        self.reach_cells = int(math.ceil((cfg.sim.task.agent_radius + 0.1) / self.res))
        self.dist: np.ndarray | None = None
        self.since_plan = 0
        self.best = math.inf  # least distance to the current target (on the current field) so far
        self.best_area = 0.0  # most explored area (m²) so far
        self.best_step = 0  # step of the last progress
        self.steps = 0

    # ------------------------------------------------------------------------------- per step
    def action(self, pose: np.ndarray) -> int:
        rc = self.spec.world_to_cell(pose[:2])
        here = (int(rc[0]), int(rc[1]))
        if self.mode == FRONTIER:
            self._frontier_step(here)
        if self.mode == RANDOM_GOALS:
            self._random_step(here)
        assert self.dist is not None
        self.steps += 1
        self.since_plan += 1
        return greedy_action(self.world, self.dist, pose, self.cfg.sim.turn_angle, self.cfg.sim.task.forward_step)

    def _frontier_step(self, here: tuple[int, int]) -> None:
        # Progress: the map grows, or the agent gets nearer the frontier it heads for.
        explored = float(np.count_nonzero(self.smap.data[CH_EXPLORED])) * self.smap.spec.resolution ** 2
        d = float(self.dist[here]) if self.dist is not None else math.inf
        if explored > self.best_area + _PROGRESS or d < self.best - _PROGRESS:
            self.best_step = self.steps
        self.best_area, self.best = max(self.best_area, explored), min(self.best, d)
        if d <= self.cfg.arrive_radius:
            _stamp(self.visited, here, self.visited_disk)  # reached: what is left there is not worth a visit
            self.dist = None
        if self.steps - self.best_step >= self.cfg.stuck_steps:
            # No progress (say, a frontier that cannot be seen from where its field leads): drop
            # what is round here and walk to one random place before coming back to frontiers.
            _stamp(self.visited, here, self.visited_disk)
            self.mode, self.dist, self.best = RANDOM_GOALS, None, math.inf
            return
        if self.dist is None or self.since_plan >= self.cfg.replan_every:
            self.dist = self._frontier_field()
            self.since_plan = 0
            if self.dist is None:
                self.frontier = False  # nothing left to explore in reach: random places from now on
                self.mode = RANDOM_GOALS
            else:
                self.best = float(self.dist[here])  # a new field: progress is measured on it from here

    def _random_step(self, here: tuple[int, int]) -> None:
        if self.dist is not None:
            d = float(self.dist[here])
            if d < self.best - _PROGRESS:
                self.best, self.best_step = d, self.steps
            if d <= self.cfg.arrive_radius or self.steps - self.best_step >= self.cfg.stuck_steps:
                self.dist = None
                if self.frontier:  # a frontier driver's detour is over
                    self.mode, self.best, self.best_step = FRONTIER, math.inf, self.steps
                    self._frontier_step(here)
                    if self.mode == FRONTIER:
                        return
        if self.dist is None:
            self.dist = self._place_field(here)
            self.best, self.best_step = float(self.dist[here]), self.steps

    # ----------------------------------------------------------------------------- planning
    def _frontier_field(self) -> np.ndarray | None:
        """Geodesic distance (scene grid) to the navigable cells near the frontiers of the agent's map."""
        smap = self.smap
        clusters = frontier_clusters(frontier_mask(smap.explored, smap.obstacle), min_size=self.cfg.frontier_min_cells)
        if not clusters:
            return None
        dr, dc = smap.spec.offset_to(self.spec)
        cells = np.concatenate([f.cells for f in clusters]) + np.array([dr, dc])
        cells = cells[self.spec.contains_cell(cells)]
        if len(cells) == 0:
            return None
        src = np.zeros(self.region.shape, dtype=np.uint8)
        src[cells[:, 0], cells[:, 1]] = 1
        # Grow by a square (a separable max filter: several times faster than a disk dilation),
        # only round the frontiers' bounding box.
        (r0, c0), (r1, c1) = cells.min(axis=0), cells.max(axis=0) + 1
        k = self.reach_cells
        r0, c0 = max(r0 - k, 0), max(c0 - k, 0)
        sl = (slice(r0, r1 + k), slice(c0, c1 + k))
        src[sl] = ndimage.maximum_filter(src[sl], size=2 * k + 1)
        src = src.astype(bool) & self.region & ~self.visited
        if not src.any():
            return None
        return geodesic_distance(self.region, src, self.res)

    def _place_field(self, here: tuple[int, int]) -> np.ndarray:
        """Geodesic distance to one random place of the region, preferably min_goal_distance away."""
        d2 = ((self.region_cells - np.asarray(here)) ** 2).sum(axis=1) * self.res ** 2
        far = np.flatnonzero(d2 >= self.cfg.min_goal_distance ** 2)
        pool = far if len(far) else np.arange(len(self.region_cells))
        goal = self.region_cells[pool[self.rng.integers(len(pool))]]
        src = np.zeros(self.region.shape, dtype=bool)
        src[goal[0], goal[1]] = True
        return geodesic_distance(self.region, src, self.res)
