"""Is the unseen layout inferable from a partial map? The room-type figures of ``dipp model quality``.

A pair holds the room class of every cell of its window (``dipp.data.pairs``: ROOM_CLASSES, seen or
not). Over the traversable cells not yet explored, a predictor's room class is scored against the
true one: accuracy and macro-F1 over the seven room types (a cell called "outside" counts as a miss),
overall and split by whether the cell's room is already partly explored (then recognising the room
the agent is in is enough) or not at all (then only the layout can tell).

References on the same cells:

- ``distance_prior``: the best map-free predictor, the room class most common at the cell's distance
  from the explored area (0.5 m bins), counted over the TRAINING pairs (``LayoutStats``);
- for the off-map goal ranking (``field_scores.ranking_auc``, as ``goal_auc_off_map``), the goal-in-room
  rates (``LayoutStats.rates``: how often a traversable cell of each class lies near the goal's
  success zone, in the training houses that hold the goal) painted by each predictor's room
  probabilities: the model's, the distance prior's, and the true room classes' (``rooms_known``,
  privileged: the most a room-level prior read this way can rank).

Pure functions over arrays, except ``fit_layout_stats`` which reads a dataset.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import ndimage

from dipp.categories import CH_EXPLORED, NUM_GOALS, NUM_ROOM_CLASSES, ROOM_CLASSES, ROOM_OUTSIDE, ROOM_UNKNOWN
from dipp.eval.field_scores import near_zone, ranking_auc, traversable

DISTANCE_BIN_M = 0.5  # the distance prior's bins
NUM_DISTANCE_BINS = 40  # 0 .. 20 m; farther cells share the last bin
ROOM_TYPE_CLASSES = tuple(range(1, NUM_ROOM_CLASSES))  # the classes macro-F1 averages over (not "outside")
GROUPS = ("all", "room_partly_explored", "room_unexplored")
PREDICTORS = ("model", "distance_prior")


# ------------------------------------------------------------------------------------ statistics
def distance_bins(explored: np.ndarray, metres_per_cell: float) -> np.ndarray:
    """Each cell's distance to the nearest explored cell, as a bin index (0 on explored cells)."""
    d = ndimage.distance_transform_edt(~explored) * metres_per_cell if explored.any() else \
        np.full(explored.shape, np.inf)
    return np.minimum(d / DISTANCE_BIN_M, NUM_DISTANCE_BINS - 1).astype(np.int64)


@dataclass(frozen=True)
class LayoutStats:
    """What the map-free references learn from training pairs: room classes by distance from the explored
    area, and how often a cell of each class lies near a goal's success zone."""

    class_by_distance: np.ndarray  # (NUM_DISTANCE_BINS, ROOM_CLASSES) unseen traversable cells counted
    near_by_class: np.ndarray  # (goals, ROOM_CLASSES) traversable cells near the goal's zone
    cells_by_class: np.ndarray  # (goals, ROOM_CLASSES) traversable cells, in pairs of that goal
    pairs: int

    def distance_probs(self) -> np.ndarray:
        """(bins, classes) P(class | distance bin); a bin never seen takes the pooled frequencies."""
        counts = self.class_by_distance.astype(float)
        pooled = counts.sum(axis=0) + 1e-9
        out = np.where(counts.sum(axis=1, keepdims=True) > 0, counts, pooled[None])
        return out / out.sum(axis=1, keepdims=True)

    def rates(self) -> np.ndarray:
        """(goals, classes) P(near the goal's zone | a traversable cell of that class); 0 where never seen."""
        return np.divide(self.near_by_class, self.cells_by_class, out=np.zeros(self.near_by_class.shape),
                         where=self.cells_by_class > 0)


def count_pair(item: dict[str, Any], metres_per_cell: float, cutoff_nav: float) -> tuple[np.ndarray, ...]:
    """One training pair's contribution to LayoutStats (class_by_distance, near_by_class[goal],
    cells_by_class[goal])."""
    rooms = np.asarray(item["rooms"])
    target = np.asarray(item["target"])
    explored = np.asarray(item["map"])[CH_EXPLORED] > 0
    trav = traversable(target) & (rooms != ROOM_UNKNOWN)
    unseen = trav & ~explored
    by_distance = np.zeros((NUM_DISTANCE_BINS, NUM_ROOM_CLASSES), dtype=np.int64)
    np.add.at(by_distance, (distance_bins(explored, metres_per_cell)[unseen], rooms[unseen]), 1)
    near = near_zone(target[1], cutoff_nav) & trav
    return (by_distance, np.bincount(rooms[near], minlength=NUM_ROOM_CLASSES)[:NUM_ROOM_CLASSES],
            np.bincount(rooms[trav], minlength=NUM_ROOM_CLASSES)[:NUM_ROOM_CLASSES])


def fit_layout_stats(dataset, indices: Sequence[int], metres_per_cell: float, cutoff_nav: float) -> LayoutStats:
    """LayoutStats over the given pairs of a (training) PairDataset."""
    by_distance = np.zeros((NUM_DISTANCE_BINS, NUM_ROOM_CLASSES), dtype=np.int64)
    near = np.zeros((NUM_GOALS, NUM_ROOM_CLASSES), dtype=np.int64)
    cells = np.zeros((NUM_GOALS, NUM_ROOM_CLASSES), dtype=np.int64)
    for i in indices:
        item = dataset[int(i)]
        d, n, c = count_pair(item, metres_per_cell, cutoff_nav)
        g = int(item["goal"])
        by_distance += d
        near[g] += n
        cells[g] += c
    return LayoutStats(by_distance, near, cells, len(indices))


# ------------------------------------------------------------------------------------- scoring
def confusion(true: np.ndarray, pred: np.ndarray, n: int = NUM_ROOM_CLASSES) -> np.ndarray:
    """(n, n) counts: rows the true class, columns the predicted one."""
    return np.bincount(np.asarray(true, np.int64) * n + np.asarray(pred, np.int64), minlength=n * n).reshape(n, n)


def macro_f1(conf: np.ndarray, classes: Sequence[int] = ROOM_TYPE_CLASSES) -> float | None:
    """The mean F1 of ``classes`` that occur (as truth or prediction); None when none does."""
    f1 = []
    for k in classes:
        tp, fp, fn = conf[k, k], conf[:, k].sum() - conf[k, k], conf[k, :].sum() - conf[k, k]
        if tp + fp + fn:
            f1.append(2 * tp / (2 * tp + fp + fn))
    return float(np.mean(f1)) if f1 else None


def accuracy(conf: np.ndarray) -> float | None:
    total = conf.sum()
    return float(np.trace(conf) / total) if total else None


def rates_field(room_probs: np.ndarray, rates: np.ndarray) -> np.ndarray:
    """(S, S) the goal-in-room rate expected under per-cell room probabilities (classes, S, S); ``rates``
    one goal's row of LayoutStats.rates."""
    return np.tensordot(rates, room_probs, axes=(0, 0))


def one_hot(classes: np.ndarray, n: int = NUM_ROOM_CLASSES) -> np.ndarray:
    """(S, S) classes -> (n, S, S) probabilities; unknown cells count as outside."""
    c = np.where(classes < n, classes, ROOM_OUTSIDE)
    return (np.arange(n)[:, None, None] == c[None]).astype(np.float32)


def score_layout(item: dict[str, Any], room_probs: np.ndarray | None, stats: LayoutStats, metres_per_cell: float,
                 cutoff_nav: float, on_map: bool, nav_all: np.ndarray | None = None) -> dict[str, Any]:
    """One pair's layout figures: per predictor and group the confusion over its unseen traversable
    cells; off the map (``not on_map``), the goal ranking of each predictor's rates field and, given the
    model's every-goal fields ``nav_all`` (goals, S, S), its field for this goal's ranking and argmax hit."""
    rooms, ids = np.asarray(item["rooms"]), np.asarray(item["room_ids"])
    target = np.asarray(item["target"])
    explored = np.asarray(item["map"])[CH_EXPLORED] > 0
    unseen = traversable(target) & ~explored & (rooms != ROOM_UNKNOWN)
    seen_rooms = np.unique(ids[explored & (ids > 0) & (ids != ROOM_UNKNOWN)])
    partly = np.isin(ids, seen_rooms)
    groups = {"all": unseen, "room_partly_explored": unseen & partly, "room_unexplored": unseen & ~partly}
    prior = stats.distance_probs()[distance_bins(explored, metres_per_cell)].transpose(2, 0, 1)
    probs = {"distance_prior": prior, "model": room_probs}
    row: dict[str, Any] = {"layout_cells": int(unseen.sum())}
    for name, p in probs.items():
        if p is None:
            continue
        pred = np.argmax(p, axis=0)
        for group, cells in groups.items():
            row[f"layout_conf_{name}_{group}"] = confusion(rooms[cells], pred[cells])
    if not on_map and explored.any():
        near, rates = near_zone(target[1], cutoff_nav), stats.rates()[int(item["goal"])]
        probs["rooms_known"] = one_hot(rooms)
        for name, p in probs.items():
            if p is not None:
                row[f"layout_auc_{name}"] = ranking_auc(rates_field(p, rates), near, unseen)
        if nav_all is not None:
            field = np.asarray(nav_all)[int(item["goal"])]
            row["layout_auc_nav_all"] = ranking_auc(field, near, unseen)
            row["layout_hit_nav_all"] = bool(near.flat[int(np.argmax(field))])
    return row


def summarize_layout(rows: Sequence[dict[str, Any]]) -> dict[str, Any] | None:
    """The layout figures of scored pairs (None when no row has them): per predictor and group, accuracy
    and macro-F1 over the pooled cells; the off-map rates-field rankings."""
    if not rows or "layout_cells" not in rows[0]:
        return None
    out: dict[str, Any] = {"classes": list(ROOM_CLASSES), "cells": int(sum(r["layout_cells"] for r in rows))}
    for name in PREDICTORS:
        if f"layout_conf_{name}_all" not in rows[0]:
            continue
        out[name] = {}
        for group in GROUPS:
            conf = sum(r[f"layout_conf_{name}_{group}"] for r in rows)
            out[name][group] = {"cells": int(conf.sum()), "accuracy": accuracy(conf), "macro_f1": macro_f1(conf)}
    ranking = {}
    for name in PREDICTORS + ("rooms_known",):
        x = np.array([r[f"layout_auc_{name}"] for r in rows if f"layout_auc_{name}" in r], dtype=float)
        x = x[np.isfinite(x)]
        if len(x):
            ranking[name] = {"goal_auc_off_map": float(x.mean()), "pairs": int(len(x))}
    out["rates_field_ranking"] = ranking
    off = [r for r in rows if "layout_auc_nav_all" in r]
    if off:
        auc = np.array([r["layout_auc_nav_all"] for r in off], dtype=float)
        out["nav_all_off_map"] = {"goal_auc_off_map": float(auc[np.isfinite(auc)].mean()) if np.isfinite(auc).any()
                                  else None, "goal_hit_off_map": float(np.mean([r["layout_hit_nav_all"] for r in off])),
                                  "pairs": len(off)}
    return out


def layout_lines(layout: dict[str, Any] | None) -> list[str]:
    """The printed table of the layout figures."""
    if not layout:
        return []

    def f(v):
        return "-" if v is None else f"{v:.3f}"

    lines = [f"room type of the {layout['cells']} unseen traversable cells (accuracy / macro-F1 over the 7 types):",
             f"{'':22s}{'all':>16s}{'room partly seen':>20s}{'room unseen':>16s}"]
    for name, label in (("model", "model"), ("distance_prior", "by distance (no map)")):
        if name in layout:
            cols = [f"{f(layout[name][g]['accuracy'])} / {f(layout[name][g]['macro_f1'])}" for g in GROUPS]
            lines.append(f"{label:22s}{cols[0]:>16s}{cols[1]:>20s}{cols[2]:>16s}")
    rk = layout.get("rates_field_ranking", {})
    if rk:
        parts = [f"{label} {f(rk[name]['goal_auc_off_map'])}" for name, label in
                 (("model", "model's rooms"), ("distance_prior", "by distance"), ("rooms_known", "rooms known"))
                 if name in rk]
        lines.append("goal ranking off the map by goal-in-room rates (ROC area): " + ", ".join(parts))
    na = layout.get("nav_all_off_map")
    if na:
        lines.append(f"the every-goal U_nav head off the map: ROC area {f(na['goal_auc_off_map'])}, goal hit "
                     f"{f(na['goal_hit_off_map'])} ({na['pairs']} pairs)")
    return lines
