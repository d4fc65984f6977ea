"""Lifelong sequences: the file, its checks, the generator and the shipped val-v2-lifelong."""

from __future__ import annotations

import copy
import functools
import gzip
import json
import math
import shutil

import pytest

from dipp.cli import main
from dipp.config import LifelongConfig, PerceptionConfig, SimConfig, to_dict
from dipp.seeding import derive_seed
from dipp.sim.episodes import EpisodeError, episode_benchmark, episode_map_window
from dipp.sim.lifelong import (
    LifelongGoal,
    LifelongSequence,
    check_sequences,
    generate_sequences,
    load_sequences,
    make_lifelong_benchmark,
    reached_point,
    read_lifelong_file,
    save_sequences,
    shipped_lifelong,
    verify_lifelong_benchmark,
)
from dipp.sim.valsets import shipped
from dipp.sim.world import load_world
from tests.conftest import EXAMPLE_SCENE


@pytest.fixture(scope="module")
def flat():
    return load_world(EXAMPLE_SCENE)


def _distance(world, category, xy) -> float:
    rc = world.grids.spec.world_to_cell(xy)
    return round(float(world.distance_to_goal(category)[rc[0], rc[1]]), 4)


def _sequence(world, start=(4.0, 3.7), cats=("tv", "couch", "bed")) -> LifelongSequence:
    goals, point = [], start
    for c in cats:
        goals.append(LifelongGoal(c, _distance(world, c, point), point))
        point = reached_point(world, c, point)
    return LifelongSequence("s0", EXAMPLE_SCENE.name, start, 0.5, tuple(goals))


@pytest.fixture(scope="module")
def good_doc(flat, tmp_path_factory) -> dict:
    path = tmp_path_factory.mktemp("ll") / "good.json.gz"
    save_sequences(path, [_sequence(flat)], EXAMPLE_SCENE.parent, {"size_cells": 480, "resolution": 0.05})
    return json.loads(gzip.decompress(path.read_bytes()))


def test_a_saved_file_reads_back_as_written(flat, tmp_path):
    seq = _sequence(flat)
    path = tmp_path / "s.json.gz"
    save_sequences(path, [seq], EXAMPLE_SCENE.parent, {"size_cells": 480, "resolution": 0.05})
    (back,), window = read_lifelong_file(path)
    assert window == {"size_cells": 480, "resolution": 0.05}
    assert back.goals == seq.goals and back.start_position == seq.start_position
    assert math.isclose(back.start_yaw, seq.start_yaw, abs_tol=1e-9) and back.scene_path == str(EXAMPLE_SCENE)
    assert back.shortest_path_length == pytest.approx(sum(g.geodesic_distance for g in seq.goals))
    # a subtask is an ObjectNav episode from the point the previous goal is reached (or where the agent stands)
    sub = back.subtask(1)
    assert (sub.episode_id, sub.object_category, sub.start_position) == ("s0/1", "couch", seq.goals[1].from_position)
    assert back.subtask(2, (1.0, 2.0), 0.3, 4.5).start_position == (1.0, 2.0)
    assert load_sequences(path) == [back]
    with pytest.raises(EpisodeError, match=r"format: a lifelong file .* `dipp eval --lifelong`"):
        episode_map_window(path)  # not an ObjectNav episode file


def _bad(doc: dict, edit) -> dict:
    d = copy.deepcopy(doc)
    edit(d)
    return d


def _set(path, value):
    def edit(d):
        *head, last = path
        for k in head:
            d = d[k]
        if value is KeyError:
            del d[last]
        else:
            d[last] = value
    return edit


BAD = [
    (("format",), "dipp-lifelong/9", "format"),
    (("format",), "dipp-episodes/1", "format"),
    (("episodes",), [], "episodes"),
    (("episodes", 0, "goals"), KeyError, "episodes[0].goals"),
    (("episodes", 0, "goals"), [], "episodes[0].goals"),
    (("episodes", 0, "goals", 1, "object_category"), "sofa", "episodes[0].goals[1].object_category"),
    (("episodes", 0, "goals", 1, "object_category"), "tv", "episodes[0].goals[1].object_category"),
    (("episodes", 0, "goals", 2, "info", "geodesic_distance"), -1.0, "episodes[0].goals[2].info.geodesic_distance"),
    (("episodes", 0, "goals", 2, "info", "geodesic_distance"), "far", "episodes[0].goals[2].info.geodesic_distance"),
    (("episodes", 0, "goals", 0, "info", "from_position"), KeyError, "episodes[0].goals[0].info.from_position"),
    (("episodes", 0, "goals", 0, "info", "from_position"), [1e9, 0], "episodes[0].goals[0].info.from_position[0]"),
    (("episodes", 0, "start_rotation"), [0, 0, 0.9, 0.9], "episodes[0].start_rotation"),
    (("episodes", 0, "start_position"), [1, "x", 0], "episodes[0].start_position[1]"),
    (("episodes", 0, "episode_id"), 7, "episodes[0].episode_id"),
    (("map", "resolution"), 0, "map.resolution"),
    (("benchmark",), "val", "benchmark"),
]


@pytest.mark.parametrize(("path", "value", "field"), BAD, ids=[f"{b[2]}={b[1]!r}" for b in BAD])
def test_a_bad_file_is_refused_in_one_line_naming_the_field(good_doc, tmp_path, path, value, field):
    f = tmp_path / "bad.json.gz"
    f.write_bytes(gzip.compress(json.dumps(_bad(good_doc, _set(path, value))).encode()))
    with pytest.raises(EpisodeError) as e:
        read_lifelong_file(f)
    msg = str(e.value)
    assert e.value.field == field and msg.startswith(f"{f}: {field}: ") and "\n" not in msg


def test_a_repeated_id_and_broken_gzip_are_named(good_doc, tmp_path):
    d = copy.deepcopy(good_doc)
    d["episodes"].append(copy.deepcopy(d["episodes"][0]))
    f = tmp_path / "twice.json.gz"
    f.write_bytes(gzip.compress(json.dumps(d).encode()))
    with pytest.raises(EpisodeError, match=r"episodes\[1\]\.episode_id: 's0' appears more than once"):
        read_lifelong_file(f)
    f.write_bytes(gzip.compress(json.dumps(good_doc).encode())[:40])
    with pytest.raises(EpisodeError) as e:
        read_lifelong_file(f)
    assert str(f) in str(e.value) and "\n" not in str(e.value)


def test_sequences_that_cannot_run_are_named_by_field(flat, tmp_path):
    seq = _sequence(flat)
    wall = LifelongSequence("w", seq.scene_id, (3.6, 1.5), 0.0, seq.goals, str(EXAMPLE_SCENE))
    missing = LifelongSequence("m", "nowhere.json", seq.start_position, 0.0, seq.goals, str(tmp_path / "nowhere.json"))
    fine = LifelongSequence("ok", seq.scene_id, seq.start_position, 0.0, seq.goals, str(EXAMPLE_SCENE))
    assert check_sequences([fine]) == []
    problems = check_sequences([wall, fine, missing])
    assert [(q.episode_id, q.field) for q in problems] == [("w", "episodes[0].start_position"),
                                                           ("m", "episodes[2].scene_id")]
    # a goal the scene lacks, named by its place in the sequence
    scene = json.loads(EXAMPLE_SCENE.read_text())
    scene["objects"] = [o for o in scene["objects"] if o["category"] != "toilet"]
    (tmp_path / "flat-2bed.json").write_text(json.dumps(scene))
    goals = seq.goals[:2] + (LifelongGoal("toilet", 2.0, (1.0, 1.0)),)
    absent = LifelongSequence("a", seq.scene_id, seq.start_position, 0.0, goals, str(tmp_path / "flat-2bed.json"))
    (q,) = check_sequences([absent])
    assert q.field == "episodes[0].goals[2].object_category" and "holds no toilet" in q.problem


def test_generated_sequences_chain_each_goal_from_where_the_last_is_reached(flat):
    seqs = generate_sequences(flat, EXAMPLE_SCENE.name, 4, seed=3, min_goals=5, max_goals=10, map_size_cells=480)
    assert len(seqs) == 4 and [s.episode_id for s in seqs] == [f"flat-2bed-L{k:02d}" for k in range(4)]
    assert seqs == generate_sequences(flat, EXAMPLE_SCENE.name, 4, seed=3, min_goals=5, max_goals=10,
                                      map_size_cells=480)  # seeded
    for s in seqs:
        assert 5 <= len(s.goals) <= 10 and s.goals[0].from_position == s.start_position
        assert flat.is_navigable(*s.start_position)
        for k, g in enumerate(s.goals):
            assert 1.0 <= g.geodesic_distance <= 30.0
            assert g.geodesic_distance == _distance(flat, g.object_category, g.from_position)
            if k:
                prev = s.goals[k - 1]
                assert g.object_category != prev.object_category
                assert g.from_position == reached_point(flat, prev.object_category, prev.from_position)
                rc = flat.grids.spec.world_to_cell(g.from_position)
                assert flat.success_zone(prev.object_category)[rc[0], rc[1]]  # on the zone of the goal before


def test_the_reached_point_is_the_nearest_zone_cell(flat):
    start = (4.0, 3.7)
    xy = reached_point(flat, "tv", start)
    d_there = flat.geodesic_between(start, xy)
    assert d_there == pytest.approx(_distance(flat, "tv", start), abs=0.06)  # the zone's cell the shortest path ends on


def test_cli_writes_a_lifelong_file_and_refuses_bad_goal_ranges(flat, tmp_path, capsys):
    scenes = tmp_path / "houses"
    scenes.mkdir()
    shutil.copy(EXAMPLE_SCENE, scenes / EXAMPLE_SCENE.name)
    out = tmp_path / "ll.json.gz"

    def cli(*args) -> int:
        with pytest.raises(SystemExit) as e:
            main(["episodes", "lifelong", "--scenes", str(scenes), *args])
        return e.value.code

    assert cli("--out", str(out), "--per-scene", "2", "--goals", "5..6", "--seed", "4") == 0
    seqs = load_sequences(out)
    assert len(seqs) == 2 and all(5 <= len(s.goals) <= 6 for s in seqs)
    assert "wrote 2 sequences" in capsys.readouterr().out
    assert episode_benchmark(out) is None  # a plain folder of houses: no benchmark settings, the default map
    assert read_lifelong_file(out)[1]["size_cells"] == SimConfig().grid.map_size_cells
    for goals in ("5-10", "6..5", "0..3"):
        assert cli("--out", str(tmp_path / "x.json.gz"), "--goals", goals) == 2
        err = capsys.readouterr().err
        assert "goals" in err and len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------- val-v2-lifelong
def test_shipped_val_v2_lifelong_is_the_documented_one():
    m = verify_lifelong_benchmark(shipped_lifelong())
    cfg = LifelongConfig()
    assert m["name"] == cfg.name == "val-v2-lifelong" and m["source"] == "val-v2"
    assert m["sequences"] >= 100 and m["houses"] == 48 and m["map_window"] == {"size_cells": 1200, "resolution": 0.05}
    assert set(m["goals_per_sequence"]) == {str(k) for k in range(5, 11)}
    seqs = load_sequences(shipped_lifelong() / "episodes.json.gz", check_navigable=False)
    assert len(seqs) == m["sequences"] and sum(len(s.goals) for s in seqs) == m["subtasks"]
    houses = json.loads((shipped("v2") / "benchmark.json").read_text())["scenes_sha256"]
    assert {s.scene_id for s in seqs} == set(houses)
    bench = episode_benchmark(shipped_lifelong() / "episodes.json.gz")
    assert bench == {"name": "val-v2-lifelong", "perception": to_dict(PerceptionConfig.detector()),
                     "odometry_noise": False}


def test_shipped_sequences_of_the_first_houses_regenerate_exactly():
    """Each house's sequences have their own seed: two houses stand for the file (the whole is slow)."""
    import dataclasses

    from dipp.sim.sensor import Sensor
    from dipp.sim.valsets import _hidden

    cfg = LifelongConfig()
    seqs = load_sequences(shipped_lifelong() / "episodes.json.gz", check_navigable=False)
    stored = json.loads(gzip.decompress((shipped_lifelong() / "episodes.json.gz").read_bytes()))["episodes"]
    sim = SimConfig()
    sim = dataclasses.replace(sim, grid=dataclasses.replace(sim.grid, map_size_cells=1200))
    for name in sorted({s.scene_id for s in seqs})[:2]:
        world = load_world(shipped("v2") / "scenes" / name, sim)
        accept = functools.partial(_hidden, world, Sensor(world.mesh, sim.sensor))
        again = generate_sequences(world, name, cfg.per_scene, derive_seed(cfg.seed, name, "lifelong"), cfg.min_goals,
                                   cfg.max_goals, cfg.min_distance, cfg.max_distance, 1200, accept)
        assert [s.to_dict() for s in again] == [r for r in stored if r["scene_id"] == name]


@pytest.mark.slow
def test_shipped_val_v2_lifelong_regenerates_byte_for_byte(tmp_path):
    shutil.copytree(shipped("v2"), tmp_path / "val-v2")
    m = make_lifelong_benchmark(tmp_path / "val-v2-lifelong", source_dir=tmp_path / "val-v2", progress=False)
    assert m == json.loads((shipped_lifelong() / "benchmark.json").read_text())
    assert ((tmp_path / "val-v2-lifelong" / "episodes.json.gz").read_bytes()
            == (shipped_lifelong() / "episodes.json.gz").read_bytes())
