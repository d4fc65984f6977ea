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

import numpy as np

from dipp.categories import GOAL_CATEGORIES
from dipp.fileio import atomic_write_bytes
from dipp.seeding import derive_seed
from dipp.sim.grid import GridSpec, largest_component
from dipp.sim.world import World

FORMAT = "dipp-episodes/1"


class EpisodeError(ValueError):
    pass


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
    def from_dict(d: dict, scene_path: str | None = None, where: str = "episode") -> Episode:
        try:
            q = d["start_rotation"]
            yaw = 2 * math.atan2(float(q[2]), float(q[3]))
            pos = d["start_position"]
            cat = d["object_category"]
            if cat not in GOAL_CATEGORIES:
                raise EpisodeError(f"{where}: object_category {cat!r} is not a goal category")
            return Episode(str(d["episode_id"]), str(d["scene_id"]), (float(pos[0]), float(pos[1])),
                           math.atan2(math.sin(yaw), math.cos(yaw)), cat,
                           float(d["info"]["geodesic_distance"]), scene_path)
        except (KeyError, IndexError, TypeError, ValueError) as e:
            if isinstance(e, EpisodeError):
                raise
            raise EpisodeError(f"{where}: malformed episode ({type(e).__name__}: {e})") from None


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


def load_episodes(path: str | Path, check_navigable: bool = True) -> list[Episode]:
    """Read an episode file; with ``check_navigable`` every start is checked against its scene."""
    path = Path(path)
    try:
        raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
        doc = json.loads(raw)
    except FileNotFoundError:
        raise EpisodeError(f"{path}: no such file") from None
    except (OSError, json.JSONDecodeError) as e:
        raise EpisodeError(f"{path}: not a gzipped JSON episode file ({e})") from None
    if not isinstance(doc, dict) or "episodes" not in doc:
        raise EpisodeError(f"{path}: missing 'episodes'")
    root = (path.parent / doc.get("scene_dataset", ".")).resolve()
    out = [Episode.from_dict(d, str(root / str(d.get("scene_id", ""))), f"{path}: episodes[{i}]")
           for i, d in enumerate(doc["episodes"])]
    if check_navigable:
        _check_starts(path, out)
    return out


def episode_map_window(path: str | Path) -> dict | None:
    """The agent map an episode file's starts were chosen for ({"size_cells", "resolution"}), or None
    for a file that does not record it."""
    path = Path(path)
    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    m = json.loads(raw).get("map")
    return None if m is None else {"size_cells": int(m["size_cells"]), "resolution": float(m["resolution"])}


def episode_benchmark(path: str | Path) -> dict | None:
    """The benchmark settings an episode file records ({"name", "perception": a PerceptionConfig
    dict or None, "odometry_noise"}), or None for a file without them."""
    path = Path(path)
    raw = gzip.decompress(path.read_bytes()) if path.suffix == ".gz" else path.read_bytes()
    b = json.loads(raw).get("benchmark")
    if b is not None and not isinstance(b, dict):
        raise EpisodeError(f"{path}: 'benchmark' must be an object, got {type(b).__name__}")
    return b


def _check_starts(path: Path, episodes: list[Episode]) -> None:
    from dipp.sim.world import load_world

    worlds: dict[str, World] = {}
    for i, ep in enumerate(episodes):
        assert ep.scene_path is not None
        if ep.scene_path not in worlds:
            if not os.path.exists(ep.scene_path):
                raise EpisodeError(f"{path}: episodes[{i}].scene_id: scene file {ep.scene_path} not found")
            worlds[ep.scene_path] = load_world(ep.scene_path)
        if not worlds[ep.scene_path].is_navigable(*ep.start_position):
            raise EpisodeError(f"{path}: episodes[{i}].start_position {list(ep.start_position)} is not navigable")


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
    grids = world.grids
    spec = grids.spec
    reachable = largest_component(grids.navigable)
    goals = []
    wanted = GOAL_CATEGORIES if categories is None else tuple(categories)
    unknown = sorted(set(wanted) - set(GOAL_CATEGORIES))
    if unknown:
        raise EpisodeError(f"generate_episodes: {unknown} are not goal categories")
    for cat in GOAL_CATEGORIES:
        if cat in wanted and cat in world.categories_present():
            zone = world.success_zone(cat) & reachable
            if zone.any():
                goals.append(cat)
    if not goals or count <= 0:
        return []
    cells = np.argwhere(reachable)
    if map_size_cells is not None:
        cells = cells[_fits_window(cells, reachable, map_size_cells)]
        if len(cells) == 0:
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
    """The agent's map placement for an episode: centred on the start (DESIGN.md)."""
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
    save_episodes(out, episodes, scenes_dir,
                  {"size_cells": config.grid.map_size_cells, "resolution": config.grid.resolution})
    if skipped:
        print(f"note: {skipped} scene(s) gave fewer than {per_scene} episodes (no reachable goal or no start "
              "from which the house fits the agent's map)")
    return len(episodes)

