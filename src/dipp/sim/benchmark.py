"""The embedded benchmark: a fixed, versioned val set of held-out procedural houses and ObjectNav
episodes balanced over the six goal categories (issue 7).

    dipp episodes benchmark --out DIR       (BenchmarkConfig's defaults: val-v1)

writes ``DIR/scenes/*.json`` (houses of ``BenchmarkConfig.seed``; training sets use other seeds, so
no house is shared), ``DIR/episodes.json.gz`` (``per_category`` episodes for each goal, grouped by
scene), ``DIR/demo.json.gz`` (the first episode of each goal: the bundled demo set) and
``DIR/benchmark.json`` (name, config, counts and the files' sha256, so a result can name exactly
what it ran on). The shipped copy is ``dipp.sim.benchmark.SHIPPED``.

Balance: for each goal, the houses that hold it take turns, one episode at a time, until the goal has
``per_category`` episodes; every draw has its own seed from (seed, house, goal, turn), so the set does
not depend on the order goals are visited.
"""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import asdict
from pathlib import Path

from dipp.categories import GOAL_CATEGORIES
from dipp.config import BenchmarkConfig, SimConfig
from dipp.fileio import atomic_write_text, file_sha256
from dipp.seeding import derive_seed
from dipp.sim.episodes import Episode, EpisodeError, generate_episodes, save_episodes

FORMAT = "dipp-benchmark/1"
SHIPPED = Path(__file__).resolve().parent.parent / "assets" / "benchmarks" / BenchmarkConfig().name
MAX_MISSES = 20  # consecutive failed draws after which a house is dropped for a goal


def balanced_episodes(worlds: dict, per_category: int, seed: int, map_size_cells: int,
                      min_distance: float = 1.0, max_distance: float = 30.0) -> list[Episode]:
    """``per_category`` episodes for every goal over ``worlds`` ({scene file name: World}), the
    houses holding a goal taking turns; grouped by scene, in file-name order."""
    names = sorted(worlds)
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
            eps = generate_episodes(worlds[host], host, 1, derive_seed(seed, host, cat, turn), min_distance,
                                    max_distance, map_size_cells, max_tries=200, categories=[cat],
                                    first_index=next_index[host])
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
    out = Path(out_dir)
    scene_paths = generate_scenes(out / "scenes", cfg.houses, cfg.seed, progress=progress)
    worlds = {p.name: load_world(p, sim) for p in tqdm(scene_paths, desc="houses", unit="house", disable=not progress)}
    episodes = balanced_episodes(worlds, cfg.per_category, cfg.seed, sim.grid.map_size_cells, cfg.min_distance,
                                 cfg.max_distance)
    window = {"size_cells": sim.grid.map_size_cells, "resolution": sim.grid.resolution}
    save_episodes(out / "episodes.json.gz", episodes, out / "scenes", window)
    demo = first_per_category(episodes, cfg.demo_episodes_per_category)
    save_episodes(out / "demo.json.gz", demo, out / "scenes", window)
    manifest = {
        "format": FORMAT, "name": cfg.name, "config": asdict(cfg),
        "map_window": window, "houses": len(scene_paths),
        "episodes": len(episodes), "by_category": dict(Counter(e.object_category for e in episodes)),
        "episodes_per_house": dict(Counter(e.scene_id for e in episodes)),
        "files": {name: file_sha256(out / name) for name in ("episodes.json.gz", "demo.json.gz")},
        "scenes_sha256": {p.name: file_sha256(p) for p in scene_paths},
    }
    atomic_write_text(out / "benchmark.json", json.dumps(manifest, indent=1) + "\n")
    return manifest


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
