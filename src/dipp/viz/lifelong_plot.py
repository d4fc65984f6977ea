"""A lifelong sequence in pictures: one panel per subtask, the house drawn from its scene, the paths
of the subtasks before it faint, its own path in colour (from where the previous one ended), the
goal's instances ringed, and the agent's graph as it stood at the end of that subtask (DIPP agents;
an agent without a graph shows the paths only). Drawn from a sequence record of
``dipp eval --lifelong`` (dipp.eval.lifelong), which keeps each subtask's path and graph.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from dipp.fileio import atomic_write_png

_PATH_COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#17becf", "#8c564b", "#e377c2",
                 "#7f7f7f", "#bcbd22")


def plot_sequence(scene, record: dict, out: str | Path, title: str | None = None, columns: int = 5) -> Path:
    """The picture of one sequence record (its ``subtasks`` with ``path``, ``nodes``, ``edges``) in
    ``scene`` (a dipp Scene), written as a PNG to ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    from dipp.viz.scene_plot import draw_scene

    subs = record["subtasks"]
    if not subs:
        raise ValueError(f"sequence {record.get('id')!r} has no subtasks to draw")
    cols = min(columns, len(subs))
    rows = math.ceil(len(subs) / cols)
    pts = np.concatenate([np.asarray(r.polygon, dtype=float) for r in scene.rooms])
    (x0, y0), (x1, y1) = pts.min(axis=0) - 0.3, pts.max(axis=0) + 0.3
    width = 3.2
    fig, axes = plt.subplots(rows, cols, figsize=(width * cols, width * rows * (y1 - y0) / (x1 - x0) + 0.6),
                             dpi=110, squeeze=False)
    for ax in axes.flat[len(subs):]:
        ax.axis("off")
    for k, (ax, s) in enumerate(zip(axes.flat, subs)):
        draw_scene(ax, scene, label_rooms=False)
        for j in range(k):
            p = np.asarray(subs[j]["path"], dtype=float).reshape(-1, 2)
            if len(p):
                ax.plot(p[:, 0], p[:, 1], color="0.55", lw=0.9, ls=":", zorder=6)
        p = np.asarray(s["path"], dtype=float).reshape(-1, 2)
        colour = _PATH_COLOURS[k % len(_PATH_COLOURS)]
        if len(p):
            ax.plot(p[:, 0], p[:, 1], color=colour, lw=1.6, zorder=8)
            ax.plot(*p[0], "o", color=colour, ms=4, zorder=9)
            ax.plot(*p[-1], "s" if s["success"] else "x", color=colour, ms=5, mew=1.5, zorder=9)
        for o in scene.objects:
            if o.category == s["category"]:
                ax.add_patch(Circle(o.center, 0.55, fill=False, ec=colour, lw=1.2, ls="--", zorder=7))
        nodes = np.asarray(s.get("nodes") or [], dtype=float).reshape(-1, 2)
        if len(nodes):
            ids = s.get("node_ids") or range(len(nodes))  # the edges name the graph's node ids
            index = {int(i): n for i, n in zip(ids, nodes)}
            for u, v in s.get("edges") or []:
                if u in index and v in index:
                    ax.plot([index[u][0], index[v][0]], [index[u][1], index[v][1]], color="k", lw=0.5, alpha=0.7,
                            zorder=10)
            ax.plot(nodes[:, 0], nodes[:, 1], "o", ms=2.5, mfc="w", mec="k", mew=0.6, zorder=11)
        verdict = f"SPL {s['spl']:.2f}" if s["success"] else "failed"
        ax.set_title(f"{k + 1}. {s['category'].replace('_', ' ')}: {verdict}, {len(nodes)} nodes", fontsize=8)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title or f"sequence {record.get('id')}", fontsize=9)
    fig.tight_layout()
    out = Path(out)
    atomic_write_png(out, fig)
    plt.close(fig)
    return out
