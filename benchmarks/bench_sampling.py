"""Sampler speed vs mapping quality: the analog of the paper's Fig. 4 (Sec. V-C).

For each sampler and step count: seconds per decision (one map, CFG with both branches in one batched
forward) and a Node-Recall proxy: local maxima of the sampled U_topo matched to ground-truth nodes
within 1.5 m, with the peaks' precision beside it (a noisy field has peaks everywhere and recalls
everything). Ratios are against DDPM at the paper's 500 steps. On a shared machine the seconds
include waiting for a core: compare rows of one run. The target: a fast sampler at <= 20 steps
keeps >= 97 % of the 500-step Node Recall and is >= 25x faster.

    python benchmarks/bench_sampling.py [--checkpoint RUN_OR_CKPT] [--data DIR] [--pairs N] [--quick]

--quick (what `dipp bench` runs) is speed only, on one pair: DDPM-500's time from 25 of its steps
(each a forward of the same cost), the fast samplers at 20 and 10 steps; no verdict on the target.

Without --checkpoint the shipped cpu checkpoint is measured; --untrained measures a freshly
initialised cpu-preset model instead, labelled UNTRAINED (its timings are real, its recall is
noise). Without --data the pairs are SyntheticPairs (nodes = the
room centres); a dataset directory's pairs must carry "nodes" (N x 2, target-grid cells).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch
from skimage.feature import peak_local_max

from dipp.config import ModelConfig
from dipp.eval.metrics import node_recall
from dipp.model import SyntheticPairs, TopoDiff, sample
from dipp.model.checkpoint import SHIPPED_CHECKPOINT

SETTINGS = [("ddpm", 1000), ("ddpm", 700), ("ddpm", 500), ("ddim", 50), ("ddim", 20), ("ddim", 10),
            ("dpm++", 50), ("dpm++", 20), ("dpm++", 10)]
REFERENCE = ("ddpm", 500)
QUICK_SETTINGS = [REFERENCE, ("ddim", 20), ("ddim", 10), ("dpm++", 20), ("dpm++", 10)]
# --quick times DDPM over this many of its steps and scales to 500 (every DDPM step is one batched
# forward, the same cost whatever the count): the speed-ups stand, its recall is not measured.
QUICK_TIMED_STEPS = 25


def predicted_nodes(u_topo: np.ndarray, min_distance: int, threshold: float) -> np.ndarray:
    """Local maxima of U_topo above ``threshold`` (row, col cells)."""
    return peak_local_max(u_topo, min_distance=min_distance, threshold_abs=threshold, exclude_border=False)


def load_pairs(data: str | None, n: int, size: int, seed: int) -> list[dict]:
    if data is None:
        ds = SyntheticPairs(n, size, seed)
    else:
        from dipp.data.dataset import PairDataset

        ds = PairDataset(Path(data), split="val", augment=False)  # held-out scenes, as stored
    # spread over the split (consecutive pairs share a snapshot and differ only in the goal)
    items = [ds[int(i)] for i in np.unique(np.linspace(0, len(ds) - 1, min(n, len(ds))).round())]
    for it in items:
        if "nodes" not in it:
            raise SystemExit(f"{data}: pairs carry no 'nodes' (N x 2 target cells); Node Recall needs them")
    return items


def run(model: TopoDiff, pairs: list[dict], settings, guidance: float | None, min_distance: int, threshold: float,
        radius_m: float, mpc: float, seed: int, timed_steps: int | None = None) -> list[dict]:
    """One row per (sampler, steps); with ``timed_steps`` the reference's time is that of a DDPM run of
    that many steps scaled to its own count, and its Node Recall is not measured (NaN)."""
    size = model.config.input_size
    sample(model, pairs[0]["map"], int(pairs[0]["goal"]), sampler="dpm++", steps=2, seed=seed)  # warm-up
    rows = []
    for sampler, steps in settings:
        times, recalled, total, precise, n_pred = [], 0.0, 0, 0.0, 0
        scaled = timed_steps is not None and (sampler, steps) == REFERENCE
        for i, it in enumerate(pairs):
            t = time.perf_counter()
            topo, _ = sample(model, it["map"], int(it["goal"]), sampler=sampler,
                             steps=timed_steps if scaled else steps, guidance=guidance, seed=seed + i)
            times.append((time.perf_counter() - t) * (steps / timed_steps if scaled else 1.0))
            if scaled:
                continue
            gt = np.asarray(it["nodes"], dtype=float).reshape(-1, 2) * (size / it["target"].shape[-1])
            pred = predicted_nodes(topo.numpy(), min_distance, threshold)
            recalled += node_recall(gt * mpc, pred * mpc, radius_m) * len(gt)  # pooled over all gt nodes
            total += len(gt)
            if len(pred):  # precision too: a noise field has peaks everywhere and "recalls" every node
                precise += node_recall(pred * mpc, gt * mpc, radius_m) * len(pred)
                n_pred += len(pred)
        nan = float("nan")
        rows.append({"sampler": sampler, "steps": steps, "s_per_decision": float(np.mean(times)),
                     "node_recall": nan if scaled else recalled / max(total, 1),
                     "precision": nan if scaled else precise / max(n_pred, 1),
                     "peaks_per_map": nan if scaled else n_pred / len(pairs),
                     "gt_nodes_per_map": nan if scaled else total / len(pairs),
                     "timed_steps": timed_steps if scaled else steps})
        r = rows[-1]
        how = f" (timed over {timed_steps} steps, recall not measured)" if scaled else ""
        print(f"  {sampler:>5} {steps:>4}: {r['s_per_decision']:.3f} s, NR {r['node_recall']:.3f}, "
              f"precision {r['precision']:.3f}, {r['peaks_per_map']:.1f} peaks/map{how}", flush=True)
    ref = next(r for r in rows if (r["sampler"], r["steps"]) == REFERENCE)
    for r in rows:
        r["nr_vs_ddpm500"] = r["node_recall"] / ref["node_recall"] if ref["node_recall"] > 0 else float("nan")
        r["speedup_vs_ddpm500"] = ref["s_per_decision"] / r["s_per_decision"]
    return rows


def table(rows: list[dict], label: str, trained: bool = True) -> str:
    out = [f"### Sampling: seconds per decision and Node Recall ({label})", "",
           "| sampler | steps | s / decision | Node Recall | NR / DDPM-500 | speed-up vs DDPM-500 | precision "
           "| peaks / map |", "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        out.append(f"| {r['sampler']} | {r['steps']} | {r['s_per_decision']:.3f} | {r['node_recall']:.3f} | "
                   f"{r['nr_vs_ddpm500']:.3f} | {r['speedup_vs_ddpm500']:.1f}x | {r['precision']:.3f} | "
                   f"{r['peaks_per_map']:.1f} |")
    gt = [r["gt_nodes_per_map"] for r in rows if r["gt_nodes_per_map"] == r["gt_nodes_per_map"]]
    out.append(f"\nground-truth nodes per map: {gt[0]:.1f}" if gt else "")
    fast = [r for r in rows if r["sampler"] != "ddpm" and r["steps"] <= 20]
    ok = [r for r in fast if r["nr_vs_ddpm500"] >= 0.97 and r["speedup_vs_ddpm500"] >= 25]
    verdict = ", ".join(f"{r['sampler']} {r['steps']}" for r in ok) if ok else "not met"
    scaled = [r for r in rows if r["timed_steps"] != r["steps"]]
    if scaled:
        verdict = (f"not decided (quick: DDPM-{scaled[0]['steps']} timed over {scaled[0]['timed_steps']} of its steps, "
                   "its recall not measured; run without --quick)")
    out += ["", "target (<= 20 steps, >= 97 % of DDPM-500 NR, >= 25x faster): "
            + (verdict if trained else "n/a (untrained model; only the speed-ups mean something)")]
    return "\n".join(out)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", default=None, help="checkpoint or run directory (default: the shipped one)")
    p.add_argument("--untrained", action="store_true", help="a freshly initialised cpu-preset model instead")
    p.add_argument("--data", default=None, help="dataset directory with 'nodes' per pair (default: synthetic)")
    p.add_argument("--pairs", type=int, default=2, help="validation pairs")
    p.add_argument("--quick", action="store_true", help=f"speed only, 1 pair: DDPM-500 timed over "
                   f"{QUICK_TIMED_STEPS} of its steps, the fast samplers at 20 and 10 steps")
    p.add_argument("--min-distance", type=int, default=3, help="peak_local_max min_distance, cells")
    p.add_argument("--threshold", type=float, default=0.5, help="peak_local_max threshold_abs on U_topo")
    p.add_argument("--radius-m", type=float, default=1.5, help="Node Recall match radius (paper: 1.5 m)")
    p.add_argument("--metres-per-cell", type=float, default=None, help="default: the model's map_extent / size")
    p.add_argument("--guidance", default="auto",
                   help="CFG scale, 'none' (conditional branch only) or 'auto': 7.5 (paper), none for a Stage-1 model")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--out", default=None, help="write the rows as JSON here")
    a = p.parse_args(argv)
    torch.set_num_threads(a.threads)
    checkpoint = a.checkpoint or (None if a.untrained else SHIPPED_CHECKPOINT)
    if checkpoint is not None:
        model = TopoDiff.from_pretrained(checkpoint)
        label = f"{model.checkpoint_info['path']}, {model.checkpoint_info['weights']} weights"
    else:
        torch.manual_seed(a.seed)
        model = TopoDiff(ModelConfig.cpu()).eval()
        label = "UNTRAINED cpu-preset model: timings only, recall is noise"
    if a.guidance == "auto":  # a Stage-1 model never saw a goal: guiding it would amplify untrained embeddings
        guidance = None if model.checkpoint_info.get("stage") == 1 else model.diffusion_config.guidance_scale
    else:
        guidance = None if a.guidance == "none" else float(a.guidance)
    n_pairs = 1 if a.quick else a.pairs
    mpc = a.metres_per_cell or model.config.metres_per_cell
    pairs = load_pairs(a.data, n_pairs, model.config.input_size, a.seed + 1)
    print(f"{label}; {model.num_parameters() / 1e6:.2f} M params, {model.config.input_size}^2 grid, "
          f"{mpc:.3f} m/cell, {len(pairs)} pairs, guidance {guidance}, {a.threads} threads", flush=True)
    rows = run(model, pairs, QUICK_SETTINGS if a.quick else SETTINGS, guidance, a.min_distance, a.threshold,
               a.radius_m, mpc, a.seed, timed_steps=QUICK_TIMED_STEPS if a.quick else None)
    print()
    print(table(rows, label, trained=checkpoint is not None))
    if a.out:
        Path(a.out).write_text(json.dumps({"label": label, "rows": rows}, indent=2))


if __name__ == "__main__":
    main()
