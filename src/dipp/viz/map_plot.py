"""Pictures of the agent's semantic map: one colour per channel, the agent and its trail; and a
per-step GIF of an episode.

``map_rgb`` is a plain numpy renderer (fast enough for a frame per step); ``save_map_png`` adds a
legend and metre axes with matplotlib; ``MapGifRecorder`` collects frames during an episode and
writes a GIF with imageio. North is up in every picture (row 0 of the map is its southern edge).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from skimage.draw import polygon as fill_polygon

from dipp.categories import (
    CATEGORIES,
    CH_EXPLORED,
    CH_FIRST_CATEGORY,
    CH_OBSTACLE,
    CH_PAST,
    GOAL_CATEGORIES,
    NUM_MAP_CHANNELS,
)
from dipp.mapping.mapper import SemanticMap
from dipp.viz.palette import CATEGORY_COLORS

UNEXPLORED_RGB = (255, 255, 255)
EXPLORED_RGB = (228, 232, 236)
OBSTACLE_RGB = (96, 96, 104)
TRAIL_RGB = (235, 90, 60)
AGENT_RGB = (20, 90, 220)
GOAL_OUTLINE_RGB = (255, 0, 160)


def _rgb255(c: Sequence[float]) -> np.ndarray:
    return np.asarray([round(255 * v) for v in c], dtype=np.uint8)


def _category_order() -> list[int]:
    """Categories drawn in this order: others first, goal classes last so they stay visible."""
    goals = [CATEGORIES.index(g) for g in GOAL_CATEGORIES]
    return [k for k in range(len(CATEGORIES)) if k not in goals] + goals


def crop_box(smap: SemanticMap, margin: int = 10) -> tuple[int, int, int, int]:
    """(row0, row1, col0, col1) of the map's explored, obstacle and trail cells plus a margin; the
    whole map when nothing is marked."""
    marked = (smap.data[CH_EXPLORED] | smap.data[CH_OBSTACLE] | smap.data[CH_PAST]).astype(bool)
    rows, cols = smap.data.shape[1:]
    if not marked.any():
        return 0, rows, 0, cols
    rr, cc = np.nonzero(marked)
    return (max(int(rr.min()) - margin, 0), min(int(rr.max()) + margin + 1, rows),
            max(int(cc.min()) - margin, 0), min(int(cc.max()) + margin + 1, cols))


def map_rgb(smap: SemanticMap, box: tuple[int, int, int, int] | None = None, scale: int = 2,
            goal: int | str | None = None, show_agent: bool = True) -> np.ndarray:
    """(h, w, 3) uint8 picture of a map, north up: white unexplored, light grey explored, dark grey
    obstacles, a colour per category (dipp.viz.palette), the trail in orange-red and the agent as a
    blue triangle pointing along its heading. ``box`` = (row0, row1, col0, col1) crops (default: the
    whole map); ``scale`` upsamples each cell to scale x scale pixels; ``goal`` outlines that
    category's cells in magenta."""
    data = smap.data
    if data.ndim != 3 or data.shape[0] != NUM_MAP_CHANNELS:
        raise ValueError(f"map data must be ({NUM_MAP_CHANNELS}, H, W), got {data.shape}")
    if scale < 1:
        raise ValueError(f"scale must be >= 1, got {scale}")
    r0, r1, c0, c1 = box or (0, data.shape[1], 0, data.shape[2])
    if not (0 <= r0 < r1 <= data.shape[1] and 0 <= c0 < c1 <= data.shape[2]):
        raise ValueError(f"crop box {box} does not fit a map of {data.shape[1:]} cells")
    d = data[:, r0:r1, c0:c1].astype(bool)
    img = np.empty(d.shape[1:] + (3,), dtype=np.uint8)
    img[:] = UNEXPLORED_RGB
    img[d[CH_EXPLORED]] = EXPLORED_RGB
    img[d[CH_OBSTACLE]] = OBSTACLE_RGB
    for k in _category_order():
        img[d[CH_FIRST_CATEGORY + k]] = _rgb255(CATEGORY_COLORS[CATEGORIES[k]])
    img[d[CH_PAST]] = TRAIL_RGB
    if goal is not None:
        k = CATEGORIES.index(goal) if isinstance(goal, str) else int(goal)
        cells = d[CH_FIRST_CATEGORY + k]
        inner = cells.copy()
        inner[1:-1, 1:-1] = cells[1:-1, 1:-1] & cells[:-2, 1:-1] & cells[2:, 1:-1] & cells[1:-1, :-2] & cells[1:-1, 2:]
        img[cells & ~inner] = GOAL_OUTLINE_RGB
    img = np.repeat(np.repeat(img, scale, axis=0), scale, axis=1)
    if show_agent and smap.trail:
        x, y, yaw = smap.trail[-1]
        # Agent position in (upsampled) pixel units of the crop, rows still south-up here.
        pc = ((x - smap.spec.origin[0]) / smap.spec.resolution - c0) * scale
        pr = ((y - smap.spec.origin[1]) / smap.spec.resolution - r0) * scale
        size = max(4.0, 4.0 * scale)  # about 20 cm: visible next to the 3 x 3 trail
        angles = np.array([0.0, 2.5, -2.5]) + yaw
        lengths = np.array([1.6, 1.0, 1.0]) * size
        rr, cc = fill_polygon(pr + lengths * np.sin(angles), pc + lengths * np.cos(angles), shape=img.shape[:2])
        img[rr, cc] = AGENT_RGB
    return img[::-1].copy()  # north up


def legend_entries(smap: SemanticMap) -> list[tuple[str, tuple[int, int, int]]]:
    """(label, RGB) of the channels present in a map, for a legend."""
    out = [("explored", EXPLORED_RGB), ("obstacle", OBSTACLE_RGB), ("trail", TRAIL_RGB), ("agent", AGENT_RGB)]
    for k in _category_order():
        if smap.data[CH_FIRST_CATEGORY + k].any():
            out.append((CATEGORIES[k], tuple(int(v) for v in _rgb255(CATEGORY_COLORS[CATEGORIES[k]]))))
    return out


def save_map_png(smap: SemanticMap, path: str | Path, title: str | None = None, goal: int | str | None = None,
                 margin: int = 10, dpi: int = 150) -> Path:
    """Write a picture of the map (cropped to what was seen) with world-metre axes and a legend."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    box = crop_box(smap, margin)
    img = map_rgb(smap, box, scale=1, goal=goal, show_agent=False)
    (x0, y0), res = smap.spec.origin, smap.spec.resolution
    r0, r1, c0, c1 = box
    extent = (x0 + c0 * res, x0 + c1 * res, y0 + r0 * res, y0 + r1 * res)
    fig, ax = plt.subplots(figsize=(7, 6))
    ax.imshow(img, extent=extent, interpolation="nearest")
    if smap.trail:
        x, y, yaw = smap.trail[-1]
        ax.annotate("", xy=(x + 0.4 * math.cos(yaw), y + 0.4 * math.sin(yaw)), xytext=(x, y),
                    arrowprops=dict(arrowstyle="-|>", color=np.asarray(AGENT_RGB) / 255, lw=2))
    handles = [Patch(fc=np.asarray(rgb) / 255, ec="k", lw=0.3, label=label) for label, rgb in legend_entries(smap)]
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=7, frameon=False)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title(title or f"semantic map, {len(smap.trail)} updates")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


class MapGifRecorder:
    """Collects one picture per step during an episode and writes them as a GIF.

    Frames are kept cropped to what each step's map had seen, anchored in absolute cells, so memory
    stays small; ``save`` pastes them into the union of their boxes, giving every frame the same
    size and placement even if the map was recentred in between."""

    def __init__(self, scale: int = 2, margin: int = 10, goal: int | str | None = None, max_frames: int = 2000):
        if scale < 1 or margin < 0 or max_frames < 1:
            raise ValueError("scale and max_frames must be >= 1 and margin >= 0")
        self.scale, self.margin, self.goal, self.max_frames = scale, margin, goal, max_frames
        self._frames: list[tuple[np.ndarray, int, int, np.ndarray | None]] = []

    def __len__(self) -> int:
        return len(self._frames)

    def add(self, smap: SemanticMap, rgb: np.ndarray | None = None) -> None:
        """Record the map now (and, optionally, the egocentric RGB frame to show beside it)."""
        if len(self._frames) >= self.max_frames:
            raise ValueError(f"MapGifRecorder holds at most {self.max_frames} frames")
        box = crop_box(smap, self.margin)
        img = map_rgb(smap, box, self.scale, self.goal)
        # Absolute cell of the box's north-west corner: world-anchored, so recentring cannot shift it.
        base_r = round(smap.spec.origin[1] / smap.spec.resolution) + box[1]
        base_c = round(smap.spec.origin[0] / smap.spec.resolution) + box[2]
        self._frames.append((img, base_r, base_c, None if rgb is None else np.asarray(rgb, dtype=np.uint8)))

    def frames(self) -> list[np.ndarray]:
        """Every frame at one common size (map on the left, RGB view on the right when given)."""
        if not self._frames:
            return []
        s = self.scale
        top = max(f[1] for f in self._frames)  # northmost edge (absolute row, exclusive)
        left = min(f[2] for f in self._frames)
        bottom = min(f[1] - f[0].shape[0] // s for f in self._frames)
        right = max(f[2] + f[0].shape[1] // s for f in self._frames)
        height, width = (top - bottom) * s, (right - left) * s
        out = []
        for img, base_r, base_c, rgb in self._frames:
            canvas = np.empty((height, width, 3), dtype=np.uint8)
            canvas[:] = UNEXPLORED_RGB
            y, x = (top - base_r) * s, (base_c - left) * s
            canvas[y:y + img.shape[0], x:x + img.shape[1]] = img
            if rgb is not None:
                canvas = np.concatenate([canvas, fit_height(rgb, height)], axis=1)
            out.append(canvas)
        if any(f[3] is None for f in self._frames) and any(f[3] is not None for f in self._frames):
            w = max(f.shape[1] for f in out)
            out = [np.pad(f, ((0, 0), (0, w - f.shape[1]), (0, 0)), constant_values=255) for f in out]
        return out

    def save(self, path: str | Path, fps: float = 5.0) -> Path:
        """Write the GIF (looping); raises ValueError when no frame was recorded."""
        import imageio.v3 as iio

        frames = self.frames()
        if not frames:
            raise ValueError("no frames recorded")
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        path = Path(path)
        iio.imwrite(path, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        return path


def fit_height(rgb: np.ndarray, height: int) -> np.ndarray:
    """An RGB frame resized (nearest neighbour) to a given height, keeping its aspect."""
    h, w = rgb.shape[:2]
    width = max(1, round(w * height / h))
    rows = np.minimum((np.arange(height) * h / height).astype(int), h - 1)
    cols = np.minimum((np.arange(width) * w / width).astype(int), w - 1)
    return rgb[rows][:, cols]
