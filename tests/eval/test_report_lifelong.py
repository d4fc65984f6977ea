"""The report's lifelong section on hand-made lifelong folders, and the sequence picture."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dipp.eval.lifelong import summarize_lifelong
from dipp.eval.report import build_report
from dipp.eval.report_lifelong import (
    index_curves,
    is_lifelong_folder,
    load_lifelong_run,
    memory_differences,
)
from dipp.sim.lifelong import LifelongGoal, LifelongSequence, save_sequences
from dipp.sim.scene import load_scene
from dipp.viz.lifelong_plot import plot_sequence
from tests.conftest import EXAMPLE_SCENE


def _sub(k: int, spl: float, path=None, nodes=None) -> dict:
    return {"index": k, "category": ("tv", "couch", "bed")[k % 3], "success": spl > 0, "spl": spl,
            "dts": 0.0 if spl > 0 else 1.5, "path_length": 2.0, "steps": 20,
            "path": path or [[4.0, 3.7], [3.0 - k * 0.5, 3.7]], "nodes": nodes, "node_ids": None, "edges": None}


def _record(eid: str, spls: list[float], nodes=None) -> dict:
    subs = [_sub(k, v, nodes=nodes) for k, v in enumerate(spls)]
    done = sum(v > 0 for v in spls)
    return {"id": eid, "scene": "flat-2bed", "subtasks": subs, "success": done == len(spls),
            "completed_fraction": done / len(spls), "subtasks_completed": done, "path_length": 2.0 * len(spls),
            "shortest_path_length": 1.0 * len(spls), "spl": sum(spls) / len(spls), "dts": 0.0, "error": None}


def _folder(root: Path, name: str, agent: str, memory: str, records: list[dict], episodes: Path | None = None) -> Path:
    d = root / name
    d.mkdir()
    settings = {"agent": agent, "lifelong": memory}
    for r in records:
        r.update(agent=agent, memory=memory, settings=settings)
    (d / "episodes.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    summary = summarize_lifelong(records, total=len(records), agent=agent, settings=settings)
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "config.json").write_text(json.dumps({"agent": agent, "lifelong": memory,
                                               "episodes": None if episodes is None else str(episodes)}))
    return d


@pytest.fixture
def folders(tmp_path) -> dict[str, Path]:
    seqs = [LifelongSequence(f"s{i}", EXAMPLE_SCENE.name, (4.0, 3.7), 0.0,
                             (LifelongGoal("tv", 3.4, (4.0, 3.7)), LifelongGoal("couch", 1.4, (1.0, 6.0)),
                              LifelongGoal("bed", 5.0, (1.5, 7.0)))) for i in range(4)]
    ll = tmp_path / "ll.json.gz"
    save_sequences(ll, seqs, EXAMPLE_SCENE.parent)
    nodes = [[2.0, 3.7], [4.0, 6.0]]
    a = [_record("s0", [0.5, 0.9, 0.8], nodes), _record("s1", [0.0, 0.7, 0.6], nodes),
         _record("s2", [0.4, 0.8, 0.0], nodes), _record("s3", [0.3, 0.9, 0.9], nodes)]
    c = [_record("s0", [0.5, 0.4, 0.3]), _record("s1", [0.0, 0.3, 0.2]), _record("s2", [0.4, 0.5, 0.0]),
         _record("s3", [0.3, 0.4, 0.5])]
    return {"a": _folder(tmp_path, "hier-a", "dipp-hier", "all", a, ll),
            "c": _folder(tmp_path, "hier-c", "dipp-hier", "none", c, ll)}


def test_lifelong_folders_are_told_apart_and_read(folders, tmp_path):
    assert is_lifelong_folder(folders["a"]) and not is_lifelong_folder(tmp_path)
    run = load_lifelong_run(folders["a"])
    assert (run.agent, run.memory, len(run.records)) == ("dipp-hier", "all", 4)
    assert run.label == "DIPP (hierarchical), (a) all kept"


def test_memory_is_compared_on_the_later_subtasks_of_the_same_sequences(folders):
    runs = [load_lifelong_run(folders["a"]), load_lifelong_run(folders["c"])]
    (d,) = memory_differences(runs)
    later_a = [(0.9 + 0.8) / 2, (0.7 + 0.6) / 2, 0.4, 0.9]
    later_c = [0.35, 0.25, 0.25, 0.45]
    assert (d.agent, d.a, d.b, d.n) == ("dipp-hier", "all", "none", 4)
    assert d.diff == pytest.approx(sum(later_a) / 4 - sum(later_c) / 4)
    assert d.lo <= d.diff <= d.hi and d.lo > 0  # every sequence gains: the interval lies above zero
    curves = index_curves(runs)
    k, m, lo, hi, n = curves["DIPP (hierarchical), (a) all kept"][1]
    assert (k, n) == (2, 4) and m == pytest.approx(0.825) and lo <= m <= hi


def test_report_has_the_lifelong_table_the_plot_and_the_picture(folders, tmp_path):
    figs = tmp_path / "figs"
    text = build_report([folders["a"], folders["c"]], figure_dir=figs, report_dir=tmp_path, today="2026-01-01")
    assert "## Lifelong: several goals per house without reset" in text and "Table I" not in text
    assert "| DIPP (hierarchical), (a) all kept | 4 | 12 |" in text
    assert "(a) all kept − (c) reset per goal | 4 | +" in text and "helps" in text
    assert "GOAT-Bench" in text and "17.6 to 9.4" in text
    assert (figs / "lifelong_spl_by_index.png").stat().st_size > 1000
    assert (figs / "lifelong_sequence.png").stat().st_size > 1000 and "figs/lifelong_sequence.png" in text


def test_the_sequence_picture_has_a_panel_per_subtask(tmp_path):
    record = _record("s0", [0.5, 0.0, 0.7], nodes=[[2.0, 3.7], [4.0, 6.0]])
    record["subtasks"][2]["edges"] = [[0, 1]]
    out = plot_sequence(load_scene(EXAMPLE_SCENE), record, tmp_path / "seq.png")
    import matplotlib.image

    h, w, _ = matplotlib.image.imread(out).shape
    assert w > 2.5 * h  # three panels side by side
    with pytest.raises(ValueError, match="no subtasks"):
        plot_sequence(load_scene(EXAMPLE_SCENE), {"id": "x", "subtasks": []}, tmp_path / "none.png")


def test_ordinary_and_lifelong_folders_share_one_report(folders, tmp_path):
    ordinary = Path(__file__).resolve().parents[2] / "docs" / "results" / "eval-v2" / "fbe"
    text = build_report([ordinary, folders["a"]], today="2026-01-01")
    assert "Runs read: 1." in text and "## Lifelong: several goals per house without reset" in text
    assert text.index("Table I") < text.index("## Lifelong")
    assert "(No figures: give a figure folder" in text
