"""The embedded benchmark: a fixed, versioned val set of held-out procedural houses and ObjectNav
episodes balanced over the six goal categories.

    dipp episodes benchmark --out DIR [--version v1|v2]      (BenchmarkConfig.v1() / .v2())

writes ``DIR/scenes/*.json`` (houses of ``BenchmarkConfig.seed``; training sets use other seeds, so
no house is shared), ``DIR/episodes.json.gz`` (``per_category`` episodes for each goal, grouped by
scene), ``DIR/demo.json.gz`` (the first episode of each goal: the bundled demo set) and
``DIR/benchmark.json`` (name, config, counts and the files' sha256, so a result can name exactly
what it ran on). The shipped copies are ``shipped("v1")`` (``SHIPPED``) and ``shipped("v2")``.

The versions:

- val-v1: 24 houses of the ``v1`` house preset (seed 1000), 216 episodes, a 24 m agent map,
  ground-truth perception;
- val-v2: 48 houses of the Gibson-matched preset (seed 2000), 360 episodes, a 60 m agent map
  (twice the largest house: it holds the house from any start; the DIPP agents hand the model a
  24 m window of it, ``dipp.mapping.window``), starts from which no instance of the goal is in
  view whichever way the agent turns (``goal_in_view``), and benchmark settings in the episode
  files that ``dipp eval`` applies: the detector model (``dipp.sim.perception``), odometry noise off.

Balance: for each goal, the houses that hold it take turns, one episode at a time, until the goal has
``per_category`` episodes; every draw has its own seed from (seed, house, goal, turn), so the set does
not depend on the order goals are visited.
"""

from __future__ import annotations

import functools
import json
import math
from collections import Counter
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np

from dipp.categories import GOAL_CATEGORIES, category_index
from dipp.config import BenchmarkConfig, PerceptionConfig, ProcgenConfig, SimConfig, to_dict
from dipp.fileio import atomic_write_text, file_sha256
from dipp.seeding import derive_seed
from dipp.sim.episodes import Episode, EpisodeError, generate_episodes, save_episodes
from dipp.sim.sensor import Sensor

FORMAT = "dipp-benchmark/1"
SHIPPED = Path(__file__).resolve().parent.parent / "assets" / "benchmarks" / BenchmarkConfig().name  # val-v1
MAX_MISSES = 20  # consecutive failed draws after which a house is dropped for a goal


def goal_in_view(world, sensor: Sensor, xy, category: str, turns: int = 12) -> bool:
    """Whether an instance of ``category`` is in view within the depth range from ``xy``, at any of
    ``turns`` headings evenly round (12: the agent's 30° turns; the 79° view overlaps between them)."""
    goal = category_index(category)
    for k in range(turns):
        t, prim = sensor.cast(float(xy[0]), float(xy[1]), 2 * math.pi * k / turns)
        if np.any((sensor.categories_of(prim) == goal) & (t < sensor.cfg.max_depth)):
            return True
    return False


def balanced_episodes(worlds: dict, per_category: int, seed: int, map_size_cells: int,
                      min_distance: float = 1.0, max_distance: float = 30.0, hidden_goal: bool = False,
                      sensor_cfg=None) -> list[Episode]:
    """``per_category`` episodes for every goal over ``worlds`` ({scene file name: World}), the
    houses holding a goal taking turns; grouped by scene, in file-name order. With ``hidden_goal``,
    a start from which the goal is in view (``goal_in_view``) is drawn again."""
    names = sorted(worlds)
    sensors: dict[str, Sensor] = {}
    next_index = Counter()
    out: list[Episode] = []
    for cat in GOAL_CATEGORIES:
        hosts = [n for n in names if cat in worlds[n].categories_present()]
        misses = Counter()
        made, turn = 0, 0
        while made < per_category:
            hosts = [h for h in hosts if misses[h] < MAX_MISSES]
            if not hosts:
                raise EpisodeError(f"benchmark: only {made} of {per_category} '{cat}' episodes could be drawn "
                                   f"from {len(names)} houses; use more houses")
            host = hosts[turn % len(hosts)]
            accept = None
            if hidden_goal:
                if host not in sensors:
                    sensors[host] = Sensor(worlds[host].mesh, sensor_cfg or SimConfig().sensor)
                accept = functools.partial(_hidden, worlds[host], sensors[host])
            eps = generate_episodes(worlds[host], host, 1, derive_seed(seed, host, cat, turn), min_distance,
                                    max_distance, map_size_cells, max_tries=200, categories=[cat],
                                    first_index=next_index[host], accept=accept)
            turn += 1
            if eps:
                out.extend(eps)
                next_index[host] += 1
                misses[host] = 0
                made += 1
            else:
                misses[host] += 1
    order = {n: i for i, n in enumerate(names)}
    return sorted(out, key=lambda e: (order[e.scene_id], e.episode_id))


def _hidden(world, sensor: Sensor, xy, category: str) -> bool:
    return not goal_in_view(world, sensor, xy, category)


def first_per_category(episodes: list[Episode], per_category: int = 1) -> list[Episode]:
    """The first ``per_category`` episodes of each goal in file order (the bundled demo set, and
    `dipp eval --per-category`)."""
    taken = Counter()
    out = []
    for e in episodes:
        if taken[e.object_category] < per_category:
            out.append(e)
            taken[e.object_category] += 1
    return out


def make_benchmark(out_dir: str | Path, cfg: BenchmarkConfig | None = None, sim: SimConfig | None = None,
                   progress: bool = True) -> dict:
    """Generate the benchmark into ``out_dir`` (see the module docstring); returns its manifest.
    Deterministic: the same config gives byte-identical files. Houses already there are kept."""
    from tqdm import tqdm

    from dipp.sim.procgen import generate_scenes
    from dipp.sim.world import load_world

    cfg = cfg or BenchmarkConfig()
    sim = sim or SimConfig()
    sim = replace(sim, grid=replace(sim.grid, map_size_cells=cfg.map_size_cells))
    out = Path(out_dir)
    scene_paths = generate_scenes(out / "scenes", cfg.houses, cfg.seed, ProcgenConfig.preset(cfg.houses_preset),
                                  progress=progress)
    worlds = {p.name: load_world(p, sim) for p in tqdm(scene_paths, desc="houses", unit="house", disable=not progress)}
    episodes = balanced_episodes(worlds, cfg.per_category, cfg.seed, sim.grid.map_size_cells, cfg.min_distance,
                                 cfg.max_distance, cfg.hidden_goal, sim.sensor)
    window = {"size_cells": sim.grid.map_size_cells, "resolution": sim.grid.resolution}
    settings = benchmark_settings(cfg)
    save_episodes(out / "episodes.json.gz", episodes, out / "scenes", window, settings)
    demo = first_per_category(episodes, cfg.demo_episodes_per_category)
    save_episodes(out / "demo.json.gz", demo, out / "scenes", window, settings)
    manifest = {
        "format": FORMAT, "name": cfg.name, "config": manifest_config(cfg),
        "map_window": window, "houses": len(scene_paths),
        "episodes": len(episodes), "by_category": dict(Counter(e.object_category for e in episodes)),
        "episodes_per_house": dict(Counter(e.scene_id for e in episodes)),
        "files": {name: file_sha256(out / name) for name in ("episodes.json.gz", "demo.json.gz")},
        "scenes_sha256": {p.name: file_sha256(p) for p in scene_paths},
    }
    atomic_write_text(out / "benchmark.json", json.dumps(manifest, indent=1) + "\n")
    return manifest


def manifest_config(cfg: BenchmarkConfig) -> dict:
    """The config as a manifest records it: the fields added with val-v2 are left out where they
    hold val-v1's values, so val-v1's manifest reads as it did."""
    out, v1 = asdict(cfg), asdict(BenchmarkConfig.v1())
    for name in _V2_FIELDS:
        if out[name] == v1[name]:
            del out[name]
    return out


_V2_FIELDS = ("houses_preset", "map_size_cells", "perception", "odometry_noise", "hidden_goal")


def benchmark_settings(cfg: BenchmarkConfig) -> dict | None:
    """What the episode files record for ``dipp eval`` to apply: the detector model and odometry noise
    (None for a benchmark with neither, as val-v1)."""
    if not (cfg.perception or cfg.odometry_noise):
        return None
    return {"name": cfg.name, "perception": to_dict(PerceptionConfig.detector()) if cfg.perception else None,
            "odometry_noise": bool(cfg.odometry_noise)}


def shipped(version: str = "v1") -> Path:
    """The shipped copy of benchmark ``version`` ("v1", "v2")."""
    return SHIPPED.parent / BenchmarkConfig.version(version).name


def verify_benchmark(directory: str | Path) -> dict:
    """Check a benchmark folder against its manifest (every file's sha256); returns the manifest or
    raises ValueError naming the file that differs."""
    d = Path(directory)
    try:
        manifest = json.loads((d / "benchmark.json").read_text())
    except FileNotFoundError:
        raise ValueError(f"{d}: no benchmark.json (make one with `dipp episodes benchmark --out {d}`)") from None
    if manifest.get("format") != FORMAT:
        raise ValueError(f"{d / 'benchmark.json'}: format {manifest.get('format')!r}, expected {FORMAT!r}")
    files = {**manifest["files"], **{f"scenes/{k}": v for k, v in manifest["scenes_sha256"].items()}}
    for name, digest in files.items():
        if not (d / name).is_file():
            raise ValueError(f"{d / name}: missing (benchmark {manifest['name']})")
        if file_sha256(d / name) != digest:
            raise ValueError(f"{d / name}: differs from benchmark {manifest['name']}'s manifest")
    return manifest
