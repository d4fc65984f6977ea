"""How a field scores against its target on one pair's grid: the pieces every quality figure shares
(``dipp.eval.model_quality``, ``dipp.eval.layout_quality``, ``dipp.eval.room_prior``). Pure functions."""

from __future__ import annotations

import numpy as np
from scipy import stats

HIT_WITHIN_M = 0.5  # a goal guess this close (geodesic) to the success zone is a hit


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of two fields (NaN when either is constant)."""
    a, b = a.ravel() - a.mean(), b.ravel() - b.mean()
    d = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / d) if d > 0 else float("nan")


def near_zone(target_nav: np.ndarray, cutoff_nav: float, within_m: float = HIT_WITHIN_M) -> np.ndarray:
    """Cells within ``within_m`` (geodesic) of the success zone, read off the true U_nav (Eq. 4)."""
    return target_nav >= 1 - within_m / cutoff_nav


def traversable(target: np.ndarray) -> np.ndarray:
    """Cells the targets call traversable (either potential above 0 there)."""
    return (target[0] > 0) | (target[1] > 0)


def ranking_auc(score: np.ndarray, positive: np.ndarray, among: np.ndarray) -> float:
    """The chance that a ``positive`` cell of ``among`` outranks a negative one of ``among`` (ties count
    half): the area under the ROC curve of ``score``. NaN when either side is empty."""
    s, pos = np.asarray(score, dtype=float)[among], np.asarray(positive)[among]
    n_pos, n_neg = int(pos.sum()), int((~pos).sum())
    if n_pos == 0 or n_neg == 0:
        return float("nan")
    ranks = stats.rankdata(s)
    return float((ranks[pos].sum() - n_pos * (n_pos + 1) / 2) / (n_pos * n_neg))
