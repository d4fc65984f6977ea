"""The semantic mapper: egocentric depth + per-pixel categories + pose -> allocentric top-down map.

Follows SemExp (Chaplot et al., 2020) as the paper does (Sec. IV-D-a): the depth image becomes a
point cloud (intrinsics from the HFOV), the pose moves it into the world frame, and the points are
binned into the 5 cm cells of a global map with height bands. The map's channels are
``dipp.categories.MAP_CHANNELS``: obstacle, explored, current_location, past_locations, then one per
category. Values are 0/1 (uint8); an update sets cells to 1, which is a max-fusion with the past.

What marks what, per update:
- a pixel with depth in (min_depth, max_depth) is a surface point. depth == max_depth is "no hit
  within range" and depth <= min_depth "closer than min_depth" (clipped, so the surface could be
  anywhere nearer: binned at min_depth it would land behind a wall the agent stands next to);
  neither gives a point, as in SemExp. depth == 0 (no reading) is the same case;
- obstacle: points with height in [obstacle_min_height, camera_height + obstacle_max_height_margin]
  (the band), each binned POINT_PUSH of a cell beyond its hit (into the solid it lies on);
- bridging: at long range or grazing incidence neighbouring pixels of one surface land several
  cells apart, which leaves dotted walls. Two image-neighbours (in a row or a column) that are both
  obstacle points at most ``MapperConfig.obstacle_bridge`` apart on the floor plane are joined: the
  cells between them become obstacle (and explored). The default, 0.25 m, is below the agent's
  diameter, so a bridge never closes a gap the agent could pass.
- category k: points of category k in that same band, where at least ``category_min_points`` of
  them fall in one cell in this update (a noise gate against stray pixels);
- explored: every cell of a point at any height (floor, furniture, walls and ceiling: SemExp's
  whole-column projection, so the floor behind a tall chair counts as looked at when the ceiling
  above it was seen), and, with ``MapperConfig.carve_free_space``, the cells under every ray that
  stays at or below the band's top all the way to its end: the ray crossed that space at the agent's
  height and met nothing (free-space carving along rays). With no pitch, each image column is a
  vertical plane through the camera, so the union of its rays' floor traces is one segment from the
  camera to the column's farthest such ray end; carving samples those segments. Carving is what
  makes the floor next to the agent explored: at 0.88 m with a 79° HFOV the lowest ray meets the
  floor 1.4 m away, so binning alone leaves a blind disc around every viewpoint. It also marks the
  floor behind furniture lower than the camera (a ray passed over it), as SemExp's whole-column
  projection does, but not behind taller things. A no-hit pixel (depth == max_depth) counts as free
  up to max_depth along its ray;
- solid behind a surface: every obstacle point of a steep surface also marks (obstacle and explored)
  the cell ``MapperConfig.obstacle_depth`` (0.05 m, one cell) further along its ray. A point is the
  face of something solid; the scene format's walls are 0.1 m thick and furniture is boxes, so the
  cell behind a face is matter too (a ray crosses at least 0.05 m of a solid 0.05 m thick, whatever
  its angle). Steep: the point and its image neighbour above or below, both in the band, differ more
  in height than in horizontal range; the top of a table is not steep, and behind its far edge there
  is air. The mark only ever goes away from the camera, never into the free space before the face;
- current_location: a (2r+1)² square at the pose (cleared each update); past_locations: the same
  squares, accumulated, joined by straight lines between consecutive poses closer than
  ``trail_max_gap``;
- pockets (``MapperConfig.fill_pockets``): after the marks above, a free region enclosed by
  obstacle cells, which the agent can therefore never reach, is solid: it is filled (obstacle and
  explored). A camera at 0.88 m sees only the faces of furniture taller than itself (wardrobes,
  fridges) or topped near its height (counters, sinks, ovens at 0.86-0.92 m; couches, whose tops it
  grazes): the map gets the outline and an empty inside, and no later view fills it, since the floor
  under furniture is never in sight. Furniture against a wall is enclosed by its seen front and sides
  and the wall. SemExp-style maps treat such unreachable enclosed pockets as obstacle too, and it is
  what a person drawing the plan from these views would do. The rule: a square probe of
  ``pocket_seal_width`` (0.25 m, 5 cells; as ``obstacle_bridge``, below the agent's 0.36 m diameter)
  may stand wherever it covers no obstacle cell (unknown cells count as free: nothing unexplored is
  ever assumed closed), and it reaches the cells it covers from every stand connected (8-neighbours)
  to the agent's trail (past_locations). A 4-connected free region it cannot reach is a pocket when it
  has at most ``pocket_max_area`` (3 m²: the size of a couch or a kitchen run; a room is larger, and
  rooms are joined by doors anyway), no trail cell, and at most ``pocket_max_floor_fraction`` (5%) of
  its cells with a floor point (where floor was seen it is floor, not furniture). So openings narrower
  than the probe count as closed (the 3 cm between a piece and the wall, the holes of a face seen at a
  grazing angle; niches that narrow are filled too: the agent cannot enter them either), while a
  doorway, at least 0.6 m, always lets the probe through: a doorway is never closed, and a room is
  never filled. On the scans of tests/mapping/test_quality.py no door gap and no navigable cell of the
  complete map is filled. With drifting poses, walls and faces are mapped twice and askew: a door gap
  can narrow below the probe, and phantom lines can enclose real floor; the fill follows that map
  (a door so narrowed was already closed to a planner). The search is local: an update that adds
  obstacle cells looks at a window reaching ``pocket_window_margin`` (2 m) beyond its obstacle
  points, all a new seal can close; the window's edge counts as reachable, so a pocket is filled once
  it lies closed inside one update's window. Filled cells are obstacle marks like any other (max
  fusion: they stay).

The mapper trusts the pose it is given (true or drifting odometry). A pose outside the map raises
MapBoundsError, or with ``on_exit="recentre"`` moves the map's window to centre on the pose (cells
that leave the window are lost; every map keeps its own GridSpec). Points that fall outside the map
are dropped and counted in ``SemanticMap.dropped_points``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage
from skimage.draw import line as draw_line

from dipp.categories import (
    CH_CURRENT,
    CH_EXPLORED,
    CH_FIRST_CATEGORY,
    CH_OBSTACLE,
    CH_PAST,
    NUM_CATEGORIES,
    NUM_MAP_CHANNELS,
)
from dipp.config import GridConfig, MapperConfig, SensorConfig
from dipp.geometry.grid import GridSpec, transfer
from dipp.mapping.projection import camera_intrinsics, normalised_rays
from dipp.mapping.semantic_map import MAP_FORMAT, MapBoundsError, SemanticMap  # noqa: F401 (the mapper's types)

# Points are binned this many cells further along their ray (on the floor plane) than the hit: the
# matter is behind the surface, so a face lying on a cell border marks the cell of the solid rather
# than the free cell in front of it (walls and boxes aligned with the grid would otherwise split
# between the two by rounding).
POINT_PUSH = 0.2
_EIGHT = np.ones((3, 3), dtype=bool)
_FOUR = ndimage.generate_binary_structure(2, 1)


def find_pockets(obstacle: np.ndarray, floor: np.ndarray, trail: np.ndarray, probe: int,
                 max_cells: int, max_floor_fraction: float = 0.0) -> np.ndarray:
    """The pockets of a window of a map (boolean (rows, cols) masks), see the module doc: 4-connected
    free regions that a square probe of ``probe`` cells a side (odd; see seal_cells) cannot enter from
    the trail or from the window's edge (so only regions closed inside the window count), with at most
    ``max_cells`` cells, no trail cell and at most ``max_floor_fraction`` of their cells in ``floor``
    (where a floor point was seen)."""
    obstacle, floor, trail = (np.asarray(a, dtype=bool) for a in (obstacle, floor, trail))
    if obstacle.ndim != 2 or obstacle.shape != floor.shape or obstacle.shape != trail.shape:
        raise ValueError(f"obstacle {obstacle.shape}, floor {floor.shape} and trail {trail.shape} must be "
                         "equal 2-D shapes")
    if probe < 1 or probe % 2 == 0:
        raise ValueError(f"probe must be a positive odd number of cells, got {probe}")
    out = np.zeros(obstacle.shape, dtype=bool)
    if obstacle.size == 0 or not obstacle.any():
        return out
    free = ~obstacle
    # Where the probe's centre may stand (beyond the window counts as free), and what it covers from
    # the centres connected to the window's edge or to the trail.
    centres = ndimage.minimum_filter(free.view(np.uint8), size=probe, mode="constant", cval=1).view(bool)
    lab, n = ndimage.label(centres, structure=_EIGHT)
    if n:
        seed = np.zeros(n + 1, dtype=bool)
        for edge in (lab[0], lab[-1], lab[:, 0], lab[:, -1], lab[trail]):
            seed[edge] = True
        seed[0] = False
        reach = ndimage.maximum_filter(seed[lab].view(np.uint8), size=probe, mode="constant", cval=0)
        unreachable = free & ~reach.view(bool)
    else:
        unreachable = free
    lab, n = ndimage.label(unreachable, structure=_FOUR)
    if n == 0:
        return out
    size = np.bincount(lab.ravel(), minlength=n + 1)
    bad = size > max_cells
    bad[0] = True
    for edge in (lab[0], lab[-1], lab[:, 0], lab[:, -1], lab[trail]):
        bad[edge] = True
    bad |= np.bincount(lab[floor], minlength=n + 1) > max_floor_fraction * size
    return ~bad[lab]


def seal_cells(width: float, resolution: float) -> int:
    """The probe side (cells, odd) that seals openings narrower than ``width`` metres: round(width /
    resolution), made odd upwards (0.25 m at 5 cm: 5 cells, so openings of up to 4 cells = 0.2 m)."""
    cells = max(1, round(width / resolution))
    return cells if cells % 2 else cells + 1


@dataclass(frozen=True)
class _Camera:
    """What the kernel needs of one image size, computed once."""

    xn: np.ndarray  # (W,) x / z of each column's rays
    yn: np.ndarray  # (H, 1) y / z of each row's rays
    col_scale: np.ndarray  # (W,) sqrt(1 + xn²): horizontal range = depth * col_scale
    push: np.ndarray  # (W,) depth increment that moves a point POINT_PUSH further on the floor plane
    deep: np.ndarray  # (W,) depth increment that moves a point MapperConfig.obstacle_depth further
    max_range: float  # farthest horizontal range of any point (m)
    ray_lo: np.ndarray  # (R,) image column left of each carving ray
    ray_hi: np.ndarray  # (R,) image column right of it
    radius: np.ndarray  # (K,) horizontal distance of each carving sample from the camera (m)
    first: np.ndarray  # (R,) index of the first sample each ray carries (see _camera)
    fwd: np.ndarray  # (R * K,) forward offsets of the samples, in cells, ray-major
    left: np.ndarray  # (R * K,) leftward offsets, in cells


def _camera(height: int, width: int, sensor: SensorConfig, resolution: float, obstacle_depth: float) -> _Camera:
    intr = camera_intrinsics(width, height, sensor.hfov_deg)
    xn2d, yn2d = normalised_rays(height, width, intr)
    xn, yn = xn2d[0].copy(), yn2d[:, :1].copy()
    col_scale = np.sqrt(1.0 + xn.astype(np.float64) ** 2)
    max_range = sensor.max_depth * float(col_scale.max())
    # Carving rays: neighbours < 0.7 cell apart at max range, samples half a cell apart along each
    # ray, so a swept wedge has no holes.
    gap = 0.7 * resolution
    n_rays = max(2, math.ceil(math.radians(sensor.hfov_deg) * sensor.max_depth / gap))
    pos = np.linspace(0.0, width - 1.0, n_rays)  # ray positions in column units
    ray_lo = np.floor(pos).astype(np.intp)
    ray_hi = np.minimum(ray_lo + 1, width - 1)
    frac = pos - ray_lo
    ray_xn = (1 - frac) * xn[ray_lo] + frac * xn[ray_hi]
    step = resolution / 2
    radius = (np.arange(math.ceil(max_range / step)) + 0.5) * step
    # Near the camera the rays crowd together: at radius r only every s-th ray is needed, s the
    # largest power of two with s * (ray gap) * r <= gap. Ray j carries the samples where s divides
    # j, which is a suffix of its samples (s shrinks as r grows); the last ray carries all, so the
    # wedge's edge is swept too. This halves the samples of a full wedge.
    dtheta = float(np.max(np.abs(np.diff(np.arctan(ray_xn)))))
    level = np.floor(np.log2(np.maximum(gap / (dtheta * radius), 1.0))).astype(np.int64)  # (K,)
    j = np.arange(n_rays)
    twos = np.full(n_rays, 62, dtype=np.int64)  # 2-adic valuation of j (j = 0: divisible by all)
    twos[1:] = np.round(np.log2(j[1:] & -j[1:])).astype(np.int64)
    twos[-1] = 62
    first = np.argmax(level[None, :] <= twos[:, None], axis=1)  # level only falls, so a suffix
    norm = 1.0 / np.sqrt(1.0 + ray_xn ** 2)
    fwd = (norm[:, None] * radius[None, :]) / resolution
    left = (-ray_xn * norm)[:, None] * radius[None, :] / resolution  # camera x points right
    push = (POINT_PUSH * resolution / col_scale).astype(np.float32)
    deep = (obstacle_depth / col_scale).astype(np.float32)
    return _Camera(xn, yn, col_scale.astype(np.float32), push, deep, max_range, ray_lo, ray_hi, radius, first,
                   fwd.astype(np.float32).ravel(), left.astype(np.float32).ravel())


@dataclass
class _Frame:
    """One update's projection, shared by its marking steps: per-environment pose terms in cell units
    (shaped to broadcast over (B, H, W)) and every pixel's map cell."""

    cam: _Camera
    n: int  # map side, cells
    hw: int  # cells per channel
    itype: type  # index dtype of the flat map
    cos: np.ndarray
    sin: np.ndarray
    off_c: np.ndarray
    off_r: np.ndarray
    base: np.ndarray  # flat offset of each environment's map
    all_inside: bool  # no point can fall off the map (the bounds tests are skipped)
    colf: np.ndarray  # (B, H, W) float cell coordinates of every pixel's point
    rowf: np.ndarray
    col: np.ndarray
    row: np.ndarray
    cell: np.ndarray  # (B, H, W) flat index of that cell in the map's first channel


class SemanticMapper:
    """Builds and holds the semantic maps of ``batch_size`` environments.

    ``update(depth, semantic, pose)`` fuses one observation into environment ``env``'s map;
    ``update_batch(depth (B, H, W), semantic (B, H, W), poses (B, 3))`` fuses one observation per
    environment in a single vectorised pass. A map is centred on the start position given to
    ``reset`` or, when none was given, on the first pose it receives.
    """

    def __init__(self, sensor: SensorConfig | None = None, grid: GridConfig | None = None,
                 cfg: MapperConfig | None = None, batch_size: int = 1):
        if batch_size < 1:
            raise ValueError(f"batch_size must be >= 1, got {batch_size}")
        self.sensor, self.grid, self.cfg = sensor or SensorConfig(), grid or GridConfig(), cfg or MapperConfig()
        if self.grid.map_size_cells < 1 or self.grid.resolution <= 0:
            raise ValueError("GridConfig.map_size_cells and resolution must be positive")
        if self.grid.category_min_points < 1:
            raise ValueError("GridConfig.category_min_points must be >= 1")
        self.batch_size = batch_size
        n = self.grid.map_size_cells
        self._data = np.zeros((batch_size, NUM_MAP_CHANNELS, n, n), dtype=np.uint8)
        # Cells where a floor point (below the obstacle band) was seen: evidence against a pocket.
        self._floor = np.zeros((batch_size, n, n), dtype=np.uint8)
        self._maps: list[SemanticMap | None] = [None] * batch_size
        self._cameras: dict[tuple[int, int], _Camera] = {}
        self.band = (self.grid.obstacle_min_height,
                     self.sensor.camera_height + self.grid.obstacle_max_height_margin)

    # ------------------------------------------------------------------------------------ state
    def reset(self, start_xy: Sequence[float] | None = None, env: int | None = None) -> None:
        """Clear one environment's map (``env``) or all of them. The map is centred on ``start_xy``
        (world metres), or on the first pose the next update gives when it is None."""
        envs = range(self.batch_size) if env is None else [self._check_env(env)]
        for b in envs:
            self._data[b] = 0
            self._floor[b] = 0
            self._maps[b] = None
            if start_xy is not None:
                self._maps[b] = self._new_map(b, start_xy)

    def _new_map(self, b: int, xy: Sequence[float]) -> SemanticMap:
        x, y = float(xy[0]), float(xy[1])
        if not (math.isfinite(x) and math.isfinite(y)):
            raise ValueError(f"start position must be finite, got {xy}")
        spec = GridSpec.centred((x, y), self.grid.resolution, self.grid.map_size_cells)
        return SemanticMap(self._data[b], spec)

    @property
    def maps(self) -> list[SemanticMap]:
        """The maps of all environments (each one's data is a view into the mapper's array)."""
        out = []
        for b, m in enumerate(self._maps):
            if m is None:
                raise ValueError(f"environment {b} has no map yet: call reset(start_xy) or update first")
            out.append(m)
        return out

    @property
    def map(self) -> SemanticMap:
        """The map of environment 0 (the single-environment case)."""
        m = self._maps[0]
        if m is None:
            raise ValueError("no map yet: call reset(start_xy) or update first")
        return m

    def _check_env(self, env: int) -> int:
        if not 0 <= int(env) < self.batch_size:
            raise ValueError(f"env {env} out of range 0..{self.batch_size - 1}")
        return int(env)

    # ----------------------------------------------------------------------------------- update
    def update(self, depth: np.ndarray, semantic: np.ndarray | None, pose: Sequence[float],
               env: int = 0) -> SemanticMap:
        """Fuse one observation of environment ``env``: depth (H, W) metres, semantic (H, W) CATEGORIES
        ids or -1 (None: no semantic channels), pose (x, y, yaw) in the world frame."""
        depth = np.asarray(depth)
        sem = None if semantic is None else np.asarray(semantic)[None]
        self.update_batch(depth[None], sem, np.asarray(pose, dtype=np.float64)[None], envs=[env])
        return self._maps[self._check_env(env)]  # type: ignore[return-value]

    def update_batch(self, depth: np.ndarray, semantic: np.ndarray | None, poses: np.ndarray,
                     envs: Sequence[int] | None = None) -> list[SemanticMap]:
        """Fuse one observation per environment: depth and semantic (B, H, W), poses (B, 3). ``envs``
        names the environment of each row (default 0..B-1), so a subset of a batch can be updated."""
        depth, semantic, poses, env_idx = self._validate(depth, semantic, poses, envs)
        for k, b in enumerate(env_idx):
            self._place(b, poses[k])
        boxes = self._fuse(depth, semantic, poses, env_idx)
        for k, b in enumerate(env_idx):
            self._mark_location(b, poses[k])
            if self.cfg.fill_pockets and boxes[k] is not None:
                self._fill_pockets(b, boxes[k])
        return [self._maps[b] for b in env_idx]  # type: ignore[misc]

    def _validate(self, depth, semantic, poses, envs):
        depth = np.asarray(depth)
        if depth.ndim != 3:
            raise ValueError(f"depth must be (B, H, W), got shape {depth.shape}")
        if not np.issubdtype(depth.dtype, np.floating):
            raise ValueError(f"depth must be a float array of metres, got dtype {depth.dtype}")
        b, h, w = depth.shape
        if h < 1 or w < 1:
            raise ValueError(f"depth image is empty: {depth.shape}")
        if not np.isfinite(depth).all():
            raise ValueError("depth contains NaN or infinite values")
        if depth.min() < 0:
            raise ValueError(f"depth contains negative values (min {float(depth.min()):.3f} m)")
        if semantic is not None:
            semantic = np.asarray(semantic)
            if semantic.shape != depth.shape:
                raise ValueError(f"semantic shape {semantic.shape} differs from depth shape {depth.shape}")
            if not np.issubdtype(semantic.dtype, np.integer):
                raise ValueError(f"semantic must hold integer category ids, got dtype {semantic.dtype}")
            lo, hi = int(semantic.min()), int(semantic.max())
            if lo < -1 or hi >= NUM_CATEGORIES:
                bad = lo if lo < -1 else hi
                raise ValueError(f"unknown category id {bad} in semantic; expected -1 or 0..{NUM_CATEGORIES - 1}")
        poses = np.asarray(poses, dtype=np.float64)
        if poses.shape != (b, 3):
            raise ValueError(f"poses must be (B, 3) = (x, y, yaw) with B = {b}, got shape {poses.shape}")
        if not np.isfinite(poses).all():
            raise ValueError("poses contain NaN or infinite values")
        env_idx = list(range(b)) if envs is None else [self._check_env(e) for e in envs]
        if len(env_idx) != b or len(set(env_idx)) != b:
            raise ValueError(f"envs must name {b} distinct environments, got {list(envs or [])}")
        return depth.astype(np.float32, copy=False), semantic, poses, env_idx

    def _place(self, b: int, pose: np.ndarray) -> None:
        """Make sure environment b has a map containing the pose (create, recentre or refuse)."""
        m = self._maps[b]
        if m is None:
            self._maps[b] = self._new_map(b, pose[:2])
            return
        if m.spec.contains_cell(m.spec.world_to_cell(pose[:2])):
            return
        if self.cfg.on_exit == "error":
            (x0, y0), (rows, cols), res = m.spec.origin, m.spec.shape, m.spec.resolution
            raise MapBoundsError(
                f"env {b}: pose ({pose[0]:.2f}, {pose[1]:.2f}) is outside the map "
                f"x [{x0:.2f}, {x0 + cols * res:.2f}), y [{y0:.2f}, {y0 + rows * res:.2f}); "
                "use a larger GridConfig.map_size_cells or MapperConfig(on_exit='recentre')")
        new = GridSpec.centred((float(pose[0]), float(pose[1])), m.spec.resolution, m.spec.shape[0])
        self._data[b] = transfer(self._data[b], m.spec, new)
        self._floor[b] = transfer(self._floor[b], m.spec, new)
        m.spec = new

    def _camera_for(self, h: int, w: int) -> _Camera:
        cam = self._cameras.get((h, w))
        if cam is None:
            cam = self._cameras[(h, w)] = _camera(h, w, self.sensor, self.grid.resolution, self.cfg.obstacle_depth)
        return cam

    def _fuse(self, depth: np.ndarray, semantic: np.ndarray | None, poses: np.ndarray,
              env_idx: list[int]) -> list[tuple[int, int, int, int] | None]:
        """Mark one observation per environment; returns, per row, the cell box (r0, r1, c0, c1) of its
        obstacle points where they added obstacle cells, or None (no new cell: no pocket can close)."""
        fr = self._project(depth, poses, env_idx)
        hw, itype = fr.hw, fr.itype
        band_lo, band_hi = (np.float32(v) for v in self.band)
        z = np.float32(self.sensor.camera_height) - depth * fr.cam.yn  # world height
        # Measured distances only: not clipped at min_depth, not 0.
        valid = depth > np.float32(self.sensor.min_depth) * np.float32(1 + 1e-6)
        low = z <= band_hi
        hit_px = valid & (depth < np.float32(self.sensor.max_depth) * np.float32(1 - 1e-6))  # a hit
        if not fr.all_inside:
            inside = (fr.col >= 0) & (fr.col < fr.n) & (fr.row >= 0) & (fr.row < fr.n)
            dropped = hit_px & ~inside
            if dropped.any():
                per_env = dropped.reshape(len(env_idx), -1).sum(axis=1)
                for k, b in enumerate(env_idx):
                    self._maps[b].dropped_points += int(per_env[k])  # type: ignore[union-attr]
            hit_px &= inside
        cell = fr.cell
        flat = self._data.reshape(-1)
        flat[cell[hit_px] + itype(CH_EXPLORED * hw)] = 1
        floor_idx = cell[hit_px & (z < band_lo)]
        if len(env_idx) == 1:  # cell = env * C * hw + row * n + col; the floor grids are env * hw + row * n + col
            floor_idx -= itype(env_idx[0] * (NUM_MAP_CHANNELS - 1) * hw)
        else:
            per_env = itype(NUM_MAP_CHANNELS * hw)
            floor_idx = (floor_idx // per_env) * itype(hw) + floor_idx % per_env
        self._floor.reshape(-1)[floor_idx] = 1
        in_band = hit_px & (z >= band_lo) & low
        boxes, before = self._obstacle_boxes(fr, in_band, env_idx)
        flat[cell[in_band] + itype(CH_OBSTACLE * hw)] = 1
        if self.cfg.obstacle_depth > 0:
            self._mark_behind(flat, fr, depth, z, in_band)
        if self.cfg.obstacle_bridge > 0:
            for axis in (1, 2):  # neighbours in a column, then in a row
                idx = self._bridge(fr.colf, fr.rowf, in_band, fr.base, axis, itype)
                flat[idx + itype(CH_OBSTACLE * hw)] = 1
                flat[idx + itype(CH_EXPLORED * hw)] = 1
        if semantic is not None:
            self._mark_categories(flat, fr, semantic, in_band)
        if self.cfg.carve_free_space:
            rng = depth * fr.cam.col_scale  # horizontal range of every pixel's point
            rng[~(valid & low)] = 0
            col_range = rng.max(axis=1)  # (B, W) farthest end of a ray that stays in the band
            ray_range = np.minimum(col_range[:, fr.cam.ray_lo], col_range[:, fr.cam.ray_hi])  # (B, R)
            for k in range(len(env_idx)):  # per environment: scalars beat per-sample gathers here
                self._carve(flat, fr.cam, ray_range[k], float(fr.cos[k, 0, 0]), float(fr.sin[k, 0, 0]),
                            float(fr.off_c[k, 0, 0]), float(fr.off_r[k, 0, 0]), int(fr.base[k, 0, 0]),
                            fr.all_inside, itype)
        for k, box in enumerate(boxes):
            if box is not None and before[k] == np.count_nonzero(
                    self._data[env_idx[k], CH_OBSTACLE, box[0]:box[1], box[2]:box[3]]):
                boxes[k] = None  # nothing new: no pocket can have closed
        return boxes

    def _project(self, depth: np.ndarray, poses: np.ndarray, env_idx: list[int]) -> _Frame:
        """Every pixel's map cell for this update (each point pushed POINT_PUSH cells on along its ray)."""
        nb, h, w = depth.shape
        cam = self._camera_for(h, w)
        n = self.grid.map_size_cells
        res = self.grid.resolution
        origins = np.array([self._maps[b].spec.origin for b in env_idx])  # type: ignore[union-attr]
        # Per-environment scalars in cell units, shaped to broadcast over (B, H, W).
        cos = (np.cos(poses[:, 2]) / res).astype(np.float32).reshape(nb, 1, 1)
        sin = (np.sin(poses[:, 2]) / res).astype(np.float32).reshape(nb, 1, 1)
        off_c = ((poses[:, 0] - origins[:, 0]) / res).astype(np.float32).reshape(nb, 1, 1)
        off_r = ((poses[:, 1] - origins[:, 1]) / res).astype(np.float32).reshape(nb, 1, 1)
        itype = np.int32 if self._data.size < 2**31 else np.int64
        base = (np.asarray(env_idx, dtype=itype) * itype(NUM_MAP_CHANNELS * n * n)).reshape(nb, 1, 1)
        # Every point lies within max_range of its camera: when all cameras are that far from the
        # map's edges, no point can fall outside and the bounds test is skipped.
        reach = (cam.max_range + self.cfg.obstacle_depth) / res + 2
        all_inside = bool(np.all((off_c > reach) & (off_c < n - reach) & (off_r > reach) & (off_r < n - reach)))
        # World cell of every pixel: forward = depth, left = -xs, rotated by yaw, shifted to the agent.
        pushed = depth + cam.push
        xs = pushed * cam.xn
        colf = cos * pushed
        colf += sin * xs
        colf += off_c
        rowf = sin * pushed
        rowf -= cos * xs
        rowf += off_r
        col = np.floor(colf).astype(itype)
        row = np.floor(rowf).astype(itype)
        cell = row * n
        cell += col
        cell += base
        return _Frame(cam, n, n * n, itype, cos, sin, off_c, off_r, base, all_inside, colf, rowf, col, row, cell)

    def _obstacle_boxes(self, fr: _Frame, in_band: np.ndarray, env_idx: list[int]
                        ) -> tuple[list[tuple[int, int, int, int] | None], list[int]]:
        """Each environment's box of obstacle points (and of the solid behind them), and how many obstacle
        cells it holds before this update: a pocket can only close where one is added."""
        boxes: list[tuple[int, int, int, int] | None] = [None] * len(env_idx)
        before = [0] * len(env_idx)
        grow = 2 + math.ceil(self.cfg.obstacle_depth / self.grid.resolution)
        n = fr.n
        for k in range(len(env_idx)):
            sel = in_band[k]
            if sel.any():
                rr, cc = fr.rowf[k][sel], fr.colf[k][sel]
                box = (max(math.floor(rr.min()) - grow, 0), min(math.floor(rr.max()) + grow + 1, n),
                       max(math.floor(cc.min()) - grow, 0), min(math.floor(cc.max()) + grow + 1, n))
                boxes[k] = box
                before[k] = np.count_nonzero(self._data[env_idx[k], CH_OBSTACLE, box[0]:box[1], box[2]:box[3]])
        return boxes, before

    def _mark_behind(self, flat: np.ndarray, fr: _Frame, depth: np.ndarray, z: np.ndarray,
                     in_band: np.ndarray) -> None:
        """The solid behind each obstacle point (module doc): obstacle and explored one cell further on.

        Only points of steep surfaces (faces, not the tops of furniture: behind a top's far edge there
        is air): a pixel and the one below it in band, whose points differ more in height than in
        horizontal range. (The lower one's cell behind is the same or the next pair's.)"""
        nb, h, w = depth.shape
        cam, itype, n, hw = fr.cam, fr.itype, fr.n, fr.hw
        face = np.zeros_like(in_band)
        pair = face[:, :-1]
        np.logical_and(in_band[:, 1:], in_band[:, :-1], out=pair)
        d_range = np.diff(depth * cam.col_scale, axis=1)
        d_height = np.diff(z, axis=1)
        pair &= np.abs(d_range, out=d_range) < np.abs(d_height, out=d_height)
        # One pixel per cell of each image column suffices: a face's pixels in one column share
        # their range, so all of them that share a cell share the cell behind it too.
        face[:, 1:] &= ~face[:, :-1] | (fr.cell[:, 1:] != fr.cell[:, :-1])
        px = np.flatnonzero(face)
        # The offset to the cell behind depends on the environment and the image column only.
        k, j = px // (h * w), px % w
        dcol = (fr.cos * cam.deep + fr.sin * (cam.deep * cam.xn)).reshape(nb, w)
        drow = (fr.sin * cam.deep - fr.cos * (cam.deep * cam.xn)).reshape(nb, w)
        cf = fr.colf.reshape(-1)[px]
        cf += dcol[k, j]
        rf = fr.rowf.reshape(-1)[px]
        rf += drow[k, j]
        c2 = np.floor(cf).astype(itype)
        idx = np.floor(rf).astype(itype)
        if not fr.all_inside:
            ok = (c2 >= 0) & (c2 < n) & (idx >= 0) & (idx < n)
            c2, idx, k = c2[ok], idx[ok], k[ok]
        idx *= itype(n)
        idx += c2
        idx += fr.base.reshape(-1)[k]
        flat[idx + itype(CH_OBSTACLE * hw)] = 1
        flat[idx + itype(CH_EXPLORED * hw)] = 1

    def _mark_categories(self, flat: np.ndarray, fr: _Frame, semantic: np.ndarray, in_band: np.ndarray) -> None:
        """Category cells of the labelled obstacle points (at least ``category_min_points`` in a cell)."""
        cat_px = in_band & (semantic >= 0)
        if cat_px.any():
            itype = fr.itype
            idx = fr.cell[cat_px] + (semantic[cat_px].astype(itype) + itype(CH_FIRST_CATEGORY)) * itype(fr.hw)
            if self.grid.category_min_points > 1:
                uniq, counts = np.unique(idx, return_counts=True)
                idx = uniq[counts >= self.grid.category_min_points]
            flat[idx] = 1

    def _bridge(self, colf, rowf, ok, base, axis: int, itype) -> np.ndarray:
        """Map cells between neighbouring pixels (along ``axis`` of (B, H, W)) whose points are both
        obstacle points at most ``obstacle_bridge`` apart on the floor plane: samples of one surface
        that a far or grazing view spreads over several cells (see module doc)."""
        n = self.grid.map_size_cells
        nb, h, w = ok.shape
        step = w if axis == 1 else 1  # flat offset of the neighbour below / to the right
        flat_ok = ok.reshape(-1)
        cand = np.flatnonzero(flat_ok[:-step] & flat_ok[step:])
        # Drop pairs that wrap around an image edge (last column, or last row of a batch item).
        cand = cand[(cand // w) % h != h - 1] if axis == 1 else cand[cand % w != w - 1]
        if cand.size == 0:
            return np.zeros(0, dtype=itype)
        cf, rf = colf.reshape(-1), rowf.reshape(-1)
        c0, r0 = cf[cand], rf[cand]
        dc, dr = cf[cand + step] - c0, rf[cand + step] - r0
        gap = np.maximum(np.abs(dc), np.abs(dr))
        keep = (gap > 1.0) & (gap <= self.cfg.obstacle_bridge / self.grid.resolution)
        if not keep.any():
            return np.zeros(0, dtype=itype)
        c0, r0, dc, dr, gap = c0[keep], r0[keep], dc[keep], dr[keep], gap[keep]
        env_base = base.reshape(-1)[cand[keep] // (h * w)]
        count = np.ceil(2.0 * gap).astype(np.int64) - 1  # samples <= half a cell apart
        first = np.cumsum(count) - count
        k = np.arange(int(count.sum())) - np.repeat(first, count)
        t = ((k + 1) / np.repeat(count + 1, count)).astype(np.float32)
        col = np.floor(np.repeat(c0, count) + t * np.repeat(dc, count)).astype(itype)
        row = np.floor(np.repeat(r0, count) + t * np.repeat(dr, count)).astype(itype)
        idx = row * itype(n) + col + np.repeat(env_base, count)
        inside = (col >= 0) & (col < n) & (row >= 0) & (row < n)
        return idx[inside]

    def _carve(self, flat, cam: _Camera, ray_range, cos, sin, off_c, off_r, base, all_inside, itype) -> None:
        """Mark explored the samples of each ray up to its range (see module doc and _camera)."""
        n = self.grid.map_size_cells
        k_count = cam.radius.size
        stop = np.searchsorted(cam.radius, ray_range, side="right")  # samples with radius <= range
        count = np.maximum(stop - cam.first, 0)
        total = int(count.sum())
        if total == 0:
            return
        # Flat sample indices of every ray's run [first, stop), without a (R, K) mask.
        start = np.arange(cam.first.size) * k_count + cam.first
        sample = np.repeat(start - (np.cumsum(count) - count), count) + np.arange(total)
        f, lft = cam.fwd[sample], cam.left[sample]
        c, s = np.float32(cos), np.float32(sin)  # already divided by the resolution
        res = np.float32(self.grid.resolution)
        colf = f * (c * res)
        colf -= lft * (s * res)
        colf += np.float32(off_c)
        rowf = f * (s * res)
        rowf += lft * (c * res)
        rowf += np.float32(off_r)
        col = np.floor(colf, out=colf).astype(itype)
        row = np.floor(rowf, out=rowf).astype(itype)
        inside = None if all_inside else (col >= 0) & (col < n) & (row >= 0) & (row < n)
        idx = row  # in place from here on: row is not needed any more
        idx *= n
        idx += col
        idx += itype(base + CH_EXPLORED * n * n)
        flat[idx if inside is None else idx[inside]] = 1

    def _fill_pockets(self, b: int, box: tuple[int, int, int, int]) -> None:
        """Fill the pockets (module doc) of environment b's map in a window around ``box``."""
        n, res = self.grid.map_size_cells, self.grid.resolution
        margin = math.ceil(self.cfg.pocket_window_margin / res)
        r0, r1 = max(box[0] - margin, 0), min(box[1] + margin, n)
        c0, c1 = max(box[2] - margin, 0), min(box[3] + margin, n)
        if r1 <= r0 or c1 <= c0:
            return
        data = self._data[b]
        obstacle = data[CH_OBSTACLE, r0:r1, c0:c1]
        pockets = find_pockets(obstacle.view(bool), self._floor[b, r0:r1, c0:c1].view(bool),
                               data[CH_PAST, r0:r1, c0:c1].view(bool), seal_cells(self.cfg.pocket_seal_width, res),
                               round(self.cfg.pocket_max_area / (res * res)), self.cfg.pocket_max_floor_fraction)
        if pockets.any():
            obstacle[pockets] = 1
            data[CH_EXPLORED, r0:r1, c0:c1][pockets] = 1

    def _mark_location(self, b: int, pose: np.ndarray) -> None:
        m = self._maps[b]
        assert m is not None
        n = self.grid.map_size_cells
        rad = self.cfg.location_radius_cells
        (x0, y0), res = m.spec.origin, m.spec.resolution
        r, c = math.floor((pose[1] - y0) / res), math.floor((pose[0] - x0) / res)
        cur = self._data[b, CH_CURRENT]
        cur[:] = 0
        cur[max(0, r - rad):r + rad + 1, max(0, c - rad):c + rad + 1] = 1
        rows, cols = np.array([r]), np.array([c])
        if m.trail:
            px, py = m.trail[-1][:2]
            if math.hypot(pose[0] - px, pose[1] - py) <= self.cfg.trail_max_gap:
                rows, cols = draw_line(math.floor((py - y0) / res), math.floor((px - x0) / res), r, c)
        off = np.arange(-rad, rad + 1)
        rr = (rows[:, None, None] + off[None, :, None]).repeat(off.size, axis=2).ravel()
        cc = (cols[:, None, None] + off[None, None, :]).repeat(off.size, axis=1).ravel()
        ok = (rr >= 0) & (rr < n) & (cc >= 0) & (cc < n)
        self._data[b, CH_PAST][rr[ok], cc[ok]] = 1
        m.trail.append((float(pose[0]), float(pose[1]), float(pose[2])))
