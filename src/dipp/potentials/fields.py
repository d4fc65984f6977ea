"""Ground-truth potentials (paper Sec. IV-B, Fig. 3 step 2):

    U_topo(x)    = max(1 - d(x, V_topo) / d_cutoff^topo, 0)     (Eq. 3)
    U_nav(x, g)  = max(1 - d_g(x, S_g) / d_cutoff^nav, 0)       (Eq. 4)

with d the geodesic distance through the traversable space (fast marching), S_g the union of the
success zones of every instance of g. Both are float32 (H, W) in [0, 1] and 0 off the traversable
space or where no path reaches the targets.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from dipp.categories import CATEGORIES
from dipp.config import PotentialsConfig, TaskConfig
from dipp.geometry.geodesic import geodesic_distance, instances_success_zone
from dipp.potentials.nodes import SkeletonGraph, topo_nodes
from dipp.sim.grid import SceneGrids


def topo_potential(traversable: np.ndarray, nodes: np.ndarray, resolution: float, cutoff: float) -> np.ndarray:
    """U_topo (Eq. 3) for nodes (N, 2) given as cell coordinates (row, col), possibly fractional.

    Each node is seeded at its nearest traversable cell (a node on a filled hole or a wall edge
    still counts), so U_topo is exactly 1 there.
    """
    traversable = _check(traversable, resolution, cutoff)
    nodes = np.asarray(nodes, dtype=float)
    if nodes.size == 0:
        nodes = np.zeros((0, 2))
    if nodes.ndim != 2 or nodes.shape[1] != 2 or not np.isfinite(nodes).all():
        raise ValueError(f"nodes must be a finite (N, 2) array of (row, col), got shape {np.shape(nodes)}")
    sources = np.zeros(traversable.shape, dtype=bool)
    if len(nodes) and traversable.any():
        rc = np.rint(nodes).astype(int)
        h, w = traversable.shape
        outside = (rc[:, 0] < 0) | (rc[:, 0] >= h) | (rc[:, 1] < 0) | (rc[:, 1] >= w)
        if outside.any():
            raise ValueError(f"node(s) {nodes[outside].tolist()} lie outside the {h}x{w} grid")
        rc = _snap(traversable, rc)
        sources[rc[:, 0], rc[:, 1]] = True
    return _potential(traversable, sources, resolution, cutoff)


def nav_potential(traversable: np.ndarray, success_mask: np.ndarray, resolution: float,
                  cutoff: float) -> np.ndarray:
    """U_nav (Eq. 4) for a success region S_g given as a bool mask.

    Only the traversable part of ``success_mask`` counts: the distance never shortcuts through the
    cells of an object footprint that a caller's mask may include.
    """
    traversable = _check(traversable, resolution, cutoff)
    success_mask = np.asarray(success_mask)
    if success_mask.shape != traversable.shape or success_mask.dtype != bool:
        raise ValueError(f"success_mask must be a bool array of shape {traversable.shape}, "
                         f"got {success_mask.dtype} {success_mask.shape}")
    return _potential(traversable, success_mask & traversable, resolution, cutoff)


def traversable_space(grids: SceneGrids, cfg: PotentialsConfig | None = None) -> np.ndarray:
    """The mask of ``grids`` that the potentials treat as traversable (``cfg.traversable``)."""
    cfg = cfg or PotentialsConfig()
    return grids.navigable if cfg.traversable == "navigable" else grids.free


def goal_success_zone(grids: SceneGrids, goal_category: str, instance_categories: list[str],
                      task: TaskConfig | None = None) -> np.ndarray:
    """S_g: navigable cells within the success distance (geodesic, through the floor) of the
    footprint of any instance of ``goal_category``; all False when the grid holds none."""
    task = task or TaskConfig()
    if goal_category not in CATEGORIES:
        raise ValueError(f"unknown goal category {goal_category!r}; expected one of {', '.join(CATEGORIES)}")
    inst = grids.instance_map
    if inst.max(initial=-1) >= len(instance_categories):
        raise ValueError(f"instance_map refers to object {int(inst.max())} but only "
                         f"{len(instance_categories)} instance categories were given")
    ids = [i for i, c in enumerate(instance_categories) if c == goal_category]
    return instances_success_zone(grids.navigable, grids.floor, inst, ids, grids.spec.resolution,
                                  task.success_distance)


def ground_truth_potentials(grids: SceneGrids, goal_category: str, instance_categories: list[str],
                            cfg: PotentialsConfig | None = None, *, task: TaskConfig | None = None,
                            graph: SkeletonGraph | None = None, u_topo: np.ndarray | None = None,
                            rooms: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray] | None:
    """(U_topo, U_nav) of one scene and goal, each float32 on the grid of ``grids``.

    ``instance_categories[i]`` is the category of object i of the scene (the index used by
    ``grids.instance_map``). Returns None when the goal has no instance on the grid or its success
    zone holds no traversable cell: there is no target to learn.

    Nodes and U_topo do not depend on the goal: pass ``u_topo`` (from an earlier call) or ``graph``
    to reuse them across the goals of one scene. Otherwise the nodes are extracted here,
    geometrically unless a room-label map ``rooms`` is given.
    """
    cfg = cfg or PotentialsConfig()
    trav = traversable_space(grids, cfg)
    zone = goal_success_zone(grids, goal_category, instance_categories, task) & trav
    if not zone.any():
        return None
    res = grids.spec.resolution
    if u_topo is None:
        if graph is None:
            graph = topo_nodes(trav, res, cfg, rooms=rooms)
        u_topo = topo_potential(trav, graph.nodes, res, cfg.cutoff_topo)
    elif u_topo.shape != trav.shape or u_topo.dtype != np.float32:
        raise ValueError(f"u_topo must be float32 of shape {trav.shape}, got {u_topo.dtype} {u_topo.shape}")
    u_nav = nav_potential(trav, zone, res, cfg.cutoff_nav)
    return u_topo, u_nav


# ---------------------------------------------------------------------------------------- internal
def _check(traversable: np.ndarray, resolution: float, cutoff: float) -> np.ndarray:
    traversable = np.asarray(traversable)
    if traversable.ndim != 2 or traversable.dtype != bool:
        raise ValueError(f"traversable must be a 2-D bool array, got {traversable.dtype} {traversable.shape}")
    if not resolution > 0:
        raise ValueError(f"resolution must be > 0, got {resolution!r}")
    if not cutoff > 0:
        raise ValueError(f"cutoff must be > 0 metres, got {cutoff!r}")
    return traversable


def _snap(traversable: np.ndarray, rc: np.ndarray) -> np.ndarray:
    """Nearest traversable cell of each (row, col)."""
    bad = ~traversable[rc[:, 0], rc[:, 1]]
    if bad.any():
        _, (ir, ic) = ndimage.distance_transform_edt(~traversable, return_indices=True)
        rc = rc.copy()
        rc[bad] = np.stack([ir[rc[bad, 0], rc[bad, 1]], ic[rc[bad, 0], rc[bad, 1]]], axis=1)
    return rc


def _potential(traversable: np.ndarray, sources: np.ndarray, resolution: float, cutoff: float) -> np.ndarray:
    """max(1 - d / cutoff, 0) with d the geodesic distance to ``sources``; 0 off ``traversable``."""
    out = np.zeros(traversable.shape, dtype=np.float32)
    if not sources.any():
        return out
    # March only over the bounding box of the traversable space: paths cannot leave it, and on a
    # 480 x 480 global map most cells are outside the house.
    rr, cc = np.nonzero(traversable)
    sl = (slice(rr.min(), rr.max() + 1), slice(cc.min(), cc.max() + 1))
    d = geodesic_distance(traversable[sl], sources[sl], resolution)
    u = np.clip(1.0 - d / cutoff, 0.0, 1.0)  # inf (unreachable, blocked) gives 0
    u[~traversable[sl]] = 0.0
    out[sl] = u
    return out
