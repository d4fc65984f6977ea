"""The embedded benchmark (issue 7): fixed, versioned, balanced, held out from training."""

from __future__ import annotations

import dataclasses
import filecmp
import json
import shutil
from collections import Counter

import pytest

from dipp.categories import GOAL_CATEGORIES
from dipp.config import BenchmarkConfig
from dipp.sim.benchmark import SHIPPED, make_benchmark, verify_benchmark
from dipp.sim.episodes import episode_map_window, load_episodes
from dipp.sim.procgen import house_seed

SMALL = dataclasses.replace(BenchmarkConfig(), name="small", houses=4, per_category=3, seed=7)


def test_small_benchmark_is_balanced_grouped_and_deterministic(tmp_path):
    m = make_benchmark(tmp_path / "a", SMALL, progress=False)
    eps = load_episodes(tmp_path / "a" / "episodes.json.gz")  # checks every start is navigable
    assert m["episodes"] == len(eps) == 3 * len(GOAL_CATEGORIES)
    assert Counter(e.object_category for e in eps) == {c: 3 for c in GOAL_CATEGORIES}
    assert len({e.episode_id for e in eps}) == len(eps)
    scenes = [e.scene_id for e in eps]
    assert scenes == sorted(scenes)  # grouped by scene: an evaluation loads each house once
    assert all(1.0 <= e.geodesic_distance <= 30.0 for e in eps)
    assert episode_map_window(tmp_path / "a" / "episodes.json.gz") == {"size_cells": 480, "resolution": 0.05}
    demo = load_episodes(tmp_path / "a" / "demo.json.gz")
    assert [e.object_category for e in demo] == list(GOAL_CATEGORIES)
    make_benchmark(tmp_path / "b", SMALL, progress=False)
    cmp = filecmp.dircmp(tmp_path / "a", tmp_path / "b")
    assert not cmp.diff_files and not cmp.left_only and not cmp.right_only


def test_shipped_benchmark_is_the_documented_one():
    m = verify_benchmark(SHIPPED)
    cfg = BenchmarkConfig()
    assert m["name"] == cfg.name and m["houses"] >= 20 and m["episodes"] >= 200
    assert m["by_category"] == {c: cfg.per_category for c in GOAL_CATEGORIES}
    assert len(load_episodes(SHIPPED / "episodes.json.gz", check_navigable=False)) == m["episodes"]


def test_shipped_benchmark_regenerates_byte_for_byte(tmp_path):
    m = make_benchmark(tmp_path / "v", progress=False)
    assert m == json.loads((SHIPPED / "benchmark.json").read_text())


def test_benchmark_houses_are_disjoint_from_the_training_houses():
    cfg = BenchmarkConfig()
    shipped = {json.loads(p.read_text())["generator"]["seed"] for p in (SHIPPED / "scenes").glob("*.json")}
    assert shipped == {house_seed(cfg.seed, i) for i in range(cfg.houses)}
    train = {house_seed(0, i) for i in range(5000)}  # `dipp scenes generate --seed 0`, any size up to 5000
    assert not shipped & train


def test_a_changed_benchmark_file_is_named(tmp_path):
    d = tmp_path / "copy"
    shutil.copytree(SHIPPED, d)
    verify_benchmark(d)
    p = next((d / "scenes").glob("*.json"))
    p.write_text(p.read_text().replace('"living_room"', '"office"', 1))
    with pytest.raises(ValueError, match=p.name):
        verify_benchmark(d)
    with pytest.raises(ValueError, match="no benchmark.json"):
        verify_benchmark(tmp_path)
