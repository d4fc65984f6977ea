"""Lifelong sequences: several goals in a row in one house, no reset between them (GOAT-Bench's
setting), their JSON.gz file, its checks, and the shipped ``val-v2-lifelong``.

File layout (``dipp-lifelong/1``), the ObjectNav episode file's with a list of goals per record::

    {"format": "dipp-lifelong/1", "scene_dataset": "<scenes dir, relative to this file>",
     "map": {"size_cells": 1200, "resolution": 0.05},
     "benchmark": {"name": "val-v2-lifelong", "perception": {...}, "odometry_noise": false},
     "episodes": [{"episode_id": "proc-s2000-00000-L00", "scene_id": "proc-s2000-00000.json",
                   "start_position": [x, y, 0.0], "start_rotation": [0, 0, sin(yaw/2), cos(yaw/2)],
                   "goals": [{"object_category": "bed",
                              "info": {"geodesic_distance": 6.1, "from_position": [x, y, 0.0]}},
                             {"object_category": "tv", "info": {...}}, ...]}, ...]}

``map`` and ``benchmark`` are optional and mean what they mean in an episode file
(dipp.sim.episodes): the agent map the starts were chosen for, and the settings ``dipp eval``
applies (the detector model, odometry noise).

Each goal's ``from_position`` is the point its subtask is measured from: the start for the first
goal; for a later one, the point where the previous goal is reached, fixed as the previous goal's
success-zone cell nearest (geodesic) to the previous ``from_position`` (the first in row-major order
among equals). ``geodesic_distance`` is the geodesic distance from there to the goal's success zone,
so the goals' distances add up to the shortest path through the whole sequence in its order. Two
consecutive goals differ (a goal repeated at once would be reached where it stands).
"""

from __future__ import annotations

import functools
import gzip
import json
import math
import os
from collections import Counter
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from dipp.categories import GOAL_CATEGORIES
from dipp.fileio import atomic_write_bytes, atomic_write_text, file_sha256
from dipp.geometry.geodesic import geodesic_distance
from dipp.seeding import derive_seed
from dipp.sim.episodes import (
    MAX_FILE_BYTES,
    MAX_GEODESIC_M,
    Episode,
    EpisodeError,
    EpisodeProblem,
    _EpisodeFields,
    start_pool,
    world_or_problem,
)
from dipp.sim.scene import MAX_COORD_M
from dipp.validation import InputError, read_json, show

FORMAT = "dipp-lifelong/1"
MANIFEST_FORMAT = "dipp-lifelong-benchmark/1"
MAX_SEQUENCES = 100_000
MAX_GOALS = 100  # goals per sequence a reader takes on (GOAT-Bench has 5-10)
MAX_MISSES = 200  # draws of a sequence in one house before the house gives fewer than asked


@dataclass(frozen=True)
class LifelongGoal:
    object_category: str
    geodesic_distance: float  # metres from ``from_position`` to the goal's success zone
    from_position: tuple[float, float]  # where the previous goal is reached (the start for the first goal)

    def to_dict(self) -> dict:
        return {"object_category": self.object_category,
                "info": {"geodesic_distance": self.geodesic_distance,
                         "from_position": [self.from_position[0], self.from_position[1], 0.0]}}


@dataclass(frozen=True)
class LifelongSequence:
    episode_id: str
    scene_id: str  # file name of the scene inside the file's scene dataset
    start_position: tuple[float, float]
    start_yaw: float
    goals: tuple[LifelongGoal, ...]
    scene_path: str | None = None  # resolved path of the scene file (not stored)

    def to_dict(self) -> dict:
        half = self.start_yaw / 2
        return {"episode_id": self.episode_id, "scene_id": self.scene_id,
                "start_position": [self.start_position[0], self.start_position[1], 0.0],
                "start_rotation": [0.0, 0.0, math.sin(half), math.cos(half)],
                "goals": [g.to_dict() for g in self.goals]}

    @property
    def shortest_path_length(self) -> float:
        """The shortest path through all goals in order (metres): the sum of their distances."""
        return float(sum(g.geodesic_distance for g in self.goals))

    def subtask(self, k: int, position: tuple[float, float] | None = None, yaw: float | None = None,
                geodesic_distance: float | None = None) -> Episode:
        """Goal ``k`` as an ObjectNav episode (id ``<sequence id>/<k>``): from ``position`` and ``yaw``
        (where the agent stands; default the start for the first goal, else the goal's
        ``from_position``), measured by ``geodesic_distance`` (default the file's)."""
        g = self.goals[k]
        if position is None:
            position = self.start_position if k == 0 else g.from_position
        return Episode(f"{self.episode_id}/{k}", self.scene_id, (float(position[0]), float(position[1])),
                       self.start_yaw if yaw is None else float(yaw), g.object_category,
                       g.geodesic_distance if geodesic_distance is None else float(geodesic_distance),
                       self.scene_path)


# ------------------------------------------------------------------------------------ the file
class _SequenceFields(_EpisodeFields):
    """An episode record's checks (start, rotation, goal category: dipp.sim.episodes), with goals."""

    def sequence(self, d: Any, where: str, scene_path: str | None) -> LifelongSequence:
        self.obj(d, where)
        goals_raw = self.array(d, "goals", where, min_len=1, max_len=MAX_GOALS)
        goals: list[LifelongGoal] = []
        for k, g in enumerate(goals_raw):
            gw = f"{where}.goals[{k}]"
            self.obj(g, gw)
            cat = self.get(g, "object_category", gw)
            if not isinstance(cat, str) or cat not in GOAL_CATEGORIES:
                self.fail(f"{gw}.object_category", f"{show(cat)} is not a goal category; expected one of "
                          f"{', '.join(GOAL_CATEGORIES)}")
            if k > 0 and cat == goals[-1].object_category:
                self.fail(f"{gw}.object_category", f"{cat!r} again right after goals[{k - 1}]: it would be reached "
                          "where that one is")
            info = self.obj(self.get(g, "info", gw), f"{gw}.info")
            dist = self.number(info, "geodesic_distance", f"{gw}.info", positive=True, hi=MAX_GEODESIC_M, unit=" m")
            pos = self.check_array(self.get(info, "from_position", f"{gw}.info"), f"{gw}.info.from_position", 2, 3)
            x, y, *_ = (self.check_number(v, f"{gw}.info.from_position[{i}]", lo=-MAX_COORD_M, hi=MAX_COORD_M,
                                          unit=" m") for i, v in enumerate(pos))
            goals.append(LifelongGoal(cat, dist, (x, y)))
        # the id, scene, start and rotation are checked as an episode's (the first goal stands in for its goal)
        start = self.episode({**d, "object_category": goals[0].object_category, "info": {"geodesic_distance": 1.0}},
                             where, scene_path)
        return LifelongSequence(start.episode_id, start.scene_id, start.start_position, start.start_yaw,
                                tuple(goals), scene_path)


def save_sequences(path: str | Path, sequences, scene_dataset: str | Path, map_window: dict | None = None,
                   benchmark: dict | None = None) -> None:
    """Write sequences as JSON.gz (the module docstring's layout); ``scene_dataset`` is stored relative
    to the file's folder; ``map_window`` and ``benchmark`` as dipp.sim.episodes.save_episodes."""
    path = Path(path)
    rel = os.path.relpath(Path(scene_dataset).resolve(), path.parent.resolve())
    doc: dict[str, Any] = {"format": FORMAT, "scene_dataset": rel}
    if map_window is not None:
        doc["map"] = {"size_cells": int(map_window["size_cells"]), "resolution": float(map_window["resolution"])}
    if benchmark is not None:
        doc["benchmark"] = benchmark
    doc["episodes"] = [s.to_dict() for s in sequences]
    atomic_write_bytes(path, gzip.compress(json.dumps(doc).encode(), mtime=0))


def read_lifelong_file(path: str | Path) -> tuple[list[LifelongSequence], dict | None]:
    """Read and check a lifelong file: (its sequences, its map window or None). Every problem is an
    EpisodeError naming the file and the field, on one line."""
    path = Path(path)
    src = str(path)
    try:
        doc = read_json(path, max_bytes=MAX_FILE_BYTES, max_containers=MAX_SEQUENCES * (4 + 3 * MAX_GOALS) + 100,
                        gzip_allowed=True, what="lifelong file")
    except InputError as e:
        raise EpisodeError(e.source, e.field, e.problem) from None
    p = _SequenceFields(src)
    p.obj(doc, "<root>")
    if doc.get("format") == "dipp-episodes/1":
        p.fail("format", "an ObjectNav episode file (one goal per episode); a lifelong file is 'dipp-lifelong/1' "
                         "(make one with `dipp episodes lifelong`)")
    p.format(doc, FORMAT, "dipp-lifelong")
    scene_dataset = p.string(doc, "scene_dataset", default=".", max_len=4096)
    window = p.map_window(doc.get("map"))
    b = doc.get("benchmark")
    if b is not None and not isinstance(b, dict):
        p.fail("benchmark", f"must be an object, got {show(b)}")
    items = p.array(doc, "episodes", min_len=1, max_len=MAX_SEQUENCES)
    root = (path.parent / scene_dataset).resolve()
    out: list[LifelongSequence] = []
    seen: dict[str, int] = {}
    for i, d in enumerate(items):
        scene_id = p.string(p.obj(d, f"episodes[{i}]"), "scene_id", f"episodes[{i}]", max_len=1000)
        seq = p.sequence(d, f"episodes[{i}]", str(root / scene_id))
        if seen.setdefault(seq.episode_id, i) != i:
            p.fail(f"episodes[{i}].episode_id", f"{seq.episode_id!r} appears more than once (first as "
                   f"episodes[{seen[seq.episode_id]}])")
        out.append(seq)
    return out, window


def load_sequences(path: str | Path, check_navigable: bool = True) -> list[LifelongSequence]:
    """Read a lifelong file; with ``check_navigable`` every sequence is checked against its scene
    (``check_sequences``) and the first that cannot run is refused."""
    out, _ = read_lifelong_file(path)
    if check_navigable:
        problems = check_sequences(out)
        if problems:
            raise EpisodeError(str(path), problems[0].field, problems[0].problem)
    return out


def check_sequences(sequences: list[LifelongSequence], config=None,
                    indices: list[int] | None = None) -> list[EpisodeProblem]:
    """Sequences that cannot be run as their file says, each with the reason (one per sequence, its
    first): the scene file is missing or does not load, the start is outside the house or not
    navigable, or a goal is absent from the scene or cannot be reached from the start (every place
    the agent comes to is reached from the start). Each scene is loaded once."""
    problems = []
    order = sorted(range(len(sequences)), key=lambda k: (sequences[k].scene_path or "", k))
    current: tuple[str, Any] | None = None
    for k in order:
        seq = sequences[k]
        i = k if indices is None else indices[k]
        where = f"episodes[{i}]"
        path = seq.scene_path or ""
        if current is None or current[0] != path:
            current = None  # the last world goes before the next loads
            current = (path, world_or_problem(path, config))
        world = current[1]
        problem = _sequence_problem(world, seq, where)
        if problem is not None:
            problems.append(EpisodeProblem(i, seq.episode_id, *problem))
    return sorted(problems, key=lambda q: q.index)


def _sequence_problem(world, seq: LifelongSequence, where: str) -> tuple[str, str] | None:
    if isinstance(world, str):
        return f"{where}.scene_id", world
    x, y = seq.start_position
    if world.scene is not None and world.scene.room_of((x, y)) is None:
        return f"{where}.start_position", f"[{x:g}, {y:g}] lies outside the house"
    if not world.is_navigable(x, y):
        return f"{where}.start_position", (f"[{x:g}, {y:g}] is not navigable (in a wall or an object, or too close "
                                           "to one for the agent)")
    r, c = world.grids.spec.world_to_cell((x, y))
    for k, g in enumerate(seq.goals):
        field = f"{where}.goals[{k}].object_category"
        if g.object_category not in world.categories_present():
            return field, f"scene {seq.scene_id} holds no {g.object_category}"
        if not math.isfinite(float(world.distance_to_goal(g.object_category)[r, c])):
            return field, f"no {g.object_category} of scene {seq.scene_id} can be reached from the start [{x:g}, {y:g}]"
    return None


# ------------------------------------------------------------------------------------ generating
def reached_point(world, category: str, xy) -> tuple[float, float]:
    """Where a goal is reached from ``xy``: the cell of its success zone nearest to ``xy`` by geodesic
    distance (the first in row-major order among equals), as world metres rounded to 0.1 mm."""
    grids = world.grids
    spec = grids.spec
    src = np.zeros(spec.shape, dtype=bool)
    rc = spec.world_to_cell(np.asarray(xy, dtype=float))
    src[rc[0], rc[1]] = True
    d = geodesic_distance(grids.navigable, src, spec.resolution)
    d = np.where(world.success_zone(category), d, np.inf)
    best = np.unravel_index(int(np.argmin(d)), d.shape)
    if not math.isfinite(float(d[best])):
        raise ValueError(f"reached_point: no {category} of {world.name} is reachable from {tuple(xy)}")
    x, y = spec.cell_to_world(np.asarray(best))
    return round(float(x), 4), round(float(y), 4)


def _goal_chain(world, goals: list[str], xy, n: int, rng: np.random.Generator, min_distance: float,
                max_distance: float) -> list[LifelongGoal] | None:
    """``n`` goals in a row from ``xy``: each drawn evenly among the goals other than the previous one
    whose zone lies within the distance bounds of the point where the previous one is reached; None
    when none does at some point."""
    spec = world.grids.spec
    chain: list[LifelongGoal] = []
    point = (round(float(xy[0]), 4), round(float(xy[1]), 4))
    for _ in range(n):
        rc = spec.world_to_cell(np.asarray(point))
        prev = chain[-1].object_category if chain else None
        options = [(c, float(world.distance_to_goal(c)[rc[0], rc[1]])) for c in goals if c != prev]
        options = [(c, d) for c, d in options if min_distance <= d <= max_distance]
        if not options:
            return None
        cat, d = options[int(rng.integers(len(options)))]
        chain.append(LifelongGoal(cat, round(d, 4), point))
        point = reached_point(world, cat, point)
    return chain


def generate_sequences(world, scene_id: str, count: int, seed: int, min_goals: int = 5, max_goals: int = 10,
                       min_distance: float = 1.0, max_distance: float = 30.0, map_size_cells: int | None = None,
                       accept=None, max_tries: int = MAX_MISSES) -> list[LifelongSequence]:
    """Draw ``count`` sequences in one world: a navigable start in the house's largest connected part
    (from which, with ``map_size_cells``, the whole house fits the agent's map window centred on it),
    a goal count drawn evenly in [min_goals, max_goals], and the goals in turn (``_goal_chain``).
    ``accept(xy, category)``, when given, must hold for the start and its first goal (val-v2: the
    goal out of sight). Ids are ``<scene>-L<k>``."""
    rng = np.random.default_rng(seed)
    spec = world.grids.spec
    goals, cells = start_pool(world, map_size_cells)
    if len(goals) < 2 or count <= 0 or len(cells) == 0:
        return []  # consecutive goals differ: a house with one goal has no sequence
    out: list[LifelongSequence] = []
    for _ in range(max_tries):
        if len(out) == count:
            break
        n = int(rng.integers(min_goals, max_goals + 1))
        rc = cells[rng.integers(len(cells))]
        xy = spec.cell_to_world(rc) + rng.uniform(-0.4, 0.4, size=2) * spec.resolution
        yaw = round(float(rng.uniform(-math.pi, math.pi)), 6)
        if not world.is_navigable(*xy):
            continue
        chain = _goal_chain(world, goals, xy, n, rng, min_distance, max_distance)
        if chain is None or (accept is not None and not accept(chain[0].from_position, chain[0].object_category)):
            continue
        out.append(LifelongSequence(f"{scene_id.removesuffix('.json')}-L{len(out):02d}", scene_id,
                                    chain[0].from_position, yaw, tuple(chain)))
    return out


def benchmark_of_scenes(scenes_dir: str | Path) -> dict | None:
    """The manifest of the benchmark whose ``scenes/`` folder ``scenes_dir`` is (``benchmark.json``
    beside it), or None for a plain folder of scenes."""
    from dipp.sim.valsets import FORMAT as BENCHMARK_FORMAT

    path = Path(scenes_dir).resolve().parent / "benchmark.json"
    if Path(scenes_dir).resolve().name != "scenes" or not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
    except (ValueError, UnicodeDecodeError):
        return None
    return manifest if isinstance(manifest, dict) and manifest.get("format") == BENCHMARK_FORMAT else None


def generate_lifelong_file(scenes_dir: str | Path, out: str | Path, per_scene: int, min_goals: int, max_goals: int,
                           seed: int, min_distance: float = 1.0, max_distance: float = 30.0,
                           progress: bool = True) -> list[LifelongSequence]:
    """Sequences for every scene of a folder, written as one lifelong file; returns them.

    When the folder is a benchmark's ``scenes/`` (``dipp episodes benchmark``, or a shipped one), the
    file takes that benchmark's agent map, its settings (the detector model: named
    ``<benchmark>-lifelong``) and its rule of a goal out of sight at the start; a plain folder gets
    the default agent map and no settings. Each scene has its own seed from ``seed`` and its file
    name, so adding a scene does not change the others'."""
    from tqdm import tqdm

    from dipp.config import BenchmarkConfig, SimConfig
    from dipp.sim.sensor import Sensor
    from dipp.sim.valsets import _hidden, benchmark_settings
    from dipp.sim.world import load_world

    scenes_dir = Path(scenes_dir)
    paths = sorted(scenes_dir.glob("*.json"))
    if not paths:
        raise EpisodeError(f"{scenes_dir}: no scene files (*.json)")
    out = Path(out)
    if not out.name.endswith(".json.gz"):
        raise EpisodeError(f"{out}: lifelong files end in .json.gz")
    if not 1 <= min_goals <= max_goals <= MAX_GOALS:
        raise EpisodeError(f"goals: expected 1 <= MIN <= MAX <= {MAX_GOALS}, got {min_goals}..{max_goals}")
    manifest = benchmark_of_scenes(scenes_dir)
    sim = SimConfig()
    settings, hidden = None, False
    if manifest is not None:
        bench = BenchmarkConfig(**manifest["config"])
        sim = replace(sim, grid=replace(sim.grid, map_size_cells=bench.map_size_cells))
        settings = benchmark_settings(replace(bench, name=f"{bench.name}-lifelong"))
        hidden = bench.hidden_goal
    sequences: list[LifelongSequence] = []
    short = 0
    for path in tqdm(paths, desc="sequences", unit="scene", disable=not progress):
        world = load_world(path, sim)
        accept = functools.partial(_hidden, world, Sensor(world.mesh, sim.sensor)) if hidden else None
        seqs = generate_sequences(world, path.name, per_scene, derive_seed(seed, path.name, "lifelong"), min_goals,
                                  max_goals, min_distance, max_distance, sim.grid.map_size_cells, accept)
        short += len(seqs) < per_scene
        sequences.extend(seqs)
    if not sequences:
        raise EpisodeError(f"{scenes_dir}: no sequence could be drawn (houses with fewer than two reachable goals?)")
    save_sequences(out, sequences, scenes_dir, {"size_cells": sim.grid.map_size_cells,
                                                "resolution": sim.grid.resolution}, settings)
    if short and progress:
        print(f"note: {short} scene(s) gave fewer than {per_scene} sequences (fewer than two reachable goals, or "
              "no start from which the house fits the agent's map)")
    return sequences


# --------------------------------------------------------------------------------- the benchmark
def make_lifelong_benchmark(out_dir: str | Path, cfg=None, source_dir: str | Path | None = None,
                            progress: bool = True) -> dict:
    """The lifelong benchmark ``cfg`` (LifelongConfig, default val-v2-lifelong) on the houses of the
    benchmark folder ``source_dir`` (default the shipped ``cfg.source``): ``out_dir/episodes.json.gz``
    (the scenes referred to where they lie) and ``out_dir/benchmark.json`` (config, counts, the
    file's and the scenes' sha256). Deterministic: byte-identical files from the same inputs."""
    from dipp.config import LifelongConfig
    from dipp.sim.valsets import shipped, verify_benchmark

    cfg = cfg or LifelongConfig()
    source = Path(source_dir) if source_dir is not None else shipped(cfg.source)
    src_manifest = verify_benchmark(source)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    seqs = generate_lifelong_file(source / "scenes", out / "episodes.json.gz", cfg.per_scene, cfg.min_goals,
                                  cfg.max_goals, cfg.seed, cfg.min_distance, cfg.max_distance, progress)
    _, window = read_lifelong_file(out / "episodes.json.gz")
    manifest = {
        "format": MANIFEST_FORMAT, "name": cfg.name, "config": asdict(cfg), "source": src_manifest["name"],
        "map_window": window, "houses": len({s.scene_id for s in seqs}), "sequences": len(seqs),
        "subtasks": sum(len(s.goals) for s in seqs),
        "goals_per_sequence": {str(k): v for k, v in sorted(Counter(len(s.goals) for s in seqs).items())},
        "by_category": dict(Counter(g.object_category for s in seqs for g in s.goals).most_common()),
        "files": {"episodes.json.gz": file_sha256(out / "episodes.json.gz")},
        "scenes_sha256": src_manifest["scenes_sha256"],
    }
    atomic_write_text(out / "benchmark.json", json.dumps(manifest, indent=1) + "\n")
    return manifest


def shipped_lifelong() -> Path:
    """The shipped lifelong benchmark folder (val-v2-lifelong)."""
    from dipp.config import LifelongConfig
    from dipp.sim.valsets import SHIPPED

    return SHIPPED.parent / LifelongConfig().name


def verify_lifelong_benchmark(directory: str | Path) -> dict:
    """Check a lifelong benchmark folder against its manifest (the sequences file's sha256 and the
    scenes' it refers to); returns the manifest or raises ValueError naming what differs."""
    d = Path(directory)
    try:
        manifest = json.loads((d / "benchmark.json").read_text())
    except FileNotFoundError:
        raise ValueError(f"{d}: no benchmark.json") from None
    if manifest.get("format") != MANIFEST_FORMAT:
        raise ValueError(f"{d / 'benchmark.json'}: format {manifest.get('format')!r}, expected {MANIFEST_FORMAT!r}")
    for name, digest in manifest["files"].items():
        if not (d / name).is_file() or file_sha256(d / name) != digest:
            raise ValueError(f"{d / name}: missing or differs from {manifest['name']}'s manifest")
    seqs, _ = read_lifelong_file(d / "episodes.json.gz")
    scenes = Path(seqs[0].scene_path or "").parent
    for name, digest in manifest["scenes_sha256"].items():
        if not (scenes / name).is_file() or file_sha256(scenes / name) != digest:
            raise ValueError(f"{scenes / name}: missing or differs from {manifest['name']}'s manifest")
    return manifest
