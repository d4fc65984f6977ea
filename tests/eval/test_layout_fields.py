"""dipp model layout-fields: the candidates of a layout model's U_nav, the automatic blend, the export."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from dipp.eval.layout_fields import BLEND_WEIGHTS, candidates, choose_weight, score, summarize


def _out(s: int = 8) -> dict:
    """A decision's layout outputs on an s x s grid: goal head peaked at (1, 1), every-goal head at
    (6, 6), room class 1 (of 3) covering the right half."""
    nav = np.zeros((s, s))
    nav[1, 1] = 1
    nav_all = np.zeros((2, s, s))
    nav_all[0, 6, 6] = 1
    rooms = np.zeros((3, s, s))
    rooms[0, :, : s // 2] = 1
    rooms[1, :, s // 2 :] = 1
    return {"nav": nav, "nav_all": nav_all, "rooms": rooms}


def test_a_seen_goal_reads_the_goal_head_and_an_unseen_one_the_blend():
    rates = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    seen = candidates(_out(), 0, rates, seen=True)
    assert all(np.array_equal(seen[f"blend {w:g}"], seen["goal head"]) for w in BLEND_WEIGHTS)
    unseen = candidates(_out(), 0, rates, seen=False)
    # the rates field: goal 0 lives in class 1, the right half, scaled to 1 at its top
    assert unseen["rooms x rates"][:, 4:].min() == pytest.approx(1.0) and unseen["rooms x rates"][:, :4].max() == 0
    assert np.allclose(unseen["blend 1"], unseen["rooms x rates"])
    assert np.allclose(unseen["blend 0.5"], 0.5 * unseen["every-goal head"] + 0.5 * unseen["rooms x rates"])


def test_hits_ranking_and_the_one_sided_binomial_over_the_pairs():
    s = 8
    target = np.zeros((2, s, s), np.float32)
    target[0] = 1  # every cell traversable
    rr, cc = np.mgrid[0:s, 0:s]
    target[1] = np.clip(1 - np.hypot(rr - 6, cc - 6) / 10.0, 0, 1)  # the goal at (6, 6)
    m = np.zeros((19, s, s), np.float32)
    m[1, :, :2] = 1  # explored: the two left columns
    item = {"map": m, "goal": np.int64(0), "target": target}
    right = np.where(cc >= 5, 1.0, 0.0) - 0.01 * np.hypot(rr - 6, cc - 6)
    fields = {"right": right, "left": np.where(cc < 2, 1.0, 0.0)}
    rows = score(fields, item, cutoff=10.0)
    assert rows["right"]["hit"] and not rows["left"]["hit"] and not rows["right"]["on_map"]
    # among the unseen cells, "right" ranks the goal's cell first; "left" is flat there (ties count half)
    assert rows["right"]["auc"] == pytest.approx(1.0) and rows["left"]["auc"] == pytest.approx(0.5)
    summary = summarize([rows["right"]] * 10)
    assert summary["off_map_hits"] == 10 and summary["goal_hit_on_map"] is None
    assert summary["p_off_map"] < 1e-3


def test_auto_takes_the_most_hits_among_the_blends_that_rank_nearly_best():
    res = {f"blend {w:g}": {"goal_auc_off_map": auc, "off_map_hits": hits}
           for w, auc, hits in zip(BLEND_WEIGHTS, (0.70, 0.695, 0.60, 0.701), (20, 25, 40, 10))}
    assert choose_weight(res) == 0.5  # 0.75 has the most hits but ranks 0.1 below the best


def test_the_command_scores_a_layout_model_and_exports_the_blend_it_chose(tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app
    from dipp.config import RegressorConfig
    from dipp.data import build_dataset
    from dipp.model.checkpoint import write_checkpoint
    from dipp.model.inference import load_model
    from dipp.model.regressor import PotentialRegressor
    from tests.data.conftest import TINY, write_scenes

    build_dataset(write_scenes(tmp_path / "scenes"), tmp_path / "ds", 24, seed=3, cfg=TINY, progress=False)
    torch.manual_seed(0)
    net = PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4, layout_head=True))
    ema = {k: v + 0.01 if v.is_floating_point() else v for k, v in net.state_dict().items()}
    write_checkpoint(tmp_path / "lay" / "stage2-final", config={**net.config_dict(), "stage": 2, "step": 5},
                     model_state=net.state_dict(), ema_state=ema, train_state={"step": 5})
    base = ["model", "layout-fields", "--checkpoint", str(tmp_path / "lay"), "--data", str(tmp_path / "ds"),
            "--pairs", "6"]
    out, export = tmp_path / "f.json", tmp_path / "export"
    res = CliRunner().invoke(app, [*base, "--split", "train", "--out", str(out), "--export", str(export),
                                   "--weight", "auto"])
    assert res.exit_code == 0, res.output
    figures = json.loads(out.read_text())
    assert figures["split"] == "train" and set(figures["candidates"]) >= {"goal head", "rooms x rates", "blend 1"}
    assert "U_nav read as" in res.output and "--weight auto: blend" in res.output
    chosen = choose_weight(figures["candidates"])
    model = load_model(export)
    assert model.config.nav_source == "blend" and model.config.nav_rooms_weight == chosen
    assert np.allclose(np.asarray(model.config.goal_room_rates), np.asarray(figures["rates"]), atol=1e-6)
    # the run's EMA weights: the export differs only in how a decision reads them
    for key, value in model.state_dict().items():
        assert torch.equal(value, ema[key])

    # an export that exists is kept unless told; bad weights are refused before any work
    res = CliRunner().invoke(app, [*base, "--export", str(export), "--weight", "0.5"])
    assert res.exit_code != 0 and "exists; pass --overwrite" in str(res.exception)
    res = CliRunner().invoke(app, [*base, "--export", str(export), "--weight", "auto", "--overwrite"])
    assert res.exit_code != 0 and "--weight auto chooses on training pairs" in str(res.exception)
    for bad in ("1.5", "lots"):
        res = CliRunner().invoke(app, [*base, "--export", str(tmp_path / "e2"), "--weight", bad])
        assert res.exit_code != 0 and "--weight must be" in str(res.exception)
    res = CliRunner().invoke(app, [*base, "--weight", "0.5"])
    assert res.exit_code != 0 and "go together" in str(res.exception)
    assert not (tmp_path / "e2").exists()


def test_a_model_without_layout_heads_is_refused(tmp_path):
    from dipp.config import RegressorConfig
    from dipp.data import build_dataset
    from dipp.eval.layout_fields import layout_fields
    from dipp.model.regressor import PotentialRegressor
    from tests.data.conftest import TINY, write_scenes

    build_dataset(write_scenes(tmp_path / "scenes"), tmp_path / "ds", 12, seed=3, cfg=TINY, progress=False)
    PotentialRegressor(RegressorConfig(input_size=16, widths=(8, 16), norm_num_groups=4)).save_pretrained(
        tmp_path / "reg")
    with pytest.raises(ValueError, match="not a model with layout heads"):
        layout_fields(tmp_path / "reg", tmp_path / "ds", pairs=2)
