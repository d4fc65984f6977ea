"""How good is an agent's map? Figures against the simulator's complete map.

The protocol the tests and benchmarks/bench_mapping.py share:
- ``scan_poses``: a scripted trajectory that turns 360° (12 headings 30° apart) on the navigable
  cell nearest each room's centroid (optionally also on the centre of any part of a room its
  centre cannot see past the walls, such as the arm of an L-shaped hallway);
- ``drifted_poses``: the same trajectory as dead-reckoning odometry with accumulating Gaussian drift
  (the noise model of dipp.sim.env: per forward step N(0, trans_std) on both body axes, per action
  N(0, rot_std) on the heading);
- ``evaluate_map``: explored IoU over the house, obstacle IoU with a cell of tolerance, per-object
  category recall and per-cell category precision.

Ground truth is ``dipp.sim.grid.scene_grids(scene)``: explored = floor | walls (the house), obstacle
and category channels of ``semantic_map``; the agent's map is brought into the scene's grid with
``transfer`` (same resolution, snapped origins), and agent cells that fall outside the scene's grid
count as false positives.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np
from scipy import ndimage

from dipp.categories import CATEGORIES, CH_EXPLORED, CH_OBSTACLE, category_channel, category_index
from dipp.config import GridConfig, MapperConfig, SensorConfig, TaskConfig
from dipp.geometry.grid import rasterize_polygon, transfer
from dipp.mapping.mapper import SemanticMap, SemanticMapper
from dipp.mapping.projection import camera_intrinsics, normalised_rays
from dipp.sim.grid import SceneGrids
from dipp.sim.scene import Scene

_SQUARE = np.ones((3, 3), dtype=bool)


# ------------------------------------------------------------------------------------ trajectories
def scan_poses(scene: Scene, grids: SceneGrids, n_yaws: int = 12, start_yaw: float = 0.0,
               cover_rooms: bool = False, max_range: float | None = None) -> np.ndarray:
    """(N, 3) world poses (x, y, yaw) of the scripted scan: for each room in scene order, stop on the
    navigable cell inside the room nearest its centroid and turn through ``n_yaws`` headings
    360°/n_yaws apart. Rooms with no navigable cell are skipped.

    With ``cover_rooms`` a room whose floor is partly out of sight from that stop (an L-shaped
    hallway's arm: walls occlude, furniture does not count) gets further stops, each on the navigable
    cell nearest the centroid of the largest unseen part, until at most 10% of the room is unseen
    (or 3 extra stops). Sight reaches ``max_range`` (default SensorConfig().max_depth)."""
    if n_yaws < 1:
        raise ValueError(f"n_yaws must be >= 1, got {n_yaws}")
    max_range = SensorConfig().max_depth if max_range is None else max_range
    yaws = [float(np.arctan2(np.sin(y), np.cos(y))) for y in start_yaw + np.arange(n_yaws) * (2 * math.pi / n_yaws)]
    out = []
    for room in scene.rooms:
        inside = rasterize_polygon(grids.spec, np.asarray(room.polygon)) & grids.floor
        nav = inside & grids.navigable
        if not nav.any():
            continue
        c = room.shape.centroid
        stops = [_nearest_cell(grids, nav, (c.x, c.y))]
        if cover_rooms:
            seen = np.zeros_like(inside)
            for _ in range(3):
                seen |= visible_cells(grids.walls, stops[-1], max_range / grids.spec.resolution)
                unseen = inside & ~seen
                if unseen.sum() <= 0.1 * inside.sum():
                    break
                labels, n = ndimage.label(unseen, structure=_SQUARE)
                part = labels == 1 + int(np.argmax(np.bincount(labels.ravel())[1:]))
                if not (part & nav).any():
                    break
                centre = grids.spec.cell_to_world(np.argwhere(part)).mean(axis=0)
                stops.append(_nearest_cell(grids, part & nav, centre))
        for rc in stops:
            x, y = grids.spec.cell_to_world(rc)
            out.extend((float(x), float(y), yaw) for yaw in yaws)
    if not out:
        raise ValueError(f"scene {scene.name!r} has no navigable cell in any room")
    return np.asarray(out, dtype=np.float64)


def _nearest_cell(grids: SceneGrids, mask: np.ndarray, xy) -> tuple[int, int]:
    cells = np.argwhere(mask)
    pts = grids.spec.cell_to_world(cells)
    k = int(np.argmin((pts[:, 0] - xy[0]) ** 2 + (pts[:, 1] - xy[1]) ** 2))
    return int(cells[k, 0]), int(cells[k, 1])


def visible_cells(occluder: np.ndarray, origin: tuple[int, int], max_range_cells: float,
                  n_rays: int = 720) -> np.ndarray:
    """Cells in line of sight of a cell on a 2-D grid: rays every 360°/n_rays, sampled each half
    cell, stop at the first occluder cell (which is itself seen), up to ``max_range_cells``."""
    occluder = np.asarray(occluder, dtype=bool)
    theta = np.arange(n_rays) * (2 * math.pi / n_rays)
    steps = (np.arange(int(math.ceil(2 * max_range_cells))) + 0.5) / 2
    r = np.floor(origin[0] + 0.5 + np.sin(theta)[:, None] * steps[None, :]).astype(np.int64)
    c = np.floor(origin[1] + 0.5 + np.cos(theta)[:, None] * steps[None, :]).astype(np.int64)
    ok = (r >= 0) & (r < occluder.shape[0]) & (c >= 0) & (c < occluder.shape[1])
    hit = np.where(ok, occluder[np.clip(r, 0, occluder.shape[0] - 1), np.clip(c, 0, occluder.shape[1] - 1)], True)
    # A sample is seen when no earlier sample of its ray hit an occluder.
    before = np.zeros_like(hit)
    before[:, 1:] = np.logical_or.accumulate(hit, axis=1)[:, :-1]
    keep = ok & ~before
    out = np.zeros_like(occluder)
    out[r[keep], c[keep]] = True
    return out


def drifted_poses(poses: np.ndarray, rng: np.random.Generator, task: TaskConfig | None = None) -> np.ndarray:
    """Odometry estimates of a pose sequence: the first pose is exact, every later one is the previous
    estimate composed with the true relative motion plus noise. A motion of distance d counts as
    ceil(d / forward_step) forward steps (each N(0, odom_trans_std) forward and sideways) and a turn
    of |dyaw| as round(|dyaw| / turn_angle) actions; every action adds N(0, odom_rot_std_deg) to the
    heading. Heading drift then bends all later displacements, as real dead reckoning does."""
    task = task or TaskConfig()
    poses = np.asarray(poses, dtype=np.float64)
    if poses.ndim != 2 or poses.shape[1] != 3:
        raise ValueError(f"poses must be (N, 3), got {poses.shape}")
    est = poses.copy()
    rot_std, turn = math.radians(task.odom_rot_std_deg), math.radians(task.turn_angle_deg)
    for i in range(1, len(poses)):
        prev, cur = poses[i - 1], poses[i]
        c, s = math.cos(prev[2]), math.sin(prev[2])
        dx, dy = cur[0] - prev[0], cur[1] - prev[1]
        fwd, lat = c * dx + s * dy, -s * dx + c * dy  # true motion in the previous body frame
        dyaw = math.atan2(math.sin(cur[2] - prev[2]), math.cos(cur[2] - prev[2]))
        n_fwd = math.ceil(math.hypot(dx, dy) / task.forward_step - 1e-9)
        n_act = n_fwd + max(round(abs(dyaw) / turn), 1 if n_fwd == 0 else 0)
        if n_fwd:
            fwd += rng.normal(0.0, task.odom_trans_std * math.sqrt(n_fwd))
            lat += rng.normal(0.0, task.odom_trans_std * math.sqrt(n_fwd))
        dyaw += rng.normal(0.0, rot_std * math.sqrt(n_act))
        ce, se = math.cos(est[i - 1, 2]), math.sin(est[i - 1, 2])
        est[i, 0] = est[i - 1, 0] + ce * fwd - se * lat
        est[i, 1] = est[i - 1, 1] + se * fwd + ce * lat
        est[i, 2] = math.atan2(math.sin(est[i - 1, 2] + dyaw), math.cos(est[i - 1, 2] + dyaw))
    return est


# ----------------------------------------------------------------------------------------- scans
@dataclass(frozen=True)
class ScanFrames:
    """The observations of a trajectory, stacked: what the mapper and the figures need."""

    poses: np.ndarray  # (N, 3) true world poses
    depth: np.ndarray  # (N, H, W) float32
    semantic: np.ndarray  # (N, H, W) int16
    instance: np.ndarray  # (N, H, W) int32


def render_scan(scene: Scene, poses: np.ndarray, sensor: SensorConfig | None = None,
                rng: np.random.Generator | None = None) -> ScanFrames:
    """Render a scene from every pose with the simulator's sensor (rng only for seg_noise)."""
    from dipp.sim.mesh import scene_mesh
    from dipp.sim.sensor import Sensor

    cam = Sensor(scene_mesh(scene), sensor or SensorConfig())
    obs = [cam.render(float(x), float(y), float(yaw), rng=rng) for x, y, yaw in np.asarray(poses)]
    return ScanFrames(np.asarray(poses, dtype=np.float64), np.stack([o["depth"] for o in obs]),
                      np.stack([o["semantic"] for o in obs]), np.stack([o["instance"] for o in obs]))


def house_mapper(scene: Scene, sensor: SensorConfig | None = None, grid: GridConfig | None = None,
                 cfg: MapperConfig | None = None) -> SemanticMapper:
    """A mapper whose map is centred on the house and covers it with a metre to spare (at least
    GridConfig.map_size_cells), so a scan through every room never leaves the map."""
    grid = grid or GridConfig()
    xmin, ymin, xmax, ymax = scene.bounds()
    side = math.ceil((max(xmax - xmin, ymax - ymin) + 2.0) / grid.resolution)
    grid = replace(grid, map_size_cells=max(grid.map_size_cells, side))
    mapper = SemanticMapper(sensor, grid, cfg)
    mapper.reset(((xmin + xmax) / 2, (ymin + ymax) / 2))
    return mapper


def map_scan(scene: Scene, frames: ScanFrames, poses: np.ndarray | None = None, sensor: SensorConfig | None = None,
             grid: GridConfig | None = None, cfg: MapperConfig | None = None) -> SemanticMap:
    """The map of a scan, built from ``poses`` (default: the true ones; pass drifted_poses for
    odometry noise) with a house_mapper."""
    mapper = house_mapper(scene, sensor, grid, cfg)
    poses = frames.poses if poses is None else np.asarray(poses, dtype=np.float64)
    if len(poses) != len(frames.depth):
        raise ValueError(f"{len(poses)} poses for {len(frames.depth)} frames")
    for k in range(len(poses)):
        mapper.update(frames.depth[k], frames.semantic[k], poses[k])
    return mapper.map


# -------------------------------------------------------------------------------------- visibility
def scan_visibility(scene: Scene, frames: ScanFrames, sensor: SensorConfig | None = None,
                    grid: GridConfig | None = None) -> np.ndarray:
    """in_band_pixel_counts summed over a scan's frames."""
    total = np.zeros(len(scene.objects), dtype=np.int64)
    for depth, inst in zip(frames.depth, frames.instance):
        total += in_band_pixel_counts(depth, inst, len(scene.objects), sensor, grid)
    return total


def in_band_pixel_counts(depth: np.ndarray, instance: np.ndarray, n_objects: int,
                         sensor: SensorConfig | None = None, grid: GridConfig | None = None) -> np.ndarray:
    """(n_objects,) pixels of each object instance whose surface point lies in the mapper's obstacle
    band and within the measured depth range: what the mapper can see of it in this frame."""
    sensor, grid = sensor or SensorConfig(), grid or GridConfig()
    depth, instance = np.asarray(depth), np.asarray(instance)
    if depth.shape != instance.shape or depth.ndim != 2:
        raise ValueError(f"depth {depth.shape} and instance {instance.shape} must be equal (H, W) shapes")
    h, w = depth.shape
    _, yn = normalised_rays(h, w, camera_intrinsics(w, h, sensor.hfov_deg), np.float64)
    z = sensor.camera_height - yn * depth
    # Measured depths only, as the mapper: clipped at min_depth or max_depth is no point.
    ok = (depth > sensor.min_depth * (1 + 1e-6)) & (depth < sensor.max_depth * (1 - 1e-6))
    ok &= (instance >= 0) & (instance < n_objects)
    ok &= (z >= grid.obstacle_min_height) & (z <= sensor.camera_height + grid.obstacle_max_height_margin)
    return np.bincount(instance[ok].astype(np.int64), minlength=n_objects)[:n_objects]


# ---------------------------------------------------------------------------------------- figures
def _to_scene(mask: np.ndarray, smap: SemanticMap, grids: SceneGrids) -> tuple[np.ndarray, int]:
    """A map mask in the scene's grid, and how many of its cells fell outside that grid."""
    mask = np.asarray(mask, dtype=bool)
    moved = transfer(mask, smap.spec, grids.spec, fill=False)
    return moved, int(mask.sum()) - int(moved.sum())


def _iou(inter: int, union: int) -> float:
    return float(inter) / union if union else 1.0


def explored_iou(smap: SemanticMap, grids: SceneGrids) -> float:
    """IoU of the mapper's explored cells with the house (floor | walls); explored cells off the
    house, outside the scene grid included, are false positives."""
    pred, outside = _to_scene(smap.data[CH_EXPLORED], smap, grids)
    house = grids.floor | grids.walls
    return _iou(int((pred & house).sum()), int((pred | house).sum()) + outside)


def tolerant_scores(pred: np.ndarray, true: np.ndarray, tolerance: int,
                    extra_false: int = 0) -> tuple[float, float, float]:
    """(IoU, precision, recall) where a cell matches when the other mask has a cell within
    ``tolerance`` cells (Chebyshev). Precision p counts predicted cells near a true cell, recall r
    true cells near a predicted one, and IoU = 1 / (1/p + 1/r - 1), which is the plain IoU when
    tolerance is 0. ``extra_false`` adds predicted cells known to be wrong (off the grid)."""
    pred, true = np.asarray(pred, dtype=bool), np.asarray(true, dtype=bool)
    n_pred, n_true = int(pred.sum()) + extra_false, int(true.sum())
    if n_pred == 0 and n_true == 0:
        return 1.0, 1.0, 1.0
    if n_pred == 0 or n_true == 0:
        return 0.0, float(n_pred == 0), float(n_true == 0)
    grow = (lambda m: ndimage.binary_dilation(m, _SQUARE, iterations=tolerance)) if tolerance else (lambda m: m)
    precision = int((pred & grow(true)).sum()) / n_pred
    recall = int((true & grow(pred)).sum()) / n_true
    if precision == 0 or recall == 0:
        return 0.0, precision, recall
    return 1.0 / (1.0 / precision + 1.0 / recall - 1.0), precision, recall


def tolerant_iou(pred: np.ndarray, true: np.ndarray, tolerance: int, extra_false: int = 0) -> float:
    """The IoU of tolerant_scores."""
    return tolerant_scores(pred, true, tolerance, extra_false)[0]


def obstacle_scores(smap: SemanticMap, grids: SceneGrids, tolerance: int = 1) -> tuple[float, float, float]:
    """Tolerant (IoU, precision, recall) of the obstacle channel with the complete map's (walls and
    in-band objects, whole footprints: the inside of a box the camera cannot see over counts too)."""
    pred, outside = _to_scene(smap.data[CH_OBSTACLE], smap, grids)
    return tolerant_scores(pred, grids.semantic_map[CH_OBSTACLE].astype(bool), tolerance, outside)


def obstacle_iou(smap: SemanticMap, grids: SceneGrids, tolerance: int = 1) -> float:
    """Tolerant IoU of the obstacle channel with the complete map's."""
    return obstacle_scores(smap, grids, tolerance)[0]


def recall_objects(scene: Scene, visible_pixels: np.ndarray, min_height: float = 0.3, min_pixels: int = 1) -> list[int]:
    """Indices of the objects the recall counts: a map category, taller than ``min_height`` and seen
    in the band by at least ``min_pixels`` pixels over the trajectory."""
    return [i for i, o in enumerate(scene.objects)
            if o.category in CATEGORIES and o.size[2] > min_height and visible_pixels[i] >= min_pixels]


def category_recall(smap: SemanticMap, grids: SceneGrids, scene: Scene, objects: list[int],
                    tolerance: int = 2) -> tuple[float, list[int]]:
    """Fraction of ``objects`` whose category channel has a cell within ``tolerance`` cells of the
    object's footprint; and the indices of those missed. 1.0 when there are none to find."""
    missed = []
    channels: dict[str, np.ndarray] = {}
    for i in objects:
        obj = scene.objects[i]
        foot = rasterize_polygon(grids.spec, obj.corners())
        if not foot.any():  # thinner than a cell: its centre's cell
            r, c = grids.spec.world_to_cell(obj.center)
            foot[r, c] = True
        near = ndimage.binary_dilation(foot, _SQUARE, iterations=tolerance) if tolerance else foot
        if obj.category not in channels:
            ch = category_channel(category_index(obj.category))
            channels[obj.category] = _to_scene(smap.data[ch], smap, grids)[0]
        pred = channels[obj.category]
        if not (pred & near).any():
            missed.append(i)
    return (1.0 - len(missed) / len(objects) if objects else 1.0), missed


def category_precision(smap: SemanticMap, grids: SceneGrids, tolerance: int = 2) -> tuple[float, int]:
    """Fraction of the mapper's category cells within ``tolerance`` cells of a true cell of the same
    category in the complete map, over all categories; and the number of category cells. 1.0 when
    the map has no category cell."""
    good = total = 0
    for k in range(len(CATEGORIES)):
        ch = category_channel(k)
        pred, outside = _to_scene(smap.data[ch], smap, grids)
        n = int(pred.sum()) + outside
        if n == 0:
            continue
        true = grids.semantic_map[ch].astype(bool)
        near = ndimage.binary_dilation(true, _SQUARE, iterations=tolerance) if tolerance and true.any() else true
        good += int((pred & near).sum())
        total += n
    return (good / total if total else 1.0), total


@dataclass(frozen=True)
class MapQuality:
    explored_iou: float
    obstacle_iou: float  # with ``obstacle_tolerance`` cells of tolerance
    obstacle_precision: float  # mapped obstacle cells near a true one
    obstacle_recall: float  # true obstacle cells near a mapped one (what the camera could see of them)
    wall_recall: float  # wall cells near a mapped obstacle: the part of the obstacles a camera can see whole
    category_recall: float  # objects found / objects in view
    category_precision: float
    objects_in_view: int
    objects_missed: tuple[int, ...]
    category_cells: int

    def to_dict(self) -> dict:
        return asdict(self)


def evaluate_map(smap: SemanticMap, grids: SceneGrids, scene: Scene, visible_pixels: np.ndarray,
                 obstacle_tolerance: int = 1, category_tolerance: int = 2, min_height: float = 0.3,
                 min_pixels: int = 1) -> MapQuality:
    """All the issue-3 figures of one map; ``visible_pixels`` from in_band_pixel_counts summed over
    the frames that built the map."""
    objects = recall_objects(scene, visible_pixels, min_height, min_pixels)
    recall, missed = category_recall(smap, grids, scene, objects, category_tolerance)
    precision, cells = category_precision(smap, grids, category_tolerance)
    o_iou, o_prec, o_rec = obstacle_scores(smap, grids, obstacle_tolerance)
    pred, _ = _to_scene(smap.data[CH_OBSTACLE], smap, grids)
    grown = ndimage.binary_dilation(pred, _SQUARE, iterations=obstacle_tolerance) if obstacle_tolerance else pred
    walls = int(grids.walls.sum())
    wall_recall = float((grown & grids.walls).sum()) / walls if walls else 1.0
    return MapQuality(explored_iou(smap, grids), o_iou, o_prec, o_rec, wall_recall, recall, precision,
                      len(objects), tuple(missed), cells)
