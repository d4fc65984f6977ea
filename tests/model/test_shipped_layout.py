"""The shipped models that imagine the layout: each loads with its weights checked, and off the map its
decision's U_nav is the blend its config names, of its own room probabilities and every-goal field."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from dipp.categories import CH_EXPLORED, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES
from dipp.model.inference import check_weights, decision_setting, has_layout, load_model, predict_layout

CHECKPOINTS = Path(__file__).resolve().parents[2] / "src" / "dipp" / "assets" / "checkpoints"


@pytest.mark.parametrize("name", ["topodiff-layout-cpu", "topodiff-layout-s12-cpu", "regress-layout-cpu"])
def test_a_shipped_layout_model_decides_off_the_map_by_its_blend(name):
    path = CHECKPOINTS / name
    raw = check_weights(path)
    model = load_model(path)
    cfg = model.config
    assert has_layout(model) and cfg.nav_source == "blend" and 0.0 <= cfg.nav_rooms_weight <= 1.0
    rates = np.asarray(cfg.goal_room_rates)
    assert rates.shape == (cfg.num_goals, NUM_ROOM_CLASSES) and ((rates >= 0) & (rates <= 1)).all()
    # the card gives the export command of the weights it ships
    assert f"stage2-step{raw['step']:08d}" in (path / "MODEL_CARD.md").read_text()

    s, goal = cfg.input_size, 2
    m = torch.zeros(NUM_MAP_CHANNELS, s, s)
    m[CH_EXPLORED, s // 2 - 4:s // 2 + 4, s // 2 - 4:s // 2 + 4] = 1  # a small explored room, no goal on it
    out = predict_layout(model, m, goal, **decision_setting(model))
    np.testing.assert_allclose(out["rooms"].sum(axis=0), 1.0, atol=1e-4)
    rooms = np.einsum("k,khw->hw", rates[goal], out["rooms"])
    w = cfg.nav_rooms_weight
    expect = (1 - w) * out["nav_all"][goal] + w * rooms / max(rooms.max(), 1e-6)
    np.testing.assert_allclose(out["nav"], expect, atol=1e-4)
    assert out["nav"].max() > out["nav"].min()  # a field with a preference, not a constant
