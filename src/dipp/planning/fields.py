"""The distance fields the FMM local planner reads again instead of marching (dipp.planning.fmm_local's
docstring says when): a march kept where it is exact (``Marched``, ``reused_field``), and a field kept
for a few steps while nothing mapped since lies near its path (``KeptField``). Pure functions over
the planner's window-sized arrays; the band a first march towards a target stops at; and the dilated
obstacles of the last window, kept for the next (``kept_dilation``).

A first march's band reaches FIRST_BAND_DETOUR times the straight line to the target (plus what a step
reads beyond the agent's distance, and the slack): most ways to a target near enough to be marched at
full resolution are that straight. A longer one is marched again with a band twice as far, and so
on (FIRST_BAND_TRIES bands, then whole): the failed bands cost about a third of the last."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

FIRST_BAND_DETOUR = 1.5
FIRST_BAND_TRIES = 3  # bands of 1, 2 and 4 times the first; then the march is whole


def straight_line(sources: np.ndarray, a, resolution: float) -> float:
    """The straight-line distance (m) from cell ``a`` to the nearest True cell of ``sources``; inf
    without one."""
    src = np.argwhere(sources)
    return float(np.hypot(src[:, 0] - a[0], src[:, 1] - a[1]).min()) * resolution if len(src) else np.inf


def first_march_band(line: float, extra: float) -> float:
    """The band (m) of a first march towards sources ``line`` metres away in straight line: that times
    FIRST_BAND_DETOUR, plus ``extra``."""
    return FIRST_BAND_DETOUR * line + extra


@dataclass(frozen=True)
class Marched:
    """A full-resolution march, kept so a later step may read it where it is exact."""

    key: tuple  # the target: stop_allowed, the goal cells, the stop zone
    window: tuple[int, int, int, int]  # map cells it covers
    trav: np.ndarray  # the traversable cells it was marched over
    sources: np.ndarray  # its sources
    dist: np.ndarray  # the field
    band: float | None  # how far (m) a banded march reached; None: everywhere


def embed(a: np.ndarray, window, box, fill) -> np.ndarray:
    """``a`` (of ``window``, map cells) placed in the larger ``box``, ``fill`` elsewhere."""
    if tuple(window) == tuple(box):
        return a
    out = np.full((box[1] - box[0], box[3] - box[2]), fill, dtype=a.dtype)
    out[window[0] - box[0]:window[1] - box[0], window[2] - box[2]:window[3] - box[2]] = a
    return out


def reused_field(m: Marched, window, trav: np.ndarray, sources: np.ndarray, a,
                 read_margin: float) -> np.ndarray | None:
    """``m``'s field on ``window`` (map cells) when a new march over ``trav`` from ``sources`` would give
    the same values wherever a step from ``a`` (window cells) reads, that is up to the agent's
    distance plus ``read_margin``; else None. It would when the sources are the same and every cell
    whose traversability changed (the window's edge included), and each neighbour of one, lay farther
    than that in ``m``: fast marching accepts cells in order of distance, and a cell's value comes from
    cells accepted before it. Cells ``m``'s window did not cover read inf: they lie beyond."""
    box = (min(m.window[0], window[0]), max(m.window[1], window[1]),
           min(m.window[2], window[2]), max(m.window[3], window[3]))
    if not np.array_equal(embed(m.sources, m.window, box, False), embed(sources, window, box, False)):
        return None
    old = embed(m.dist, m.window, box, np.inf)
    reads = float(old[a[0] + window[0] - box[0], a[1] + window[2] - box[2]]) + read_margin
    if not np.isfinite(reads) or (m.band is not None and reads > m.band):
        return None
    changed = np.argwhere(embed(m.trav, m.window, box, False) ^ embed(trav, window, box, False))
    if len(changed):
        h, w = old.shape
        for dr in (-1, 0, 1):  # each changed cell and its 8 neighbours
            for dc in (-1, 0, 1):
                rr, cc = np.clip(changed[:, 0] + dr, 0, h - 1), np.clip(changed[:, 1] + dc, 0, w - 1)
                if float(old[rr, cc].min()) <= reads:
                    return None
    return old[window[0] - box[0]:window[1] - box[0], window[2] - box[2]:window[3] - box[2]]


@dataclass
class KeptField:
    """A distance field kept for the steps after it was marched (dipp.planning.fmm_local's docstring)."""

    key: tuple  # the target it was marched to: stop_allowed, the goal cells, the stop zone
    window: tuple[int, int, int, int]  # map cells it covers
    dist: np.ndarray  # window-sized
    obstacle: np.ndarray  # the window's obstacle cells it was marched on
    collisions: int  # the collision map's version it was marched on
    reach: tuple[np.ndarray, tuple[int, int, int, int]]  # cells near its path (a mask of the box), the box
    valid: tuple[int, int, int, int]  # map cells where it holds (the fine square of a coarse-to-fine march)
    band: float | None = None  # how far (m) a banded march reached; None: everywhere
    age: int = 0  # steps it has been used for since

    @property
    def near(self) -> np.ndarray:
        return self.reach[0]

    @property
    def near_box(self) -> tuple[int, int, int, int]:
        return self.reach[1]


def descent_path(dist: np.ndarray, start) -> np.ndarray:
    """(K, 2) cells from ``start`` down the field ``dist`` to where it stops falling (a source, or the
    exit of a coarse-to-fine field's fine square), each step to the 8-neighbour of least distance."""
    h, w = dist.shape
    r, c = int(start[0]), int(start[1])
    path = [(r, c)]
    for _ in range(h * w):
        r0, c0 = max(r - 1, 0), max(c - 1, 0)
        nb = dist[r0:r + 2, c0:c + 2]
        k = int(np.argmin(nb))
        nr, nc = r0 + k // nb.shape[1], c0 + k % nb.shape[1]
        if not dist[nr, nc] < dist[r, c]:
            break
        r, c = nr, nc
        path.append((r, c))
    return np.array(path, dtype=int)


def path_reach(dist: np.ndarray, a, reach_cells: int) -> tuple[np.ndarray, tuple[int, int, int, int]]:
    """The cells within ``reach_cells`` of the path down ``dist`` from ``a``, as a mask of the path's
    box grown by that much (clipped to the field), and the box."""
    path = descent_path(dist, a)
    h, w = dist.shape
    r0, r1 = max(0, path[:, 0].min() - reach_cells), min(h, path[:, 0].max() + reach_cells + 1)
    c0, c1 = max(0, path[:, 1].min() - reach_cells), min(w, path[:, 1].max() + reach_cells + 1)
    on = np.ones((r1 - r0, c1 - c0), dtype=bool)
    on[path[:, 0] - r0, path[:, 1] - c0] = False
    return ndimage.distance_transform_edt(on) <= reach_cells, (r0, r1, c0, c1)


def kept_dilation(last: tuple, window: tuple[int, int, int, int], obstacle: np.ndarray, reach: int,
                  dilate) -> np.ndarray | None:
    """``dilate(obstacle)`` for ``window`` (map cells r0, r1, c0, c1; ``obstacle`` its cells), from
    ``last`` = (its window, obstacles, dilation): the same cells, recomputed only where they may differ.
    A cell's dilation reads the window's obstacles within ``reach`` cells of it, so a cell farther than
    that from every edge of the two windows' overlap (an edge both windows share aside) and from every
    obstacle changed since keeps the last value; the rest is dilated again, each box with ``reach``
    cells of context. None when the windows overlap too little to gain (dilate it whole). ``last``'s
    dilation is patched in place when the window is the same."""
    lw, lobst, lgrown = last
    (r0, r1, c0, c1), (l0, l1, k0, k1) = window, lw
    h, w = obstacle.shape
    # the overlap, then the cells of it (in the new window's frame) whose last value holds
    i0, i1, j0, j1 = max(r0, l0), min(r1, l1), max(c0, k0), min(c1, k1)
    if (i1 - i0) * (j1 - j0) * 2 < h * w or i1 <= i0 or j1 <= j0:
        return None
    R0 = i0 - r0 + (reach if r0 != l0 else 0)
    R1 = i1 - r0 - (reach if r1 != l1 else 0)
    C0 = j0 - c0 + (reach if c0 != k0 else 0)
    C1 = j1 - c0 - (reach if c1 != k1 else 0)
    if R1 <= R0 or C1 <= C0:
        return None
    if tuple(window) == tuple(lw):
        grown = lgrown
    else:
        grown = np.empty((h, w), dtype=bool)
        grown[R0:R1, C0:C1] = lgrown[R0 + r0 - l0:R1 + r0 - l0, C0 + c0 - k0:C1 + c0 - k0]
    boxes = [(0, R0, 0, w), (R1, h, 0, w), (R0, R1, 0, C0), (R0, R1, C1, w)]  # the frame round the kept part
    changed = np.argwhere(obstacle[i0 - r0:i1 - r0, j0 - c0:j1 - c0] ^ lobst[i0 - l0:i1 - l0, j0 - k0:j1 - k0])
    if len(changed):
        (a0, b0), (a1, b1) = changed.min(axis=0) + (i0 - r0, j0 - c0), changed.max(axis=0) + (i0 - r0 + 1, j0 - c0 + 1)
        boxes.append((max(0, a0 - reach), min(h, a1 + reach), max(0, b0 - reach), min(w, b1 + reach)))
    for p0, p1, q0, q1 in boxes:
        if p1 <= p0 or q1 <= q0:
            continue
        e0, e1, f0, f1 = max(0, p0 - reach), min(h, p1 + reach), max(0, q0 - reach), min(w, q1 + reach)
        grown[p0:p1, q0:q1] = dilate(obstacle[e0:e1, f0:f1])[p0 - e0:p1 - e0, q0 - f0:q1 - f0]
    return grown
