"""dipp model quality: the scoring on hand-made pairs, the references, and the command on a tiny build."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, NUM_MAP_CHANNELS, category_channel
from dipp.eval.model_quality import (
    NODE_THRESHOLDS,
    evaluate_model,
    hand_rule_pick,
    near_zone,
    node_counts,
    node_sweep,
    peaks,
    pearson,
    ranking_auc,
    score_pair,
    summarize,
)

S = 20  # a 20 x 20 pair grid at 0.25 m


def _pair(goal_on_map: bool) -> dict:
    """An open explored room, walls on the border; the goal (chair, 0) at cells (4..5, 14..15); U_nav
    rises toward it, U_topo peaks at the centre node (10, 10)."""
    m = np.zeros((NUM_MAP_CHANNELS, S, S), np.float32)
    m[CH_EXPLORED] = 1
    m[CH_OBSTACLE, 0, :] = m[CH_OBSTACLE, -1, :] = m[CH_OBSTACLE, :, 0] = m[CH_OBSTACLE, :, -1] = 1
    if goal_on_map:
        m[category_channel(0), 4:6, 14:16] = 1
    rr, cc = np.mgrid[0:S, 0:S]
    d_goal = np.hypot(rr - 4.5, cc - 14.5) * 0.25
    nav = np.clip(1 - np.maximum(d_goal - 1.0, 0) / 10.0, 0, 1)
    topo = np.clip(1 - np.hypot(rr - 10, cc - 10) * 0.25 / 3.0, 0, 1)
    return {"map": m, "goal": np.int64(0), "target": np.stack([topo, nav]).astype(np.float32),
            "nodes": np.array([[10.0, 10.0]], np.float32)}


def test_hand_rule_picks_the_clearest_seen_free_cell_near_the_goal():
    pair = _pair(True)
    pick = hand_rule_pick(pair["map"], 0, 0.25)
    assert pick is not None
    r, c = pick
    marks = np.argwhere(pair["map"][category_channel(0)] > 0)
    assert np.hypot(*(marks - [r, c]).T).min() * 0.25 <= 1.0  # within 1 m of the goal's marks
    assert pair["map"][CH_OBSTACLE, r, c] == 0 and pair["map"][category_channel(0), r, c] == 0
    assert r > 4  # it moved away from the wall at row 0, toward open space
    assert hand_rule_pick(_pair(False)["map"], 0, 0.25) is None


def test_score_pair_counts_hits_nodes_and_the_references():
    pair = _pair(True)
    topo, nav = pair["target"]
    row = score_pair(topo, nav, pair, 0.25, 10.0)  # the targets themselves: a perfect model
    assert row["on_map"] and row["hit"] and row["hand_rule_hit"] == 1.0
    assert row["corr_topo"] == pytest.approx(1.0) and row["recalled"] == 1 and row["precise"] == 1
    near = near_zone(pair["target"][1], 10.0)
    assert row["chance"] == pytest.approx(near[(topo > 0) | (nav > 0)].mean())
    off = _pair(False)
    wrong = score_pair(topo, np.roll(nav, 10, axis=1), off, 0.25, 10.0)
    assert not wrong["on_map"] and not wrong["hit"] and wrong["hand_rule_hit"] == wrong["chance"]
    assert pearson(np.ones((3, 3)), np.eye(3)) != pearson(np.ones((3, 3)), np.eye(3))  # NaN: a constant field
    assert wrong["unseen_hit"] == wrong["chance"]  # all explored: nothing unseen to pick from


def test_the_unseen_chance_picks_among_traversable_cells_not_yet_explored():
    pair = _pair(False)
    pair["map"][CH_EXPLORED, :, 10:] = 0  # the goal's half of the room not yet seen
    topo, nav = pair["target"]
    row = score_pair(topo, nav, pair, 0.25, 10.0)
    near, trav = near_zone(nav, 10.0), (topo > 0) | (nav > 0)
    assert row["unseen_hit"] == pytest.approx(near[trav & (pair["map"][CH_EXPLORED] == 0)].mean())
    assert row["unseen_hit"] > row["chance"]  # the goal lies in the unseen half


def test_ranking_auc_reads_how_a_field_orders_the_cells():
    rng = np.random.default_rng(0)
    score = rng.random((10, 10))
    among = np.ones((10, 10), bool)
    among[0] = False  # cells outside the set do not count
    top = score >= np.quantile(score[among], 0.8)
    assert ranking_auc(score, top & among, among) == pytest.approx(1.0)
    assert ranking_auc(-score, top & among, among) == pytest.approx(0.0)
    assert ranking_auc(np.zeros((10, 10)), top & among, among) == pytest.approx(0.5)  # ties count half
    big = np.ones((60, 60), bool)
    assert 0.45 < ranking_auc(rng.random((60, 60)), rng.random((60, 60)) < 0.2, big) < 0.55  # a blind field
    assert np.isnan(ranking_auc(score, np.zeros((10, 10), bool), among))


def test_node_counts_cut_once_found_peaks_as_a_search_at_each_height_would():
    from scipy import ndimage
    rng = np.random.default_rng(1)
    field = ndimage.gaussian_filter(rng.random((40, 40)), 2)
    field = (field - field.min()) / (field.max() - field.min())
    gt = rng.random((12, 2)) * 40 * 0.25
    counts = node_counts(field, gt, 0.25)
    for t, c in zip(NODE_THRESHOLDS, counts):
        assert c[2] == len(peaks(field, t))
    assert [c[2] for c in counts] == sorted((c[2] for c in counts), reverse=True)  # fewer peaks as they rise
    assert [c[0] for c in counts] == sorted((c[0] for c in counts), reverse=True)  # and recall falls


def test_node_sweep_takes_the_best_recall_whose_precision_is_high_enough():
    # one pair with 10 ground-truth nodes; per height (recalled, precise, peaks)
    counts = [(9, 5, 20), (8, 7, 10), (6, 6, 7), (4, 4, 4)] + [(0, 0, 0)] * (len(NODE_THRESHOLDS) - 4)
    sweep = node_sweep([{"gt_nodes": 10, "counts": counts}], "counts")
    at = sweep["node_recall_at_precision"]
    assert at["threshold"] == NODE_THRESHOLDS[1] and at["node_recall"] == 0.8 and at["node_precision"] == 0.7
    assert sweep["node_pr"][0]["node_precision"] == 0.25 and sweep["node_pr"][-1]["node_precision"] is None
    strict = node_sweep([{"gt_nodes": 10, "counts": counts}], "counts", min_precision=1.01)
    assert strict["node_recall_at_precision"]["node_recall"] is None


def test_off_the_map_the_field_ranks_the_unseen_cells_and_the_explorer_reference_too():
    pair = _pair(False)
    pair["map"][CH_EXPLORED, :, 6:] = 0  # seen: columns 0..5; the goal's cells (columns 9..19) are farther
    topo, nav = pair["target"]
    row = score_pair(topo, nav, pair, 0.25, 10.0)
    assert row["goal_auc"] == pytest.approx(1.0)  # the true field ranks the goal's cells first
    assert 0 <= row["near_seen_auc"] < 0.5  # nearest the seen area first puts columns 6..8 ahead
    assert score_pair(topo, 1 - nav, pair, 0.25, 10.0)["goal_auc"] == pytest.approx(0.0)  # the reverse order
    assert np.isnan(score_pair(topo, nav, _pair(True), 0.25, 10.0)["goal_auc"])  # on the map: not asked


def test_node_recall_is_split_by_whether_the_node_is_on_an_explored_cell():
    pair = _pair(True)
    pair["nodes"] = np.array([[10.0, 3.0], [10.0, 16.0]], np.float32)  # one seen, one beyond column 9
    pair["map"][CH_EXPLORED, :, 10:] = 0
    rr, cc = np.mgrid[0:S, 0:S]
    topo = np.clip(1 - np.hypot(rr - 10, cc - 3) * 0.25 / 2.0, 0, 1)  # a peak on the seen node only
    row = score_pair(topo, pair["target"][1], pair, 0.25, 10.0)
    assert row["gt_nodes"] == 2 and row["gt_nodes_seen"] == 1 and row["recalled_seen"] == 1 and row["recalled"] == 1
    res = summarize([row], [0.0])
    assert res["node_recall_seen"] == 1.0 and res["node_recall_unseen"] == 0.0
    assert res["gt_nodes_seen_fraction"] == 0.5


def test_summary_splits_by_goal_on_map_and_names_the_figures():
    class Pairs:
        def __init__(self):
            self.items = [_pair(True), _pair(True), _pair(False)]

        def __len__(self):
            return len(self.items)

        def __getitem__(self, i):
            return self.items[i]

    def perfect(m, g, k):
        return Pairs().items[0]["target"]

    res = evaluate_model(perfect, Pairs(), 10, 0.25, 10.0)
    for key in ("goal_hit", "goal_hit_chance", "goal_hit_on_map", "goal_hit_off_map", "goal_hit_off_map_chance",
                "corr_topo", "corr_nav", "node_recall", "node_precision", "peaks_per_map", "seconds_per_decision",
                "pairs"):
        assert key in res, key
    assert res["pairs"] == 3 and res["on_map_fraction"] == pytest.approx(2 / 3)
    assert res["on_map"]["pairs"] == 2 and res["off_map"]["pairs"] == 1
    assert res["goal_hit"] == 1.0 and res["node_recall"] == 1.0
    chance = res["references"]["chance"]
    assert chance["goal_hit"] == pytest.approx(res["goal_hit_chance"]) and chance["corr_topo"] is None
    assert res["references"]["unseen_chance"]["pairs"] == 3
    hand = res["references"]["hand_rule"]
    assert hand["goal_hit_on_map"] == 1.0 and hand["goal_hit_off_map"] == pytest.approx(res["goal_hit_off_map_chance"])
    assert [c["threshold"] for c in res["node_pr"]] == list(NODE_THRESHOLDS)
    assert res["node_recall_at_precision"]["node_recall"] == 1.0
    assert res["references"]["target_field"]["node_recall_at_precision"]["node_recall"] == 1.0
    assert res["references"]["chance"]["goal_auc_off_map"] == 0.5  # one pair off the map
    assert "near_seen" in res["references"]
    assert summarize([], [])["pairs"] == 0


def test_the_command_scores_a_checkpoint_of_either_kind(tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app
    from dipp.config import RegressorConfig
    from dipp.data import build_dataset
    from dipp.model.regressor import PotentialRegressor
    from tests.data.conftest import TINY, write_scenes

    build_dataset(write_scenes(tmp_path / "scenes"), tmp_path / "ds", 24, seed=3, cfg=TINY, progress=False)
    torch.manual_seed(0)
    PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4)).save_pretrained(
        tmp_path / "reg")
    out = tmp_path / "q.json"
    res = CliRunner().invoke(app, ["model", "quality", "--checkpoint", str(tmp_path / "reg"), "--data",
                                   str(tmp_path / "ds"), "--pairs", "5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "hand rule" in res.output and "chance" in res.output
    q = json.loads(out.read_text())
    assert q["pairs"] >= 1 and q["setting"]["kind"] == "regression" and q["setting"]["sampler"] is None
    assert q["setting"]["split"] == "val" and f"{q['pairs']} val pairs" in res.output
    assert 0 <= q["goal_hit_chance"] <= 1 and q["references"]["hand_rule"]["pairs"] == q["pairs"]
    # pairs with room rasters: the map-free room-type reference is scored; a plain twin has no layout
    assert "distance_prior" in q["layout"] and "model" not in q["layout"] and "by distance (no map)" in res.output
    PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4, layout_head=True)
                       ).save_pretrained(tmp_path / "lay")
    res = CliRunner().invoke(app, ["model", "quality", "--checkpoint", str(tmp_path / "lay"), "--data",
                                   str(tmp_path / "ds"), "--pairs", "5", "--out", str(out)])
    assert res.exit_code == 0, res.output
    lay = json.loads(out.read_text())["layout"]
    assert lay["model"]["all"]["cells"] == lay["distance_prior"]["all"]["cells"] == lay["cells"] > 0
    # the sampler's settings do not apply to it: refused, not ignored and recorded as used
    res = CliRunner().invoke(app, ["model", "quality", "--checkpoint", str(tmp_path / "reg"), "--data",
                                   str(tmp_path / "ds"), "--sampler", "ddim", "--steps", "5"])
    assert res.exit_code != 0 and str(res.exception) == (f"{tmp_path / 'reg'}: --sampler ddim, --steps 5: not for a "
                                                         "regression model (one forward pass, no sampler); leave "
                                                         "them out")


def test_a_dataset_without_val_pairs_is_refused_with_the_command_that_builds_them_and_its_train_pairs_score(
        tmp_path, monkeypatch, capsys):
    import sys

    from dipp.cli import main
    from dipp.config import RegressorConfig
    from dipp.data import build_dataset
    from dipp.model.regressor import PotentialRegressor
    from tests.data.conftest import TINY, write_scenes

    build_dataset(write_scenes(tmp_path / "scenes"), tmp_path / "ds", 24, seed=3, cfg=TINY, progress=False,
                  split="train")
    PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4)).save_pretrained(
        tmp_path / "reg")
    monkeypatch.setattr(sys, "argv", ["dipp", "model", "quality", "--checkpoint", str(tmp_path / "reg"), "--data",
                                      str(tmp_path / "ds"), "--out", str(tmp_path / "q.json")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "no val pairs to score (its build has not finished)" in err and "--split val" in err
    assert not (tmp_path / "q.json").exists()

    # the pairs it was built with score with --split train; a split that does not exist is refused
    monkeypatch.setattr(sys, "argv", sys.argv[:-2] + ["--split", "train", "--pairs", "4", "--out",
                                                      str(tmp_path / "q.json")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 0
    out = capsys.readouterr().out
    q = json.loads((tmp_path / "q.json").read_text())
    assert q["setting"]["split"] == "train" and q["pairs"] == 4 and "4 train pairs" in out
    monkeypatch.setattr(sys, "argv", sys.argv[:-4] + ["--split", "test"])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2 and "split must be 'val' or 'train'" in capsys.readouterr().err


def test_the_scene_folder_adds_the_room_references_off_the_map(tmp_path, monkeypatch, capsys):
    import sys

    from dipp.cli import main
    from dipp.config import RegressorConfig
    from dipp.data import build_dataset
    from dipp.model.regressor import PotentialRegressor
    from tests.data.conftest import TINY, write_scenes

    scenes = write_scenes(tmp_path / "scenes")
    build_dataset(scenes, tmp_path / "ds", 24, seed=3, cfg=TINY, progress=False)
    PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4)).save_pretrained(
        tmp_path / "reg")
    args = ["dipp", "model", "quality", "--checkpoint", str(tmp_path / "reg"), "--data", str(tmp_path / "ds"),
            "--split", "train", "--pairs", "18", "--out", str(tmp_path / "q.json")]
    monkeypatch.setattr(sys, "argv", args + ["--scenes", str(scenes)])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 0
    out = capsys.readouterr().out
    q = json.loads((tmp_path / "q.json").read_text())
    off = round((1 - q["on_map_fraction"]) * q["pairs"])
    assert off >= 1  # the tiny build's training pairs have the goal off the map in most of them
    room, goal_room = q["references"]["room_type"], q["references"]["goal_room"]
    assert room["pairs"] == goal_room["pairs"] == off
    assert 0 <= room["goal_hit_off_map"] <= 1 and 0 <= goal_room["goal_hit_off_map"] <= 1
    assert 0 <= room["goal_auc_off_map"] <= 1 and q["setting"]["scenes"] == str(scenes)
    assert "room types known" in out and "goal's room known" in out and "privileged" in out

    # without the folder the references are not there; a folder without the build's scenes is refused
    monkeypatch.setattr(sys, "argv", args)
    with pytest.raises(SystemExit):
        main()
    assert "room types known" not in capsys.readouterr().out
    assert "room_type" not in json.loads((tmp_path / "q.json").read_text())["references"]
    (tmp_path / "empty").mkdir()
    monkeypatch.setattr(sys, "argv", args + ["--scenes", str(tmp_path / "empty")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2 and "training scenes of" in capsys.readouterr().err
