"""The evaluation harness: result files, resuming, faults, refusals, workers, the CLI."""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest

from dipp.agents.registry import AgentError
from dipp.eval.runner import evaluate, load_records
from dipp.eval.workers import DIAGNOSTIC_KEYS, scene_nodes
from dipp.sim.episodes import Episode, save_episodes
from dipp.sim.world import load_world
from tests.conftest import EXAMPLE_SCENE

MAX_STEPS = 40  # short episodes: the couch one runs out of steps, the others stop in their zone
RECORD_KEYS = {"id", "scene", "category", "success", "spl", "dts", "node_recall", "num_nodes", "steps",
               "path_length", "geodesic_distance", "final_distance", "called_stop", "stop_reason", "seconds",
               "error", "agent", "settings"}
SUMMARY_KEYS = {"sr", "spl", "dts", "node_recall", "n", "n_errors", "ci", "per_category", "agent", "settings",
                "complete", "seconds"}
VOLATILE = ("seconds", "timing", "wall_seconds")  # wall times differ between runs


@pytest.fixture(scope="module")
def flat():
    return load_world(EXAMPLE_SCENE)


def _episode(world, start, yaw, category, eid) -> Episode:
    rc = world.grids.spec.world_to_cell(start)
    return Episode(eid, EXAMPLE_SCENE.name, start, yaw, category, float(world.distance_to_goal(category)[rc[0], rc[1]]))


@pytest.fixture(scope="module")
def episodes_file(flat, tmp_path_factory) -> Path:
    eps = [_episode(flat, (4.0, 2.0), -math.pi / 2, "toilet", "e0"),
           _episode(flat, (2.0, 3.7), -math.pi / 2, "bed", "e1"),
           _episode(flat, (8.0, 3.7), math.pi, "couch", "e2")]
    path = tmp_path_factory.mktemp("eps") / "eps.json.gz"
    save_episodes(path, eps, EXAMPLE_SCENE.parent, {"size_cells": 480, "resolution": 0.05})
    return path


@pytest.fixture(scope="module")
def fbe_run(episodes_file, tmp_path_factory) -> Path:
    """A complete fbe evaluation, made in two goes (limit 2, then the rest)."""
    out = tmp_path_factory.mktemp("fbe") / "fbe"
    first = evaluate("fbe", episodes_file, out, limit=2, progress=False, max_steps=MAX_STEPS)
    assert first["n"] == 2 and not first["complete"]
    evaluate("fbe", episodes_file, out, progress=False, max_steps=MAX_STEPS)
    return out


def _stable(obj):
    if isinstance(obj, dict):
        return {k: _stable(v) for k, v in obj.items() if k not in VOLATILE}
    if isinstance(obj, list):
        return [_stable(v) for v in obj]
    return obj


def _summary(out: Path) -> dict:
    return json.loads((out / "summary.json").read_text())


def test_records_and_summary_have_the_right_keys(fbe_run, episodes_file):
    recs = load_records(fbe_run / "episodes.jsonl")
    assert [r["id"] for r in recs] == ["e0", "e1", "e2"]
    for r in recs:
        assert RECORD_KEYS <= set(r)
        assert r["error"] is None and r["agent"] == "fbe" and r["node_recall"] is None  # fbe places no nodes
        assert r["settings"]["agent"] == "fbe" and r["settings"]["max_steps"] == MAX_STEPS
        # the stall diagnostics of every map agent (docs/agents.md); fbe makes no goal estimates
        assert set(DIAGNOSTIC_KEYS) <= set(r) and r["estimate_sources"] is None
        assert 0 <= r["longest_blocked_run"] <= r["blocked_forwards"] and isinstance(r["replan_causes"], dict)
    e0, e2 = recs[0], recs[2]
    assert e0["success"] and e0["dts"] == 0.0 and 0 < e0["spl"] <= 1 and e0["called_stop"]
    assert not e2["success"] and e2["steps"] == MAX_STEPS and e2["spl"] == 0 and e2["dts"] > 0
    assert e2["dts"] == e2["final_distance"] and e2["geodesic_distance"] > 7
    s = _summary(fbe_run)
    assert SUMMARY_KEYS <= set(s) and s["complete"] and s["n"] == 3 and s["n_errors"] == 0
    assert s["sr"] == pytest.approx(2 / 3) and s["spl"] == pytest.approx(np.mean([r["spl"] for r in recs]))
    assert s["node_recall"] is None and s["ci"]["node_recall"] is None
    assert set(s["ci"]) == {"sr", "spl", "dts", "node_recall"}
    assert s["ci"]["sr"][0] <= s["sr"] <= s["ci"]["sr"][1]
    assert s["per_category"]["couch"] == {"sr": 0.0, "spl": 0.0, "dts": e2["dts"], "node_recall": None, "n": 1}
    cfg = json.loads((fbe_run / "config.json").read_text())
    assert cfg["num_episodes"] == 3 and cfg["episodes"] == str(episodes_file.resolve())
    assert len(cfg["episodes_sha256"]) == 64 and cfg["dipp_version"] and cfg["settings"] == s["settings"]


def test_rerun_skips_finished_episodes(fbe_run, monkeypatch):
    before = (fbe_run / "episodes.jsonl").read_text()
    summary = _summary(fbe_run)
    import dipp.eval.workers as workers

    def no_episode(*args, **kwargs):
        raise AssertionError("a finished episode was run again")

    monkeypatch.setattr(workers, "run_episode", no_episode)
    cfg = json.loads((fbe_run / "config.json").read_text())
    again = evaluate("fbe", cfg["episodes"], fbe_run, progress=False, max_steps=MAX_STEPS)
    assert (fbe_run / "episodes.jsonl").read_text() == before
    assert _stable(again) == _stable(summary)


def test_killed_run_resumes_to_the_same_summary(fbe_run, episodes_file, tmp_path):
    out = tmp_path / "killed"
    shutil.copytree(fbe_run, out)
    text = (out / "episodes.jsonl").read_text()
    cut = text.rstrip("\n").rfind("\n") + 1
    (out / "episodes.jsonl").write_text(text[:cut + 40])  # the last line half written
    assert [r["id"] for r in load_records(out / "episodes.jsonl")] == ["e0", "e1"]
    again = evaluate("fbe", episodes_file, out, progress=False, max_steps=MAX_STEPS)
    assert [r["id"] for r in load_records(out / "episodes.jsonl")] == ["e0", "e1", "e2"]
    assert _stable(again) == _stable(_summary(fbe_run))
    # a bad line that is not the last one is an error, not silently skipped
    lines = (out / "episodes.jsonl").read_text().splitlines()
    (out / "episodes.jsonl").write_text("\n".join([lines[0], "{oops", *lines[1:]]) + "\n")
    with pytest.raises(ValueError, match="line 2"):
        load_records(out / "episodes.jsonl")


def test_a_crashing_agent_is_a_recorded_failure(episodes_file, tmp_path, monkeypatch):
    from dipp.agents.fbe import FrontierAgent

    act = FrontierAgent.act

    def flaky(self, obs):
        if self.episode.episode_id == "e1" and self.steps == 3:
            raise RuntimeError("boom")
        return act(self, obs)

    monkeypatch.setattr(FrontierAgent, "act", flaky)
    s = evaluate("fbe", episodes_file, tmp_path / "crash", limit=2, progress=False, max_steps=MAX_STEPS)
    e0, e1 = load_records(tmp_path / "crash" / "episodes.jsonl")
    assert e0["error"] is None and e0["success"]
    assert e1["error"].startswith("RuntimeError: boom") and "flaky" in e1["error"]
    assert not e1["success"] and e1["spl"] == 0.0 and e1["steps"] == 3
    assert e1["dts"] == e1["final_distance"] >= 0
    assert s["n"] == 2 and s["n_errors"] == 1 and s["sr"] == 0.5


def test_mismatched_checkpoint_is_refused_before_any_episode(episodes_file, tmp_path):
    import torch

    from dipp.config import ModelConfig
    from dipp.model import TopoDiff

    torch.manual_seed(0)
    TopoDiff(dataclasses.replace(ModelConfig.cpu(), map_extent_m=12.0)).save_pretrained(tmp_path / "ck12")
    with pytest.raises(ValueError, match=r"map_extent_m=12.0 m.*spans 24 m"):
        evaluate("dipp-hier", episodes_file, tmp_path / "out", checkpoint=tmp_path / "ck12", progress=False)
    assert not (tmp_path / "out").exists()
    # a matching one runs, and its settings tell which model it was
    TopoDiff(ModelConfig.cpu()).save_pretrained(tmp_path / "ck")
    s = evaluate("dipp-hier", episodes_file, tmp_path / "ok", checkpoint=tmp_path / "ck", options={"steps": 1},
                 limit=1, progress=False, max_steps=MAX_STEPS)
    assert s["n"] == 1 and s["n_errors"] == 0 and s["settings"]["checkpoint"] == str((tmp_path / "ck").resolve())
    assert set(s["settings"]["model"]) == {"stage", "step", "epoch", "curriculum", "init"}
    assert s["settings"]["steps"] == 1 and s["settings"]["sampler"] == "dpm++" and s["settings"]["mode"] == "hier"
    # an episode file whose starts were chosen for another agent map
    other = tmp_path / "other.json.gz"
    save_episodes(other, [_episode(load_world(EXAMPLE_SCENE), (4.0, 2.0), 0.0, "toilet", "x")],
                  EXAMPLE_SCENE.parent, {"size_cells": 240, "resolution": 0.05})
    with pytest.raises(ValueError, match="240 cells"):
        evaluate("fbe", other, tmp_path / "out", progress=False)


def test_different_settings_or_episodes_into_the_same_folder_are_refused(fbe_run, tmp_path, flat):
    cfg = json.loads((fbe_run / "config.json").read_text())
    with pytest.raises(ValueError, match="other settings .--retarget-every 5 here, --retarget-every 10 there"):
        evaluate("fbe", cfg["episodes"], fbe_run, options={"retarget_every": 5}, progress=False, max_steps=MAX_STEPS)
    with pytest.raises(ValueError, match=f"other settings .--max-steps 500 here, --max-steps {MAX_STEPS} there"):
        evaluate("fbe", cfg["episodes"], fbe_run, progress=False)
    other = tmp_path / "other.json.gz"
    save_episodes(other, [_episode(flat, (4.0, 2.0), 0.0, "toilet", "x")], EXAMPLE_SCENE.parent)
    with pytest.raises(ValueError, match="another episode file"):
        evaluate("fbe", other, fbe_run, progress=False, max_steps=MAX_STEPS)
    with pytest.raises(AgentError, match="unknown agent"):
        evaluate("nope", other, tmp_path / "a", progress=False)
    with pytest.raises(AgentError, match="unknown option"):
        evaluate("fbe", other, tmp_path / "b", options={"alpha": 0.3}, progress=False)
    with pytest.raises(AgentError, match="takes no checkpoint"):
        evaluate("fbe", other, tmp_path / "c", checkpoint=tmp_path, progress=False)
    assert not any((tmp_path / d).exists() for d in "abc")


def test_a_folder_of_another_run_is_refused_before_any_work_in_the_options_words(fbe_run, episodes_file, tmp_path,
                                                                                 monkeypatch):
    def no_work(*args, **kwargs):
        raise AssertionError("the inputs were prepared before the folder was checked")

    monkeypatch.setattr("dipp.eval.runner._prepare", no_work)
    with pytest.raises(ValueError, match=f"{fbe_run}: holds a run of --agent fbe, not --agent dipp-fusion; use "):
        evaluate("dipp-fusion", episodes_file, fbe_run, options={"alpha": 0.5}, progress=False)
    out = tmp_path / "fusion"
    out.mkdir()
    cfg = json.loads((fbe_run / "config.json").read_text())
    cfg["agent"] = cfg["settings"]["agent"] = "dipp-fusion"
    cfg["settings"]["alpha"] = 0.3
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"other settings \(--alpha 0.5 here, --alpha 0.3 there\)"):
        evaluate("dipp-fusion", episodes_file, out, options={"alpha": 0.5}, progress=False, max_steps=MAX_STEPS)
    del cfg["settings"]["alpha"]
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"\(--alpha 0.5 here, not recorded there\)"):
        evaluate("dipp-fusion", episodes_file, out, options={"alpha": 0.5}, progress=False, max_steps=MAX_STEPS)


def test_workers_give_the_same_results(fbe_run, episodes_file, tmp_path):
    """Two spawn workers, node baseline with per-episode counts from another run's folder."""
    two = tmp_path / "two"
    opts = {"node_counts_from": str(fbe_run)}  # fbe's num_nodes is 0 everywhere: a valid (empty) count
    evaluate("random-nodes", episodes_file, two, options={"num_nodes": 4}, workers=2, limit=2, progress=False,
             max_steps=MAX_STEPS)
    evaluate("random-nodes", episodes_file, tmp_path / "one", options={"num_nodes": 4}, limit=2, progress=False,
             max_steps=MAX_STEPS)
    by_id = {r["id"]: _stable(r) for r in load_records(two / "episodes.jsonl")}
    one = [_stable(r) for r in load_records(tmp_path / "one" / "episodes.jsonl")]
    assert [by_id[r["id"]] for r in one] == one and len(one) == 2
    assert all(r["node_recall"] is not None and r["num_nodes"] == 4 for r in one)
    assert _stable(_summary(two)) == _stable(_summary(tmp_path / "one"))
    s = evaluate("frontier-nodes", episodes_file, tmp_path / "counts", options=opts, limit=1, progress=False,
                 max_steps=MAX_STEPS)
    assert s["settings"]["node_counts_from"] == str((fbe_run / "episodes.jsonl").resolve())
    assert load_records(tmp_path / "counts" / "episodes.jsonl")[0]["num_nodes"] == 0


def test_ctrl_c_on_workers_ends_in_one_line_saying_what_was_kept(tmp_path):
    """Ctrl-C reaches the whole process group, workers included: the run stops with one line, no traceback."""
    import os
    import signal
    import subprocess
    import sys
    import time

    from dipp.sim.valsets import shipped

    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dipp.cli", "eval", "--agent", "fbe", "--episodes",
           str(shipped("v1") / "episodes.json.gz"), "--out", str(out), "--workers", "2", "--limit", "4"]

    def as_a_terminal() -> None:  # a suite run as a background job inherits SIGINT ignored; a terminal's is not
        signal.signal(signal.SIGINT, signal.SIG_DFL)

    run = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True, start_new_session=True,
                           env={**os.environ, "OMP_NUM_THREADS": "1"}, preexec_fn=as_a_terminal)
    try:
        deadline = time.monotonic() + 120
        while not ((out / "episodes.jsonl").is_file() and (out / "episodes.jsonl").read_text().strip()):
            assert run.poll() is None and time.monotonic() < deadline, "no episode finished"
            time.sleep(0.1)
        os.killpg(run.pid, signal.SIGINT)  # as a terminal's Ctrl-C: to every process of the group
        _, err = run.communicate(timeout=60)
    finally:
        if run.poll() is None:
            os.killpg(run.pid, signal.SIGKILL)
    last = err.strip().splitlines()[-1].split("\r")[-1]  # after the progress bar's
    kept = len(load_records(out / "episodes.jsonl"))
    assert run.returncode == 130 and "Traceback" not in err and "KeyboardInterrupt" not in err
    assert last == (f"interrupted: {kept} of 216 episodes done and kept in {out / 'episodes.jsonl'}; run the same "
                    "command again to resume")
    assert 1 <= kept < 4 and _summary(out)["n"] == kept


def test_scene_nodes_are_the_ground_truth_skeleton_nodes(flat):
    nodes = scene_nodes(flat)
    assert nodes.ndim == 2 and nodes.shape[1] == 2 and len(nodes) > 3
    assert all(flat.is_navigable(*p) for p in nodes)
    nodes[0] = -99  # a copy: the cache is not changed
    assert scene_nodes(flat)[0, 0] != -99


def test_cli_eval(episodes_file, tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app

    out = tmp_path / "cli"
    args = ["eval", "--agent", "random-nodes", "--num-nodes", "3", "--episodes", str(episodes_file), "--out",
            str(out), "--limit", "1", "--max-steps", str(MAX_STEPS), "--seed", "1"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "random-nodes: SR 1.000" in result.output and "1 of 3 episodes done" in result.output
    s = _summary(out)
    assert s["settings"]["num_nodes"] == 3 and s["settings"]["seed"] == 1
    bad = CliRunner().invoke(app, [*args, "--node-counts-from", str(out)])
    assert bad.exit_code != 0 and "not both" in str(bad.exception)


def test_per_category_takes_a_balanced_subset(flat, tmp_path):
    eps = [_episode(flat, (4.0, 2.0), -math.pi / 2, "toilet", "t0"),
           _episode(flat, (4.2, 2.0), -math.pi / 2, "toilet", "t1"),
           _episode(flat, (2.0, 3.7), -math.pi / 2, "bed", "b0")]
    path = tmp_path / "eps.json.gz"
    save_episodes(path, eps, EXAMPLE_SCENE.parent, {"size_cells": 480, "resolution": 0.05})
    s = evaluate("fbe", path, tmp_path / "out", per_category=1, progress=False, max_steps=MAX_STEPS)
    assert [r["id"] for r in load_records(tmp_path / "out" / "episodes.jsonl")] == ["t0", "b0"]
    assert s["complete"] and s["n"] == 2 and set(s["per_category"]) == {"toilet", "bed"}
    # a larger subset into the same folder extends it: the finished episodes are kept
    s = evaluate("fbe", path, tmp_path / "out", per_category=2, progress=False, max_steps=MAX_STEPS)
    assert s["n"] == 3 and s["complete"]
    assert [r["id"] for r in load_records(tmp_path / "out" / "episodes.jsonl")] == ["t0", "b0", "t1"]


def test_val_v2_runs_with_its_detector_and_its_map_unless_told_not_to(tmp_path):
    from dipp.sim.valsets import shipped

    demo = shipped("v2") / "demo.json.gz"
    on = evaluate("fbe", demo, tmp_path / "on", limit=1, progress=False, max_steps=4)
    assert on["settings"]["perception"] == "detector" and on["settings"]["odometry_noise"] is False
    assert on["settings"]["map_size_cells"] == 1200 and on["n_errors"] == 0
    off = evaluate("fbe", demo, tmp_path / "off", limit=1, progress=False, max_steps=4, benchmark_noise=False)
    assert off["settings"]["perception"] is None and off["n_errors"] == 0
    with pytest.raises(ValueError, match="different settings"):  # one folder never mixes the two
        evaluate("fbe", demo, tmp_path / "on", limit=1, progress=False, max_steps=4, benchmark_noise=False)
    # a run on the noise-free benchmark records none of it, as before
    v1 = evaluate("fbe", shipped("v1") / "demo.json.gz", tmp_path / "v1", limit=1, progress=False, max_steps=2)
    assert "perception" not in v1["settings"] and "map_size_cells" not in v1["settings"]


def test_video_k_records_the_k_worst_episodes_as_evaluated(fbe_run, episodes_file, tmp_path):
    from dipp.eval.videos import worst_episodes

    out = tmp_path / "fbe"
    shutil.copytree(fbe_run, out)
    recs = load_records(out / "episodes.jsonl")
    worst = worst_episodes(recs, 2)
    assert [r["spl"] for r in worst] == sorted(r["spl"] for r in recs)[:2]
    assert worst[0]["id"] == "e2"  # the couch episode runs out of steps: SPL 0
    notes: list[str] = []
    monkey = pytest.MonkeyPatch()
    monkey.setattr("builtins.print", lambda *a, **k: notes.append(" ".join(map(str, a))))
    try:
        evaluate("fbe", episodes_file, out, progress=True, max_steps=MAX_STEPS, videos=2)
    finally:
        monkey.undo()
    folder = out / "videos"
    clips = sorted(p.name for p in folder.iterdir() if p.suffix in (".mp4", ".gif"))
    assert clips == sorted(f"{r['id']}{Path(clips[0]).suffix}" for r in worst)
    assert all((folder / f"{r['id']}.png").stat().st_size > 0 for r in worst)
    assert not [p for p in folder.iterdir() if p.name.startswith(".part-")]
    assert not any("differs from its evaluation" in n for n in notes)  # the replay is the evaluated episode
    index = (folder / "index.md").read_text()
    assert all(f"| {r['id']} |" in index for r in worst)
    stamp = (folder / clips[0]).stat().st_mtime_ns
    evaluate("fbe", episodes_file, out, progress=False, max_steps=MAX_STEPS, videos=2)
    assert (folder / clips[0]).stat().st_mtime_ns == stamp  # a rerun keeps what is there


def test_the_folder_records_every_agent_setting_and_a_changed_one_is_refused(fbe_run, episodes_file, tmp_path):
    from dipp.config import EvalConfig, from_dict

    cfg = json.loads((fbe_run / "config.json").read_text())
    assert from_dict(EvalConfig, cfg["configs"]) == EvalConfig()  # whole: the episode file's map is the default one
    out = tmp_path / "changed"
    shutil.copytree(fbe_run, out)
    cfg["configs"]["agent"]["planner"]["replan_every_steps"] += 1  # as if the default had changed since
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match=r"configs\.agent\.planner\.replan_every_steps"):
        evaluate("fbe", episodes_file, out, progress=False, max_steps=MAX_STEPS)
    del cfg["configs"]  # a folder written before the configs were recorded
    (out / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(ValueError, match="agent configs were not recorded"):
        evaluate("fbe", episodes_file, out, progress=False, max_steps=MAX_STEPS)


def test_cli_oracle_mode_and_the_paper_planner_are_recorded(episodes_file, tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app

    out = tmp_path / "oracle"
    r = CliRunner().invoke(app, ["eval", "--agent", "oracle-potential", "--episodes", str(episodes_file), "--out",
                                 str(out), "--mode", "fusion", "--paper-planner", "--limit", "1", "--max-steps", "20"])
    assert r.exit_code == 0, r.output
    s = _summary(out)["settings"]
    assert (s["mode"], s["shortcut"], s["frontier_fallback"], s["verify_estimates"]) == ("fusion", False, False, False)
    rec = load_records(out / "episodes.jsonl")[0]
    assert rec["settings"]["mode"] == "fusion"
    r = CliRunner().invoke(app, ["eval", "--agent", "fbe", "--episodes", str(episodes_file), "--out",
                                 str(tmp_path / "f"), "--mode", "fusion", "--limit", "1"])
    assert r.exit_code != 0 and "--mode is for the oracles" in str(r.exception)
