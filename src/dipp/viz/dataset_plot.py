"""``dipp dataset show DIR --out PNG``: a grid of training pairs.

One row per pair: the partial map m_t the model sees (dipp.viz.map_plot colours; the agent as a
blue arrow), U_topo with the ground-truth nodes (yellow dots), and U_nav for the pair's goal with
that goal's cells of m_t outlined (when the agent has seen any). Each row is cropped to where the
map or the targets are non-zero; axes in world metres, north up.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dipp.categories import CATEGORIES, GOAL_CATEGORIES, category_channel
from dipp.data.dataset import PairDataset
from dipp.geometry.grid import GridSpec
from dipp.mapping.mapper import SemanticMap
from dipp.viz.map_plot import map_rgb


def pick_pairs(n_pairs: int, n: int, seed: int) -> list[int]:
    """n distinct pair indices spread over the dataset (seeded), ascending."""
    if n_pairs == 0:
        return []
    return sorted(int(i) for i in np.random.default_rng(seed).choice(n_pairs, size=min(n, n_pairs), replace=False))


def _crop(m: np.ndarray, target: np.ndarray, margin: int = 2) -> tuple[int, int, int, int]:
    marked = (m.max(axis=0) > 0) | (target.max(axis=0) > 0)
    if not marked.any():
        return 0, m.shape[1], 0, m.shape[2]
    rr, cc = np.nonzero(marked)
    return (max(int(rr.min()) - margin, 0), min(int(rr.max()) + margin + 1, m.shape[1]),
            max(int(cc.min()) - margin, 0), min(int(cc.max()) + margin + 1, m.shape[2]))


def plot_pairs(dataset: PairDataset, indices: list[int], out: str | Path, title: str | None = None,
               dpi: int = 110) -> Path:
    """Write the grid of ``indices`` of ``dataset`` (read without augmentation) to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if not indices:
        raise ValueError("no pairs to show (the dataset split is empty)")
    rows = len(indices)
    fig, axes = plt.subplots(rows, 3, figsize=(11.5, 3.5 * rows), squeeze=False)
    for row, i in enumerate(indices):
        item, info = dataset.item(i, 0), dataset.info(i)
        m, target, nodes = item["map"].numpy(), item["target"].numpy(), item["nodes"].numpy()
        goal = int(item["goal"])
        cell = float(info["cell_size"])
        spec = GridSpec(info["map_origin"], cell, m.shape[1:])
        smap = SemanticMap((m > 0).astype(np.uint8), spec, [tuple(float(v) for v in info["pose"])])
        r0, r1, c0, c1 = _crop(m, target)
        x0, y0 = info["map_origin"]
        extent = (x0 + c0 * cell, x0 + c1 * cell, y0 + r0 * cell, y0 + r1 * cell)
        ax_map, ax_topo, ax_nav = axes[row]
        ax_map.imshow(map_rgb(smap, (r0, r1, c0, c1), scale=1, goal=goal, show_agent=False), extent=extent,
                      interpolation="nearest")
        x, y, yaw = info["pose"]
        arrow = dict(arrowstyle="-|>", color=(0.08, 0.35, 0.86), lw=2)
        ax_map.annotate("", xy=(x + 0.6 * math.cos(yaw), y + 0.6 * math.sin(yaw)), xytext=(x, y), arrowprops=arrow)
        ax_map.set_title(f"m_t: {info['scene']} step {info['step']} ({info['kind'].replace('_', ' ')})", fontsize=8)
        walls = np.ma.masked_where(m[0, r0:r1, c0:c1] <= 0, m[0, r0:r1, c0:c1])
        for ax, ch, cmap, label in ((ax_topo, 0, "viridis", "U_topo (complete map) + nodes"),
                                    (ax_nav, 1, "magma", f"U_nav: {GOAL_CATEGORIES[goal]}")):
            ax.imshow(target[ch, r0:r1, c0:c1][::-1], extent=extent, cmap=cmap, vmin=0, vmax=1,
                      interpolation="nearest")
            ax.imshow(walls[::-1], extent=extent, cmap="Greys", vmin=0, vmax=1.5, alpha=0.35, interpolation="nearest")
            ax.set_title(label, fontsize=8)
        if len(nodes):
            nx = x0 + (nodes[:, 1] + 0.5) * cell
            ny = y0 + (nodes[:, 0] + 0.5) * cell
            ax_topo.scatter(nx, ny, s=14, c="yellow", edgecolors="k", linewidths=0.5, zorder=3)
        goal_cells = m[category_channel(CATEGORIES[goal])]
        if goal_cells.any():
            ax_nav.contour(np.arange(m.shape[2]) * cell + x0 + cell / 2, np.arange(m.shape[1]) * cell + y0 + cell / 2,
                           goal_cells, levels=[0.5], colors="cyan", linewidths=0.8)
        ax_nav.plot([x], [y], marker="o", ms=4, color=(0.08, 0.35, 0.86))
        for ax in axes[row]:
            ax.set_xlim(extent[0], extent[1])
            ax.set_ylim(extent[2], extent[3])
            ax.tick_params(labelsize=6)
    fig.suptitle(title or f"{len(indices)} training pairs", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=dpi)
    plt.close(fig)
    return out


def show_dataset(root: str | Path, out: str | Path, n: int = 6, split: str = "train", seed: int = 0) -> Path:
    """``dipp dataset show``: ``n`` pairs of a dataset folder's ``split``, picked with ``seed``."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    ds = PairDataset(root, split=split, augment=False)
    idx = pick_pairs(len(ds), n, seed)
    m = ds.manifests[0]
    title = (f"{Path(root).name}: {len(ds)} {split} pairs, {m['pair']['size']}x{m['pair']['size']} cells of "
             f"{m['pair']['cell_size']} m; showing {len(idx)}")
    return plot_pairs(ds, idx, out, title=title)
