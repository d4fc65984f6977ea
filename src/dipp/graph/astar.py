"""Grid search and grid geometry for the topological graph: A* on boolean grids, the same search from
many sources at once (bounded Dijkstra, in C), coarse grids for fast edge checks, and
straight-segment visibility.

Grids follow dipp.sim.grid: cell (row, col), row = y. A* moves in 8 directions (cost 1 or sqrt 2 in
cells) and never cuts a corner: a diagonal move needs both of its orthogonal neighbours free, so a
path never squeezes between two blocked cells that touch at a corner.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from dipp.geometry.grid import GridSpec

SQRT2 = math.sqrt(2.0)


@dataclass(frozen=True)
class GridPath:
    """A path on a grid: the cells (K, 2) as (row, col) from start to goal, and its length in cells."""

    cells: np.ndarray
    cost: float


def octile(a, b) -> float:
    """The 8-connected grid distance (in cells) between two cells: A*'s admissible heuristic."""
    dr, dc = abs(int(a[0]) - int(b[0])), abs(int(a[1]) - int(b[1]))
    return (dr + dc) + (SQRT2 - 2.0) * min(dr, dc)


def _check_cell(free: np.ndarray, rc, what: str) -> tuple[int, int]:
    r, c = int(rc[0]), int(rc[1])
    if not (0 <= r < free.shape[0] and 0 <= c < free.shape[1]):
        raise ValueError(f"astar: {what} cell {(r, c)} lies outside the grid of shape {free.shape}")
    return r, c


def astar(free: np.ndarray, start, goal, max_cost: float = math.inf) -> GridPath | None:
    """Shortest 8-connected path from ``start`` to ``goal`` over the True cells of ``free``.

    Returns None when no path exists or when every path is longer than ``max_cost`` cells: the search
    stops as soon as the smallest f = g + h left in the queue exceeds the bound, so a hopeless check
    only explores the ellipse of cells that could still lie on a short enough path.
    """
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise ValueError(f"astar: free must be a 2-D grid, got shape {free.shape}")
    s = _check_cell(free, start, "start")
    g = _check_cell(free, goal, "goal")
    if not (free[s] and free[g]):
        return None
    if s == g:
        return GridPath(np.array([s], dtype=np.int64), 0.0)
    if octile(s, g) > max_cost:
        return None
    # A False border lets the inner loop skip bounds checks; bytes index faster than numpy in a loop.
    h_, w_ = free.shape
    w2 = w_ + 2
    padded = np.zeros((h_ + 2, w2), dtype=np.uint8)
    padded[1:-1, 1:-1] = free
    ok = padded.tobytes()
    n = len(ok)
    start_i, goal_i = (s[0] + 1) * w2 + s[1] + 1, (g[0] + 1) * w2 + g[1] + 1
    gr, gc = g[0] + 1, g[1] + 1
    straight = (1, -1, w2, -w2)
    # diagonal offset and the two orthogonal offsets it needs free
    diagonal = ((w2 + 1, w2, 1), (w2 - 1, w2, -1), (-w2 + 1, -w2, 1), (-w2 - 1, -w2, -1))
    best = [math.inf] * n
    parent = [-1] * n
    closed = bytearray(n)
    best[start_i] = 0.0
    bound = max_cost + 1e-9
    k = SQRT2 - 2.0
    heap = [(octile(s, g), 0.0, start_i)]
    while heap:
        f, gcost, i = heapq.heappop(heap)
        if closed[i]:
            continue
        if f > bound:
            return None
        if i == goal_i:
            return GridPath(_trace(parent, i, w2), gcost)
        closed[i] = 1
        for d in straight:
            j = i + d
            if ok[j] and not closed[j]:
                ng = gcost + 1.0
                if ng < best[j]:
                    best[j] = ng
                    parent[j] = i
                    dr, dc = abs(j // w2 - gr), abs(j % w2 - gc)
                    heapq.heappush(heap, (ng + dr + dc + k * (dr if dr < dc else dc), ng, j))
        for d, a, b in diagonal:
            j = i + d
            if ok[j] and not closed[j] and ok[i + a] and ok[i + b]:
                ng = gcost + SQRT2
                if ng < best[j]:
                    best[j] = ng
                    parent[j] = i
                    dr, dc = abs(j // w2 - gr), abs(j % w2 - gc)
                    heapq.heappush(heap, (ng + dr + dc + k * (dr if dr < dc else dc), ng, j))
    return None


def _trace(parent: list[int], i: int, w2: int) -> np.ndarray:
    out = []
    while i >= 0:
        out.append((i // w2 - 1, i % w2 - 1))
        i = parent[i]
    return np.array(out[::-1], dtype=np.int64)


# ------------------------------------------------------------------------------- many sources at once
@dataclass(frozen=True)
class GridGraph:
    """The moves of ``astar`` as a sparse graph: one vertex per free cell (``index`` maps a cell to
    its vertex, -1 when blocked; ``cells`` the other way), costs 1 and sqrt 2 in cells."""

    matrix: csr_matrix
    index: np.ndarray
    cells: np.ndarray


def grid_graph(free: np.ndarray) -> GridGraph:
    free = np.asarray(free, dtype=bool)
    if free.ndim != 2:
        raise ValueError(f"grid_graph: free must be a 2-D grid, got shape {free.shape}")
    h, w = free.shape
    index = np.full(free.shape, -1, dtype=np.int64)
    cells = np.argwhere(free)
    index[cells[:, 0], cells[:, 1]] = np.arange(len(cells))
    src, dst, cost = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        r0, r1 = 0, h - dr
        c0, c1 = max(0, -dc), w - max(0, dc)
        a = free[r0:r1, c0:c1] & free[r0 + dr:r1 + dr, c0 + dc:c1 + dc]
        if dr and dc:  # no corner cutting: both orthogonal neighbours free
            a &= free[r0 + dr:r1 + dr, c0:c1] & free[r0:r1, c0 + dc:c1 + dc]
        rr, cc = np.nonzero(a)
        src.append(index[rr + r0, cc + c0])
        dst.append(index[rr + r0 + dr, cc + c0 + dc])
        cost.append(np.full(len(rr), SQRT2 if dr and dc else 1.0))
    i, j, c = np.concatenate(src), np.concatenate(dst), np.concatenate(cost)
    n = len(cells)
    matrix = csr_matrix((np.concatenate([c, c]), (np.concatenate([i, j]), np.concatenate([j, i]))), shape=(n, n))
    return GridGraph(matrix, index, cells)


def bounded_paths(graph: GridGraph, sources, limit: float) -> tuple[np.ndarray, np.ndarray]:
    """Shortest 8-connected path lengths (in cells) from each source cell (S, 2) to every free cell,
    as ``astar`` measures them, searched only up to ``limit`` (farther cells: inf), and the
    predecessor array for ``grid_path``: (dist (S, V), predecessors (S, V))."""
    src = graph.index[tuple(np.asarray(sources, dtype=np.int64).reshape(-1, 2).T)]
    if np.any(src < 0):
        raise ValueError("bounded_paths: every source must be a free cell")
    dist, pred = dijkstra(graph.matrix, directed=True, indices=src, limit=limit, return_predecessors=True)
    return dist, pred


def grid_path(graph: GridGraph, predecessors: np.ndarray, target) -> np.ndarray:
    """Cells (K, 2) from the source of ``predecessors`` (one row of bounded_paths') to ``target``."""
    v = int(graph.index[int(target[0]), int(target[1])])
    out = []
    while v >= 0:
        out.append(v)
        v = int(predecessors[v])
    return graph.cells[out[::-1]]


# ------------------------------------------------------------------------------------ coarse grids
def coarse_spec(spec: GridSpec, factor: int) -> GridSpec:
    """The grid with the same origin and ``factor`` times larger cells, covering ``spec`` entirely."""
    factor = int(factor)
    if factor < 1:
        raise ValueError(f"coarse_spec: factor must be >= 1, got {factor}")
    rows, cols = -(-spec.shape[0] // factor), -(-spec.shape[1] // factor)
    return GridSpec(spec.origin, spec.resolution * factor, (rows, cols))


def block_fraction(mask: np.ndarray, factor: int) -> np.ndarray:
    """Fraction of True cells in each ``factor`` x ``factor`` block (cells past the edge count False)."""
    mask = np.asarray(mask)
    if mask.ndim != 2:
        raise ValueError(f"block_fraction: mask must be 2-D, got shape {mask.shape}")
    factor = int(factor)
    if factor < 1:
        raise ValueError(f"block_fraction: factor must be >= 1, got {factor}")
    if factor == 1:
        return mask.astype(np.float32)
    rows, cols = -(-mask.shape[0] // factor), -(-mask.shape[1] // factor)
    padded = np.zeros((rows * factor, cols * factor), dtype=np.uint16 if factor * factor < 2 ** 16 else np.uint32)
    padded[:mask.shape[0], :mask.shape[1]] = mask
    # integer sums (exact), one strided slice at a time: several times faster than summing the
    # (rows, f, cols, f) view along its short axes
    across = padded[:, 0::factor].copy()
    for k in range(1, factor):
        across += padded[:, k::factor]
    total = across[0::factor].copy()
    for k in range(1, factor):
        total += across[k::factor]
    return total.astype(np.float32) / (factor * factor)


def coarsen(mask: np.ndarray, factor: int, min_fraction: float) -> np.ndarray:
    """A coarse boolean grid: a block is True when at least ``min_fraction`` of its cells are."""
    if not 0.0 < min_fraction <= 1.0:
        raise ValueError(f"coarsen: min_fraction must be in (0, 1], got {min_fraction}")
    # The small tolerance keeps "all cells" (1.0) exact despite float32 means.
    return block_fraction(mask, factor) >= min_fraction - 1e-6


def nearest_free(free: np.ndarray, rc, radius: int) -> tuple[int, int] | None:
    """The free cell nearest (Euclidean) to ``rc`` within a square of ``radius`` cells, or None.
    ``rc`` may lie outside the grid."""
    r, c = int(rc[0]), int(rc[1])
    h, w = free.shape
    if 0 <= r < h and 0 <= c < w and free[r, c]:
        return r, c
    r0, r1, c0, c1 = max(0, r - radius), min(h, r + radius + 1), max(0, c - radius), min(w, c + radius + 1)
    if r0 >= r1 or c0 >= c1:
        return None
    rr, cc = np.nonzero(free[r0:r1, c0:c1])
    if rr.size == 0:
        return None
    d2 = (rr + r0 - r) ** 2 + (cc + c0 - c) ** 2
    k = int(np.argmin(d2))  # argmin keeps the first of equals: a deterministic choice
    return int(rr[k] + r0), int(cc[k] + c0)


# ------------------------------------------------------------------------------- straight segments
def segment_cells(spec: GridSpec, a, b) -> np.ndarray:
    """Cells (K, 2) that a straight world segment from ``a`` to ``b`` crosses, sampled every half cell
    (a sample on every cell the segment spends at least half a cell in)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    n = max(2, int(math.ceil(float(np.hypot(*(b - a))) / (spec.resolution / 2))) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    return spec.world_to_cell(a + t * (b - a))


def polyline_cells(spec: GridSpec, path) -> np.ndarray:
    """Cells (K, 2) along a world polyline (P, 2), every segment sampled at least every half cell."""
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    if len(path) < 2:
        return spec.world_to_cell(path)
    seg = path[1:] - path[:-1]
    longest = float(np.max(np.hypot(seg[:, 0], seg[:, 1])))
    n = max(2, int(math.ceil(longest / (spec.resolution / 2))) + 1)
    t = np.linspace(0.0, 1.0, n)[None, :, None]
    return spec.world_to_cell(path[:-1, None, :] + t * seg[:, None, :]).reshape(-1, 2)


def segment_clear(mask: np.ndarray, spec: GridSpec, a, b, outside: bool = False) -> bool:
    """Whether every cell along the segment from ``a`` to ``b`` (sampled as ``segment_cells`` does)
    is True in ``mask``; cells off the grid count as ``outside``."""
    return bool(pairs_clear(mask, spec, np.asarray(a, dtype=float)[None], np.asarray(b, dtype=float)[None],
                            outside)[0])


def pairs_clear(mask: np.ndarray, spec: GridSpec, a, b, outside: bool = False) -> np.ndarray:
    """``segment_clear`` for many segments a[i] -> b[i] (P, 2) at once: (P,) bool. Each segment is
    sampled exactly as it would be alone, so a verdict never depends on the batch."""
    a = np.asarray(a, dtype=float).reshape(-1, 2)
    b = np.asarray(b, dtype=float).reshape(-1, 2)
    if len(a) == 0:
        return np.zeros(0, dtype=bool)
    length = np.hypot(*(b - a).T)
    count = np.maximum(2, np.ceil(length / (spec.resolution / 2)).astype(np.int64) + 1)
    k = np.arange(int(count.max()))[None, :]
    t = np.minimum(k / (count[:, None] - 1), 1.0)[..., None]  # samples past a segment's end repeat it
    cells = spec.world_to_cell(a[:, None, :] + t * (b - a)[:, None, :])  # (P, n, 2)
    inside = spec.contains_cell(cells)
    rows = np.clip(cells[..., 0], 0, spec.shape[0] - 1)
    cols = np.clip(cells[..., 1], 0, spec.shape[1] - 1)
    return np.where(inside, mask[rows, cols], outside).all(axis=1)


def segments_clear(mask: np.ndarray, spec: GridSpec, a, points, outside: bool = False) -> np.ndarray:
    """``segment_clear`` from one point ``a`` to each of ``points`` (N, 2), vectorised: (N,) bool."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    return pairs_clear(mask, spec, np.broadcast_to(np.asarray(a, dtype=float), points.shape), points, outside)
