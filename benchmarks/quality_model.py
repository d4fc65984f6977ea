"""Quality of a trained Topo-Diff on the held-out (val) pairs of a dataset (issue 5, item 7).

For each val pair, one guided sample (DPM-Solver++, 20 steps by default) at the pair's own grid:
- Node Recall at 1.5 m of the peaks of the sampled U_topo against the pair's ground-truth nodes, and
  the peaks' precision (a noise field has peaks everywhere and "recalls" every node);
- the Pearson correlation of each sampled field with its target (1 = the target's shape);
- goal hit: whether the argmax of the sampled U_nav lies within 0.5 m (geodesic) of the true success
  zone, i.e. where the true U_nav >= 1 - 0.5 / d_cutoff_nav; chance = the share of traversable cells
  (true U_topo > 0 or U_nav > 0) that meet the same test, the hit rate of a uniformly random pick.

    python benchmarks/quality_model.py --checkpoint RUN --data DATASET [--pairs N] [--steps K]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
import torch
from skimage.feature import peak_local_max

from dipp.config import PotentialsConfig
from dipp.data.dataset import PairDataset
from dipp.eval.metrics import node_recall
from dipp.model import TopoDiff, sample


def evaluate(model: TopoDiff, ds: PairDataset, n: int, sampler: str, steps: int, guidance: float | None,
             seed: int, metres_per_cell: float, hit_within_m: float = 0.5) -> dict:
    cutoff = PotentialsConfig().cutoff_nav
    idx = np.unique(np.linspace(0, len(ds) - 1, min(n, len(ds))).round().astype(int))
    recalled = total = precise = n_pred = 0.0
    hits, chances, corr_topo, corr_nav = [], [], [], []
    for k, i in enumerate(idx):
        it = ds[int(i)]
        target = it["target"].numpy()
        size = target.shape[-1]
        topo, nav = sample(model, it["map"], int(it["goal"]), sampler=sampler, steps=steps, guidance=guidance,
                           seed=seed + k, out_size=size)
        topo, nav = np.asarray(topo), np.asarray(nav)
        gt = np.asarray(it["nodes"], dtype=float).reshape(-1, 2) * metres_per_cell
        pred = peak_local_max(topo, min_distance=2, threshold_abs=0.5, exclude_border=False) * metres_per_cell
        recalled += node_recall(gt, pred) * len(gt)
        total += len(gt)
        if len(pred):
            precise += node_recall(pred, gt) * len(pred)
            n_pred += len(pred)
        corr_topo.append(_corr(topo, target[0]))
        corr_nav.append(_corr(nav, target[1]))
        near = target[1] >= 1 - hit_within_m / cutoff
        trav = (target[0] > 0) | (target[1] > 0)
        r, c = np.unravel_index(int(np.argmax(nav)), nav.shape)
        hits.append(bool(near[r, c]))
        chances.append(float(near[trav].mean()) if trav.any() else 0.0)
    return {"pairs": len(idx), "node_recall": recalled / max(total, 1), "node_precision": precise / max(n_pred, 1),
            "peaks_per_map": n_pred / len(idx), "gt_nodes_per_map": total / len(idx),
            "goal_hit_rate": float(np.mean(hits)), "goal_hit_chance": float(np.mean(chances)),
            "corr_topo": float(np.nanmean(corr_topo)), "corr_nav": float(np.nanmean(corr_nav))}


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation of a sampled field with its target (NaN when either is constant)."""
    a, b = a.ravel() - a.mean(), b.ravel() - b.mean()
    d = float(np.sqrt((a * a).sum() * (b * b).sum()))
    return float((a * b).sum() / d) if d > 0 else float("nan")


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", required=True, help="checkpoint or run directory (EMA weights)")
    p.add_argument("--data", required=True, help="dataset directory (its val split is used)")
    p.add_argument("--pairs", type=int, default=40)
    p.add_argument("--sampler", default="dpm++")
    p.add_argument("--steps", type=int, default=20)
    p.add_argument("--guidance", type=float, default=7.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--out", default=None, help="write the figures as JSON here")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    model = TopoDiff.from_pretrained(a.checkpoint)
    ds = PairDataset(a.data, split="val", augment=False)
    mpc = ds.manifests[0]["config"]["cell_size"] if "cell_size" in ds.manifests[0].get("config", {}) else 0.25
    res = evaluate(model, ds, a.pairs, a.sampler, a.steps, a.guidance, a.seed, mpc)
    res.update(checkpoint=str(model.checkpoint_info.get("path")), sampler=a.sampler, steps=a.steps,
               guidance=a.guidance)
    print(json.dumps(res, indent=1))
    if a.out:
        with open(a.out, "w") as f:
            json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
