"""The egocentric RGB-D + semantic camera: Embree ray casting against a :class:`SceneMesh`.

Camera model (what a mapper needs to unproject): a pinhole at (x, y, camera_height) looking along
the agent's yaw with no pitch or roll; square pixels; HFOV ``hfov_deg`` across the full image
width. Pixel (row v, column u) has its centre at image coordinates (u, v) and looks along
((u - cx) / fx, (v - cy) / fy, 1) in the camera frame (x right, y down, z forward), with
(fx, fy, cx, cy) = :attr:`Sensor.intrinsics` and (cx, cy) = ((W - 1) / 2, (H - 1) / 2).

``depth`` is z-depth (distance along the optical axis, as Habitat's depth sensor), clipped to
[min_depth, max_depth]; a ray that hits nothing reads max_depth. ``semantic`` and ``instance`` come
from the face hit and are not limited by the depth range (as Habitat's semantic sensor).
"""

from __future__ import annotations

import math

import numpy as np
from embreex import mesh_construction
from embreex import rtcore_scene as rtcs
from scipy import ndimage

from dipp.categories import CATEGORIES, NO_CATEGORY, NUM_CATEGORIES
from dipp.config import SensorConfig
from dipp.sim.mesh import KIND_CEILING, KIND_FLOOR, KIND_OBJECT, KIND_WALL, SceneMesh

# Base colours (RGB 0..255) for the shaded picture: one per category, one per structural kind.
CATEGORY_COLOURS: dict[str, tuple[int, int, int]] = {
    "chair": (214, 96, 77), "couch": (67, 147, 195), "potted_plant": (77, 175, 74),
    "bed": (152, 78, 163), "toilet": (240, 240, 235), "tv": (40, 40, 48),
    "dining_table": (166, 118, 29), "oven": (120, 120, 130), "sink": (190, 200, 210),
    "refrigerator": (225, 228, 232), "book": (228, 26, 28), "clock": (255, 200, 60),
    "vase": (0, 160, 160), "cup": (250, 150, 180), "bottle": (100, 200, 120),
}
KIND_COLOURS: dict[int, tuple[int, int, int]] = {
    KIND_FLOOR: (176, 146, 110),  # wooden floor
    KIND_WALL: (222, 214, 196),  # painted walls
    KIND_OBJECT: (140, 128, 116),  # obstacle-only furniture
    KIND_CEILING: (240, 240, 240),
}
BACKGROUND_COLOUR = (0, 0, 0)  # rays that leave the scene
FOG_COLOUR = (200, 205, 215)
FOG_AT_MAX_DEPTH = 0.35  # fraction of fog colour mixed in at max_depth (a depth cue in pictures)
LIGHT_DIRECTION = (0.35, 0.55, 0.76)  # one fixed directional light, so shading is per face
AMBIENT = 0.45
DEFAULT_SENSOR_CONFIG = SensorConfig()  # frozen, so one shared default instance is safe


class Sensor:
    """RGB-D + semantic + instance camera over one mesh. Not thread-safe (it reuses ray buffers);
    pickling rebuilds the Embree scene, so a Sensor can be sent to worker processes."""

    def __init__(self, mesh: SceneMesh, cfg: SensorConfig = DEFAULT_SENSOR_CONFIG):
        _check_config(cfg)
        self.mesh, self.cfg = mesh, cfg
        self._build()

    # ------------------------------------------------------------------------------------ setup
    def _build(self) -> None:
        mesh, cfg = self.mesh, self.cfg
        self._scene = rtcs.EmbreeScene()
        # One geometry, so Embree's primID is the face index into the mesh.
        mesh_construction.TriangleMesh(self._scene, mesh.vertices.astype(np.float32),
                                       mesh.faces.astype(np.int32))
        w, h = cfg.width, cfg.height
        fx = w / (2.0 * math.tan(math.radians(cfg.hfov_deg) / 2.0))
        self._intrinsics = (fx, fx, (w - 1) / 2.0, (h - 1) / 2.0)
        u, v = np.meshgrid(np.arange(w), np.arange(h))
        xc = (u - self._intrinsics[2]) / fx
        yc = (v - self._intrinsics[3]) / fx
        # Directions at yaw 0 in the world frame (forward +x, right -y, down -z). Their forward
        # component is 1, so Embree's hit distance t (in units of the direction length) is the
        # z-depth itself: t * |d| * cos(angle to the axis) with cos = 1 / |d|.
        self._dirs0 = np.stack([np.ones_like(xc), -xc, -yc], axis=-1).reshape(-1, 3).astype(np.float32)
        self._dirs = np.empty_like(self._dirs0)  # rotated copy, rewritten by every cast
        self._origins = np.empty_like(self._dirs0)

        # Per-face lookup tables with a sentinel last entry: primID -1 (no hit) indexes it.
        self._semantic_lut = np.append(mesh.face_category, np.int16(NO_CATEGORY)).astype(np.int16)
        self._instance_lut = np.append(mesh.face_instance, np.int32(-1)).astype(np.int32)
        colours = np.vstack([_face_colours(mesh), np.asarray(BACKGROUND_COLOUR, np.float32)])
        self._colour_lut = [np.ascontiguousarray(colours[:, k]) for k in range(3)]  # one per channel
        self._fog_rgb = np.asarray(FOG_COLOUR, np.float32)
        # Category of each instance (from its faces), for the segmentation-noise model.
        self._instance_category = np.full(max(mesh.num_instances, 1), NO_CATEGORY, np.int16)
        obj = mesh.face_instance >= 0
        self._instance_category[mesh.face_instance[obj]] = mesh.face_category[obj]

    def __getstate__(self):
        return {"mesh": self.mesh, "cfg": self.cfg}

    def __setstate__(self, state):
        self.mesh, self.cfg = state["mesh"], state["cfg"]
        self._build()

    @property
    def intrinsics(self) -> tuple[float, float, float, float]:
        """(fx, fy, cx, cy) in pixels; see the module docstring for the pixel convention."""
        return self._intrinsics

    # ----------------------------------------------------------------------------------- render
    def cast(self, x: float, y: float, yaw: float) -> tuple[np.ndarray, np.ndarray]:
        """Raw ray cast: (z-depth (H*W,) float32 unclipped, 1e37 where nothing is hit; face index
        (H*W,) int32, -1 where nothing is hit), rows first."""
        for name, val in (("x", x), ("y", y), ("yaw", yaw)):
            if not math.isfinite(val):
                raise ValueError(f"Sensor.render: {name} must be finite, got {val}")
        c, s = math.cos(yaw), math.sin(yaw)
        # Rotation about z by yaw (row vectors, so multiply by the transpose).
        rot_t = np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]], np.float32)
        np.matmul(self._dirs0, rot_t, out=self._dirs)
        self._origins[:] = (x, y, self.cfg.camera_height)
        hit = self._scene.run(self._origins, self._dirs, output=1)
        return hit["tfar"], hit["primID"]

    def categories_of(self, prim: np.ndarray) -> np.ndarray:
        """The CATEGORIES index (or -1) of the faces ``cast`` hit (int16, -1 where nothing is hit)."""
        return self._semantic_lut.take(prim)

    def render(self, x: float, y: float, yaw: float, rng: np.random.Generator | None = None,
               rgb: bool = True) -> dict:
        """One frame at world pose (x, y, yaw): "rgb" (H, W, 3) uint8, "depth" (H, W) float32 z-depth
        in metres clipped to [min_depth, max_depth], "semantic" (H, W) int16 CATEGORIES index or -1,
        "instance" (H, W) int32 object index or -1. Without ``rgb`` there is no "rgb" (the agents read
        depth and semantics; the colours cost a tenth of a frame).

        With ``cfg.seg_noise`` the semantic image is a detector-like corruption of the ground truth
        (see :func:`noisy_segmentation`) drawn from ``rng``, which is then required; "instance"
        always stays ground truth."""
        cfg = self.cfg
        if cfg.seg_noise and rng is None:
            raise ValueError("Sensor.render: cfg.seg_noise is on, so pass a seeded np.random.Generator as rng")
        t, prim = self.cast(x, y, yaw)
        shape = (cfg.height, cfg.width)
        depth = np.clip(t, cfg.min_depth, cfg.max_depth)
        semantic = self._semantic_lut.take(prim).reshape(shape)
        instance = self._instance_lut.take(prim).reshape(shape)
        if cfg.seg_noise:
            semantic = noisy_segmentation(semantic, instance, self._instance_category, cfg, rng)
        out = {"rgb": self._colours(prim, depth, shape)} if rgb else {}
        out.update(depth=depth.reshape(shape), semantic=semantic, instance=instance)
        return out

    def picture(self, x: float, y: float, yaw: float) -> np.ndarray:
        """The RGB frame (H, W, 3) uint8 at world pose (x, y, yaw), as ``render`` draws it."""
        t, prim = self.cast(x, y, yaw)
        return self._colours(prim, np.clip(t, self.cfg.min_depth, self.cfg.max_depth),
                             (self.cfg.height, self.cfg.width))

    def _colours(self, prim: np.ndarray, depth: np.ndarray, shape) -> np.ndarray:
        """The shaded picture (H, W, 3) uint8 of a cast's faces and (flat) depths."""
        cfg = self.cfg
        # Colour channel by channel: 1-D gathers and arithmetic are ~3x faster than on (N, 3) rows.
        fog = depth * np.float32(FOG_AT_MAX_DEPTH / cfg.max_depth)
        keep = 1.0 - fog
        rgb = np.empty((prim.size, 3), np.uint8)
        for k in range(3):
            ch = self._colour_lut[k].take(prim)
            ch *= keep
            ch += self._fog_rgb[k] * fog
            rgb[:, k] = ch
        return rgb.reshape(shape + (3,))


# ----------------------------------------------------------------------------------------- helpers
def noisy_segmentation(semantic: np.ndarray, instance: np.ndarray, instance_category: np.ndarray,
                       cfg: SensorConfig, rng: np.random.Generator) -> np.ndarray:
    """A detector-like semantic image from ground truth. For each visible instance that has a
    category (in increasing instance order, one uniform draw each): with ``seg_miss_prob`` it is
    missed (-1), else with ``seg_confusion_prob`` it is labelled as another category, chosen
    uniformly. Then every instance mask is eroded by ``seg_erode_px`` pixels (a square structuring
    element; the image border does not erode, as the object may continue beyond it), as detector
    masks rarely reach object boundaries. Pixels without an instance keep their label."""
    semantic = np.asarray(semantic)
    instance = np.asarray(instance)
    ids = np.flatnonzero(np.bincount(instance.ravel() + 1)[1:])  # visible instances, sorted (faster than unique)
    gt = instance_category[ids].astype(np.int16)
    u = rng.random(len(ids))
    other = rng.integers(0, NUM_CATEGORIES - 1, len(ids))
    other = other + (other >= gt)  # skip the true category, keep the draw uniform over the rest
    label = gt.copy()
    confused = (u >= cfg.seg_miss_prob) & (u < cfg.seg_miss_prob + cfg.seg_confusion_prob) & (gt >= 0)
    label[confused] = other[confused]
    label[u < cfg.seg_miss_prob] = NO_CATEGORY
    lut = np.full(int(instance.max(initial=-1)) + 2, NO_CATEGORY, np.int16)  # last entry: instance -1
    lut[ids] = label
    out = np.where(instance >= 0, lut[instance], semantic).astype(np.int16)
    k = cfg.seg_erode_px
    if k > 0:
        size = 2 * k + 1
        # A pixel survives the erosion of its own instance's mask iff its whole window is that instance.
        keep = (ndimage.maximum_filter(instance, size=size, mode="nearest")
                == ndimage.minimum_filter(instance, size=size, mode="nearest"))
        out[~keep & (instance >= 0)] = NO_CATEGORY
    return out


def _face_colours(mesh: SceneMesh) -> np.ndarray:
    """(F, 3) float32 shaded colour of each face: its base colour times a two-sided Lambert term for
    one fixed light (two-sided because scanned meshes are not consistently wound)."""
    base = np.array([KIND_COLOURS[k] for k in range(4)], np.float32)[mesh.face_kind]
    cat_rgb = np.array([CATEGORY_COLOURS[c] for c in CATEGORIES], np.float32)
    has_cat = mesh.face_category >= 0
    base[has_cat] = cat_rgb[mesh.face_category[has_cat]]
    light = np.asarray(LIGHT_DIRECTION) / np.linalg.norm(LIGHT_DIRECTION)
    lambert = np.abs(mesh.face_normals() @ light)
    shade = AMBIENT + (1.0 - AMBIENT) * lambert
    return (base * shade[:, None].astype(np.float32)).astype(np.float32)


def _check_config(cfg: SensorConfig) -> None:
    problems = []
    if cfg.width < 1 or cfg.height < 1:
        problems.append(f"image size {cfg.width} x {cfg.height} must be positive")
    if not 0 < cfg.hfov_deg < 180:
        problems.append(f"hfov_deg {cfg.hfov_deg} must lie in (0, 180)")
    if not 0 <= cfg.min_depth < cfg.max_depth:
        problems.append(f"depth range [{cfg.min_depth}, {cfg.max_depth}] must satisfy 0 <= min < max")
    if not math.isfinite(cfg.camera_height):
        problems.append("camera_height must be finite")
    for name in ("seg_miss_prob", "seg_confusion_prob"):
        if not 0 <= getattr(cfg, name) <= 1:
            problems.append(f"{name} {getattr(cfg, name)} must lie in [0, 1]")
    if cfg.seg_miss_prob + cfg.seg_confusion_prob > 1:
        problems.append("seg_miss_prob + seg_confusion_prob must not exceed 1")
    if cfg.seg_erode_px < 0:
        problems.append(f"seg_erode_px {cfg.seg_erode_px} must be >= 0")
    if problems:
        raise ValueError("SensorConfig: " + "; ".join(problems))
