"""The Habitat round trip on the whole of val-v2 (slow): exported and imported back it gives the same
episodes, FBE gives the same results on the first 12, and habitat-lab's own reader parses the export."""

from __future__ import annotations

import json
import math
import os
import subprocess
from pathlib import Path

import pytest

from dipp.eval.runner import evaluate
from dipp.sim.episodes import read_episode_file
from dipp.sim.habitat import export_habitat
from dipp.sim.habitat_import import import_habitat
from dipp.sim.mesh_import import load_ply
from dipp.sim.valsets import shipped
from dipp.sim.world import load_world

pytestmark = pytest.mark.slow
VAL_V2 = shipped("v2") / "episodes.json.gz"
CHECKER = Path(__file__).with_name("habitat_lab_check.py")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    root = tmp_path_factory.mktemp("val-v2-habitat")
    counts = export_habitat(VAL_V2, root / "habitat", progress=False)
    imported = import_habitat(counts["file"], root / "habitat", root / "back", progress=False)
    return root, counts, imported


def test_val_v2_comes_back_the_same(exported):
    root, counts, imported = exported
    ours, window = read_episode_file(VAL_V2)
    back, back_window = read_episode_file(root / "back" / "episodes.json.gz")
    assert counts["episodes"] == imported["episodes"] == len(ours) == 360 and not imported["skipped"]
    assert back_window == window and imported["demoted"] == 0
    moved, rel = 0.0, 0.0
    plys: dict[str, object] = {}
    for a, b in zip(ours, back):
        assert (a.episode_id, a.object_category) == (b.episode_id, b.object_category)
        moved = max(moved, math.dist(a.start_position, b.start_position))
        rel = max(rel, abs(b.geodesic_distance / a.geodesic_distance - 1))
        assert abs(math.remainder(a.start_yaw - b.start_yaw, 2 * math.pi)) < 1e-6
        if b.scene_id not in plys:
            plys[b.scene_id] = (load_world(a.scene_path), load_ply(b.scene_path))
        world, ply = plys[b.scene_id]
        cats = ply.instance_categories
        goals = {int(ply.instance_names[i]) - 1 for i, c in enumerate(cats) if c == a.object_category}
        assert goals == set(world.instance_ids(a.object_category)), a.episode_id
    print(f"val-v2 round trip: starts moved at most {moved * 100:.3g} cm, geodesic distances differ by at most "
          f"{rel * 100:.3g} %")
    assert moved < 0.01 and rel <= 0.02


def test_fbe_runs_the_same_on_the_imported_episodes(exported, tmp_path):
    root, _, _ = exported
    fields = ("id", "success", "spl", "dts", "steps", "path_length")
    runs = []
    for name, episodes in (("ours", VAL_V2), ("imported", root / "back" / "episodes.json.gz")):
        s = evaluate("fbe", episodes, tmp_path / name, limit=12, workers=2, progress=False)
        assert s["n"] == 12 and s["n_errors"] == 0 and s["settings"]["perception"] == "detector"
        lines = (tmp_path / name / "episodes.jsonl").read_text().splitlines()
        runs.append((s, [{k: json.loads(line)[k] for k in fields} for line in lines]))
    (ours, ours_eps), (imp, imp_eps) = runs
    print(f"FBE on 12 val-v2 episodes: SR {ours['sr']:.3f} / {imp['sr']:.3f}, SPL {ours['spl']:.4f} / {imp['spl']:.4f}"
          " (original / imported)")
    assert sorted(imp_eps, key=lambda r: r["id"]) == sorted(ours_eps, key=lambda r: r["id"])


def test_habitat_lab_reads_the_export(exported):
    python = os.environ.get("DIPP_HABITAT_PYTHON")
    if not python:
        pytest.skip("DIPP_HABITAT_PYTHON (a venv with .ci/habitat-lab.txt, as .ci/run makes) is not set")
    root, _, _ = exported
    run = subprocess.run([python, str(CHECKER), str(root / "habitat"), str(VAL_V2)], capture_output=True, text=True,
                         timeout=900)
    print(run.stdout)
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    assert "read 360 episodes of 48 scenes" in run.stdout and "0 mismatch(es)" in run.stdout
