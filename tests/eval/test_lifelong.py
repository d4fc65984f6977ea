"""Lifelong evaluation: re-targeting without reset, the memory settings, the subtask and sequence
metrics, resuming, workers and the command line."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dipp.categories import CH_EXPLORED
from dipp.eval.lifelong import evaluate_lifelong, later_spl, run_sequence, summarize_lifelong
from dipp.eval.metrics import cluster_bootstrap_ci, sequence_metrics
from dipp.eval.runner import load_records
from dipp.eval.workers import Job, Worker
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode, save_episodes
from dipp.sim.lifelong import LifelongGoal, LifelongSequence, reached_point, save_sequences
from dipp.sim.world import load_world
from tests.conftest import EXAMPLE_SCENE

MAX_STEPS = 60  # short subtasks: a far goal runs out of steps, a near one is reached
WINDOW = {"size_cells": 480, "resolution": 0.05}
VOLATILE = ("seconds", "wall_seconds", "timing")


@pytest.fixture(scope="module")
def flat():
    return load_world(EXAMPLE_SCENE)


def _sequence(world, eid, start, yaw, cats) -> LifelongSequence:
    goals, point = [], start
    for c in cats:
        rc = world.grids.spec.world_to_cell(point)
        goals.append(LifelongGoal(c, round(float(world.distance_to_goal(c)[rc[0], rc[1]]), 4), point))
        point = reached_point(world, c, point)
    return LifelongSequence(eid, EXAMPLE_SCENE.name, start, yaw, tuple(goals), str(EXAMPLE_SCENE))


@pytest.fixture(scope="module")
def sequences(flat):
    # s0: the couch stands beside the tv (seen on the way to it); s1, s2: goals across the flat
    return [_sequence(flat, "s0", (4.0, 3.7), math.pi, ("tv", "couch")),
            _sequence(flat, "s1", (2.0, 3.7), -math.pi / 2, ("bed", "toilet", "couch")),
            _sequence(flat, "s2", (8.0, 3.7), math.pi / 2, ("chair", "bed"))]


@pytest.fixture(scope="module")
def lifelong_file(sequences, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("ll") / "seqs.json.gz"
    save_sequences(path, sequences, EXAMPLE_SCENE.parent, WINDOW)
    return path


@pytest.fixture(scope="module")
def fbe_run(lifelong_file, tmp_path_factory) -> Path:
    """A complete FBE lifelong evaluation, made in two goes (limit 2, then the rest)."""
    out = tmp_path_factory.mktemp("fbe") / "fbe"
    first = evaluate_lifelong("fbe", lifelong_file, out, limit=2, progress=False, max_steps=MAX_STEPS)
    assert first["n"] == 2 and not first["complete"]
    evaluate_lifelong("fbe", lifelong_file, out, progress=False, max_steps=MAX_STEPS)
    return out


def _stable(obj):
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_stable(v) for v in obj]
    return obj


def _records(out: Path) -> list[dict]:
    return load_records(out / "episodes.jsonl")


# ------------------------------------------------------------------------------------- re-targeting
def test_retargeting_keeps_the_pose_and_the_map(flat):
    from dipp.agents.fbe import FrontierAgent

    env = ObjectNavEnv(flat, seed=0, rgb=False)
    ep = Episode("x/0", EXAMPLE_SCENE.name, (4.0, 3.7), math.pi, "tv", 3.4)
    obs, _ = env.reset(options={"episode": ep})
    agent = FrontierAgent()
    agent.reset(ep)
    for _ in range(25):
        obs, *_ = env.step(agent.act(obs))
    pose, data = env.pose.copy(), agent.mapper.map.data.copy()
    collisions = agent.local.collision_map.copy()
    obs, info = env.retarget("bed", "x/1")
    assert np.array_equal(env.pose, pose) and np.array_equal(obs["pose"], pose) and obs["objectgoal"] == 3
    assert env.steps == 0 and env.path_length == 0 and not env.called_stop
    assert info["geodesic_distance"] == env.distance_to_success() > 0 and env.episode.object_category == "bed"
    sub = Episode("x/1", EXAMPLE_SCENE.name, tuple(pose[:2]), float(pose[2]), "bed", info["geodesic_distance"])
    agent.retarget(sub)
    assert np.array_equal(agent.mapper.map.data, data) and np.array_equal(agent.local.collision_map, collisions)
    assert agent.steps == 0 and agent.target is None and agent.episode is sub
    agent.act(obs)  # and it goes on from there: the map grows from the one it had
    assert ((agent.mapper.map.data[CH_EXPLORED] > 0) >= (data[CH_EXPLORED] > 0)).all()
    agent.reset(sub)  # the ordinary reset, by contrast, starts an empty map
    assert not agent.mapper.map.data.any()


def test_dipp_keeps_its_graph_in_a_and_rebuilds_it_in_b(flat):
    """The DIPP agent on the oracle's fields (the graph's rules are the model's; the oracle needs no model)."""
    from dipp.agents.dipp import DippAgent, OraclePotentials
    from dipp.config import ModelConfig

    env = ObjectNavEnv(flat, seed=0, rgb=False)
    ep = Episode("d/0", EXAMPLE_SCENE.name, (8.0, 3.7), math.pi, "couch", 6.0)
    agent = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier")
    obs, _ = env.reset(options={"episode": ep})
    agent.reset(ep)
    for _ in range(3):
        obs, *_ = env.step(agent.act(obs))
    nodes = agent.graph.positions.copy()
    assert len(nodes) > 0
    sub = Episode("d/1", EXAMPLE_SCENE.name, tuple(env.pose[:2]), float(env.pose[2]), "toilet", 3.0)
    agent.retarget(sub, keep_memory=True)
    assert np.array_equal(agent.graph.positions, nodes) and agent.replans == 0 and agent.goal_estimate is None
    data = agent.mapper.map.data.copy()
    agent.retarget(sub, keep_memory=False)
    assert len(agent.graph.positions) == 0 and np.array_equal(agent.mapper.map.data, data)


# --------------------------------------------------------------------------------- running sequences
def test_a_second_goal_already_on_the_map_is_reached_without_exploring(flat, sequences):
    job = Job("fbe", None, {}, 0, 500, memory="all")
    rec = run_sequence(job, sequences[0], Worker(job))
    first, second = rec["subtasks"]
    # it explored for the tv (several times the shortest path)
    assert first["success"] and not first["goal_on_map"] and first["path_length"] > 2 * first["geodesic_distance"]
    # the couch came on the map on the way: straight there, no frontier chosen, a near-shortest path
    assert second["goal_on_map"] and second["success"] and second["replan_causes"] == {}
    # (forward moves are 0.25 m: two more than the shortest path's are a turn's worth, no exploring)
    assert second["path_length"] <= second["geodesic_distance"] + 0.5 and second["steps"] < 20
    assert second["path"][0] == first["path"][-1]  # it started where the first subtask ended
    # reset per goal (setting c), the couch is not on the new map
    job_c = Job("fbe", None, {}, 0, 500, memory="none")
    rec_c = run_sequence(job_c, sequences[0], Worker(job_c))
    assert not rec_c["subtasks"][1]["goal_on_map"] and rec_c["subtasks"][0] == {**first, "seconds":
                                                                                rec_c["subtasks"][0]["seconds"]}


def test_subtask_and_sequence_metrics_of_a_hand_made_sequence():
    subs = [{"success": True, "path_length": 6.0}, {"success": False, "path_length": 10.0},
            {"success": True, "path_length": 4.0}]
    assert sequence_metrics(subs, 8.0) == {"num_subtasks": 3, "subtasks_completed": 2,
                                           "completed_fraction": pytest.approx(2 / 3), "path_length": 20.0,
                                           "shortest_path_length": 8.0, "length_ratio": 2.5}

    def sub(k, ok, spl, dts, cat="bed"):
        return {"index": k, "category": cat, "success": ok, "spl": spl, "dts": dts, "path_length": 1.0}

    recs = [{"id": "a", "subtasks": [sub(0, True, 0.5, 0.0), sub(1, True, 0.9, 0.0, "tv"), sub(2, False, 0.0, 2.0)],
             "success": False, "completed_fraction": 2 / 3, "subtasks_completed": 2, "path_length": 12.0,
             "shortest_path_length": 6.0},
            {"id": "b", "subtasks": [sub(0, False, 0.0, 3.0), sub(1, True, 0.7, 0.0, "tv")],
             "success": False, "completed_fraction": 0.5, "subtasks_completed": 1, "path_length": 8.0,
             "shortest_path_length": 4.0}]
    s = summarize_lifelong(recs, total=3, seed=1, agent="fbe", settings={"lifelong": "all"})
    assert s["n"] == 2 and s["n_subtasks"] == 5 and not s["complete"] and s["lifelong"] == "all"
    assert s["sr"] == pytest.approx(3 / 5) and s["spl"] == pytest.approx(2.1 / 5) and s["dts"] == pytest.approx(1.0)
    assert s["later"] == {"sr": pytest.approx(2 / 3), "spl": pytest.approx(1.6 / 3), "dts": pytest.approx(2 / 3),
                          "n": 3}
    assert [(b["index"], b["n"], b["spl"]) for b in s["by_index"]] == [(0, 2, 0.25), (1, 2, pytest.approx(0.8)),
                                                                       (2, 1, 0.0)]
    assert s["sequences"]["length_ratio"] == 2.0 and s["sequences"]["subtasks_completed"] == 1.5
    assert s["per_category"]["tv"] == {"sr": 1.0, "spl": pytest.approx(0.8), "dts": 0.0, "n": 2}
    lo, hi = s["ci"]["spl"]
    assert lo <= s["spl"] <= hi and s["ci"]["node_recall"] is None
    assert later_spl(recs[0]) == pytest.approx(0.45) and later_spl({"subtasks": [sub(0, True, 1, 0)]}) is None
    # whole sequences are resampled: a single sequence gives no spread
    assert cluster_bootstrap_ci([[0.2, 0.4, 0.9]]) == pytest.approx((0.5, 0.5))


# --------------------------------------------------------------------------------------- evaluation
def test_the_folder_holds_one_record_per_sequence_with_its_subtasks(fbe_run, sequences):
    recs = _records(fbe_run)
    assert [r["id"] for r in recs] == ["s0", "s1", "s2"]
    for r, seq in zip(recs, sequences):
        assert r["memory"] == "all" and r["settings"]["lifelong"] == "all" and r["error"] is None
        assert [s["category"] for s in r["subtasks"]] == [g.object_category for g in seq.goals]
        assert r["shortest_path_length"] == pytest.approx(seq.shortest_path_length)
        assert r["path_length"] == pytest.approx(sum(s["path_length"] for s in r["subtasks"]))
        assert all(s["steps"] <= MAX_STEPS for s in r["subtasks"])
        for a, b in zip(r["subtasks"], r["subtasks"][1:]):  # a failed subtask moves on from where it stood
            assert b["path"][0] == a["path"][-1]
    assert any(not s["success"] and s["steps"] == MAX_STEPS for r in recs for s in r["subtasks"])
    s = json.loads((fbe_run / "summary.json").read_text())
    assert s["complete"] and s["n"] == 3 and s["n_subtasks"] == 7 and s["agent"] == "fbe"
    cfg = json.loads((fbe_run / "config.json").read_text())
    assert cfg["lifelong"] == "all" and cfg["settings"] == s["settings"]


def test_a_killed_run_resumes_to_identical_results(fbe_run, lifelong_file, tmp_path):
    out = tmp_path / "killed"
    shutil.copytree(fbe_run, out)
    text = (out / "episodes.jsonl").read_text()
    cut = text.rstrip("\n").rfind("\n") + 1
    (out / "episodes.jsonl").write_text(text[:cut + 60])  # the last sequence half written
    assert [r["id"] for r in _records(out)] == ["s0", "s1"]
    again = evaluate_lifelong("fbe", lifelong_file, out, progress=False, max_steps=MAX_STEPS)
    assert _stable(_records(out)) == _stable(_records(fbe_run))
    assert _stable(again) == _stable(json.loads((fbe_run / "summary.json").read_text()))


def test_another_memory_setting_into_the_same_folder_is_refused(fbe_run, lifelong_file):
    with pytest.raises(ValueError, match="lifelong: 'all' there vs 'map' now"):
        evaluate_lifelong("fbe", lifelong_file, fbe_run, memory="map", progress=False, max_steps=MAX_STEPS)


def test_workers_give_the_same_results(fbe_run, lifelong_file, tmp_path):
    evaluate_lifelong("fbe", lifelong_file, tmp_path / "w2", workers=2, progress=False, max_steps=MAX_STEPS)
    order = {"s0": 0, "s1": 1, "s2": 2}
    assert sorted(_stable(_records(tmp_path / "w2")), key=lambda r: order[r["id"]]) == _stable(_records(fbe_run))


def test_inputs_that_cannot_run_are_refused_in_one_line(flat, lifelong_file, tmp_path):
    plain = tmp_path / "plain.json.gz"
    save_episodes(plain, [Episode("e", EXAMPLE_SCENE.name, (4.0, 3.7), 0.0, "tv", 3.0)], EXAMPLE_SCENE.parent, WINDOW)
    with pytest.raises(ValueError, match=r"plain.json.gz: format: an ObjectNav episode file"):
        evaluate_lifelong("fbe", plain, tmp_path / "o", progress=False)
    with pytest.raises(ValueError, match="not a lifelong agent"):
        evaluate_lifelong("random-nodes", lifelong_file, tmp_path / "o", progress=False)
    with pytest.raises(ValueError, match="memory must be one of"):
        evaluate_lifelong("fbe", lifelong_file, tmp_path / "o", memory="some", progress=False)
    wall = LifelongSequence("w", EXAMPLE_SCENE.name, (3.6, 1.5), 0.0, (LifelongGoal("tv", 3.0, (3.6, 1.5)),))
    bad = tmp_path / "wall.json.gz"
    save_sequences(bad, [wall], EXAMPLE_SCENE.parent, WINDOW)
    with pytest.raises(ValueError, match=r"episodes\[0\]\.start_position: .* not navigable .*--skip-invalid"):
        evaluate_lifelong("fbe", bad, tmp_path / "o", progress=False)


def test_cli_eval_lifelong(lifelong_file, tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app

    out = tmp_path / "cli"
    args = ["eval", "--agent", "fbe", "--episodes", str(lifelong_file), "--out", str(out), "--limit", "1",
            "--max-steps", "30", "--lifelong", "--memory", "none"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "fbe (none): subtasks SR" in result.output and "1 of 3 sequences done" in result.output
    assert json.loads((out / "summary.json").read_text())["lifelong"] == "none"
    bad = CliRunner().invoke(app, ["eval", "--agent", "fbe", "--episodes", str(lifelong_file), "--out",
                                   str(tmp_path / "x"), "--memory", "map"])
    assert bad.exit_code != 0 and "--memory goes with --lifelong" in str(bad.exception)
