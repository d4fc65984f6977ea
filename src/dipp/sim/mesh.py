"""The triangle mesh of a scene: what the ray-cast sensor sees.

A :class:`SceneMesh` is one triangle soup with a label per face: the object it belongs to, the
object's semantic category and the kind of surface (floor, wall, object, ceiling). Faces are wound
counter-clockwise seen from outside a solid (from above for floors, from below for ceilings), so the
right-hand normal points into the room. :func:`scene_mesh` builds it from a ``dipp-scene/1`` scene;
:mod:`dipp.sim.mesh_import` builds it from a scanned or modelled mesh.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from shapely.geometry import Polygon

from dipp.categories import CATEGORIES, NO_CATEGORY, NUM_CATEGORIES
from dipp.sim.grid import wall_rectangles
from dipp.sim.scene import Scene

KIND_FLOOR, KIND_WALL, KIND_OBJECT, KIND_CEILING = 0, 1, 2, 3
KIND_NAMES: tuple[str, ...] = ("floor", "wall", "object", "ceiling")

# Faces of a box whose vertices are the footprint corners 0..3 (counter-clockwise from above) at the
# base, then the same corners 4..7 at the top; every triangle is wound so its normal points outward.
_BOX_FACES = np.array([
    [0, 2, 1], [0, 3, 2],  # bottom, normal -z
    [4, 5, 6], [4, 6, 7],  # top, normal +z
    [0, 1, 5], [0, 5, 4],
    [1, 2, 6], [1, 6, 5],
    [2, 3, 7], [2, 7, 6],
    [3, 0, 4], [3, 4, 7],
], dtype=np.int32)


@dataclass(frozen=True, eq=False)
class SceneMesh:
    """A labelled triangle mesh in world metres (z up). Arrays are read-only.

    vertices (V, 3) float64; faces (F, 3) int32 indices into vertices; face_instance (F,) int32 the
    object index (into the scene's objects or an import's instance list) or -1 for structure;
    face_category (F,) int16 an index into CATEGORIES or NO_CATEGORY (-1) for floor, walls, ceiling
    and obstacle-only kinds; face_kind (F,) uint8, one of KIND_FLOOR, KIND_WALL, KIND_OBJECT,
    KIND_CEILING.
    """

    vertices: np.ndarray
    faces: np.ndarray
    face_instance: np.ndarray
    face_category: np.ndarray
    face_kind: np.ndarray

    def __post_init__(self):
        # Coerce to the contract's dtypes once, so consumers can index without checks.
        arrays = {
            "vertices": np.ascontiguousarray(self.vertices, dtype=np.float64),
            "faces": np.ascontiguousarray(self.faces, dtype=np.int32),
            "face_instance": np.ascontiguousarray(self.face_instance, dtype=np.int32),
            "face_category": np.ascontiguousarray(self.face_category, dtype=np.int16),
            "face_kind": np.ascontiguousarray(self.face_kind, dtype=np.uint8),
        }
        v, f = arrays["vertices"], arrays["faces"]
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"SceneMesh.vertices must have shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"SceneMesh.faces must have shape (F, 3), got {f.shape}")
        if len(f) == 0:
            raise ValueError("SceneMesh has no faces")
        if not np.isfinite(v).all():
            raise ValueError("SceneMesh.vertices contain NaN or infinite coordinates")
        if f.min() < 0 or f.max() >= len(v):
            raise ValueError(f"SceneMesh.faces index vertices outside 0..{len(v) - 1}")
        for name in ("face_instance", "face_category", "face_kind"):
            if arrays[name].shape != (len(f),):
                raise ValueError(f"SceneMesh.{name} must have shape ({len(f)},), got {arrays[name].shape}")
        if arrays["face_instance"].min() < -1:
            raise ValueError("SceneMesh.face_instance must be >= -1")
        cat = arrays["face_category"]
        if cat.min() < NO_CATEGORY or cat.max() >= NUM_CATEGORIES:
            raise ValueError(f"SceneMesh.face_category must lie in -1..{NUM_CATEGORIES - 1}")
        if arrays["face_kind"].max() > KIND_CEILING:
            raise ValueError(f"SceneMesh.face_kind must lie in 0..{KIND_CEILING}")
        for name, a in arrays.items():
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def num_faces(self) -> int:
        return len(self.faces)

    @property
    def num_instances(self) -> int:
        """1 + the largest object index (0 for a mesh of structure only)."""
        return int(self.face_instance.max()) + 1

    def triangles(self) -> np.ndarray:
        """(F, 3, 3) vertex coordinates of every face."""
        return self.vertices[self.faces]

    def face_normals(self) -> np.ndarray:
        """(F, 3) unit right-hand normals; zero for degenerate faces."""
        return face_normals(self.triangles())

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """(min xyz, max xyz) of the vertices that faces use."""
        used = self.vertices[np.unique(self.faces)]
        return used.min(axis=0), used.max(axis=0)

    def to_trimesh(self):
        """The mesh as a ``trimesh.Trimesh`` (unprocessed, so face order and labels still match), with
        the labels as face attributes; for export and inspection."""
        import trimesh

        m = trimesh.Trimesh(self.vertices, self.faces, process=False)
        m.face_attributes.update(instance=self.face_instance, category=self.face_category,
                                 kind=self.face_kind)
        return m


def face_normals(tri: np.ndarray) -> np.ndarray:
    """(F, 3) unit normals of triangles (F, 3, 3) by the right-hand rule; zero for degenerate ones."""
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return np.divide(n, length, out=np.zeros_like(n), where=length > 0)


def concatenate(parts: list[SceneMesh]) -> SceneMesh:
    """One mesh of several (face labels kept, vertex indices shifted)."""
    if not parts:
        raise ValueError("concatenate needs at least one mesh")
    offsets = np.cumsum([0] + [len(p.vertices) for p in parts[:-1]])
    return SceneMesh(
        np.concatenate([p.vertices for p in parts]),
        np.concatenate([p.faces + o for p, o in zip(parts, offsets)]),
        np.concatenate([p.face_instance for p in parts]),
        np.concatenate([p.face_category for p in parts]),
        np.concatenate([p.face_kind for p in parts]),
    )


# ------------------------------------------------------------------------------------------ builders
def prisms(corners: np.ndarray, z0: np.ndarray, z1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Vertical prisms over quadrilateral footprints: corners (N, 4, 2), base heights z0 (N,), top
    heights z1 (N,). Returns vertices (8N, 3) and outward-wound faces (12N, 3); prism i owns faces
    12i .. 12i+11. Footprints may be given in either orientation."""
    corners = np.asarray(corners, dtype=np.float64).reshape(-1, 4, 2)
    n = len(corners)
    z0 = np.broadcast_to(np.asarray(z0, dtype=np.float64), (n,))
    z1 = np.broadcast_to(np.asarray(z1, dtype=np.float64), (n,))
    # Shoelace sign: clockwise footprints are reversed so the box faces point outward.
    x, y = corners[..., 0], corners[..., 1]
    area2 = np.sum(x * np.roll(y, -1, axis=1) - np.roll(x, -1, axis=1) * y, axis=1)
    corners = np.where((area2 < 0)[:, None, None], corners[:, ::-1], corners)
    verts = np.empty((n, 8, 3))
    verts[:, :4, :2] = corners
    verts[:, 4:, :2] = corners
    verts[:, :4, 2] = z0[:, None]
    verts[:, 4:, 2] = z1[:, None]
    faces = (_BOX_FACES[None] + 8 * np.arange(n, dtype=np.int32)[:, None, None]).reshape(-1, 3)
    return verts.reshape(-1, 3), faces


def triangulate_polygon(xy: np.ndarray) -> np.ndarray:
    """Triangles (T, 3, 2) covering a simple polygon (N, 2), each counter-clockwise."""
    poly = Polygon(np.asarray(xy, dtype=np.float64))
    if not poly.is_valid or poly.area <= 0:
        raise ValueError("triangulate_polygon: polygon is self-intersecting or degenerate")
    parts = shapely.get_parts(shapely.constrained_delaunay_triangles(poly))
    tri = shapely.get_coordinates(parts).reshape(len(parts), 4, 2)[:, :3]  # rings repeat the first point
    ab, ac = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cw = ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0] < 0
    tri[cw] = tri[cw][:, ::-1]
    return tri


def _flat(tri_xy: np.ndarray, z: float, up: bool) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal triangles at height z; counter-clockwise input faces up, or down when not ``up``."""
    t = tri_xy if up else tri_xy[:, ::-1]
    verts = np.concatenate([t, np.full(t.shape[:2] + (1,), z)], axis=2).reshape(-1, 3)
    return verts, np.arange(len(verts), dtype=np.int32).reshape(-1, 3)


def scene_mesh(scene: Scene) -> SceneMesh:
    """The mesh of a scene: room floors at z = 0, walls (``wall_thickness`` wide, ``wall_height``
    tall) over :func:`dipp.sim.grid.wall_rectangles`, a ceiling at ``wall_height`` over every room,
    and each object as an oriented box from its elevation to its top. Object faces carry the
    object's index in ``scene.objects``; obstacle-only kinds have category NO_CATEGORY."""
    floor_tri = np.concatenate([triangulate_polygon(np.asarray(r.polygon)) for r in scene.rooms])
    pieces: list[tuple[np.ndarray, np.ndarray, int, int, int]] = []  # verts, faces, instance, cat, kind
    fv, ff = _flat(floor_tri, 0.0, up=True)
    pieces.append((fv, ff, -1, NO_CATEGORY, KIND_FLOOR))
    cv, cf = _flat(floor_tri, scene.wall_height, up=False)
    pieces.append((cv, cf, -1, NO_CATEGORY, KIND_CEILING))
    rects = wall_rectangles(scene)
    if rects:
        wv, wf = prisms(np.stack(rects), 0.0, scene.wall_height)
        pieces.append((wv, wf, -1, NO_CATEGORY, KIND_WALL))

    verts = [p[0] for p in pieces]
    faces = [p[1] for p in pieces]
    inst = [np.full(len(p[1]), p[2], np.int32) for p in pieces]
    cat = [np.full(len(p[1]), p[3], np.int16) for p in pieces]
    kind = [np.full(len(p[1]), p[4], np.uint8) for p in pieces]
    if scene.objects:
        objs = scene.objects
        ov, of = prisms(np.stack([o.corners() for o in objs]), np.array([o.elevation for o in objs]),
                        np.array([o.top for o in objs]))
        verts.append(ov)
        faces.append(of)
        inst.append(np.repeat(np.arange(len(objs), dtype=np.int32), 12))
        idx = {c: i for i, c in enumerate(CATEGORIES)}
        cat.append(np.repeat(np.array([idx.get(o.category, NO_CATEGORY) for o in objs], np.int16), 12))
        kind.append(np.full(len(of), KIND_OBJECT, np.uint8))

    offsets = np.cumsum([0] + [len(v) for v in verts[:-1]])
    return SceneMesh(np.concatenate(verts), np.concatenate([f + o for f, o in zip(faces, offsets)]),
                     np.concatenate(inst), np.concatenate(cat), np.concatenate(kind))
