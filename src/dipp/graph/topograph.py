"""The persistent topological graph G_t = (V_t, E_t) (paper Sec. IV-D-b).

At each replanning step all candidates, new and historical, are refined together:

1. DBSCAN merges close nodes into (support-weighted) centroids; DBSCAN's outliers stay as nodes.
   A cluster that holds historical nodes keeps the smallest of their ids, so ids are stable where a
   node persisted; a centroid that barely moved leaves the node where it was.
   Candidates and nodes that the map now shows too close to an obstacle move to free space within
   ``node_snap_m``, or go.
2. The edges are rebuilt as a Relative Neighbourhood Graph over the traversable map: a pair of nodes
   at most ``edge_max_length_m`` apart is a candidate edge only if a path exists that is at most k
   times their straight line (plus a small allowance for the coarse grid); it is an edge unless a
   third node is joined to both by shorter such paths. (With every pair in sight this is the
   Euclidean RNG; the plain Euclidean RNG would let a node behind a wall remove the only edge
   through a door.) A free straight segment is such a path; otherwise the pair's A* runs on a grid
   ``astar_downsample`` times coarser than the map, bounded by k times the straight line: all pairs
   of a step go into one multi-source search with that bound (scipy's Dijkstra, same moves and
   costs as ``astar``, identical lengths), which stops where every remaining path is too long.
3. Checked pairs are cached between nodes that did not move. A kept path stays valid while it
   crosses no coarse cell that has since become entirely blocked; a rejected pair is checked again
   when the free cells around it changed.

The graph lives in world metres, so it outlives the agent's map: saved per scene (JSON, format
``dipp-topograph/1``, written atomically) and loaded by a later episode, whose map starts blank.
Edges keep their validated paths in the file, so they persist until the new map contradicts them.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
from scipy.spatial import Delaunay, QhullError

from dipp.config import GraphConfig, from_dict, to_dict
from dipp.fileio import atomic_write_text
from dipp.graph.astar import (
    GridGraph,
    astar,
    bounded_paths,
    coarse_spec,
    grid_graph,
    grid_path,
    nearest_free,
    pairs_clear,
    polyline_cells,
    segment_clear,
    segments_clear,
)
from dipp.graph.candidates import Candidates, Traversability

GRAPH_FORMAT = "dipp-topograph/1"


class GraphFormatError(ValueError):
    """A graph file or dict that is not a valid ``dipp-topograph/1`` document."""

    def __init__(self, where: str, message: str):
        super().__init__(f"{where}: {message}")


# ------------------------------------------------------------------------------------ pure steps
def dbscan_labels(xy: np.ndarray, eps: float, min_samples: int) -> np.ndarray:
    """DBSCAN cluster labels of points (N, 2); -1 marks an outlier (noise).

    The textbook algorithm on a dense distance matrix (the graph has tens to hundreds of nodes, where
    this is far cheaper than a general-purpose implementation's setup), with scikit-learn's
    conventions: neighbours within ``eps`` inclusive, the point itself counted, points visited in
    index order, a border point labelled by the first cluster that reaches it.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(xy)
    if eps <= 0 or min_samples < 1:
        raise ValueError(f"dbscan_labels: need eps > 0 and min_samples >= 1, got {eps}, {min_samples}")
    labels = np.full(n, -1, dtype=np.int64)
    if n == 0:
        return labels
    near = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1]) <= eps
    core = near.sum(axis=1) >= min_samples
    cluster = 0
    for i in range(n):
        if labels[i] >= 0 or not core[i]:
            continue
        labels[i] = cluster
        stack = [i]
        while stack:
            p = stack.pop()
            for q in np.nonzero(near[p] & (labels < 0))[0]:
                labels[q] = cluster
                if core[q]:
                    stack.append(int(q))
        cluster += 1
    return labels


def relative_neighbourhood_graph(xy: np.ndarray) -> np.ndarray:
    """Edges (E, 2), i < j, of the Relative Neighbourhood Graph of points (N, 2): i-j is an edge unless
    some third point k is closer than |ij| to both i and j (lies in their lune), so the longest side
    of every triangle with a unique longest side goes."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    n = len(xy)
    if n < 2:
        return np.zeros((0, 2), dtype=np.int64)
    d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
    pairs = _delaunay_pairs(xy) if n > 64 else np.argwhere(np.triu(np.ones((n, n), dtype=bool), 1))
    keep = []
    # The RNG is a subgraph of the Delaunay triangulation, so for many points only its edges need the test.
    for chunk in np.array_split(pairs, max(1, len(pairs) // 4096 + 1)):
        if len(chunk) == 0:
            continue
        dij = d[chunk[:, 0], chunk[:, 1]]
        lune = np.maximum(d[chunk[:, 0]], d[chunk[:, 1]]) < dij[:, None] * (1 - 1e-9)
        keep.append(chunk[~lune.any(axis=1)])
    out = np.concatenate(keep) if keep else np.zeros((0, 2), dtype=np.int64)
    return out[np.lexsort((out[:, 1], out[:, 0]))].astype(np.int64)


def relative_neighbourhood_from_lengths(lengths: np.ndarray) -> np.ndarray:
    """Edges (E, 2), i < j, of the RNG under any symmetric length matrix (inf: no connection): i-j is
    an edge when its length is finite and no k has max(L_ik, L_jk) < L_ij. TopoGraph builds this
    for path lengths on the traversable map."""
    L = np.asarray(lengths, dtype=float)
    if L.ndim != 2 or L.shape[0] != L.shape[1]:
        raise ValueError(f"lengths must be a square matrix, got shape {L.shape}")
    L = L.copy()
    np.fill_diagonal(L, np.inf)
    pairs = np.argwhere(np.triu(np.isfinite(L), 1))
    keep = []
    for chunk in np.array_split(pairs, max(1, len(pairs) // 2048 + 1)):
        if len(chunk):
            lij = L[chunk[:, 0], chunk[:, 1]]
            lune = np.maximum(L[chunk[:, 0]], L[chunk[:, 1]]) < lij[:, None] * (1 - 1e-9)
            keep.append(chunk[~lune.any(axis=1)])
    out = np.concatenate(keep) if keep else np.zeros((0, 2), dtype=np.int64)
    return out.astype(np.int64).reshape(-1, 2)


def _delaunay_pairs(xy: np.ndarray) -> np.ndarray:
    try:
        tri = Delaunay(xy)
    except QhullError:  # all points on a line: test every pair
        n = len(xy)
        return np.argwhere(np.triu(np.ones((n, n), dtype=bool), 1))
    s = tri.simplices
    e = np.concatenate([s[:, [0, 1]], s[:, [1, 2]], s[:, [0, 2]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


# ------------------------------------------------------------------------------- edge validation
@dataclass(frozen=True)
class EdgeCheck:
    """Outcome of one edge test: whether a short enough path exists, its length (m) and the path as
    world points (K, 2) from one node to the other (empty when rejected); ``method`` is "line",
    "astar" or "none"."""

    ok: bool
    length: float
    path: np.ndarray
    method: str


class EdgeValidator:
    """Edge tests against one traversability snapshot; coarse grids are built on first need.

    ``check`` tests one pair (straight sight, else A*); ``check_many`` tests many with one bounded
    multi-source search on the same coarse grid, moves and costs (identical lengths, in C)."""

    def __init__(self, trav: Traversability, cfg: GraphConfig):
        self.trav, self.cfg = trav, cfg
        self._coarse: tuple | None = None
        self._graph: GridGraph | None = None
        self.astar_calls = 0  # single A* searches run
        self.batch_sources = 0  # sources of the multi-source searches run

    def _grids(self):
        if self._coarse is None:
            from scipy import ndimage

            f = self.cfg.astar_downsample
            spec = coarse_spec(self.trav.spec, f)
            # The small tolerance keeps "all cells" (1.0) exact despite float32 fractions.
            free = self.trav.block_fraction("free", f) >= self.cfg.astar_min_free_fraction - 1e-6
            blocked = self.trav.block_fraction("blocked", f) >= 1.0 - 1e-6
            # 4-connected components: exactly the cells that corner-safe 8-connected A* can link
            labels, _ = ndimage.label(free)
            integral = np.pad(free.astype(np.int64).cumsum(0).cumsum(1), ((1, 0), (1, 0)))
            self._coarse = (spec, free, blocked, labels, integral)
        return self._coarse

    def bound(self, a: np.ndarray, b: np.ndarray) -> float:
        """Longest path (m) an edge from ``a`` to ``b`` may take."""
        return self.cfg.edge_max_detour * float(np.hypot(b[0] - a[0], b[1] - a[1])) + self.cfg.edge_slack_m

    def _ends(self, a: np.ndarray, b: np.ndarray):
        """Coarse cells the two ends snap to, the metres that snapping adds, and the search budget in
        coarse cells; None when no path can be short enough."""
        spec, free, _, labels, _ = self._grids()
        snap = self.cfg.snap_radius_cells
        ca = nearest_free(free, spec.world_to_cell(a), snap)
        cb = nearest_free(free, spec.world_to_cell(b), snap)
        if ca is None or cb is None or labels[ca] != labels[cb]:
            return None
        pa, pb = spec.cell_to_world(ca), spec.cell_to_world(cb)
        ends = float(np.hypot(*(pa - a)) + np.hypot(*(pb - b)))
        budget = (self.bound(a, b) - ends) / spec.resolution
        return None if budget < 0 else (ca, cb, ends, budget)

    def _result(self, a, b, cost: float | None, ends: float, cells: np.ndarray | None, method: str) -> EdgeCheck:
        if cost is None:
            return EdgeCheck(False, math.inf, np.zeros((0, 2)), "none")
        spec = self._grids()[0]
        length = max(cost * spec.resolution + ends, float(np.hypot(*(b - a))))
        return EdgeCheck(True, length, np.vstack([a, spec.cell_to_world(cells), b]), method)

    def check(self, a, b) -> EdgeCheck:
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        if segment_clear(self.trav.free, self.trav.spec, a, b):
            return EdgeCheck(True, float(np.hypot(*(b - a))), np.stack([a, b]), "line")
        ends = self._ends(a, b)
        if ends is None:
            return self._result(a, b, None, 0.0, None, "none")
        ca, cb, snap_m, budget = ends
        self.astar_calls += 1
        path = astar(self._grids()[1], ca, cb, max_cost=budget)
        if path is None:
            return self._result(a, b, None, 0.0, None, "none")
        return self._result(a, b, path.cost, snap_m, path.cells, "astar")

    def check_many(self, pairs: list[tuple[np.ndarray, np.ndarray]]) -> list[EdgeCheck]:
        """``check`` for pairs already known not to be in straight sight, all searches at once."""
        out: list[EdgeCheck | None] = [None] * len(pairs)
        todo = []
        for k, (a, b) in enumerate(pairs):
            ends = self._ends(a, b)
            if ends is None:
                out[k] = self._result(a, b, None, 0.0, None, "none")
            else:
                todo.append((k, *ends))
        if todo:
            if self._graph is None:
                self._graph = grid_graph(self._grids()[1])
            sources = sorted({t[1] for t in todo})
            row = {c: i for i, c in enumerate(sources)}
            limit = max(t[4] for t in todo)
            self.batch_sources += len(sources)
            dist, pred = bounded_paths(self._graph, np.array(sources), limit + 1e-9)
            for k, ca, cb, snap_m, budget in todo:
                a, b = pairs[k]
                cost = float(dist[row[ca], self._graph.index[cb]])
                if cost <= budget + 1e-9:
                    out[k] = self._result(a, b, cost, snap_m, grid_path(self._graph, pred[row[ca]], cb), "astar")
                else:
                    out[k] = self._result(a, b, None, 0.0, None, "none")
        return out  # type: ignore[return-value]

    def path_cells(self, path: np.ndarray) -> tuple[tuple, np.ndarray]:
        """The coarse cells (flat indices) a stored path crosses on this grid, with the grid's key."""
        spec = self._grids()[0]
        cells = polyline_cells(spec, path)
        cells = cells[spec.contains_cell(cells)]
        return (spec.origin, spec.shape), np.unique(cells[:, 0] * spec.shape[1] + cells[:, 1])

    def still_valid(self, entry: _CachedEdge) -> bool:
        """A stored path stays valid while it crosses no coarse cell that is now entirely blocked
        (cells off this map are unknown, so they do not count against it)."""
        spec, _, blocked, _, _ = self._grids()
        key = (spec.origin, spec.shape)
        if entry.cells_key != key:
            entry.cells_key, entry.cells = self.path_cells(entry.path)
        return not bool(blocked.ravel()[entry.cells].any())

    def signature(self, a: np.ndarray, b: np.ndarray) -> tuple:
        """What a rejected edge's verdict depends on: the coarse grid's placement and how many free
        coarse cells lie in the box that holds every path within the bound."""
        spec, _, _, _, integral = self._grids()
        straight = float(np.hypot(b[0] - a[0], b[1] - a[1]))
        half_len = self.bound(a, b) / 2
        reach = math.sqrt(max(half_len ** 2 - (straight / 2) ** 2, 0.0)) + spec.resolution
        (x0, y0), res = spec.origin, spec.resolution
        rows, cols = spec.shape
        r0 = min(max(int((min(a[1], b[1]) - reach - y0) // res), 0), rows)
        r1 = min(max(int((max(a[1], b[1]) + reach - y0) // res) + 1, 0), rows)
        c0 = min(max(int((min(a[0], b[0]) - reach - x0) // res), 0), cols)
        c1 = min(max(int((max(a[0], b[0]) + reach - x0) // res) + 1, 0), cols)
        count = int(integral[r1, c1] - integral[r0, c1] - integral[r1, c0] + integral[r0, c0])
        return (spec.origin, spec.shape, count)


@dataclass(eq=False)
class _CachedEdge:
    """A tested pair (its nodes stood where TopoGraph._edge_xy says)."""

    ok: bool
    length: float
    path: np.ndarray
    signature: tuple | None  # for rejected edges
    cells_key: tuple | None = None  # the coarse grid ``cells`` were computed on
    cells: np.ndarray | None = None  # flat coarse cells the path crosses (for still_valid)


# ------------------------------------------------------------------------------------ the graph
@dataclass(frozen=True)
class GraphUpdate:
    """What one refinement did."""

    added: tuple[int, ...]  # new node ids
    merged: tuple[int, ...]  # historical ids absorbed into another node's cluster
    removed: tuple[int, ...]  # historical ids dropped: now too close to a known obstacle, no free cell near
    moved: tuple[int, ...]  # historical ids whose position changed
    num_nodes: int
    num_edges: int
    rng_pairs: int  # node pairs close enough to be an edge
    edges_checked: int  # pairs out of straight sight tested against the map this time
    edges_from_cache: int  # pairs out of straight sight whose earlier verdict still held
    searches: int  # grid searches run (sources of the multi-source search)


class TopoGraph:
    """The persistent topological graph: nodes in world metres with stable integer ids and a
    networkx.Graph whose edges carry ``length`` (m, along the validated path).

    Node attributes in ``graph``: ``x``, ``y``, ``weight`` (support: how many candidates it absorbed,
    capped at ``max_node_weight``), ``source`` ("topo" or "skeleton", where it first came from).
    """

    def __init__(self, cfg: GraphConfig | None = None, scene: str | None = None):
        self.cfg = cfg or GraphConfig()
        self.scene = scene
        self._xy: dict[int, np.ndarray] = {}
        self._weight: dict[int, float] = {}
        self._source: dict[int, str] = {}
        self._next_id = 0
        self.updates = 0
        self.graph = nx.Graph()
        self._cache: dict[tuple[int, int], _CachedEdge] = {}
        self._edge_xy: dict[int, np.ndarray] = {}  # node positions the cache was made for

    # ------------------------------------------------------------------------------- read access
    @property
    def ids(self) -> np.ndarray:
        """Node ids (N,), ascending."""
        return np.array(sorted(self._xy), dtype=np.int64)

    @property
    def positions(self) -> np.ndarray:
        """Node positions (N, 2) in world metres, in the order of ``ids``."""
        ids = sorted(self._xy)
        return np.array([self._xy[i] for i in ids], dtype=float).reshape(-1, 2)

    @property
    def num_nodes(self) -> int:
        return len(self._xy)

    @property
    def num_edges(self) -> int:
        return self.graph.number_of_edges()

    def position(self, node_id: int) -> np.ndarray:
        try:
            return self._xy[int(node_id)].copy()
        except KeyError:
            raise KeyError(f"no node with id {node_id} in the graph") from None

    def edge_path(self, u: int, v: int) -> np.ndarray:
        """The validated path of edge u-v as world points (K, 2), from u to v."""
        if not self.graph.has_edge(u, v):
            raise KeyError(f"no edge {u}-{v} in the graph")
        entry = self._cache[(min(u, v), max(u, v))]
        return entry.path.copy() if u < v else entry.path[::-1].copy()

    def nearest_node(self, xy, visible_in: np.ndarray | None = None, spec=None) -> int | None:
        """Id of the node nearest to ``xy`` (Euclidean); with a mask and its GridSpec, the nearest
        among the nodes whose straight segment to ``xy`` stays on the mask, if any. None when empty."""
        if not self._xy:
            return None
        ids, pos = self.ids, self.positions
        d = np.hypot(*(pos - np.asarray(xy, dtype=float)).T)
        if visible_in is not None:
            if spec is None:
                raise ValueError("nearest_node: a visibility mask needs its GridSpec")
            seen = segments_clear(visible_in, spec, xy, pos, outside=True)
            if seen.any():
                d = np.where(seen, d, np.inf)
        return int(ids[int(np.argmin(d))])

    def shortest_path(self, source: int, target: int) -> list[int] | None:
        """Node ids of the shortest graph path (A* over edge lengths, Euclidean heuristic), or None."""
        if source not in self.graph or target not in self.graph:
            raise KeyError(f"node {source if source not in self.graph else target} is not in the graph")
        xy = self._xy

        def h(u: int, v: int) -> float:
            return float(np.hypot(*(xy[u] - xy[v])))

        try:
            return nx.astar_path(self.graph, source, target, heuristic=h, weight="length")
        except nx.NetworkXNoPath:
            return None

    # ---------------------------------------------------------------------------------- refining
    def update(self, candidates: Candidates | np.ndarray, trav: Traversability) -> GraphUpdate:
        """One refinement with this step's candidates (Candidates or world points (M, 2)) on the
        current traversability: DBSCAN merge, then RNG edges checked by A* (cached)."""
        cfg = self.cfg
        src = candidates.source if isinstance(candidates, Candidates) else None
        cand = np.asarray(candidates.xy if isinstance(candidates, Candidates) else candidates, dtype=float)
        cand = cand.reshape(-1, 2)
        if not np.all(np.isfinite(cand)):
            raise ValueError("TopoGraph.update: candidate positions must be finite")
        removed, snapped = self._settle_nodes(trav)
        cand, ok = self._settle_all(cand, trav)
        if src is not None:
            src = src[ok]

        old_ids = sorted(self._xy)
        n_hist = len(old_ids)
        pts = np.vstack([np.array([self._xy[i] for i in old_ids]).reshape(-1, 2), cand])
        w = np.concatenate([[self._weight[i] for i in old_ids], np.ones(len(cand))])
        labels = dbscan_labels(pts, cfg.dbscan_eps_m, cfg.dbscan_min_samples)

        new_xy: dict[int, np.ndarray] = {}
        new_w: dict[int, float] = {}
        new_src: dict[int, str] = {}
        added, merged, moved = [], [], []
        clusters = [np.nonzero(labels == lab)[0] for lab in np.unique(labels[labels >= 0])]
        singles = [np.array([i]) for i in np.nonzero(labels < 0)[0]]
        # New ids in order of each group's first member: deterministic for the same inputs.
        for members in sorted(clusters + singles, key=lambda m: int(m[0])):
            hist = [old_ids[i] for i in members if i < n_hist]
            centroid = (pts[members] * w[members, None]).sum(axis=0) / w[members].sum()
            if hist:
                nid = min(hist)
                merged += [h for h in hist if h != nid]
                old = self._xy[nid]
                pos = old if np.hypot(*(centroid - old)) < cfg.node_move_tolerance_m else centroid
            else:
                nid = self._next_id
                self._next_id += 1
                added.append(nid)
                pos = centroid
            if len(members) > 1 and _on(trav.blocked, trav.spec, pos):
                # A centroid between members can fall on an obstacle: take the member closest to it.
                k = members[int(np.argmin(np.hypot(*(pts[members] - centroid).T)))]
                pos = pts[k]
            pos = np.array(pos, dtype=float)
            if hist and not np.array_equal(pos, self._xy[nid]):
                moved.append(nid)
            new_xy[nid] = pos
            new_w[nid] = float(min(np.sum(w[members]), cfg.max_node_weight))
            first = next((i for i in members if i >= n_hist), None)
            if hist:
                new_src[nid] = self._source[nid]
            else:
                code = int(src[first - n_hist]) if src is not None and first is not None else 0
                new_src[nid] = ("topo", "skeleton")[code]
        # cached verdicts hold for pairs of nodes that stand where they stood when they were made
        unchanged = {i for i, p in new_xy.items() if i in self._edge_xy and np.array_equal(p, self._edge_xy[i])}
        self._xy, self._weight, self._source = new_xy, new_w, new_src
        stats = self._rebuild_edges(trav, unchanged)
        self.updates += 1
        moved = sorted((set(moved) | set(snapped)) & set(new_xy))
        return GraphUpdate(tuple(added), tuple(sorted(merged)), tuple(removed), tuple(moved),
                           self.num_nodes, self.num_edges, *stats)

    def _settle_all(self, xy: np.ndarray, trav: Traversability) -> tuple[np.ndarray, np.ndarray]:
        """Positions the agent can stand on: each point itself when free or unknown, else the nearest
        free cell within ``node_snap_m``; (settled points, which points were kept)."""
        spec = trav.spec
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        rc = spec.world_to_cell(xy)
        inside = spec.contains_cell(rc)
        bad = np.zeros(len(xy), dtype=bool)
        bad[inside] = trav.blocked[rc[inside, 0], rc[inside, 1]]
        out, keep = xy.copy(), np.ones(len(xy), dtype=bool)
        radius = int(math.ceil(self.cfg.node_snap_m / spec.resolution))
        for k in np.nonzero(bad)[0]:
            near = nearest_free(trav.free, rc[k], radius)
            if near is None:
                keep[k] = False
            else:
                out[k] = spec.cell_to_world(near)
        return out[keep], keep

    def _settle_nodes(self, trav: Traversability) -> tuple[list[int], list[int]]:
        """Nodes that a newly seen obstacle now crowds move to free space nearby, or go."""
        ids = sorted(self._xy)
        if not ids:
            return [], []
        old = np.array([self._xy[i] for i in ids])
        settled, keep = self._settle_all(old, trav)
        removed, snapped = [], []
        j = 0
        for k, i in enumerate(ids):
            if not keep[k]:
                removed.append(i)
                del self._xy[i], self._weight[i], self._source[i]
                continue
            if not np.array_equal(settled[j], old[k]):
                snapped.append(i)
                self._xy[i] = settled[j].copy()
            j += 1
        return removed, snapped

    def _rebuild_edges(self, trav: Traversability, unchanged: set[int]) -> tuple[int, int, int, int]:
        """The RNG of the traversability graph: i-j is an edge when a short enough path joins them and
        no third node k is joined to both by shorter such paths. In open space (every pair in straight
        sight) this is exactly the Euclidean RNG; a node behind a wall does not remove an edge, and a
        wall does not leave two rooms unjoined because their nodes' straight lines cross it.

        Every pair within ``edge_max_length_m`` gets a length: the straight line when it is free,
        else its cached verdict when that still holds (both nodes in ``unchanged``, the stored path
        not blocked, or for a rejected pair the same free cells around it), else one multi-source
        search for all the rest together."""
        ids = sorted(self._xy)
        n = len(ids)
        pos = np.array([self._xy[i] for i in ids]).reshape(-1, 2)
        g = nx.Graph()
        for i in ids:
            g.add_node(i, x=float(self._xy[i][0]), y=float(self._xy[i][1]), weight=self._weight[i],
                       source=self._source[i])
        self.graph = g
        if n < 2:
            self._cache, self._edge_xy = {}, {i: self._xy[i].copy() for i in ids}
            return 0, 0, 0, 0
        d = np.hypot(pos[:, None, 0] - pos[None, :, 0], pos[:, None, 1] - pos[None, :, 1])
        pairs = np.argwhere(np.triu(d <= self.cfg.edge_max_length_m, 1))
        los = pairs_clear(trav.free, trav.spec, pos[pairs[:, 0]], pos[pairs[:, 1]])
        validator = EdgeValidator(trav, self.cfg)
        cache: dict[tuple[int, int], _CachedEdge] = {}
        stale = []
        for (a, b), seen in zip(pairs, los):
            if seen:
                continue
            key = (ids[a], ids[b])
            e = self._cache.get(key)
            if e is not None and key[0] in unchanged and key[1] in unchanged and (
                    validator.still_valid(e) if e.ok else e.signature == validator.signature(pos[a], pos[b])):
                cache[key] = e
            else:
                stale.append((int(a), int(b)))
        reused = len(cache)
        for (a, b), res in zip(stale, validator.check_many([(pos[a], pos[b]) for a, b in stale])):
            cache[(ids[a], ids[b])] = _CachedEdge(res.ok, res.length, res.path,
                                                  None if res.ok else validator.signature(pos[a], pos[b]))
        length = np.full((n, n), np.inf)
        length[pairs[los, 0], pairs[los, 1]] = d[pairs[los, 0], pairs[los, 1]]
        index = {i: k for k, i in enumerate(ids)}
        for (u, v), e in cache.items():
            if e.ok:
                length[index[u], index[v]] = e.length
        length = np.minimum(length, length.T)
        edges = [(int(a), int(b)) for a, b in relative_neighbourhood_from_lengths(length)]
        for a, b in edges:
            key = (ids[a], ids[b])
            if key not in cache:  # in straight sight: a free segment is the path
                cache[key] = _CachedEdge(True, float(d[a, b]),
                                         np.stack([pos[a], pos[b]]), None)
            g.add_edge(ids[a], ids[b], length=float(length[a, b]))
        self._cache = cache  # only the near pairs of this time: the cache stays as small as the graph
        self._edge_xy = {i: self._xy[i].copy() for i in ids}
        return len(pairs), len(stale), reused, validator.batch_sources

    # ------------------------------------------------------------------------------- persistence
    def to_json(self) -> dict[str, Any]:
        """The graph as a plain dict (format ``dipp-topograph/1``); edges carry their paths."""
        nodes = [{"id": int(i), "x": float(self._xy[i][0]), "y": float(self._xy[i][1]),
                  "weight": float(self._weight[i]), "source": self._source[i]} for i in sorted(self._xy)]
        edges = []
        for u, v in sorted((min(e), max(e)) for e in self.graph.edges):
            entry = self._cache[(u, v)]
            edges.append({"u": int(u), "v": int(v), "length": float(entry.length),
                          "path": [[float(x), float(y)] for x, y in entry.path]})
        return {"format": GRAPH_FORMAT, "scene": self.scene, "next_id": int(self._next_id),
                "updates": int(self.updates), "config": to_dict(self.cfg), "nodes": nodes, "edges": edges}

    @classmethod
    def from_json(cls, data: dict[str, Any], cfg: GraphConfig | None = None, where: str = "<graph>") -> TopoGraph:
        """Rebuild a graph from ``to_json``'s dict; ``cfg`` overrides the stored config."""
        if not isinstance(data, dict) or data.get("format") != GRAPH_FORMAT:
            got = data.get("format") if isinstance(data, dict) else type(data).__name__
            raise GraphFormatError(where, f"format must be {GRAPH_FORMAT!r}, got {got!r}")
        try:
            stored = from_dict(GraphConfig, data.get("config", {}))
        except (TypeError, ValueError) as e:
            raise GraphFormatError(where, f"config: {e}") from None
        g = cls(cfg or stored, data.get("scene"))
        for k, node in enumerate(_list(data, "nodes", where)):
            try:
                i = int(node["id"])
                xy = np.array([float(node["x"]), float(node["y"])])
                weight, source = float(node.get("weight", 1.0)), str(node.get("source", "topo"))
            except (KeyError, TypeError, ValueError) as e:
                raise GraphFormatError(where, f"nodes[{k}]: {e!r}") from None
            if i in g._xy:
                raise GraphFormatError(where, f"nodes[{k}]: duplicate id {i}")
            if not np.all(np.isfinite(xy)):
                raise GraphFormatError(where, f"nodes[{k}]: position must be finite")
            g._xy[i], g._weight[i], g._source[i] = xy, weight, source
        g.graph.add_nodes_from((i, {"x": float(p[0]), "y": float(p[1]), "weight": g._weight[i],
                                    "source": g._source[i]}) for i, p in sorted(g._xy.items()))
        for k, edge in enumerate(_list(data, "edges", where)):
            try:
                u, v, length = int(edge["u"]), int(edge["v"]), float(edge["length"])
                path = np.asarray(edge["path"], dtype=float).reshape(-1, 2)
            except (KeyError, TypeError, ValueError) as e:
                raise GraphFormatError(where, f"edges[{k}]: {e!r}") from None
            if u not in g._xy or v not in g._xy or u == v:
                raise GraphFormatError(where, f"edges[{k}]: {u}-{v} does not join two distinct known nodes")
            if u > v:
                u, v, path = v, u, path[::-1]
            g._cache[(u, v)] = _CachedEdge(True, length, path, None)
            g.graph.add_edge(u, v, length=length)
        g._edge_xy = {i: p.copy() for i, p in g._xy.items()}
        g._next_id = max(int(data.get("next_id", 0)), max(g._xy, default=-1) + 1)
        g.updates = int(data.get("updates", 0))
        return g

    def save(self, path: str | Path) -> None:
        atomic_write_text(Path(path), json.dumps(self.to_json(), indent=1))

    @classmethod
    def load(cls, path: str | Path, cfg: GraphConfig | None = None) -> TopoGraph:
        path = Path(path)
        try:
            data = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise GraphFormatError(str(path), f"not JSON: {e}") from None
        return cls.from_json(data, cfg, where=str(path))


def _on(mask: np.ndarray, spec, xy) -> bool:
    rc = spec.world_to_cell(xy)
    return bool(spec.contains_cell(rc) and mask[rc[0], rc[1]])


def _list(data: dict, key: str, where: str) -> list:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise GraphFormatError(where, f"{key} must be a list")
    return value
