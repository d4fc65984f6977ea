"""Top-down picture of a scene: rooms, walls, doors, objects by category, and optionally an
episode's start and success zone, a trajectory and ground-truth topological nodes."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.collections import PolyCollection  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from matplotlib.patches import Polygon as MplPolygon  # noqa: E402

from dipp.categories import CATEGORIES  # noqa: E402
from dipp.sim.scene import Scene, door_gap, object_corners  # noqa: E402
from dipp.viz.palette import OBSTACLE_COLOR, ROOM_COLORS, WALL_COLOR, category_color  # noqa: E402


def draw_scene(ax, scene: Scene, label_rooms: bool = True, objects: bool = True) -> None:
    """Draw rooms, walls, doors and (with ``objects``) objects on a matplotlib axis in world metres."""
    for room in scene.rooms:
        ax.add_patch(MplPolygon(room.polygon, closed=True, fc=ROOM_COLORS[room.type], ec="none", zorder=0))
        if label_rooms:
            c = room.shape.representative_point()
            ax.text(c.x, c.y, room.type.replace("_", " "), ha="center", va="center", fontsize=6,
                    color=(0.4, 0.4, 0.4), zorder=1)
    for line in scene.walls():
        xs, ys = line.xy
        ax.plot(xs, ys, color=WALL_COLOR, lw=2.0, solid_capstyle="projecting", zorder=3)
    for door in scene.doors:
        xs, ys = door_gap(scene, door).xy
        ax.plot(xs, ys, color=(0.75, 0.55, 0.3), lw=1.0, ls=":", zorder=3)
    if objects:
        draw_objects(ax, scene)


def draw_objects(ax, scene: Scene) -> None:
    """Object footprints, lowest first: one collection per layer (standing, stacked on another), so
    a house of 450,000 objects draws in seconds where one patch per object would take minutes."""
    objs = sorted(scene.objects, key=lambda o: o.elevation)
    if not objs:
        return
    corners = object_corners(tuple(objs))
    colors = {c: category_color(c) for c in {o.category for o in objs}}
    lifted = np.array([o.elevation > 0 for o in objs])
    for layer in (False, True):
        pick = np.flatnonzero(lifted == layer)
        if len(pick):
            ax.add_collection(PolyCollection(corners[pick], closed=True, edgecolors="k", linewidths=0.3,
                                             facecolors=[colors[objs[i].category] for i in pick],
                                             zorder=4 + layer), autolim=False)


def plot_scene(scene: Scene, out: str | Path, *, episode=None, zone: np.ndarray | None = None, zone_spec=None,
               trajectory: np.ndarray | None = None, nodes: np.ndarray | None = None,
               edges: Sequence[tuple[int, int]] = (), edge_paths: Sequence[np.ndarray] | None = None,
               title: str | None = None) -> Path:
    """Write a PNG of the scene. ``nodes`` are world (x, y) points, ``edges`` index pairs into them,
    drawn straight or, where given, along ``edge_paths`` (one (K, 2) world polyline per edge);
    ``zone`` a boolean grid placed by ``zone_spec`` (a GridSpec); ``trajectory`` (N, 2) world points."""
    xmin, ymin, xmax, ymax = scene.bounds()
    w, h = xmax - xmin, ymax - ymin
    fig, ax = plt.subplots(figsize=(min(12, 2 + w * 0.5), min(12, 1.5 + h * 0.5)), dpi=120)
    draw_scene(ax, scene, objects=False)  # objects last: the layout pass below need not draw them
    if zone is not None and zone_spec is not None:
        x0, y0 = zone_spec.origin
        r = zone_spec.resolution
        extent = (x0, x0 + zone.shape[1] * r, y0, y0 + zone.shape[0] * r)
        rgba = np.zeros(zone.shape + (4,))
        rgba[zone] = (0.1, 0.8, 0.2, 0.35)
        ax.imshow(rgba, origin="lower", extent=extent, zorder=2, interpolation="nearest")
    if nodes is not None and len(nodes):
        lines = edge_paths if edge_paths is not None else [nodes[[i, j]] for i, j in edges]
        for line in lines:
            ax.plot(line[:, 0], line[:, 1], color=(0.1, 0.3, 0.9), lw=1.2, zorder=6)
        ax.scatter(nodes[:, 0], nodes[:, 1], s=30, c=[(0.1, 0.3, 0.9)], edgecolors="w", zorder=7)
    if trajectory is not None and len(trajectory):
        ax.plot(trajectory[:, 0], trajectory[:, 1], color=(0.9, 0.6, 0.0), lw=1.2, zorder=8)
    if episode is not None:
        x, y = episode.start_position
        ax.annotate("", xy=(x + 0.5 * math.cos(episode.start_yaw), y + 0.5 * math.sin(episode.start_yaw)),
                    xytext=(x, y), arrowprops={"arrowstyle": "->", "color": "r", "lw": 1.5}, zorder=9)
        ax.plot([x], [y], "o", color="r", ms=5, zorder=9)
    present = sorted({o.category for o in scene.objects}, key=lambda c: (c not in CATEGORIES, c))
    handles = [Patch(fc=category_color(c), ec="k", lw=0.3, label=c.replace("_", " "))
               for c in present if c in CATEGORIES]
    if any(c not in CATEGORIES for c in present):
        handles.append(Patch(fc=OBSTACLE_COLOR, ec="k", lw=0.3, label="other furniture"))
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1), fontsize=7, frameon=False)
    ax.set_xlim(xmin - 0.3, xmax + 0.3)
    ax.set_ylim(ymin - 0.3, ymax + 0.3)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"{scene.name}: {len(scene.rooms)} rooms, {scene.area():.0f} m²", fontsize=9)
    fig.tight_layout()
    draw_objects(ax, scene)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out)
    plt.close(fig)
    return out
