"""Episode pictures in the style of the paper's Fig. 5: the agent's first-person view, its map with
the trajectory, and the generated topological potential Û_topo as a green heatmap with the graph
(yellow nodes, their edges) on top; per step into a GIF or MP4, and a summary PNG of a few steps,
each with a legend of every mark and colour.

``EpisodeRecorder.add(observation, agent)`` keeps, per step, what the pictures need (the RGB frame,
the map crop as a picture, the explored / obstacle cells of that crop, the agent's latest Û_topo on
its own coarse grid, the graph's nodes and edges, the pose and the current target), so memory stays
at a few hundred kB a step; the panels are drawn when saving, all on one world-anchored box (the
union of what the map had seen), so every frame has the same size and placement.

``record_episode(env, agent, episode, ...)`` runs one episode while recording and writes the video
and the summary. GIFs need only imageio; MP4 needs the imageio-ffmpeg package (a project dependency),
and a clear error says so when it is missing. North is up in every picture.
"""

from __future__ import annotations

import importlib.util
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from skimage.draw import disk as draw_disk
from skimage.draw import line as draw_line
from skimage.draw import polygon as draw_polygon

from dipp.categories import CATEGORIES
from dipp.viz.map_plot import (
    AGENT_RGB,
    EXPLORED_RGB,
    GOAL_OUTLINE_RGB,
    OBSTACLE_RGB,
    TRAIL_RGB,
    UNEXPLORED_RGB,
    crop_box,
    fit_height,
    map_rgb,
)
from dipp.viz.palette import CATEGORY_COLORS

NODE_RGB = (255, 214, 0)  # the paper's yellow dots
NODE_EDGE_RGB = (60, 50, 0)
EDGE_RGB = (250, 250, 210)
TARGET_RGB = (230, 30, 30)
_HEAT_LUT: np.ndarray | None = None


def heat_lut() -> np.ndarray:
    """(256, 3) uint8: matplotlib's "Greens", the paper's heatmap colours."""
    global _HEAT_LUT
    if _HEAT_LUT is None:
        from matplotlib import colormaps

        _HEAT_LUT = (colormaps["Greens"](np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(np.uint8)
    return _HEAT_LUT


@dataclass(frozen=True)
class StepRecord:
    """What one step's pictures are drawn from (map cells in world-anchored absolute indices:
    absolute cell (r, c) covers y in [r, r + 1) x res and x in [c, c + 1) x res)."""

    step: int
    rgb: np.ndarray  # (H, W, 3) first-person view
    map_img: np.ndarray  # (rows, cols, 3) map_rgb of the crop, north up, 1 pixel per cell
    top: int  # absolute row just north of the crop (exclusive)
    left: int  # absolute column of the crop's west edge
    explored: np.ndarray  # packed bits of the crop's explored cells (rows, cols), south row first
    obstacle: np.ndarray  # packed bits of its obstacle cells
    shape: tuple[int, int]
    resolution: float
    pose: tuple[float, float, float]
    u_topo: np.ndarray | None  # (S, S) float16 on its grid, or None
    field_origin: tuple[float, float] | None
    field_resolution: float | None
    nodes: np.ndarray  # (N, 2) world metres
    edges: np.ndarray  # (E, 2, 2) world metres, segment ends
    target: tuple[float, float] | None
    label: str


def _snapshot_graph(agent) -> tuple[np.ndarray, np.ndarray]:
    graph = getattr(agent, "graph", None)
    if graph is None or graph.num_nodes == 0:
        return np.zeros((0, 2)), np.zeros((0, 2, 2))
    ids = [int(i) for i in graph.ids]
    pos = graph.positions
    index = {i: k for k, i in enumerate(ids)}
    edges = np.array([[pos[index[u]], pos[index[v]]] for u, v in graph.graph.edges]).reshape(-1, 2, 2)
    return pos.copy(), edges


class EpisodeRecorder:
    """Records an episode step by step; writes a Fig. 5-style video and summary picture."""

    def __init__(self, goal: int | str | None = None, margin: int = 20, height: int = 240, every: int = 1,
                 max_frames: int = 1000):
        if margin < 0 or height < 32 or every < 1 or max_frames < 1:
            raise ValueError("EpisodeRecorder: need margin >= 0, height >= 32, every >= 1 and max_frames >= 1")
        self.goal = CATEGORIES.index(goal) if isinstance(goal, str) else goal
        self.margin, self.height, self.every, self.max_frames = margin, height, every, max_frames
        self.records: list[StepRecord] = []
        self._seen = 0

    def __len__(self) -> int:
        return len(self.records)

    # ------------------------------------------------------------------------------------ recording
    def add(self, observation: dict[str, Any], agent, label: str | None = None) -> None:
        """Record the step ``agent`` has just decided (call after ``agent.act(observation)``)."""
        self._seen += 1
        if (self._seen - 1) % self.every:
            return
        if len(self.records) >= self.max_frames:
            raise ValueError(f"EpisodeRecorder holds at most {self.max_frames} frames (use every= to thin them)")
        smap = agent.mapper.map
        goal = self.goal if self.goal is not None else getattr(agent, "goal_category", None)
        box = crop_box(smap, self.margin)
        r0, r1, c0, c1 = box
        spec = smap.spec
        base_r = round(spec.origin[1] / spec.resolution)
        base_c = round(spec.origin[0] / spec.resolution)
        pots = getattr(agent, "last_potentials", None)
        nodes, edges = _snapshot_graph(agent)
        target = getattr(agent, "target", None)
        steps = int(getattr(agent, "steps", self._seen))
        if label is None:
            parts = [getattr(agent, "name", "agent"), f"step {steps}"]
            if goal is not None:
                parts.append(f"goal {CATEGORIES[int(goal)]}")
            if hasattr(agent, "replans"):
                parts.append(f"replans {agent.replans}")
            if len(nodes):
                parts.append(f"nodes {len(nodes)}")
            label = " | ".join(parts)
        self.records.append(StepRecord(
            step=steps,
            rgb=np.asarray(observation["rgb"], dtype=np.uint8).copy(),
            map_img=map_rgb(smap, box, scale=1, goal=goal),
            top=base_r + r1, left=base_c + c0,
            explored=np.packbits(smap.explored[r0:r1, c0:c1]),
            obstacle=np.packbits(smap.obstacle[r0:r1, c0:c1]),
            shape=(r1 - r0, c1 - c0), resolution=spec.resolution,
            pose=tuple(float(v) for v in smap.trail[-1]) if smap.trail else (math.nan,) * 3,
            u_topo=None if pots is None else np.asarray(pots.u_topo, dtype=np.float16),
            field_origin=None if pots is None else tuple(pots.spec.origin),
            field_resolution=None if pots is None else float(pots.spec.resolution),
            nodes=nodes, edges=edges,
            target=None if target is None or isinstance(target, np.ndarray) and target.ndim == 2
            else (float(target[0]), float(target[1])),
            label=label,
        ))

    def legend(self) -> list[tuple[str, str, tuple[int, int, int]]]:
        """(label, mark, RGB) of every mark and colour the pictures use, the object categories as far
        as the last map shows them; mark is "patch", "triangle", "ring", "dot", "line" or "heat"."""
        out = [("unexplored", "patch", UNEXPLORED_RGB), ("explored", "patch", EXPLORED_RGB),
               ("obstacle", "patch", OBSTACLE_RGB), ("trajectory", "patch", TRAIL_RGB),
               ("agent, pointing where it faces", "triangle", AGENT_RGB),
               ("current target (node or goal estimate)", "ring", TARGET_RGB),
               ("graph node", "dot", NODE_RGB), ("graph edge", "line", EDGE_RGB),
               ("Û_topo, low to high", "heat", tuple(int(v) for v in heat_lut()[200])),
               ("goal object's outline", "patch", GOAL_OUTLINE_RGB)]
        if self.records:
            seen = {tuple(int(v) for v in c) for c in np.unique(self.records[-1].map_img.reshape(-1, 3), axis=0)}
            for name in CATEGORIES:
                rgb = tuple(round(255 * v) for v in CATEGORY_COLORS[name])
                if rgb in seen:
                    out.append((name.replace("_", " "), "patch", rgb))
        return out

    # ------------------------------------------------------------------------------------ drawing
    def _union(self) -> tuple[int, int, int, int]:
        """(top, left, bottom, right) absolute cells covering every record's crop."""
        top = max(r.top for r in self.records)
        left = min(r.left for r in self.records)
        bottom = min(r.top - r.shape[0] for r in self.records)
        right = max(r.left + r.shape[1] for r in self.records)
        return top, left, bottom, right

    def panels(self, k: int, scale: int = 2) -> dict[str, np.ndarray]:
        """The three panels of record ``k``: "view" (first person), "map" (map + trajectory) and
        "topo" (Û_topo heatmap + graph), the last two on the union box at ``scale`` px per cell."""
        rec = self.records[k]
        top, left, bottom, right = self._union()
        h, w = top - bottom, right - left
        y, x = top - rec.top, rec.left - left  # crop's offset in the union, rows from the north
        canvas = np.empty((h, w, 3), dtype=np.uint8)
        canvas[:] = UNEXPLORED_RGB
        canvas[y:y + rec.shape[0], x:x + rec.shape[1]] = rec.map_img
        explored = np.zeros((h, w), dtype=bool)
        obstacle = np.zeros((h, w), dtype=bool)
        n = rec.shape[0] * rec.shape[1]
        # stored south row first; flip to north-up like the picture
        explored[y:y + rec.shape[0], x:x + rec.shape[1]] = np.unpackbits(rec.explored)[:n].reshape(rec.shape)[::-1]
        obstacle[y:y + rec.shape[0], x:x + rec.shape[1]] = np.unpackbits(rec.obstacle)[:n].reshape(rec.shape)[::-1]
        topo = self._topo_panel(rec, top, left, h, w, explored, obstacle)
        big = np.repeat(np.repeat(canvas, scale, axis=0), scale, axis=1)
        topo = np.repeat(np.repeat(topo, scale, axis=0), scale, axis=1)
        to_px = _Pixels(top, left, rec.resolution, scale)
        _draw_agent(big, to_px, rec.pose)
        _draw_graph(topo, to_px, rec.nodes, rec.edges)
        if rec.target is not None:
            _draw_ring(topo, to_px, rec.target, 4 * scale, TARGET_RGB)
            _draw_ring(big, to_px, rec.target, 4 * scale, TARGET_RGB)
        _draw_agent(topo, to_px, rec.pose)
        return {"view": rec.rgb, "map": big, "topo": topo}

    def _topo_panel(self, rec: StepRecord, top: int, left: int, h: int, w: int, explored: np.ndarray,
                    obstacle: np.ndarray) -> np.ndarray:
        res = rec.resolution
        if rec.u_topo is None:
            heat = np.zeros((h, w), dtype=np.float32)
        else:
            # world centres of the canvas cells, north row first, sampled bilinearly on the field's grid
            ys = (top - np.arange(h) - 0.5) * res
            xs = (left + np.arange(w) + 0.5) * res
            assert rec.field_origin is not None and rec.field_resolution is not None
            fr = (ys - rec.field_origin[1]) / rec.field_resolution - 0.5
            fc = (xs - rec.field_origin[0]) / rec.field_resolution - 0.5
            rr, cc = np.meshgrid(fr, fc, indexing="ij")
            heat = ndimage.map_coordinates(rec.u_topo.astype(np.float32), [rr, cc], order=1, mode="nearest")
        img = heat_lut()[np.clip(np.rint(heat * 255), 0, 255).astype(np.uint8)]
        # unexplored space a little lighter, so the seen part of the house stands out
        img = np.where(explored[..., None], img, (0.6 * img + 0.4 * 255).astype(np.uint8))
        img[obstacle] = OBSTACLE_RGB
        return img

    def frame(self, k: int, scale: int = 2, legend: np.ndarray | None = None) -> np.ndarray:
        """One video frame: [view | map | Û_topo + graph] at a common height, with a caption above and
        the legend strip (``legend_strip`` of ``self.legend()``, drawn here when not given) below."""
        p = self.panels(k, scale)
        hgt = self.height
        row = np.concatenate([fit_height(p["view"], hgt), _pad(4, hgt), fit_height(p["map"], hgt), _pad(4, hgt),
                              fit_height(p["topo"], hgt)], axis=1)
        if legend is None or legend.shape[1] != row.shape[1]:
            legend = legend_strip(self.legend(), row.shape[1])
        return np.concatenate([_caption(self.records[k].label, row.shape[1]), row, legend], axis=0)

    def frames(self, scale: int = 2) -> list[np.ndarray]:
        """Every frame, each with the episode's whole legend, so all have one size."""
        if not self.records:
            return []
        first = self.frame(0, scale)
        legend = legend_strip(self.legend(), first.shape[1])  # one for all: the same box, the same width
        return [first, *(self.frame(k, scale, legend) for k in range(1, len(self.records)))]

    # ------------------------------------------------------------------------------------- writing
    def save_video(self, path: str | Path, fps: float = 5.0, scale: int = 2) -> Path:
        """Write the frames as a GIF (``.gif``) or an MP4 (``.mp4``, needs imageio-ffmpeg)."""
        import imageio.v3 as iio

        path = Path(path)
        if fps <= 0:
            raise ValueError(f"fps must be positive, got {fps}")
        suffix = path.suffix.lower()
        if suffix not in (".gif", ".mp4"):
            raise ValueError(f"{path}: the video must end in .gif or .mp4")
        if not self.records:
            raise ValueError("no frames recorded")
        if suffix == ".mp4" and not mp4_available():
            raise RuntimeError(f"{path}: writing MP4 needs the imageio-ffmpeg package (pip install imageio-ffmpeg); "
                               "a .gif needs nothing more")
        frames = np.stack(self.frames(scale))
        if suffix == ".gif":
            iio.imwrite(path, frames, extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            # H.264 wants sides that are multiples of 16 (imageio-ffmpeg would rescale, with a warning)
            h, w = frames.shape[1:3]
            frames = np.pad(frames, ((0, 0), (0, -h % 16), (0, -w % 16), (0, 0)), constant_values=255)
            iio.imwrite(path, frames, extension=".mp4", plugin="FFMPEG", fps=fps, codec="libx264")
        return path

    def summary_steps(self, columns: int = 4) -> list[int]:
        """Record indices for the summary: evenly spread from the first to the last."""
        n = len(self.records)
        if n == 0:
            return []
        return sorted({int(round(v)) for v in np.linspace(0, n - 1, min(columns, n))})

    def save_summary(self, path: str | Path, records: Sequence[int] | None = None, columns: int = 4,
                     title: str | None = None, dpi: int = 120, scale: int = 2) -> Path:
        """The Fig. 5-style summary PNG: one column per chosen step, rows the first-person view, the
        map with the trajectory and Û_topo with the graph, and a legend of every mark and colour (the
        map gets a row of its own rather than Fig. 5's inset, which is too small to read)."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        if not self.records:
            raise ValueError("no frames recorded")
        ks = list(records) if records is not None else self.summary_steps(columns)
        if not ks or any(not 0 <= k < len(self.records) for k in ks):
            raise ValueError(f"record indices must lie in 0..{len(self.records) - 1}, got {ks}")
        fig, axes = plt.subplots(3, len(ks), figsize=(3.4 * len(ks), 8.4), squeeze=False)
        for j, k in enumerate(ks):
            p = self.panels(k, scale)
            axes[0, j].imshow(p["view"])
            axes[0, j].set_title(f"step {self.records[k].step}", fontsize=10)
            axes[1, j].imshow(p["map"])
            axes[2, j].imshow(p["topo"])
            for ax in axes[:, j]:
                ax.set_xticks([])
                ax.set_yticks([])
        for ax, label in zip(axes[:, 0], ("first-person view", "map + trajectory", "Û_topo + graph"), strict=True):
            ax.set_ylabel(label, fontsize=9)
        fig.suptitle(title or self.records[-1].label, fontsize=10)
        handles = _legend_handles(self.legend())
        fig.legend(handles=handles, loc="lower center", ncol=min(len(handles), 5), fontsize=8, frameon=False)
        fig.tight_layout(rect=(0, 0.06 + 0.02 * ((len(handles) - 1) // 5), 1, 1))
        path = Path(path)
        fig.savefig(path, dpi=dpi)
        plt.close(fig)
        return path


def mp4_available() -> bool:
    return importlib.util.find_spec("imageio_ffmpeg") is not None


def record_episode(env, agent, episode, video: str | Path | None = None, summary: str | Path | None = None,
                   fps: float = 5.0, every: int = 1, columns: int = 4) -> tuple[dict[str, Any], EpisodeRecorder]:
    """Run one episode of ``agent`` in ``env`` while recording it; write the video and the summary
    where asked. Returns the last step's info and the recorder."""
    obs, info = env.reset(options={"episode": episode})
    agent.reset(episode)
    rec = EpisodeRecorder(every=every)
    while True:
        action = agent.act(obs)
        rec.add(obs, agent)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    outcome = "success" if info["success"] else "failure"
    title = (f"{getattr(agent, 'name', 'agent')} on {episode.episode_id}: find {episode.object_category}, {outcome} "
             f"after {info['steps']} steps, {info['path_length']:.1f} m")
    if video is not None:
        rec.save_video(video, fps)
    if summary is not None:
        rec.save_summary(summary, columns=columns, title=title)
    return info, rec


# -------------------------------------------------------------------------------------- drawing kit
@dataclass(frozen=True)
class _Pixels:
    """World metres -> (row, col) pixels of a union-box canvas drawn at ``scale`` px per cell."""

    top: int
    left: int
    resolution: float
    scale: int

    def __call__(self, xy) -> tuple[float, float]:
        x, y = float(xy[0]), float(xy[1])
        return (self.top - y / self.resolution) * self.scale, (x / self.resolution - self.left) * self.scale


def _draw_agent(img: np.ndarray, to_px: _Pixels, pose) -> None:
    x, y, yaw = pose
    if not math.isfinite(x):
        return
    pr, pc = to_px((x, y))
    size = 4.0 * to_px.scale
    angles = np.array([0.0, 2.5, -2.5]) + yaw
    lengths = np.array([1.6, 1.0, 1.0]) * size
    # rows grow southwards on the canvas, so a northward heading is a negative row step
    rr, cc = draw_polygon(pr - lengths * np.sin(angles), pc + lengths * np.cos(angles), shape=img.shape[:2])
    img[rr, cc] = AGENT_RGB


def _draw_ring(img: np.ndarray, to_px: _Pixels, xy, radius: float, rgb) -> None:
    r, c = to_px(xy)
    outer = draw_disk((r, c), radius + 1.5, shape=img.shape[:2])
    keep = np.hypot(outer[0] - r, outer[1] - c) >= radius - 1.0
    img[outer[0][keep], outer[1][keep]] = rgb


def _draw_graph(img: np.ndarray, to_px: _Pixels, nodes: np.ndarray, edges: np.ndarray) -> None:
    h, w = img.shape[:2]
    for a, b in edges:
        (r0, c0), (r1, c1) = to_px(a), to_px(b)
        rr, cc = draw_line(int(round(r0)), int(round(c0)), int(round(r1)), int(round(c1)))
        ok = (rr >= 0) & (rr < h) & (cc >= 0) & (cc < w)
        img[rr[ok], cc[ok]] = EDGE_RGB
    radius = 2.5 * to_px.scale
    for xy in nodes:
        centre = to_px(xy)
        img[draw_disk(centre, radius + 1.2, shape=(h, w))] = NODE_EDGE_RGB
        img[draw_disk(centre, radius, shape=(h, w))] = NODE_RGB


def _pad(width: int, height: int) -> np.ndarray:
    return np.full((height, width, 3), 255, dtype=np.uint8)


def _caption(text: str, width: int, height: int = 18) -> np.ndarray:
    from PIL import Image, ImageDraw

    im = Image.new("RGB", (width, height), (255, 255, 255))
    ImageDraw.Draw(im).text((4, 3), text, fill=(0, 0, 0))
    return np.asarray(im, dtype=np.uint8)


def _legend_handles(entries) -> list:
    """Matplotlib legend handles drawn as the pictures draw each mark."""
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    def c(rgb):
        return np.asarray(rgb) / 255

    dark = c(NODE_EDGE_RGB)
    handles = []
    for label, mark, rgb in entries:
        if mark == "triangle":
            handles.append(Line2D([], [], ls="", marker=">", ms=9, mfc=c(rgb), mec=c(rgb), label=label))
        elif mark == "ring":
            handles.append(Line2D([], [], ls="", marker="o", ms=9, mfc="none", mec=c(rgb), mew=1.8, label=label))
        elif mark == "dot":
            handles.append(Line2D([], [], ls="", marker="o", ms=7, mfc=c(rgb), mec=dark, label=label))
        elif mark == "line":  # a pale line, shown on the heatmap's green as in the picture
            handles.append(Line2D([], [], color=c(rgb), lw=2.5, label=label,
                                  path_effects=_green_behind()))
        elif mark == "heat":
            handles.append(Patch(fc=c(heat_lut()[200]), ec=c(heat_lut()[40]), lw=3, label=label))
        else:
            handles.append(Patch(fc=c(rgb), ec="0.4", lw=0.4, label=label))
    return handles


def _green_behind():
    from matplotlib import patheffects

    return [patheffects.Stroke(linewidth=6, foreground=np.asarray(heat_lut()[200]) / 255), patheffects.Normal()]


def legend_strip(entries, width: int, row_height: int = 18) -> np.ndarray:
    """The legend as rows of marks and labels, ``width`` pixels wide, for the video's frames."""
    from matplotlib import font_manager
    from PIL import Image, ImageDraw, ImageFont

    # matplotlib's own font: PIL's built-in one has no Û
    font = ImageFont.truetype(font_manager.findfont("DejaVu Sans"), 11)
    items, rows, x = [], 0, 4
    for label, mark, rgb in entries:
        w = 20 + int(font.getlength(label)) + 14
        if x + w > width and x > 4:
            rows, x = rows + 1, 4
        items.append((x, rows, label, mark, rgb))
        x += w
    im = Image.new("RGB", (width, (rows + 1) * row_height + 2), (255, 255, 255))
    d = ImageDraw.Draw(im)
    for x, r, label, mark, rgb in items:
        y = r * row_height + 3
        box = (x, y, x + 12, y + 12)
        if mark == "triangle":
            d.polygon([(x, y), (x + 12, y + 6), (x, y + 12)], fill=rgb)
        elif mark == "ring":
            d.ellipse(box, outline=rgb, width=2)
        elif mark == "dot":
            d.ellipse((x + 2, y + 2, x + 10, y + 10), fill=rgb, outline=NODE_EDGE_RGB)
        elif mark == "line":
            d.rectangle(box, fill=tuple(int(v) for v in heat_lut()[200]))
            d.line((x, y + 6, x + 12, y + 6), fill=rgb, width=2)
        elif mark == "heat":
            for i in range(12):
                d.line((x + i, y, x + i, y + 12), fill=tuple(int(v) for v in heat_lut()[40 + 18 * i]))
        else:
            d.rectangle(box, fill=rgb, outline=(110, 110, 110))
        d.text((x + 18, y - 1), label, fill=(0, 0, 0), font=font)
    return np.asarray(im, dtype=np.uint8)
