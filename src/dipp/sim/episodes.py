"""ObjectNav episodes: generation and the JSON.gz file in Habitat's ObjectNav layout.

File layout (``dipp-episodes/1``)::

    {"format": "dipp-episodes/1", "scene_dataset": "<scenes dir, relative to this file>",
     "episodes": [{"episode_id": "...", "scene_id": "proc-000001.json",
                   "start_position": [x, y, 0.0], "start_rotation": [0, 0, sin(yaw/2), cos(yaw/2)],
                   "object_category": "chair", "info": {"geodesic_distance": 4.2}}, ...]}

Differences from Habitat, all forced by our z-up world frame: positions are [x, y, z] with z up
(z = 0, the floor), and the rotation quaternion [x, y, z, w] turns about z.
"""

from __future__ import annotations

import gzip
import json
import math
import os
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dipp.categories import GOAL_CATEGORIES
from dipp.fileio import atomic_write_bytes
from dipp.geometry.grid import GridSpec, largest_component
from dipp.seeding import derive_seed
from dipp.sim.scene import MAX_COORD_M
from dipp.sim.world import World
from dipp.validation import Fields, InputError, read_json, show

FORMAT = "dipp-episodes/1"


class EpisodeError(InputError):
    """A bad episode file or episode (the message names the file and the field)."""


# Bounds on what a reader takes on (the val-v1 file is 216 episodes, 30 kB compressed)
MAX_FILE_BYTES = 256 * 2**20
MAX_EPISODES = 1_000_000
MAX_GEODESIC_M = 1000.0  # metres; a house spans at most dipp.sim.scene.MAX_EXTENT_M
ROTATION_TOLERANCE = 1e-3  # |q| may differ from 1 by this much; x and y (tilt) may be this far from 0


@dataclass(frozen=True)
class Episode:
    episode_id: str
    scene_id: str  # file name of the scene inside the episode file's scene dataset
    start_position: tuple[float, float]  # world x, y (metres)
    start_yaw: float  # radians, CCW from +x
    object_category: str
    geodesic_distance: float  # metres from the start to the success zone
    scene_path: str | None = None  # resolved path of the scene file (not stored)

    def to_dict(self) -> dict:
        half = self.start_yaw / 2
        return {
            "episode_id": self.episode_id,
            "scene_id": self.scene_id,
            "start_position": [self.start_position[0], self.start_position[1], 0.0],
            "start_rotation": [0.0, 0.0, math.sin(half), math.cos(half)],
            "object_category": self.object_category,
            "info": {"geodesic_distance": self.geodesic_distance},
        }

    @staticmethod
    def from_dict(d: Any, scene_path: str | None = None, where: str = "episode", source: str = "<episodes>") -> Episode:
        """Parse and check one episode record; EpisodeError names ``source`` and the field."""
        return _EpisodeFields(source).episode(d, where, scene_path)


class _EpisodeFields(Fields):
    error = EpisodeError

    def episode(self, d: Any, where: str, scene_path: str | None) -> Episode:
        self.obj(d, where)
        eid = self.string(d, "episode_id", where, max_len=1000)
        scene_id = self.string(d, "scene_id", where, max_len=1000)
        pos = self.check_array(self.get(d, "start_position", where), f"{where}.start_position", 2, 3)
        x, y, *z = (self.check_number(v, f"{where}.start_position[{k}]", lo=-MAX_COORD_M, hi=MAX_COORD_M, unit=" m")
                    for k, v in enumerate(pos))
        q = self.vec(d, "start_rotation", 4, where, lo=-1.01, hi=1.01)
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > ROTATION_TOLERANCE:
            self.fail(f"{where}.start_rotation", f"not a unit quaternion (|q| = {norm:.6g})")
        if max(abs(q[0]), abs(q[1])) > ROTATION_TOLERANCE:
            self.fail(f"{where}.start_rotation", "must turn about z only ([0, 0, sin(yaw/2), cos(yaw/2)])")
        cat = self.get(d, "object_category", where)
        if not isinstance(cat, str) or cat not in GOAL_CATEGORIES:
            self.fail(f"{where}.object_category", f"{show(cat)} is not a goal category; expected one of "
                      f"{', '.join(GOAL_CATEGORIES)}")
        info = self.obj(self.get(d, "info", where), f"{where}.info")
        dist = self.number(info, "geodesic_distance", f"{where}.info", positive=True, hi=MAX_GEODESIC_M, unit=" m")
        yaw = 2 * math.atan2(q[2], q[3])
        return Episode(eid, scene_id, (x, y), math.atan2(math.sin(yaw), math.cos(yaw)), cat, dist, scene_path)

    def map_window(self, m: Any) -> dict | None:
        if m is None:
            return None
        self.obj(m, "map")
        return {"size_cells": self.integer(m, "size_cells", "map", lo=8, hi=100_000),
                "resolution": self.number(m, "resolution", "map", positive=True, hi=1.0, unit=" m")}


def save_episodes(path: str | Path, episodes: Iterable[Episode], scene_dataset: str | Path,
                  map_window: dict | None = None, benchmark: dict | None = None) -> None:
    """Write episodes as JSON.gz; ``scene_dataset`` is stored relative to the file's folder.
    ``map_window`` ({"size_cells", "resolution"}) records the agent map the starts were chosen for
    (the whole house fits in it), so an evaluation can refuse a model built for another map.
    ``benchmark`` (JSON-ready) records the benchmark's settings an evaluation applies (the detector
    model, odometry noise; see ``episode_benchmark``)."""
    path = Path(path)
    rel = os.path.relpath(Path(scene_dataset).resolve(), path.parent.resolve())
    doc = {"format": FORMAT, "scene_dataset": rel, "episodes": [e.to_dict() for e in episodes]}
    if map_window is not None:
        doc["map"] = {"size_cells": int(map_window["size_cells"]), "resolution": float(map_window["resolution"])}
    if benchmark is not None:
        doc["benchmark"] = benchmark
    atomic_write_bytes(path, gzip.compress(json.dumps(doc).encode(), mtime=0))


def read_episode_file(path: str | Path) -> tuple[list[Episode], dict | None]:
    """Read and check an episode file: (its episodes, its map window or None). Every problem is an
    EpisodeError naming the file and the field."""
    path = Path(path)
    src = str(path)
    try:
        doc = read_json(path, max_bytes=MAX_FILE_BYTES, max_containers=4 * MAX_EPISODES + 100, gzip_allowed=True,
                        what="episode file")
    except InputError as e:
        raise EpisodeError(e.source, e.field, e.problem) from None
    p = _EpisodeFields(src)
    p.obj(doc, "<root>")
    if doc.get("format") == "dipp-lifelong/1":
        p.fail("format", "a lifelong file (several goals per record, dipp.sim.lifelong): run it with "
                         "`dipp eval --lifelong`")
    if "format" in doc:  # Habitat's own files carry no format
        p.format(doc, FORMAT, "dipp-episodes")
    scene_dataset = p.string(doc, "scene_dataset", default=".", max_len=4096)
    window = p.map_window(doc.get("map"))
    items = p.array(doc, "episodes", max_len=MAX_EPISODES)
    root = (path.parent / scene_dataset).resolve()
    out = []
    for i, d in enumerate(items):
        scene_id = p.string(p.obj(d, f"episodes[{i}]"), "scene_id", f"episodes[{i}]", max_len=1000)
        out.append(p.episode(d, f"episodes[{i}]", str(root / scene_id)))
    return out, window


def load_episodes(path: str | Path, check_navigable: bool = True) -> list[Episode]:
    """Read an episode file; with ``check_navigable`` every episode is checked against its scene
    (see check_episodes) and the first that cannot run is refused."""
    path = Path(path)
    out, _ = read_episode_file(path)
    if check_navigable:
        problems = check_episodes(out)
        if problems:
            raise EpisodeError(str(path), problems[0].field, problems[0].problem)
    return out


def episode_map_window(path: str | Path) -> dict | None:
    """The agent map an episode file's starts were chosen for ({"size_cells", "resolution"}), or None
    for a file that does not record it."""
    return read_episode_file(path)[1]


def episode_benchmark(path: str | Path) -> dict | None:
    """The benchmark settings an episode file records ({"name", "perception": a PerceptionConfig
    dict or None, "odometry_noise"}), or None for a file without them."""
    try:
        doc = read_json(path, max_bytes=MAX_FILE_BYTES, max_containers=4 * MAX_EPISODES + 100, gzip_allowed=True,
                        what="episode file")
    except InputError as e:
        raise EpisodeError(e.source, e.field, e.problem) from None
    b = doc.get("benchmark") if isinstance(doc, dict) else None
    if b is not None and not isinstance(b, dict):
        raise EpisodeError(str(path), "benchmark", f"must be an object, got {type(b).__name__}")
    return b


@dataclass(frozen=True)
class EpisodeProblem:
    """Why an episode cannot be run: its index in the list checked, its id, the field and what is wrong."""

    index: int
    episode_id: str
    field: str
    problem: str


def world_or_problem(path: str, config=None) -> Any:
    """The scene at ``path`` as a World, or why it cannot be run (missing, or does not load) as a string."""
    from dipp.sim.world import load_world

    try:
        return load_world(path, config) if os.path.isfile(path) else f"scene file {path} not found"
    except (InputError, ValueError, OSError) as e:
        return f"scene {path} does not load ({e})"


def check_episodes(episodes: list[Episode], config=None, indices: list[int] | None = None) -> list[EpisodeProblem]:
    """Episodes that cannot be run as their file says, each with the reason: the scene file is
    missing or does not load, the start is outside the house, not navigable (in a wall or an
    object) or cut off from every instance of the goal, or the scene holds no instance of the goal.
    ``indices`` are the episodes' positions in their file (for the field names); default 0, 1, ...
    Each scene is loaded once, one at a time. The problems come in file order."""
    problems = []
    order = sorted(range(len(episodes)), key=lambda k: (episodes[k].scene_path or "", k))
    current: tuple[str, Any] | None = None  # one world in memory at a time
    for k in order:
        ep = episodes[k]
        i = k if indices is None else indices[k]
        where = f"episodes[{i}]"

        def bad(field: str, problem: str, ep=ep, i=i) -> None:
            problems.append(EpisodeProblem(i, ep.episode_id, field, problem))

        path = ep.scene_path or ""
        if current is None or current[0] != path:
            current = None  # the last world goes before the next loads
            current = (path, world_or_problem(path, config))
        world = current[1]
        if isinstance(world, str):
            bad(f"{where}.scene_id", world)
            continue
        x, y = ep.start_position
        if world.scene is not None and world.scene.room_of((x, y)) is None:
            bad(f"{where}.start_position", f"[{x:g}, {y:g}] lies outside the house")
        elif not world.is_navigable(x, y):
            bad(f"{where}.start_position", f"[{x:g}, {y:g}] is not navigable (in a wall or an object, or too "
                "close to one for the agent)")
        elif ep.object_category not in world.categories_present():
            bad(f"{where}.object_category", f"scene {ep.scene_id} holds no {ep.object_category}")
        else:
            r, c = world.grids.spec.world_to_cell((x, y))
            if not math.isfinite(float(world.distance_to_goal(ep.object_category)[r, c])):
                bad(f"{where}.object_category", f"no {ep.object_category} of scene {ep.scene_id} can be reached "
                    f"from the start [{x:g}, {y:g}]")
    return sorted(problems, key=lambda q: q.index)


def start_pool(world: World, map_size_cells: int | None = None,
               categories: Iterable[str] = GOAL_CATEGORIES) -> tuple[list[str], np.ndarray]:
    """What episodes of a world are drawn from: the goal categories of ``categories`` present with a
    success zone in the largest navigable component (GOAL_CATEGORIES order), and that component's cells
    (row, col) a start may take (with ``map_size_cells``, only those whose centred agent map holds the
    whole component)."""
    reachable = largest_component(world.grids.navigable)
    present = world.categories_present()
    goals = [c for c in GOAL_CATEGORIES if c in categories and c in present
             and (world.success_zone(c) & reachable).any()]
    cells = np.argwhere(reachable)
    if goals and map_size_cells is not None:
        cells = cells[_fits_window(cells, reachable, map_size_cells)]
    return goals, cells


def generate_episodes(world: World, scene_id: str, count: int, seed: int, min_distance: float = 1.0,
                      max_distance: float = 30.0, map_size_cells: int | None = None,
                      max_tries: int = 2000, categories: Iterable[str] | None = None,
                      first_index: int = 0, accept=None) -> list[Episode]:
    """Draw ``count`` episodes in one world: goal categories present and reachable (drawn evenly over
    the categories the house has), starts navigable and connected, outside the success zone, with a
    geodesic distance in [min_distance, max_distance].

    With ``map_size_cells``, a start is kept only if the whole navigable house fits in the agent's map
    window centred on it (the agent's map is that window), so no part of the house is off its map.
    ``categories`` restricts the goals drawn (a balanced benchmark asks for one at a time);
    ``first_index`` numbers the episode ids from there, so several calls on one scene do not collide.
    ``accept(xy, category)``, when given, must also hold for a start to be kept.
    """
    rng = np.random.default_rng(seed)
    spec = world.grids.spec
    wanted = GOAL_CATEGORIES if categories is None else tuple(categories)
    unknown = sorted(set(wanted) - set(GOAL_CATEGORIES))
    if unknown:
        raise EpisodeError(f"generate_episodes: {unknown} are not goal categories")
    goals, cells = start_pool(world, map_size_cells, wanted)
    if not goals or count <= 0 or len(cells) == 0:
        return []
    episodes: list[Episode] = []
    for _ in range(max_tries):
        if len(episodes) == count:
            break
        cat = goals[len(episodes) % len(goals)] if rng.random() < 0.5 else goals[rng.integers(len(goals))]
        rc = cells[rng.integers(len(cells))]
        d = float(world.distance_to_goal(cat)[rc[0], rc[1]])
        if not (min_distance <= d <= max_distance):
            continue
        xy = spec.cell_to_world(rc) + rng.uniform(-0.4, 0.4, size=2) * spec.resolution
        if not world.is_navigable(*xy) or (accept is not None and not accept(xy, cat)):
            continue
        yaw = float(rng.uniform(-math.pi, math.pi))
        episodes.append(Episode(f"{scene_id.removesuffix('.json')}-{first_index + len(episodes):03d}", scene_id,
                                (round(float(xy[0]), 4), round(float(xy[1]), 4)), round(yaw, 6), cat,
                                round(d, 4)))
    return episodes


def _fits_window(cells: np.ndarray, reachable: np.ndarray, size_cells: int) -> np.ndarray:
    """Which start cells leave every reachable cell at least 2 cells inside the centred window."""
    occupied = np.argwhere(reachable)
    lo, hi = occupied.min(axis=0), occupied.max(axis=0)
    half = size_cells // 2 - 2
    return np.all((cells - lo <= half) & (hi - cells <= half - 1), axis=1)


def agent_map_spec(start_xy: tuple[float, float], resolution: float, size_cells: int) -> GridSpec:
    """The agent's map placement for an episode: centred on the start (README, Conventions)."""
    return GridSpec.centred(start_xy, resolution, size_cells)


def generate_episode_file(scenes_dir: str | Path, out: str | Path, per_scene: int, seed: int,
                          config=None) -> int:
    """Episodes for every scene in a folder, written as one JSON.gz file; returns the count.

    Each scene gets its own seed derived from ``seed`` and the scene's file name, so adding a scene
    does not change the others' episodes.
    """
    from tqdm import tqdm

    from dipp.config import SimConfig
    from dipp.sim.world import load_world

    config = config or SimConfig()
    scenes_dir = Path(scenes_dir)
    paths = sorted(scenes_dir.glob("*.json"))
    if not paths:
        raise EpisodeError(f"{scenes_dir}: no scene files (*.json)")
    out = Path(out)
    if not out.name.endswith(".json.gz"):
        raise EpisodeError(f"{out}: episode files end in .json.gz")
    episodes: list[Episode] = []
    skipped = 0
    for path in tqdm(paths, desc="episodes", unit="scene"):
        world = load_world(path, config)
        scene_seed = derive_seed(seed, path.name)
        eps = generate_episodes(world, path.name, per_scene, scene_seed,
                                map_size_cells=config.grid.map_size_cells)
        skipped += len(eps) < per_scene
        episodes.extend(eps)
    if not episodes:  # an empty file would only fail later, in whatever reads it
        raise EpisodeError(f"{scenes_dir}: no episode could be drawn in its {len(paths)} scene(s): none has a goal "
                           "object reachable on foot from a start 1-30 m away whose agent map "
                           f"({config.grid.map_size_m:g} m across) holds the whole house; {out} not written")
    save_episodes(out, episodes, scenes_dir,
                  {"size_cells": config.grid.map_size_cells, "resolution": config.grid.resolution})
    if skipped:
        print(f"note: {skipped} scene(s) gave fewer than {per_scene} episodes (no reachable goal or no start "
              "from which the house fits the agent's map)")
    return len(episodes)

