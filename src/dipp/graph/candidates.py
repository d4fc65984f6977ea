"""Candidate topological nodes at a replanning step (paper Sec. IV-D-b):

1. learned candidates: local maxima of Û_topo weighted by a geometric centrality prior, a distance
   transform of the traversable space that penalises cells near walls and obstacles;
2. while the map's coverage is below tau_exp, geometric candidates on the skeleton of the
   traversable map.

Also here: ``Traversability``, the grids every graph and planning step derives from the agent's map
(free, blocked, explored), and ``resample_field``, which brings a model potential from its own coarse
grid to any grid over the same extent. All functions are pure.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

import numpy as np
from scipy import ndimage
from skimage.morphology import skeletonize

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, NUM_MAP_CHANNELS
from dipp.config import GraphConfig
from dipp.geometry.grid import GridSpec
from dipp.graph.astar import block_fraction, coarse_spec

#: a map cell counts as set where its channel exceeds this (the mapper's maps are 0/1)
MAP_THRESHOLD = 0.5

SOURCE_TOPO, SOURCE_SKELETON = 0, 1
SOURCE_NAMES = ("topo", "skeleton")


# ---------------------------------------------------------------------------------- traversability
def disk(radius_cells: float) -> np.ndarray:
    """Footprint of the cells whose centre is closer than ``radius_cells`` to the centre cell."""
    r = int(math.ceil(radius_cells))
    y, x = np.mgrid[-r:r + 1, -r:r + 1]
    return (x * x + y * y) < radius_cells * radius_cells


def dilate(mask: np.ndarray, radius_m: float, resolution: float) -> np.ndarray:
    """Cells within ``radius_m`` of a True cell, measured as scene_grids' navigable grid does (from
    cell centres, plus half a cell for the obstacle's own extent). Works on the bounding box of the
    True cells, so a sparse map of a big grid costs little."""
    mask = np.asarray(mask, dtype=bool)
    if radius_m <= 0 or not mask.any():
        return mask.copy()
    pad, rectangles = _footprint(radius_m / resolution + 0.5)
    rows, cols = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
    r0, r1 = max(0, rows[0] - pad), min(mask.shape[0], rows[-1] + pad + 1)
    c0, c1 = max(0, cols[0] - pad), min(mask.shape[1], cols[-1] + pad + 1)
    # The disk is the union of the rectangles (2h + 1) x (2w + 1) over its distinct row half-widths w
    # (h: the last row that wide), and dilating by a rectangle is two running maxima: the same cells
    # as ndimage.binary_dilation with the disk, in half the time.
    part = mask[r0:r1, c0:c1].view(np.uint8)
    grown = np.zeros(part.shape, dtype=np.uint8)
    for h, w in rectangles:
        a = ndimage.maximum_filter1d(part, 2 * w + 1, axis=1, mode="constant", cval=0) if w else part
        grown |= ndimage.maximum_filter1d(a, 2 * h + 1, axis=0, mode="constant", cval=0) if h else a
    out = np.zeros_like(mask)
    out[r0:r1, c0:c1] = grown.view(bool)
    return out


@functools.lru_cache(maxsize=64)
def _footprint(radius_cells: float) -> tuple[int, tuple[tuple[int, int], ...]]:
    """The disk's half-size and its rectangles (``_disk_rectangles``), once per radius: a dilation of
    a small box costs little more than working them out."""
    fp = disk(radius_cells)
    return fp.shape[0] // 2, tuple(_disk_rectangles(fp))


def _disk_rectangles(fp: np.ndarray) -> list[tuple[int, int]]:
    """(h, w) of the rectangles whose union is the symmetric convex footprint ``fp``: for each
    distinct half-width w of its rows, h is the farthest row offset that is at least that wide."""
    r = fp.shape[0] // 2
    half = [int(fp[r + dy].sum()) // 2 if fp[r + dy].any() else -1 for dy in range(r + 1)]
    return [(max(dy for dy in range(r + 1) if half[dy] >= w), w) for w in sorted({h for h in half if h >= 0})]


@dataclass(frozen=True, eq=False)
class Traversability:
    """What the graph and the planners know of where the agent can go, on one grid.

    ``free``: explored cells the agent's centre may occupy (clear of known obstacles by the agent
    radius). ``blocked``: cells known to be too close to an obstacle. Cells in neither are unknown:
    new nodes and edges need ``free``; existing edges are only dropped for ``blocked``.
    """

    spec: GridSpec
    obstacle: np.ndarray  # (H, W) bool, known obstacle cells
    explored: np.ndarray  # (H, W) bool
    agent_radius: float
    free: np.ndarray
    blocked: np.ndarray
    _blocks: dict = field(default_factory=dict, repr=False, compare=False)

    def block_fraction(self, which: str, factor: int) -> np.ndarray:
        """Fraction of ``which`` ("free", "blocked", "obstacle", "explored") cells in each block of
        factor x factor cells; computed once per snapshot, as candidates and edges both need them."""
        if which not in ("free", "blocked", "obstacle", "explored"):
            raise ValueError(f"Traversability.block_fraction: unknown grid {which!r}")
        key = (which, int(factor))
        if key not in self._blocks:
            self._blocks[key] = block_fraction(getattr(self, which), factor)
        return self._blocks[key]

    @classmethod
    def from_masks(cls, obstacle: np.ndarray, spec: GridSpec, agent_radius: float = 0.0,
                   explored: np.ndarray | None = None) -> Traversability:
        """From an obstacle mask (and an explored mask; default: everything explored)."""
        obstacle = np.asarray(obstacle, dtype=bool)
        if obstacle.shape != tuple(spec.shape):
            raise ValueError(f"Traversability: obstacle mask {obstacle.shape} does not match the grid {spec.shape}")
        explored = np.ones_like(obstacle) if explored is None else np.asarray(explored, dtype=bool)
        if explored.shape != obstacle.shape:
            raise ValueError(f"Traversability: explored mask {explored.shape} does not match the grid {spec.shape}")
        if agent_radius < 0:
            raise ValueError(f"Traversability: agent_radius must be >= 0, got {agent_radius}")
        blocked = dilate(obstacle, agent_radius, spec.resolution)
        return cls(spec, obstacle, explored, float(agent_radius), explored & ~blocked, blocked)

    @classmethod
    def from_free(cls, free: np.ndarray, spec: GridSpec) -> Traversability:
        """A fully known grid where ``free`` already is where the agent's centre may be."""
        free = np.asarray(free, dtype=bool)
        return cls.from_masks(~free, spec, 0.0)

    @classmethod
    def from_map(cls, semantic_map: np.ndarray, spec: GridSpec, agent_radius: float) -> Traversability:
        """From the agent's (C, H, W) map in MAP_CHANNELS layout: obstacle and explored channels."""
        m = np.asarray(semantic_map)
        if m.ndim != 3 or m.shape[0] < max(CH_OBSTACLE, CH_EXPLORED) + 1:
            raise ValueError(f"Traversability.from_map: expected a ({NUM_MAP_CHANNELS}, H, W) map, got {m.shape}")
        obstacle = m[CH_OBSTACLE] > MAP_THRESHOLD
        explored = (m[CH_EXPLORED] > MAP_THRESHOLD) | obstacle
        return cls.from_masks(obstacle, spec, agent_radius, explored)

    def coverage(self) -> float:
        """Explored fraction of the grid: the coverage compared with tau_exp."""
        return float(self.explored.mean())


# -------------------------------------------------------------------------------------- potentials
def resample_field(field: np.ndarray, field_spec: GridSpec, target: GridSpec) -> np.ndarray:
    """A potential (h, w) on its own grid, bilinearly resampled to ``target`` (float32).

    The two grids must share their origin; the field's cells are larger (e.g. 64 x 64 over the 24 m
    of a 480 x 480 map). When the extents match this is scipy.ndimage.zoom (order 1, cell areas
    aligned); otherwise each target cell centre is interpolated, and target cells past the field's
    extent take its nearest edge value.
    """
    field = np.asarray(field, dtype=np.float32)
    if field.shape != tuple(field_spec.shape):
        raise ValueError(f"resample_field: field of shape {field.shape} does not match its grid {field_spec.shape}")
    if not np.allclose(field_spec.origin, target.origin, atol=1e-6):
        raise ValueError(f"resample_field: the field's origin {field_spec.origin} differs from the target's "
                         f"{target.origin}")
    if field_spec.shape == target.shape and math.isclose(field_spec.resolution, target.resolution):
        return field.copy()
    same_extent = all(math.isclose(n * field_spec.resolution, m * target.resolution, rel_tol=1e-6)
                      for n, m in zip(field_spec.shape, target.shape))
    if same_extent:
        zoom = (target.shape[0] / field.shape[0], target.shape[1] / field.shape[1])
        out = ndimage.zoom(field, zoom, order=1, grid_mode=True, mode="nearest")
        if out.shape == tuple(target.shape):
            return out.astype(np.float32, copy=False)
    # general case: target cell centres in field-cell coordinates (cell centres at integers)
    scale = target.resolution / field_spec.resolution
    rr = (np.arange(target.shape[0]) + 0.5) * scale - 0.5
    cc = (np.arange(target.shape[1]) + 0.5) * scale - 0.5
    coords = np.meshgrid(rr, cc, indexing="ij")
    return ndimage.map_coordinates(field, coords, order=1, mode="nearest").astype(np.float32)


def centrality_prior(clearance_m: np.ndarray, saturation_m: float) -> np.ndarray:
    """The geometric centrality weight: min(clearance / saturation, 1), 0 on obstacles. Cells near
    walls and obstacles weigh less, so nodes settle in the middle of rooms and corridors."""
    if saturation_m <= 0:
        raise ValueError(f"centrality_prior: saturation_m must be > 0, got {saturation_m}")
    return np.clip(np.asarray(clearance_m, dtype=np.float32) / saturation_m, 0.0, 1.0)


# -------------------------------------------------------------------------------------- candidates
@dataclass(frozen=True)
class Candidates:
    """Candidate nodes of one step: world positions (M, 2), score (M,) and source (M,) as
    SOURCE_TOPO or SOURCE_SKELETON."""

    xy: np.ndarray
    score: np.ndarray
    source: np.ndarray

    def __len__(self) -> int:
        return len(self.xy)

    @staticmethod
    def empty() -> Candidates:
        return Candidates(np.zeros((0, 2)), np.zeros(0), np.zeros(0, dtype=np.int8))


@dataclass(frozen=True)
class WorkGrids:
    """The coarse working grids of candidate extraction (cells of ``work_downsample`` map cells)."""

    spec: GridSpec
    placeable: np.ndarray  # every map cell of the block is free
    traversable: np.ndarray  # at least half of the block is free (for the skeleton)
    clearance_m: np.ndarray  # distance from the block centre to the nearest block with a known obstacle


def work_grids(trav: Traversability, cfg: GraphConfig) -> WorkGrids:
    f = cfg.work_downsample
    spec = coarse_spec(trav.spec, f)
    frac = trav.block_fraction("free", f)
    # A block with any obstacle cell counts as obstacle: clearances err on the safe side.
    obstacle = trav.block_fraction("obstacle", f) > 0
    clearance = ndimage.distance_transform_edt(~obstacle) * spec.resolution - spec.resolution / 2
    if not obstacle.any():
        clearance = np.full(spec.shape, np.inf)
    return WorkGrids(spec, frac >= 1.0 - 1e-6, frac >= 0.5, clearance)


def _suppress(rc: np.ndarray, order: np.ndarray, min_dist_cells: float, limit: int,
              avoid: np.ndarray | None = None) -> list[int]:
    """Greedy non-maximum suppression: indices (in ``order``) of cells at least ``min_dist_cells``
    from every cell picked before them and from every ``avoid`` cell."""
    picked: list[int] = []
    taken = np.zeros((0, 2)) if avoid is None else np.asarray(avoid, dtype=float).reshape(-1, 2)
    d2min = min_dist_cells * min_dist_cells
    for i in order:
        if len(picked) >= limit:
            break
        if len(taken) and np.min(np.sum((taken - rc[i]) ** 2, axis=1)) < d2min:
            continue
        picked.append(int(i))
        taken = np.vstack([taken, rc[i][None, :].astype(float)])
    return picked


def topo_candidates(u_topo_work: np.ndarray, grids: WorkGrids, cfg: GraphConfig) -> tuple[np.ndarray, np.ndarray]:
    """Learned candidates: (xy (M, 2), score (M,)) at the local maxima of Û_topo x centrality on the
    placeable cells, best first, at least ``peak_radius_m`` apart."""
    weight = centrality_prior(grids.clearance_m, cfg.centrality_saturation_m)
    ok = grids.placeable & (grids.clearance_m >= cfg.node_min_clearance_m)
    score = np.where(ok, np.asarray(u_topo_work, dtype=np.float32) * weight, 0.0).astype(np.float32)
    radius_cells = cfg.peak_radius_m / grids.spec.resolution
    size = 2 * int(math.ceil(radius_cells)) + 1
    peaks = ok & (score >= cfg.peak_min_score) & (score >= ndimage.maximum_filter(score, size=size, mode="constant"))
    rc = np.argwhere(peaks)
    if len(rc) == 0:
        return np.zeros((0, 2)), np.zeros(0)
    values = score[rc[:, 0], rc[:, 1]]
    order = np.lexsort((rc[:, 1], rc[:, 0], -values))  # best first; ties in raster order (deterministic)
    keep = _suppress(rc, order, radius_cells, cfg.max_candidates)
    return grids.spec.cell_to_world(rc[keep]), values[keep].astype(float)


def skeleton_candidates(grids: WorkGrids, cfg: GraphConfig,
                        avoid_xy: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Geometric candidates (xy (M, 2), clearance (M,) m) on the skeleton of the smoothed traversable
    space: skeleton cells taken in order of clearance (room centres first), ``skeleton_spacing_m``
    apart and that far from ``avoid_xy`` (this step's learned candidates and the graph's nodes)."""
    space = grids.traversable
    r_open = cfg.skeleton_smoothing_m / grids.spec.resolution
    if r_open >= 0.5:
        # Opening removes one-cell spurs and slivers, so the skeleton has no whiskers there.
        space = ndimage.binary_opening(space, structure=disk(r_open + 0.5))
    if not space.any():
        return np.zeros((0, 2)), np.zeros(0)
    skel = skeletonize(space) & grids.placeable & (grids.clearance_m >= cfg.node_min_clearance_m)
    rc = np.argwhere(skel)
    if len(rc) == 0:
        return np.zeros((0, 2)), np.zeros(0)
    clearance = grids.clearance_m[rc[:, 0], rc[:, 1]]
    order = np.lexsort((rc[:, 1], rc[:, 0], -clearance))
    avoid = None
    if avoid_xy is not None and len(avoid_xy):
        spec = grids.spec
        a = np.asarray(avoid_xy, dtype=float).reshape(-1, 2)
        avoid = np.stack([(a[:, 1] - spec.origin[1]) / spec.resolution - 0.5,
                          (a[:, 0] - spec.origin[0]) / spec.resolution - 0.5], axis=1)
    keep = _suppress(rc, order, cfg.skeleton_spacing_m / grids.spec.resolution, len(rc), avoid)
    return grids.spec.cell_to_world(rc[keep]), clearance[keep].astype(float)


def extract_candidates(u_topo: np.ndarray, u_topo_spec: GridSpec, trav: Traversability,
                       cfg: GraphConfig | None = None, coverage: float | None = None,
                       existing_xy: np.ndarray | None = None) -> Candidates:
    """All candidates of one replanning step.

    ``u_topo`` is the model's topological potential on its own grid ``u_topo_spec`` (same origin as
    the map, larger cells); ``coverage`` defaults to the explored fraction of the map; skeleton
    candidates are added while it is below ``cfg.tau_exp``, kept clear of the learned ones and of
    ``existing_xy`` (the graph's current nodes, if given).
    """
    cfg = cfg or GraphConfig()
    grids = work_grids(trav, cfg)
    u_work = resample_field(u_topo, u_topo_spec, grids.spec)
    xy, score = topo_candidates(u_work, grids, cfg)
    source = np.full(len(xy), SOURCE_TOPO, dtype=np.int8)
    coverage = trav.coverage() if coverage is None else float(coverage)
    if coverage < cfg.tau_exp:
        avoid = xy if existing_xy is None else np.vstack([xy, np.asarray(existing_xy, dtype=float).reshape(-1, 2)])
        skel, clearance = skeleton_candidates(grids, cfg, avoid)
        xy = np.vstack([xy, skel])
        # Skeleton nodes carry no learned score: their centrality weight stands in.
        score = np.concatenate([score, centrality_prior(clearance, cfg.centrality_saturation_m).astype(float)])
        source = np.concatenate([source, np.full(len(skel), SOURCE_SKELETON, dtype=np.int8)])
    return Candidates(xy.reshape(-1, 2), score, source)
