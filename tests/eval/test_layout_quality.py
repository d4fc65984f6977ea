"""The room-type figures: confusion, macro-F1, the map-free distance prior and the goal-in-room rates."""

import numpy as np
import pytest

from dipp.categories import CH_EXPLORED, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES
from dipp.eval.layout_quality import (
    LayoutStats,
    accuracy,
    confusion,
    count_pair,
    distance_bins,
    layout_lines,
    macro_f1,
    one_hot,
    rates_field,
    score_layout,
    summarize_layout,
)

S, MPC, CUTOFF = 12, 0.5, 5.0


def item(goal: int = 0) -> dict:
    """A 12 x 12 window: two rooms side by side (class 1 on the left, bedroom 4 on the right, rooms 1 and 2),
    the left half explored, the goal's zone in the right room's far corner."""
    rooms = np.zeros((S, S), np.int64)
    rooms[2:10, 1:6], rooms[2:10, 6:11] = 1, 4
    ids = np.where(rooms == 1, 1, np.where(rooms == 4, 2, 0))
    target = np.zeros((2, S, S), np.float32)
    target[0][rooms > 0] = 0.5
    target[1][rooms > 0] = 0.2
    target[1][7:10, 8:11] = 1.0  # near the success zone
    m = np.zeros((NUM_MAP_CHANNELS, S, S), np.float32)
    m[CH_EXPLORED][:, :6] = 1
    return {"map": m, "target": target, "rooms": rooms, "room_ids": ids, "goal": goal}


def test_confusion_macro_f1_and_accuracy():
    true = np.array([1, 1, 2, 2, 3])
    pred = np.array([1, 2, 2, 2, 0])
    c = confusion(true, pred, 4)
    assert c[1, 1] == 1 and c[1, 2] == 1 and c[2, 2] == 2 and c[3, 0] == 1 and c.sum() == 5
    # F1: class 1 = 2/3, class 2 = 4/5, class 3 = 0 (a miss called "outside"); outside is not averaged
    assert macro_f1(c, (1, 2, 3)) == pytest.approx((2 / 3 + 4 / 5 + 0) / 3)
    assert accuracy(c) == pytest.approx(3 / 5)
    assert macro_f1(np.zeros((4, 4), int), (1, 2, 3)) is None and accuracy(np.zeros((4, 4))) is None


def test_distance_bins_and_the_counts_of_a_pair():
    it = item()
    bins = distance_bins(it["map"][CH_EXPLORED] > 0, MPC)
    assert bins[:, :6].max() == 0 and bins[5, 6] == 1 and bins[5, 10] == 5  # 0.5 m bins of 0.5 m cells
    by_distance, near, cells = count_pair(it, MPC, CUTOFF)
    assert by_distance.sum() == (it["rooms"][:, 6:] > 0).sum() == 40  # the unseen traversable cells
    assert by_distance[:, 4].sum() == 40 and by_distance[:, 1].sum() == 0
    assert near[4] == 9 and near.sum() == 9 and cells[1] == cells[4] == 40


def test_perfect_rooms_score_one_and_rates_rank_the_goal_s_room_first():
    it = item()
    by_distance, near, cells = count_pair(it, MPC, CUTOFF)
    z = np.zeros((6, NUM_ROOM_CLASSES), np.int64)
    stats = LayoutStats(by_distance, z + near, z + cells, 1)
    assert stats.rates()[0, 4] == pytest.approx(9 / 40) and stats.rates()[0, 1] == 0
    probs = one_hot(it["rooms"])
    row = score_layout(it, probs, stats, MPC, CUTOFF, on_map=False, nav_all=np.tile(it["target"][1], (6, 1, 1)))
    lay = summarize_layout([row])
    assert lay["model"]["all"]["accuracy"] == 1.0 and lay["model"]["all"]["macro_f1"] == 1.0
    assert lay["model"]["room_unexplored"]["cells"] == 40 and lay["model"]["room_partly_explored"]["cells"] == 0
    # every unseen cell is the bedroom: the rates field cannot rank within it (0.5), the every-goal field can
    assert lay["rates_field_ranking"]["rooms_known"]["goal_auc_off_map"] == pytest.approx(0.5)
    assert lay["nav_all_off_map"]["goal_auc_off_map"] == 1.0 and lay["nav_all_off_map"]["goal_hit_off_map"] == 1.0
    # the map-free prior learnt from this very pair calls every unseen cell a bedroom too
    assert lay["distance_prior"]["all"]["accuracy"] == 1.0
    # a model that calls the unseen room the explored room's class is wrong on all of it
    wrong = score_layout(it, one_hot(np.where(it["rooms"] > 0, 1, 0)), stats, MPC, CUTOFF, on_map=True)
    assert summarize_layout([wrong])["model"]["all"]["accuracy"] == 0.0
    assert any("macro-F1" in line for line in layout_lines(lay))


def test_a_room_partly_explored_is_told_apart_and_the_rates_field_is_the_expected_rate():
    it = item()
    it["map"][CH_EXPLORED][:, 6:8] = 1  # the bedroom is partly seen now
    stats = LayoutStats(*count_pair(it, MPC, CUTOFF)[:1], np.ones((6, NUM_ROOM_CLASSES)),
                        np.ones((6, NUM_ROOM_CLASSES)), 1)
    row = score_layout(it, one_hot(it["rooms"]), stats, MPC, CUTOFF, on_map=True)
    lay = summarize_layout([row])
    assert lay["model"]["room_partly_explored"]["cells"] == 24 and lay["model"]["room_unexplored"]["cells"] == 0
    p = np.full((NUM_ROOM_CLASSES, 2, 2), 1 / NUM_ROOM_CLASSES)
    rates = np.arange(NUM_ROOM_CLASSES, dtype=float)
    np.testing.assert_allclose(rates_field(p, rates), np.full((2, 2), rates.mean()))
