"""ObjectNav metrics as Habitat defines them, plus the paper's Node Recall (Sec. V-A).

- success: STOP called while inside the success zone (geodesic distance to the nearest goal
  instance's surface <= 1.0 m).
- SPL = S * l* / max(p, l*), with l* the geodesic start-to-success-zone distance and p the path
  length actually walked.
- DTS: geodesic distance to the success zone at the end of the episode (0 inside it).
- Node Recall at 1.5 m: the fraction of ground-truth nodes with a generated node within 1.5 m
  (paper Sec. V-A).
"""

from __future__ import annotations

import numpy as np


def success(called_stop: bool, in_zone: bool) -> bool:
    return bool(called_stop and in_zone)


def spl(succeeded: bool, shortest: float, path_length: float) -> float:
    if not succeeded:
        return 0.0
    if shortest < 0 or path_length < 0:
        raise ValueError(f"lengths must be >= 0 (shortest {shortest}, path {path_length})")
    denom = max(path_length, shortest)
    return 1.0 if denom == 0 else float(shortest / denom)


def dts(distance_to_zone: float) -> float:
    """Distance to success at the end; 0 inside the zone."""
    return max(0.0, float(distance_to_zone))


def node_recall(gt_nodes: np.ndarray, generated: np.ndarray, threshold: float = 1.5) -> float:
    """Fraction of ground-truth nodes (N, 2, metres) with a generated node (M, 2) within ``threshold``.
    With no ground-truth nodes the recall is undefined: NaN."""
    gt = np.asarray(gt_nodes, dtype=float).reshape(-1, 2)
    gen = np.asarray(generated, dtype=float).reshape(-1, 2)
    if len(gt) == 0:
        return float("nan")
    if len(gen) == 0:
        return 0.0
    d = np.linalg.norm(gt[:, None, :] - gen[None, :, :], axis=-1)
    return float((d.min(axis=1) <= threshold).mean())


def bootstrap_ci(values, n_resamples: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean (NaNs dropped)."""
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    means = x[rng.integers(0, len(x), size=(n_resamples, len(x)))].mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def paired_bootstrap_ci(a, b, n_resamples: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of mean(a) - mean(b), where a[i] and b[i] were measured on the
    same episode: each resample draws episode indices once and uses them for both runs, so what an
    episode gives both (its difficulty) cancels out of the interval. Pairs with a NaN are dropped."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"paired values must be two 1-d arrays of one length, got {a.shape} and {b.shape}")
    # the mean of a resample's differences is the difference of its two means
    return bootstrap_ci(a - b, n_resamples=n_resamples, level=level, seed=seed)


def cluster_bootstrap_ci(groups, n_resamples: int = 2000, level: float = 0.95, seed: int = 0) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of every value of ``groups`` (lists of values, e.g.
    the subtasks of each lifelong sequence), resampling whole groups: values of one group share its
    house and its agent's memory, so they are not independent draws (NaNs dropped)."""
    clean = [np.asarray(g, dtype=float) for g in groups]
    clean = [g[np.isfinite(g)] for g in clean]
    sums = np.array([g.sum() for g in clean if len(g)])
    counts = np.array([len(g) for g in clean if len(g)], dtype=float)
    if len(sums) == 0:
        return (float("nan"), float("nan"))
    rng = np.random.default_rng(seed)
    pick = rng.integers(0, len(sums), size=(n_resamples, len(sums)))
    means = sums[pick].sum(axis=1) / counts[pick].sum(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, 1 - (1 - level) / 2])
    return float(lo), float(hi)


def sequence_metrics(subtasks, shortest_path_length: float) -> dict:
    """A lifelong sequence's own figures from its subtasks' records (each with ``success`` and
    ``path_length``): the subtasks completed (also as a fraction), the path walked through all of
    them, and its length over the shortest path through the goals in order (``shortest_path_length``,
    the sum of the file's distances; inf when it is 0)."""
    n = len(subtasks)
    done = sum(bool(s["success"]) for s in subtasks)
    walked = float(sum(float(s["path_length"]) for s in subtasks))
    return {"num_subtasks": n, "subtasks_completed": done, "completed_fraction": done / n if n else 0.0,
            "path_length": walked, "shortest_path_length": float(shortest_path_length),
            "length_ratio": walked / shortest_path_length if shortest_path_length > 0 else float("inf")}
