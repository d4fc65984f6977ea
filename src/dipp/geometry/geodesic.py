"""Geodesic distances on grids by fast marching (scikit-fmm), and the ObjectNav success zone.

Pure functions over boolean grids. Unreachable cells get ``inf``.
"""

from __future__ import annotations

import sys

import numpy as np
from scipy import ndimage
from skfmm import pfmm
from skfmm.cfmm import cFastMarcher as _cFastMarcher

# skfmm's own marker values (skfmm.pfmm, the version pinned in pyproject.toml): a masked-out cell, the
# distance mode, and the value its C march leaves where the march did not reach
_MASK, _DISTANCE, _UNREACHED = pfmm.MASK, pfmm.DISTANCE, sys.float_info.max


def geodesic_distance(traversable: np.ndarray, sources: np.ndarray, resolution: float,
                      max_distance: float | None = None, labels: np.ndarray | None = None) -> np.ndarray:
    """Distance (metres) from every traversable cell to the nearest source cell, moving only through
    traversable cells; 0 on sources, ``inf`` where no path exists or off the traversable space.

    Source cells count as traversable. Fast marching measures Euclidean-like lengths (not the
    8-connected grid metric); the zero level set lies on the source cell centres. With
    ``max_distance`` the march stops there: cells farther read ``inf``, the others the very values of
    the whole march (it accepts cells in order of distance), at the cost of the nearer cells only.
    ``labels``: ``ndimage.label(traversable | sources)``'s labels when the caller has them already.
    """
    traversable = np.asarray(traversable, dtype=bool)
    sources = np.asarray(sources, dtype=bool)
    if traversable.shape != sources.shape:
        raise ValueError(f"shapes differ: traversable {traversable.shape}, sources {sources.shape}")
    out = np.full(traversable.shape, np.inf)
    domain = traversable | sources
    if not sources.any():
        return out
    # Only the components that touch a source can be reached; marching the others wastes time and
    # skfmm needs every masked-in region to touch the zero level set. 4-connected: fast marching
    # does not cross a diagonal touch between two cells.
    if labels is None:
        labels, n = ndimage.label(domain)
    elif labels.shape != domain.shape:
        raise ValueError(f"shapes differ: traversable {domain.shape}, labels {labels.shape}")
    else:
        n = int(labels.max())
    touches = np.zeros(n + 1, dtype=bool)
    touches[labels[sources]] = True  # sources lie in the domain: never label 0
    reach = touches[labels]
    if reach.sum() == sources.sum():
        out[sources] = 0.0
        return out
    narrow = 0.0 if max_distance is None else max(float(max_distance) - resolution / 2, resolution)
    d = _march(np.where(sources, -1.0, 1.0), ~reach, resolution, narrow)
    # the zero contour lies half a cell outside the sources: add that half cell to measure from the
    # source cell centres
    d += resolution / 2
    d[sources] = 0.0
    out[reach] = d[reach]
    return out


def _march(phi: np.ndarray, masked: np.ndarray, resolution: float, narrow: float) -> np.ndarray:
    """skfmm.distance(np.ma.MaskedArray(phi, masked), dx=resolution, narrow=narrow), filled with inf
    where it reaches no value: the very numbers, without the masked arrays' passes over the grid
    (half a millisecond a march on a local planner's window, a tenth of it). phi < 0 on the sources,
    > 0 elsewhere."""
    flag = masked.astype(np.int64)
    flag *= _MASK
    extension = np.zeros(phi.shape, dtype=np.int64)  # skfmm's extension mask, unused for a distance
    d = _cFastMarcher(phi, np.full(phi.ndim, float(resolution)), flag, None, extension, 0, _DISTANCE, 2, narrow, 0)
    d[d == _UNREACHED] = np.inf
    return d


def success_zone(navigable: np.ndarray, passable: np.ndarray, goal_cells: np.ndarray, resolution: float,
                 success_distance: float) -> np.ndarray:
    """Navigable cells within ``success_distance`` (geodesic, through ``passable`` space) of any goal
    cell. ``passable`` is the space a distance may cross (floor less walls): objects do not hide a
    goal behind them, walls do."""
    d = geodesic_distance(passable | goal_cells, _touching(goal_cells, passable), resolution)
    return navigable & (d <= success_distance)


def instances_success_zone(navigable: np.ndarray, passable: np.ndarray, instance_map: np.ndarray, ids,
                           resolution: float, success_distance: float) -> np.ndarray:
    """The union of the success zones of the given instances (cells of ``instance_map`` equal to an
    id). A path no longer than the success distance stays within that Euclidean distance of its
    start, so each zone is marched on a small window round its instance instead of the house."""
    out = np.zeros(instance_map.shape, dtype=bool)
    margin = int(np.ceil(success_distance / resolution)) + 3
    for i in ids:
        cells = np.argwhere(instance_map == i)
        if len(cells) == 0:
            continue
        (r0, c0), (r1, c1) = np.maximum(cells.min(axis=0) - margin, 0), cells.max(axis=0) + margin + 1
        sl = (slice(r0, r1), slice(c0, c1))
        out[sl] |= success_zone(navigable[sl], passable[sl], instance_map[sl] == i, resolution, success_distance)
    return out


def _touching(goal_cells: np.ndarray, passable: np.ndarray) -> np.ndarray:
    """Goal cells plus their passable neighbours: the object's surface is its footprint border."""
    return goal_cells | (ndimage.binary_dilation(goal_cells, structure=np.ones((3, 3))) & passable)
