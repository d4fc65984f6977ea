"""The embedded benchmark: fixed, versioned, balanced, held out from training."""

from __future__ import annotations

import dataclasses
import filecmp
import json
import shutil
from collections import Counter

import pytest

from dipp.categories import GOAL_CATEGORIES
from dipp.config import BenchmarkConfig, PerceptionConfig, ProcgenConfig, to_dict
from dipp.sim.episodes import episode_benchmark, episode_map_window, load_episodes
from dipp.sim.procgen import generate_scenes, house_seed
from dipp.sim.sensor import Sensor
from dipp.sim.stats import scene_stats
from dipp.sim.valsets import SHIPPED, goal_in_view, make_benchmark, shipped, verify_benchmark
from dipp.sim.world import load_world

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


# ------------------------------------------------------------------------------------- val-v2
V2 = BenchmarkConfig.v2()
SHIPPED_V2 = shipped("v2")


def test_shipped_v2_is_the_documented_one():
    m = verify_benchmark(SHIPPED_V2)
    assert m["name"] == "val-v2" and m["houses"] >= 40 and m["episodes"] >= 360
    assert m["by_category"] == {c: V2.per_category for c in GOAL_CATEGORIES}
    assert m["map_window"] == {"size_cells": V2.map_size_cells, "resolution": 0.05}
    eps = load_episodes(SHIPPED_V2 / "episodes.json.gz", check_navigable=False)
    assert all(1.0 <= e.geodesic_distance <= 30.0 for e in eps)
    bench = episode_benchmark(SHIPPED_V2 / "episodes.json.gz")
    assert bench["perception"] == to_dict(PerceptionConfig.detector()) and bench["odometry_noise"] is False
    assert episode_benchmark(SHIPPED / "episodes.json.gz") is None  # val-v1: ground truth, as before


def test_v2_houses_regenerate_byte_for_byte_and_are_disjoint_from_training(tmp_path):
    paths = generate_scenes(tmp_path, 3, V2.seed, ProcgenConfig.preset(V2.houses_preset), progress=False)
    for p in paths:
        assert p.read_bytes() == (SHIPPED_V2 / "scenes" / p.name).read_bytes()
    v2 = {json.loads(p.read_text())["generator"]["seed"] for p in (SHIPPED_V2 / "scenes").glob("*.json")}
    assert v2 == {house_seed(V2.seed, i) for i in range(V2.houses)}
    train = {house_seed(0, i) for i in range(5000)}  # `dipp scenes generate` (seed 0), any size up to 5000
    v1 = {house_seed(BenchmarkConfig().seed, i) for i in range(BenchmarkConfig().houses)}
    assert not v2 & train and not v2 & v1


def test_v2_goals_are_out_of_sight_at_the_start():
    eps = load_episodes(SHIPPED_V2 / "demo.json.gz", check_navigable=False)
    for ep in eps:
        world = load_world(ep.scene_path)
        assert not goal_in_view(world, Sensor(world.mesh, world.config.sensor), ep.start_position, ep.object_category)


def test_v2_area_distribution_is_gibson_like():
    s = scene_stats(SHIPPED_V2 / "scenes")
    assert 110 <= s["area_m2"]["median"] <= 140 and s["area_m2"]["p90"] >= 190
    assert s["layouts"].get("wings", 0) >= 5 and s["extent_m"]["max"] > 24.0


@pytest.mark.slow
def test_shipped_v2_regenerates_byte_for_byte(tmp_path):
    m = make_benchmark(tmp_path / "v", V2, progress=False)
    assert m == json.loads((SHIPPED_V2 / "benchmark.json").read_text())
