"""Ground-truth topological nodes V_topo from a complete map (paper Sec. IV-B-1, Fig. 3 step 1).

The traversable space is smoothed, skeletonised and pruned; junctions, ends of long branches and
room centres (prominent maxima of the clearance along the skeleton: the widest places) are the
candidates. Candidates closer than a merge radius along the skeleton are merged (leader clustering
in priority order), and a long bare stretch of skeleton gets a waypoint so that no part of it is
far from a node. Edges join two nodes when the skeleton links them without passing another node.

The purely geometric path is the default and works alone: a mesh scan (Gibson) knows no rooms, and
the model should learn the same kind of targets on every scene. A room-label map, where the caller
has one (the simulator does: ``room_label_map``), replaces the geometric room centres by one node at
each room's most central traversable cell.

All coordinates are grid cells (row, col), row = y (README, Conventions). Pure functions over numpy arrays.
"""

from __future__ import annotations

from dataclasses import dataclass

import networkx as nx
import numpy as np
from scipy import ndimage, sparse
from scipy.sparse.csgraph import connected_components, dijkstra
from skimage.morphology import disk, reconstruction, skeletonize

from dipp.config import PotentialsConfig
from dipp.geometry.grid import GridSpec, rasterize_polygon
from dipp.sim.scene import Scene

# Node kinds, in the order of priority when close candidates merge. A waypoint splits a long bare
# stretch of skeleton (cfg.max_node_gap).
KINDS = ("room_centre", "junction", "end", "waypoint")
_EIGHT = np.ones((3, 3), dtype=bool)


@dataclass(frozen=True)
class SkeletonGraph:
    """Topological nodes and their skeleton neighbourhood on one grid."""

    nodes: np.ndarray  # (N, 2) float64 cell coordinates (row, col), each on a traversable cell
    edges: list[tuple[int, int]]  # (i, j) with i < j, sorted
    kinds: list[str]  # per node, one of KINDS
    paths: list[np.ndarray]  # per edge, (L, 2) int skeleton cells, 8-connected, from the skeleton
    # cell nearest nodes[i] to the one nearest nodes[j]

    def __len__(self) -> int:
        return len(self.nodes)

    def world(self, spec: GridSpec) -> np.ndarray:
        """Node positions (N, 2) in world metres (x, y) for a grid placed by ``spec``."""
        return spec.cell_to_world(self.nodes)

    def to_networkx(self, resolution: float) -> nx.Graph:
        """Undirected graph: node attributes ``rc`` and ``kind``, edge attribute ``length`` (metres
        along the skeleton)."""
        g = nx.Graph()
        for i, (rc, kind) in enumerate(zip(self.nodes, self.kinds)):
            g.add_node(i, rc=tuple(rc), kind=kind)
        for (i, j), path in zip(self.edges, self.paths):
            steps = np.linalg.norm(np.diff(path, axis=0), axis=1).sum() if len(path) > 1 else 0.0
            g.add_edge(i, j, length=float(steps * resolution))
        return g


# ------------------------------------------------------------------------------------------ public
def topo_nodes(traversable: np.ndarray, resolution: float, cfg: PotentialsConfig | None = None,
               rooms: np.ndarray | None = None) -> SkeletonGraph:
    """Ground-truth topological graph of a complete map.

    ``traversable``: bool (H, W). ``resolution``: metres per cell. ``rooms``: optional int (H, W) room
    labels (-1 outside any room); when given, each room's most central traversable cell replaces the
    geometric room-centre candidates. Returns nodes sorted by (row, col) so equal inputs give equal
    graphs.
    """
    cfg = cfg or PotentialsConfig()
    traversable = _check_mask(traversable, "traversable")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution!r}")
    if rooms is not None:
        rooms = np.asarray(rooms)
        if rooms.shape != traversable.shape or not np.issubdtype(rooms.dtype, np.integer):
            raise ValueError(f"rooms must be an integer array of shape {traversable.shape}, "
                             f"got {rooms.dtype} {rooms.shape}")
    empty = SkeletonGraph(np.zeros((0, 2)), [], [], [])
    if not traversable.any():
        return empty
    # Work on the bounding box of the traversable space (plus room for the smoothing disk): the
    # global map is mostly unknown or outside, and every step below is local.
    pad = int(round(cfg.smooth_scale / 2 / resolution)) + 2
    rr, cc = np.nonzero(traversable)
    r0, c0 = max(rr.min() - pad, 0), max(cc.min() - pad, 0)
    r1, c1 = min(rr.max() + pad + 1, traversable.shape[0]), min(cc.max() + pad + 1, traversable.shape[1])
    trav = traversable[r0:r1, c0:c1]
    labels = None if rooms is None else rooms[r0:r1, c0:c1]

    space = smooth_traversable(trav, resolution, cfg)
    if not space.any():
        return empty
    clearance = ndimage.distance_transform_edt(space) * resolution  # metres to the nearest blocked cell
    skel = skeletonize(space)
    peaks = (_centre_peaks(skel, clearance, cfg.centre_prominence, resolution) if labels is None
             else np.zeros(0, dtype=np.int64))
    skel = prune_spurs(skel, clearance, resolution, cfg, keep=peaks)
    coords, graph = _pixel_graph(skel)
    if len(coords) == 0:
        return empty
    index = np.full(skel.shape, -1, dtype=np.int64)
    index[coords[:, 0], coords[:, 1]] = np.arange(len(coords))

    cand_rc, cand_kind = _candidates(coords, graph, index, peaks, skel.shape)
    n_fixed = 0
    if labels is not None:
        # Labelled room centres go first and are never merged into one another: one per room.
        room_rc = _room_centres(trav, labels)
        n_fixed = len(room_rc)
        cand_rc = np.concatenate([room_rc, cand_rc]).astype(float)
        cand_kind = np.concatenate([np.zeros(n_fixed, dtype=int), cand_kind])
    cand_rc, cand_kind = _components_without_candidates(coords, graph, clearance, cand_rc, cand_kind)
    node_rc, node_kind = _merge(cand_rc, cand_kind, clearance, cfg.merge_radius / resolution, resolution,
                                coords, graph, n_fixed=n_fixed)
    if cfg.max_node_gap > 0:
        node_rc, node_kind = _fill_gaps(coords, graph, node_rc, node_kind, cfg.max_node_gap / resolution)
    node_rc = _snap_to(trav, node_rc)

    order = np.lexsort((node_rc[:, 1], node_rc[:, 0]))
    node_rc, node_kind = node_rc[order], node_kind[order]
    edges, paths = _edges(coords, graph, node_rc)
    offset = np.array([r0, c0])
    return SkeletonGraph(nodes=(node_rc + offset).astype(float), edges=edges,
                     kinds=[KINDS[k] for k in node_kind], paths=[p + offset for p in paths])


def smooth_traversable(traversable: np.ndarray, resolution: float, cfg: PotentialsConfig) -> np.ndarray:
    """The traversable space as the skeleton sees it: small enclosed obstacles filled, slivers
    narrower than ``cfg.smooth_scale`` opened away, islands below ``cfg.min_region_area`` dropped.

    Closing is deliberately not used: on the free-space mask it would bridge 10 cm walls and join
    rooms the wall separates; filling enclosed holes gets rid of chair legs without that risk.
    """
    m = _check_mask(traversable, "traversable").copy()
    cell_area = resolution * resolution
    blocked, n = ndimage.label(~m, structure=_EIGHT)
    if n:
        sizes = np.bincount(blocked.ravel())
        border = np.unique(np.concatenate([blocked[0], blocked[-1], blocked[:, 0], blocked[:, -1]]))
        small = sizes * cell_area <= cfg.hole_area
        small[0] = False
        small[border] = False  # anything touching the grid edge is the outside, not a hole
        m |= small[blocked]
    radius = int(round(cfg.smooth_scale / 2 / resolution))
    if radius >= 1:
        m = ndimage.binary_opening(m, structure=disk(radius).astype(bool))
    comp, n = ndimage.label(m, structure=_EIGHT)
    if n:
        sizes = np.bincount(comp.ravel())
        big = sizes * cell_area >= cfg.min_region_area
        big[0] = False
        m = big[comp]
    return m


def prune_spurs(skel: np.ndarray, clearance: np.ndarray, resolution: float, cfg: PotentialsConfig,
                keep: np.ndarray | None = None) -> np.ndarray:
    """Remove short spurs and corner spurs from a skeleton, repeatedly, until none is left.

    A spur runs from an end pixel to a junction. It goes if its length less the clearance it gains
    toward the junction is under ``cfg.spur_length``, or if it is a corner spur (clearance rising
    toward the junction faster than ``cfg.corner_slope`` over its last ``cfg.corner_tail``
    metres). ``clearance`` is in metres per cell of ``skel``. Spurs holding a pixel listed in
    ``keep`` (flat indices into ``skel``) stay; so do skeleton pieces without a junction (a lone
    corridor).
    """
    skel = _check_mask(skel, "skel").copy()
    keep_mask = np.zeros(skel.shape, dtype=bool)
    if keep is not None and len(keep):
        keep_mask.ravel()[np.asarray(keep)] = True
    while True:
        coords, graph = _pixel_graph(skel)
        n = len(coords)
        if n == 0:
            return skel
        deg = np.diff(graph.indptr)
        junction = deg >= 3
        if not junction.any():
            return skel
        inner = np.flatnonzero(~junction)
        sub = graph[inner][:, inner]
        _, lab = connected_components(sub, directed=False)
        # Per segment (connected run of non-junction pixels): its ends and whether it meets a junction.
        touches = np.zeros(lab.max() + 1 if len(lab) else 0, dtype=bool)
        rows = np.repeat(np.arange(n), deg)
        to_junction = junction[graph.indices] & ~junction[rows]
        seg_of = np.full(n, -1)
        seg_of[inner] = lab
        touches[seg_of[rows[to_junction]]] = True
        end_local = np.flatnonzero(deg[inner] == 1)
        if len(end_local) == 0:
            return skel
        # Distance along the segment from its end pixel (segments with two ends are not spurs, and
        # a segment that meets no junction is skipped below, so min_only mixing does no harm).
        dist = dijkstra(sub, directed=False, indices=end_local, min_only=True)
        dist *= resolution
        cl = clearance[coords[inner, 0], coords[inner, 1]]
        ends_per_seg = np.bincount(lab[end_local], minlength=len(touches))
        kept = keep_mask[coords[inner, 0], coords[inner, 1]]
        removed = np.zeros(n, dtype=bool)
        for e in end_local:
            s = lab[e]
            if not touches[s] or ends_per_seg[s] != 1:
                continue
            members = np.flatnonzero(lab == s)
            if kept[members].any():
                continue
            length = dist[members].max() + resolution  # the step onto the junction
            # Length the widening toward the junction does not explain: a spur into a corner or a
            # shallow niche is mostly the junction's own open space reaching for the boundary.
            rise = max(cl[members[np.argmax(dist[members])]] - cl[e], 0.0)
            tail = members[dist[members] <= cfg.corner_tail]
            slope = _slope(dist[tail], cl[tail]) if len(tail) >= 3 else 0.0
            if length - rise < cfg.spur_length or slope > cfg.corner_slope:
                removed[inner[members]] = True
        if not removed.any():
            return skel
        skel[coords[removed, 0], coords[removed, 1]] = False


def room_label_map(scene: Scene, spec: GridSpec) -> np.ndarray:
    """Room index (position in ``scene.rooms``) of every cell whose centre lies in that room, -1
    elsewhere: the optional ``rooms`` input of ``topo_nodes`` for simulator scenes."""
    out = np.full(spec.shape, -1, dtype=np.int32)
    for i, room in enumerate(scene.rooms):
        out[rasterize_polygon(spec, np.asarray(room.polygon))] = i
    return out


# ---------------------------------------------------------------------------------------- internal
def _check_mask(a: np.ndarray, name: str) -> np.ndarray:
    a = np.asarray(a)
    if a.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {a.shape}")
    if a.dtype != bool:
        raise ValueError(f"{name} must be a bool array, got {a.dtype}")
    return a


def _slope(x: np.ndarray, y: np.ndarray) -> float:
    """Least-squares slope of y over x."""
    x = x - x.mean()
    den = float((x * x).sum())
    return float((x * (y - y.mean())).sum() / den) if den > 0 else 0.0


def _pixel_graph(skel: np.ndarray) -> tuple[np.ndarray, sparse.csr_matrix]:
    """Skeleton pixels (n, 2) and their adjacency (weights 1 and sqrt 2 in cells).

    8-neighbours, except that a diagonal step is dropped where the two pixels share a 4-neighbour
    on the skeleton: the staircase corners of a thinned line would otherwise look like junctions.
    """
    coords = np.argwhere(skel)
    n = len(coords)
    if n == 0:
        return coords, sparse.csr_matrix((0, 0))
    index = np.full((skel.shape[0] + 2, skel.shape[1] + 2), -1, dtype=np.int64)
    r, c = coords[:, 0] + 1, coords[:, 1] + 1
    index[r, c] = np.arange(n)
    src, dst, w = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        nb = index[r + dr, c + dc]
        ok = nb >= 0
        if dr and dc:
            ok &= (index[r + dr, c] < 0) & (index[r, c + dc] < 0)
        src.append(np.flatnonzero(ok))
        dst.append(nb[ok])
        w.append(np.full(int(ok.sum()), np.sqrt(2.0) if dr and dc else 1.0))
    s, d, ww = np.concatenate(src), np.concatenate(dst), np.concatenate(w)
    graph = sparse.csr_matrix((np.concatenate([ww, ww]), (np.concatenate([s, d]), np.concatenate([d, s]))),
                              shape=(n, n))
    return coords, graph


def _centre_peaks(skel: np.ndarray, clearance: np.ndarray, prominence: float, resolution: float) -> np.ndarray:
    """Flat indices of room-centre pixels: one per maximum of the clearance along the skeleton
    that rises at least ``prominence`` above the way to any higher one (off-skeleton cells count
    as 0, so a skeleton piece's highest point always qualifies), at the middle of its flat top.

    A maximum is its dome: the connected skeleton pixels above (peak - prominence), found by
    reconstruction as in h-maxima. Grouping by dome, not by equal-valued pixels, matters where the
    walls are jagged (not grid-aligned): the ridge of a room then wobbles by a cell and splits into
    dozens of equal tops. A flat top (within 1.5 cells of the peak) longer than twice the peak's
    clearance is a corridor of even width, whose middle means nothing: no centre.
    """
    if not skel.any():
        return np.zeros(0, dtype=np.int64)
    f = np.where(skel, clearance, 0.0)
    h = max(prominence, 1e-6)  # reconstruction needs a positive h; a tiny one keeps every maximum
    residue = f - reconstruction(f - h, f, method="dilation", footprint=_EIGHT)
    lab, _ = ndimage.label(skel & (residue > 1e-9), structure=_EIGHT)
    out = []
    for k, sl in enumerate(ndimage.find_objects(lab), start=1):
        if sl is None:
            continue
        dome = np.argwhere(lab[sl] == k) + np.array([sl[0].start, sl[1].start])
        if residue[dome[:, 0], dome[:, 1]].max() < h - 1e-9:
            continue  # a shoulder of a higher maximum, not a maximum of its own
        vals = clearance[dome[:, 0], dome[:, 1]]
        # Flat means within a cell and a half of the peak: the EDT next to a jagged wall wobbles by
        # about a cell, and a corridor's bend is a cell wider than its straight parts.
        top = dome[vals >= vals.max() - 1.5 * resolution]
        span = np.hypot(*(top.max(axis=0) - top.min(axis=0))) * resolution
        if span > 2 * vals.max():
            continue
        mid = top[np.argmin(((top - top.mean(axis=0)) ** 2).sum(axis=1))]
        out.append(mid[0] * skel.shape[1] + mid[1])
    return np.array(sorted(out), dtype=np.int64)


def _candidates(coords: np.ndarray, graph: sparse.csr_matrix, index: np.ndarray, peaks: np.ndarray,
                shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """Candidate cells and kinds (indices into KINDS): junction clusters, ends, room centres."""
    deg = np.diff(graph.indptr)
    rcs, kinds = [], []
    junction = np.flatnonzero(deg >= 3)
    if len(junction):
        _, lab = connected_components(graph[junction][:, junction], directed=False)
        for k in range(lab.max() + 1):
            pts = coords[junction[lab == k]]
            rcs.append(pts[np.argmin(((pts - pts.mean(axis=0)) ** 2).sum(axis=1))])
            kinds.append(1)
    for e in np.flatnonzero(deg == 1):
        rcs.append(coords[e])
        kinds.append(2)
    for p in peaks:
        r, c = divmod(int(p), shape[1])
        if index[r, c] >= 0:  # pruning keeps peaks, but stay safe if one was not on the skeleton
            rcs.append(np.array([r, c]))
            kinds.append(0)
    if not rcs:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    return np.array(rcs, dtype=float), np.array(kinds, dtype=int)


def _components_without_candidates(coords, graph, clearance, cand_rc, cand_kind):
    """A skeleton piece with no candidate (a closed loop, say) still gets a node: its widest pixel."""
    _, comp = connected_components(graph, directed=False)
    covered = np.zeros(comp.max() + 1, dtype=bool)
    if len(cand_rc):
        lookup = {tuple(rc): i for i, rc in enumerate(coords)}
        for rc in cand_rc.astype(int):
            i = lookup.get(tuple(rc))
            if i is not None:
                covered[comp[i]] = True
    extra = []
    for k in np.flatnonzero(~covered):
        pts = coords[comp == k]
        extra.append(pts[np.argmax(clearance[pts[:, 0], pts[:, 1]])])
    if extra:
        cand_rc = np.concatenate([cand_rc.reshape(-1, 2), np.array(extra, dtype=float)])
        cand_kind = np.concatenate([cand_kind, np.zeros(len(extra), dtype=int)])
    return cand_rc, cand_kind


def _room_centres(trav: np.ndarray, rooms: np.ndarray) -> np.ndarray:
    """Per room label, its most central traversable cell (largest clearance inside the room)."""
    out = []
    for label in np.unique(rooms[rooms >= 0]):
        mask = trav & (rooms == label)
        if not mask.any():
            continue
        sl = ndimage.find_objects(mask.astype(np.int8))[0]
        sub = np.pad(mask[sl], 1)  # the room's own border counts as blocked
        d = ndimage.distance_transform_edt(sub)[1:-1, 1:-1]
        r, c = np.unravel_index(int(np.argmax(d)), d.shape)
        out.append((r + sl[0].start, c + sl[1].start))
    return np.array(out, dtype=float).reshape(-1, 2)


def _merge(rc: np.ndarray, kind: np.ndarray, clearance: np.ndarray, radius_cells: float, resolution: float,
           coords: np.ndarray, graph: sparse.csr_matrix, n_fixed: int = 0):
    """Leader clustering along the skeleton: in priority order (kind as in KINDS, then the widest
    place), each candidate not yet absorbed becomes a node and absorbs every candidate within
    ``radius_cells`` of it or inside its clearance disk (the same open space: the ends of a long
    room's ridge belong to its centre), measured along the skeleton so that nothing merges through
    a wall.

    Unlike single linkage (DBSCAN) this cannot chain a row of junctions along a corridor into one
    node, unlike complete linkage it never splits a room's candidates into two nodes a few cells
    apart, and a node keeps the position of its most telling candidate instead of an average that
    may fall on furniture. Nodes end up at least ``radius_cells`` apart along the skeleton. The
    first ``n_fixed`` candidates (labelled room centres) all become nodes.
    """
    if len(rc) == 0:
        return np.zeros((0, 2)), np.zeros(0, dtype=int)
    ci = rc.astype(int)
    width = clearance[ci[:, 0], ci[:, 1]]
    # Candidates are skeleton pixels, except room-label centres: those stand in for their nearest.
    seed = np.argmin(((coords[None] - rc[:, None]) ** 2).sum(axis=2), axis=1)
    fixed = np.arange(len(rc)) < n_fixed
    order = np.lexsort((ci[:, 1], ci[:, 0], -width, kind, ~fixed))
    free = np.ones(len(rc), dtype=bool)
    out_rc, out_kind = [], []
    for i in order:
        if not free[i]:
            continue
        out_rc.append(rc[i])
        out_kind.append(kind[i])
        reach = max(radius_cells, width[i] / resolution)
        dist = dijkstra(graph, directed=False, indices=seed[i], limit=reach)
        free &= ~(dist[seed] < reach) | fixed
    return np.array(out_rc, dtype=float), np.array(out_kind, dtype=int)


def _fill_gaps(coords, graph, node_rc, node_kind, gap_cells: float):
    """Add waypoint nodes until every skeleton pixel lies within ``gap_cells`` (along the skeleton)
    of a node, each at the pixel farthest from all nodes so far."""
    node_rc, node_kind = list(node_rc), list(node_kind)
    while node_rc:
        pts = np.array(node_rc)
        seeds = np.unique(np.argmin(((coords[None] - pts[:, None]) ** 2).sum(axis=2), axis=1))
        dist = dijkstra(graph, directed=False, indices=seeds, min_only=True)
        dist[~np.isfinite(dist)] = 0.0  # pieces without a node got one in _components_without_candidates
        far = int(np.argmax(dist))
        if dist[far] <= gap_cells:
            break
        node_rc.append(coords[far].astype(float))
        node_kind.append(KINDS.index("waypoint"))
    return np.array(node_rc, dtype=float).reshape(-1, 2), np.array(node_kind, dtype=int)


def _snap_to(trav: np.ndarray, rc: np.ndarray) -> np.ndarray:
    """Move each cell that is not traversable (a filled hole) to the nearest traversable cell."""
    ci = np.rint(rc).astype(int)
    bad = ~trav[ci[:, 0], ci[:, 1]]
    if bad.any():
        _, (ir, ic) = ndimage.distance_transform_edt(~trav, return_indices=True)
        ci[bad] = np.stack([ir[ci[bad, 0], ci[bad, 1]], ic[ci[bad, 0], ci[bad, 1]]], axis=1)
    return ci.astype(float)


def _edges(coords: np.ndarray, graph: sparse.csr_matrix, node_rc: np.ndarray):
    """Neighbours along the skeleton and the skeleton path of each edge.

    Every skeleton pixel goes to its nearest node along the skeleton (multi-source Dijkstra from the
    node's nearest skeleton pixel); two nodes are neighbours where their shares touch, so a path
    between them never crosses a third node's share, let alone the node itself.
    """
    if len(node_rc) == 0:
        return [], []
    d2 = ((coords[None, :, :] - node_rc[:, None, :]) ** 2).sum(axis=2)
    seeds = np.argmin(d2, axis=1)
    uniq, first = np.unique(seeds, return_index=True)  # two nodes on one pixel: the first one owns it
    node_of_seed = dict(zip(uniq.tolist(), first.tolist()))
    dist, pred, src = dijkstra(graph, directed=False, indices=uniq, min_only=True, return_predecessors=True)
    owner = np.array([node_of_seed.get(int(s), -1) for s in src])
    coo = sparse.triu(graph, k=1).tocoo()
    u, v, w = coo.row, coo.col, coo.data
    a, b = owner[u], owner[v]
    cross = (a >= 0) & (b >= 0) & (a != b)
    best: dict[tuple[int, int], tuple[float, int, int]] = {}
    for uu, vv, ww, aa, bb in zip(u[cross], v[cross], w[cross], a[cross], b[cross]):
        if aa > bb:
            uu, vv, aa, bb = vv, uu, bb, aa
        total = dist[uu] + ww + dist[vv]
        key = (int(aa), int(bb))
        if key not in best or total < best[key][0]:
            best[key] = (total, int(uu), int(vv))
    edges, paths = [], []
    for key in sorted(best):
        _, uu, vv = best[key]
        path = _walk(pred, uu)[::-1] + _walk(pred, vv)
        edges.append(key)
        paths.append(coords[path])
    return edges, paths


def _walk(pred: np.ndarray, i: int) -> list[int]:
    """Pixels from ``i`` back to its Dijkstra source."""
    out = [i]
    while pred[i] >= 0:
        i = int(pred[i])
        out.append(i)
    return out
