"""The pictures of RESULTS.md, drawn from the committed result files (nothing is run):

- agents.png: SR and SPL of each agent with their 95 % intervals, on val-v2 and val-v1, beside the
  paper's Gibson figures for the agents it has;
- spl-by-distance.png: SPL against the episode's geodesic distance on val-v2 (the mean per 5 m band);
- model.png: the shipped models' goal figures off and on the map beside chance, the hand rule and the
  privileged room references, on the same val pairs.

    python benchmarks/plot_results.py [--out docs/figures]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results"
V2 = {"FBE": "eval-v2-c2f/fbe", "DIPP-hier": "eval-v2-layout/dipp-hier-layout",
      "DIPP-hier, topodiff-cpu": "eval-v2-c2f/dipp-hier",
      "layout twin (hier)": "eval-v2-rooms/dipp-regress-layout",
      "oracle potential": "eval-v2-c2f/oracle-potential"}
V1 = {"FBE": "eval-v1-c2f/fbe", "DIPP-hier": "eval-v1-c2f/dipp-hier", "DIPP-fusion": "eval-v1-c2f/dipp-fusion",
      "twin (hier)": "eval-v1-c2f/dipp-regress"}
PAPER = {"FBE": (0.643, 0.283), "DIPP-hier": (0.807, 0.476), "DIPP-fusion": (0.748, 0.454)}  # Gibson, Table I
QUALITY = {"layout Topo-Diff": "quality-1224/topodiff-layout.json",
           "Topo-Diff": "quality-1222-beyond/shipped-topodiff.json",
           "twin": "quality-1222-beyond/shipped-regress.json"}
ROOMS = "room-prior-1222/ds50k-val.json"


def _summary(run: str) -> dict:
    return json.loads((RESULTS / run / "summary.json").read_text())


def _records(run: str) -> list[dict]:
    return [json.loads(line) for line in (RESULTS / run / "episodes.jsonl").read_text().splitlines() if line.strip()]


def agents_figure(out: Path) -> Path:
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    for ax, (bench, runs) in zip(axes, (("val-v2 (360 episodes, detector)", V2), ("val-v1 (216 episodes)", V1)),
                                 strict=True):
        names = list(runs)
        y = np.arange(len(names))
        for k, (metric, colour) in enumerate((("sr", "tab:blue"), ("spl", "tab:orange"))):
            s = [_summary(runs[n]) for n in names]
            v = np.array([x[metric] for x in s])
            lo = v - np.array([x["ci"][metric][0] for x in s])
            hi = np.array([x["ci"][metric][1] for x in s]) - v
            ax.errorbar(v, y + (k - 0.5) * 0.3, xerr=[lo, hi], fmt="o", color=colour, capsize=3,
                        label=metric.upper() + " (ours, 95 % interval)")
            paper = [(i, PAPER[n][k]) for i, n in enumerate(names) if n in PAPER]
            if paper:
                ax.scatter([p for _, p in paper], [i + (k - 0.5) * 0.3 for i, _ in paper], marker="x",
                           color=colour, label=metric.upper() + " (paper, Gibson)")
        ax.set_yticks(y, names)
        ax.set_xlim(0, 1)
        ax.set_title(bench, fontsize=10)
        ax.grid(axis="x", alpha=0.3)
        ax.invert_yaxis()
    axes[1].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    path = out / "agents.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def distance_figure(out: Path) -> Path:
    import matplotlib.pyplot as plt

    edges = np.arange(0, 35, 5.0)
    fig, ax = plt.subplots(figsize=(6.5, 3.8))
    for name, run in V2.items():
        recs = _records(run)
        d = np.array([r["geodesic_distance"] for r in recs])
        spl = np.array([r["spl"] for r in recs])
        band = np.digitize(d, edges) - 1
        used = [b for b in range(len(edges) - 1) if (band == b).any()]
        ax.plot([edges[b] + 2.5 for b in used], [spl[band == b].mean() for b in used], "o-", label=name)
    counts = np.bincount(np.digitize([r["geodesic_distance"] for r in _records(V2["FBE"])], edges) - 1)
    for b, n in enumerate(counts):
        if n:
            ax.annotate(f"n={n}", (edges[b] + 2.5, 0.02), ha="center", fontsize=7, color="0.4")
    ax.set_xlabel("geodesic distance from start to goal (m), 5 m bands")
    ax.set_ylabel("mean SPL")
    ax.set_ylim(0, 1)
    ax.set_title("val-v2: SPL against the episode's distance", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    path = out / "spl-by-distance.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def model_figure(out: Path) -> Path:
    import matplotlib.pyplot as plt

    q = {n: json.loads((RESULTS / f).read_text()) for n, f in QUALITY.items()}
    rooms = json.loads((RESULTS / ROOMS).read_text())
    ref = q["Topo-Diff"]["references"]
    off = {"chance": ref["chance"]["goal_hit_off_map"], "unseen chance (privileged)": rooms["unseen_chance"],
           **{n: d["goal_hit_off_map"] for n, d in q.items()},
           "room types known (privileged)": rooms["room_type_hit"], "goal's room known (privileged)":
           rooms["goal_room_hit"]}
    on = {"chance": ref["chance"]["goal_hit_on_map"], **{n: d["goal_hit_on_map"] for n, d in q.items()},
          "hand rule": ref["hand_rule"]["goal_hit_on_map"]}
    rank = {"explorer's order": ref["near_seen"]["goal_auc_off_map"],
            **{n: d["goal_auc_off_map"] for n, d in q.items()},
            "room types known (privileged)": rooms["room_type_auc"]}
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = (("goal hit, goal off the map", off, 0.0, 0.4), ("goal hit, goal on the map", on, 0.0, 1.0),
              ("ranking of the unseen cells (ROC area)", rank, 0.4, 1.0))
    for ax, (title, vals, lo, hi) in zip(axes, panels, strict=True):
        names = list(vals)
        colours = ["tab:green" if n in QUALITY else "0.6" for n in names]
        ax.barh(names, [vals[n] for n in names], color=colours)
        for i, n in enumerate(names):
            ax.annotate(f"{vals[n]:.3f}", (vals[n], i), xytext=(3, 0), textcoords="offset points", va="center",
                        fontsize=7)
        ax.set_xlim(lo, hi)
        ax.invert_yaxis()
        ax.set_title(title, fontsize=10)
        ax.tick_params(labelsize=8)
    fig.suptitle("The shipped models (green) beside their references, 400 val pairs of ds50k", fontsize=10)
    fig.tight_layout()
    path = out / "model.png"
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def main() -> None:
    import matplotlib

    matplotlib.use("Agg")
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "figures")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    for path in (agents_figure(args.out), distance_figure(args.out), model_figure(args.out)):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
