"""Scenes from elsewhere: a scanned or modelled triangle mesh instead of a ``dipp-scene/1`` file.

Two inputs are understood:

* **PLY + sidecar.** A PLY whose faces carry an integer property (``object_id`` by default) and a
  JSON sidecar, by default ``<stem>.objects.json`` beside the PLY::

      {"format": "dipp-mesh-objects/1", "objects": {"12": "chair", "40": "cabinet"}}

  mapping object ids to categories (CATEGORIES or OBSTACLE_KINDS). Faces whose id is negative or
  not in the sidecar are structure (floor, walls, ceiling, clutter without a label); sidecar ids
  that no face carries are ignored. PLY polygons with more than three corners are fan-triangulated.
* **GLB / glTF.** Node or geometry names carry the category: ``chair``, ``chair_2``,
  ``potted_plant.001`` and ``Potted Plant`` are a chair, a chair and two potted plants. Each named
  node is one instance; unnamed child geometry belongs to its nearest named ancestor. Geometry whose
  name (and whose ancestors' names) is not a category is structure.

Both return an :class:`ImportedMesh` in the dipp frame: metres, z up, floor at z = 0. glTF is Y-up
by its specification, so GLBs are rotated by +90 degrees about x (glTF (x, y, z) -> dipp
(x, -z, y)); pass ``up="z"`` for a file that was written Z-up. PLY scans are usually Z-up already
(``up="z"`` is the default there). The floor (the lowest large upward-facing surface, see
:func:`floor_level`) is moved to z = 0 so the camera height of SensorConfig means what it says.

:func:`mesh_grids` turns any labelled mesh into the same :class:`dipp.sim.grid.SceneGrids` that
:func:`dipp.sim.grid.scene_grids` makes from a dipp scene.
"""

from __future__ import annotations

import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage

from dipp.categories import (
    CATEGORIES,
    CH_EXPLORED,
    CH_OBSTACLE,
    NO_CATEGORY,
    NUM_MAP_CHANNELS,
    OBSTACLE_KINDS,
    category_channel,
    is_known_kind,
)
from dipp.config import GridConfig, SensorConfig, TaskConfig
from dipp.geometry.grid import GridSpec
from dipp.sim.grid import SceneGrids
from dipp.sim.mesh import KIND_CEILING, KIND_FLOOR, KIND_OBJECT, KIND_WALL, SceneMesh, face_normals
from dipp.validation import InputError, read_json

SIDECAR_FORMAT = "dipp-mesh-objects/1"
STEP_HEIGHT = 0.1  # metres of geometry above the floor that the agent rolls over (thresholds, rugs)
AGENT_HEIGHT = 1.5  # metres: geometry up to here blocks the agent (as dipp.sim.grid.blocks_agent)
UP_COS = math.cos(math.radians(25.0))  # a face is horizontal if its normal is within 25 deg of z
MAX_HOLE_AREA = 0.25  # m²: smaller enclosed gaps inside structure are solid (pillars, wall interiors)
# How near (in cells) a cell centre may lie to a triangle's border and count as on it, hence inside:
# above float32's rounding of a house-sized coordinate (4e-5 cells at 25 m), so a border through a
# centre keeps it whichever way the file rounded (dipp.sim.hm3d moves its exports' near-ties beyond this).
ON_LINE = 1e-4
# Just under half a cell: a face through a cell centre then keeps that cell, as the fill counts centres
# on a triangle's border as inside.
_HALF_IN = 0.5 - ON_LINE
_CHUNK = 1 << 21  # candidate cells per vectorised rasterisation batch (bounds memory to ~100 MB)


class MeshImportError(ValueError):
    """A mesh or sidecar that cannot be imported; the message names the file and the problem."""

    def __init__(self, source: str | os.PathLike, problem: str):
        self.source, self.problem = str(source), problem
        super().__init__(f"{source}: {problem}")


@dataclass(frozen=True, eq=False)
class ImportedMesh:
    """A mesh in the dipp frame with its instances: ``mesh.face_instance`` indexes
    ``instance_categories`` (a CATEGORIES or OBSTACLE_KINDS name per instance).
    ``instance_names`` are the source's names for them (PLY object ids or GLB node names) and
    ``floor_offset`` the height (metres, after any Y-up rotation) that was subtracted from z to put
    the floor at 0."""

    mesh: SceneMesh
    instance_categories: list[str]
    instance_names: list[str] = field(default_factory=list)
    floor_offset: float = 0.0


# ------------------------------------------------------------------------------------------ loading
def load_mesh_scene(path: str | os.PathLike, **kwargs) -> ImportedMesh:
    """Load a ``.ply`` (with its sidecar) or a ``.glb`` / ``.gltf`` by its suffix; keyword arguments
    go to :func:`load_ply` or :func:`load_glb`."""
    suffix = Path(path).suffix.lower()
    if suffix == ".ply":
        return load_ply(path, **kwargs)
    if suffix in (".glb", ".gltf"):
        return load_glb(path, **kwargs)
    raise MeshImportError(path, f"unsupported mesh type {suffix!r}; expected .ply, .glb or .gltf")


load_mesh = load_mesh_scene  # short name


def sidecar_path(ply_path: str | os.PathLike) -> Path:
    """Where the object sidecar of a PLY is looked for: ``<stem>.objects.json`` beside it."""
    p = Path(ply_path)
    return p.with_name(p.stem + ".objects.json")


def read_sidecar(path: str | os.PathLike) -> dict[int, str]:
    """Object id -> category from a ``dipp-mesh-objects/1`` sidecar; MeshImportError on a bad file."""
    path = Path(path)
    if not path.is_file():
        raise MeshImportError(path, "missing object sidecar (a JSON file mapping object ids to categories, "
                                    f"{{\"format\": \"{SIDECAR_FORMAT}\", \"objects\": {{\"<id>\": \"<category>\"}}}})")
    try:
        data = read_json(path, max_bytes=64 * 2**20, max_containers=1000, what="object sidecar")
    except InputError as e:
        raise MeshImportError(path, f"sidecar is not JSON ({e.field}: {e.problem})") from None
    if not isinstance(data, dict) or data.get("format") != SIDECAR_FORMAT:
        got = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise MeshImportError(path, f"format must be {SIDECAR_FORMAT!r}, got {got!r}")
    objects = data.get("objects")
    if not isinstance(objects, dict):
        raise MeshImportError(path, "objects must be a JSON object mapping object ids to categories")
    out: dict[int, str] = {}
    for key, cat in objects.items():
        try:
            oid = int(key)
        except ValueError:
            raise MeshImportError(path, f"objects[{key!r}]: object id must be an integer") from None
        if not isinstance(cat, str) or not is_known_kind(cat):
            raise MeshImportError(path, f"objects[{key!r}]: unknown category {cat!r}; expected one of "
                                        f"{', '.join(CATEGORIES + OBSTACLE_KINDS)}")
        out[oid] = cat
    return out


def load_ply(path: str | os.PathLike, objects: str | os.PathLike | None = None, *,
             face_property: str = "object_id", up: str = "z") -> ImportedMesh:
    """A PLY with a per-face object id property and its sidecar (``objects``, default
    :func:`sidecar_path`). See the module docstring for the rules."""
    import trimesh

    path = Path(path)
    _check_up(up, path)
    if not path.is_file():
        raise MeshImportError(path, "no such file")
    try:
        loaded = trimesh.load_mesh(path, file_type="ply", process=False)
    except Exception as e:  # trimesh raises many types on malformed files
        raise MeshImportError(path, f"not a readable PLY file ({e})") from None
    meta = getattr(loaded, "metadata", {}).get("_ply_raw", {})
    raw = meta.get("face")
    if not isinstance(loaded, trimesh.Trimesh) or raw is None or raw.get("length", 0) == 0:
        raise MeshImportError(path, "has no faces (a point cloud cannot be rendered)")
    data = raw["data"]
    fields = _field_names(data)
    if face_property not in fields:
        others = [k for k in fields if k not in ("vertex_indices", "vertex_index")]
        raise MeshImportError(path, f"faces have no {face_property!r} property (face properties: {others})")
    ids = np.asarray(data[face_property]).reshape(-1)
    if ids.dtype.kind == "f" and np.all(ids == np.round(ids)):
        ids = ids.astype(np.int64)
    if ids.dtype.kind not in "iu" or len(ids) != raw["length"]:
        raise MeshImportError(path, f"face property {face_property!r} must be one integer per face")
    if len(loaded.faces) == raw["length"]:  # all triangles: trimesh kept them in file order
        faces, src = np.asarray(loaded.faces, dtype=np.int64), np.arange(raw["length"])
    else:
        lists = [k for k in fields if k in ("vertex_indices", "vertex_index")]
        if not lists:
            raise MeshImportError(path, "faces have no vertex_indices list")
        polys = data[lists[0]]
        if isinstance(polys, np.ndarray) and polys.dtype.names:  # binary: (count, indices) records
            polys = polys[polys.dtype.names[-1]]
        faces, src = _fan_triangulate(polys, path)
    vertex = meta.get("vertex", {}).get("data")
    if vertex is not None and all(k in _field_names(vertex) for k in "xyz"):
        vertices = np.column_stack([np.asarray(vertex[k], dtype=np.float64).reshape(-1) for k in "xyz"])
    else:
        vertices = np.asarray(loaded.vertices, dtype=np.float64)
    if faces.max(initial=-1) >= len(vertices):
        raise MeshImportError(path, "faces index vertices that do not exist")

    side = Path(objects) if objects is not None else sidecar_path(path)
    categories = read_sidecar(side)
    face_ids = ids[src].astype(np.int64)
    used = sorted(set(np.unique(face_ids[face_ids >= 0]).tolist()) & set(categories))
    keys = np.array(used, dtype=np.int64)
    face_instance = np.full(len(face_ids), -1, np.int32)
    if len(keys):  # instance index = rank of the object id among the labelled ones
        pos = np.minimum(np.searchsorted(keys, face_ids), len(keys) - 1)
        face_instance = np.where(keys[pos] == face_ids, pos, -1).astype(np.int32)
    return _finish(path, vertices, faces, face_instance, [categories[k] for k in used],
                   [str(k) for k in used], up)


def load_glb(path: str | os.PathLike, *, up: str = "y") -> ImportedMesh:
    """A GLB / glTF whose node or geometry names carry the categories (module docstring)."""
    import trimesh

    path = Path(path)
    _check_up(up, path)
    if not path.is_file():
        raise MeshImportError(path, "no such file")
    try:
        scene = trimesh.load_scene(path, process=False)
    except Exception as e:
        raise MeshImportError(path, f"not a readable glTF file ({e})") from None
    graph = scene.graph
    parents = graph.transforms.parents
    verts, faces, inst = [], [], []
    keys: dict[str, int] = {}
    cats: list[str] = []
    offset = 0
    for node in graph.nodes_geometry:
        matrix, geom_name = graph[node]
        geom = scene.geometry.get(geom_name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue  # points and lines are not surfaces the camera can hit
        owner = _named_owner(node, geom_name, parents)
        if owner is None:
            idx = -1
        else:
            key, cat = owner
            if key not in keys:
                keys[key] = len(cats)
                cats.append(cat)
            idx = keys[key]
        v = trimesh.transform_points(np.asarray(geom.vertices, dtype=np.float64), matrix)
        verts.append(v)
        faces.append(np.asarray(geom.faces, dtype=np.int64) + offset)
        inst.append(np.full(len(geom.faces), idx, np.int32))
        offset += len(v)
    if not faces:
        raise MeshImportError(path, "contains no triangle geometry")
    return _finish(path, np.concatenate(verts), np.concatenate(faces), np.concatenate(inst), cats,
                   list(keys), up)


def write_ply(path: str | os.PathLike, vertices: np.ndarray, faces: np.ndarray, object_ids: np.ndarray,
              face_property: str = "object_id") -> None:
    """A binary PLY that :func:`load_ply` reads: triangles with one integer object id each."""
    vertices = np.asarray(vertices, "<f4")
    faces = np.asarray(faces, "<i4")
    header = ["ply", "format binary_little_endian 1.0", f"element vertex {len(vertices)}", "property float x",
              "property float y", "property float z", f"element face {len(faces)}",
              "property list uchar int vertex_indices", f"property int {face_property}", "end_header"]
    rec = np.zeros(len(faces), np.dtype([("n", "u1"), ("v", "<i4", (3,)), ("id", "<i4")]))
    rec["n"], rec["v"], rec["id"] = 3, faces, np.asarray(object_ids, "<i4")
    Path(path).write_bytes(("\n".join(header) + "\n").encode() + vertices.tobytes() + rec.tobytes())


def write_sidecar(path: str | os.PathLike, objects: dict[int, str]) -> None:
    """The ``dipp-mesh-objects/1`` sidecar of a PLY: object id -> category or obstacle kind."""
    doc = {"format": SIDECAR_FORMAT, "objects": {str(k): v for k, v in sorted(objects.items())}}
    Path(path).write_text(json.dumps(doc, indent=1) + "\n")


def category_from_name(name: str) -> str | None:
    """The category a mesh or node name stands for, or None: lower-cased, spaces and hyphens as
    underscores, and numbering suffixes (``_2``, ``.001``) dropped; it must then be a category or an
    obstacle kind."""
    s = re.sub(r"[\s\-]+", "_", name.strip().lower())
    s = re.sub(r"([._]\d+)+$", "", s)
    return s if s and is_known_kind(s) else None


def _named_owner(node: str, geom_name: str, parents: dict) -> tuple[str, str] | None:
    """(instance key, category) of a geometry node: its own name, then its geometry's name, then
    the nearest ancestor whose name is a category; None for structure."""
    cat = category_from_name(node) or category_from_name(geom_name)
    if cat is not None:
        return node, cat
    seen = {node}
    current = parents.get(node)
    while current is not None and current not in seen:
        seen.add(current)
        cat = category_from_name(str(current))
        if cat is not None:
            return str(current), cat
        current = parents.get(current)
    return None


def _field_names(data) -> list[str]:
    """Property names of a trimesh PLY element: a dict (ASCII files) or a structured array (binary)."""
    return list(data.dtype.names or ()) if isinstance(data, np.ndarray) else list(data)


def _check_up(up: str, path: Path) -> None:
    if up not in ("y", "z"):
        raise MeshImportError(path, f"up must be 'y' or 'z', got {up!r}")


def _fan_triangulate(polys, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Triangles (T, 3) of PLY polygons and the polygon each came from (fan from the first corner)."""
    if isinstance(polys, np.ndarray) and polys.dtype != object and polys.ndim == 2:
        groups = {polys.shape[1]: (np.arange(len(polys)), polys)}
    else:
        lengths = np.array([len(p) for p in polys])
        groups = {}
        for k in np.unique(lengths):
            sel = np.nonzero(lengths == k)[0]
            groups[int(k)] = (sel, np.stack([np.asarray(polys[i]) for i in sel]))
    tris, srcs = [], []
    for k, (sel, corners) in groups.items():
        if k < 3:
            raise MeshImportError(path, f"a face has {k} corner(s); faces need at least 3")
        for j in range(1, k - 1):
            tris.append(corners[:, [0, j, j + 1]])
            srcs.append(sel)
    faces, src = np.concatenate(tris).astype(np.int64), np.concatenate(srcs)
    order = np.argsort(src, kind="stable")  # keep the file's face order
    if faces.min(initial=0) < 0:
        raise MeshImportError(path, "faces have negative vertex indices")
    return faces[order], src[order]


def _finish(source: Path, vertices: np.ndarray, faces: np.ndarray, face_instance: np.ndarray,
            categories: list[str], names: list[str], up: str) -> ImportedMesh:
    """Rotate to z up, put the floor at z = 0, and label faces."""
    if up == "y":
        vertices = np.stack([vertices[:, 0], -vertices[:, 2], vertices[:, 1]], axis=1)
    tri = vertices[faces]
    try:
        z_floor = floor_level(tri)
    except ValueError as e:
        raise MeshImportError(source, f"{e} (is the up axis right? up={up!r})") from None
    vertices = vertices - np.array([0.0, 0.0, z_floor])
    tri = tri - np.array([0.0, 0.0, z_floor])
    cat_of = np.array([CATEGORIES.index(c) if c in CATEGORIES else NO_CATEGORY for c in categories] +
                      [NO_CATEGORY], np.int16)  # last entry: structure (instance -1)
    face_category = cat_of[face_instance]
    kind = structure_kinds(tri, 0.0)
    kind[face_instance >= 0] = KIND_OBJECT
    mesh = SceneMesh(vertices, faces, face_instance, face_category, kind)
    return ImportedMesh(mesh, list(categories), list(names), float(z_floor))


# ------------------------------------------------------------------------------------------ geometry
def floor_level(tri: np.ndarray, bin_size: float = 0.02, min_fraction: float = 0.25) -> float:
    """Height of the floor: the lowest upward-facing surface holding at least ``min_fraction`` of the
    area of the largest one (area per 10 cm of height). Stray low triangles of a scan do not count;
    the answer is the area-weighted median height of that surface."""
    tri = np.asarray(tri, dtype=np.float64)
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(n, axis=1)
    up = (length > 0) & (n[:, 2] > UP_COS * length)
    if not up.any():
        raise ValueError("no upward-facing horizontal surface, so no floor")
    z = tri[up][:, :, 2].mean(axis=1)
    area = length[up] / 2
    z0 = z.min()
    bins = np.floor((z - z0) / bin_size).astype(np.int64)
    hist = np.bincount(bins, weights=area)
    smooth = np.convolve(hist, np.ones(5), mode="same")  # an uneven floor is still one surface
    first = int(np.argmax(smooth >= min_fraction * smooth.max()))
    centre = z0 + (first + 0.5) * bin_size
    sel = np.abs(z - centre) <= 2.5 * bin_size
    zs, ws = z[sel], area[sel]
    order = np.argsort(zs)
    cum = np.cumsum(ws[order])
    return float(zs[order][np.searchsorted(cum, cum[-1] / 2)])


def structure_kinds(tri: np.ndarray, z_floor: float, step_height: float = STEP_HEIGHT,
                    agent_height: float = AGENT_HEIGHT) -> np.ndarray:
    """Kind of structural faces (F,) uint8: upward faces within ``step_height`` of the floor are
    floor, downward faces above ``agent_height`` are ceiling, everything else is wall."""
    n = face_normals(tri)
    zc = tri[:, :, 2].mean(axis=1) - z_floor
    kind = np.full(len(tri), KIND_WALL, np.uint8)
    kind[(n[:, 2] > UP_COS) & (np.abs(zc) <= step_height)] = KIND_FLOOR
    kind[(n[:, 2] < -UP_COS) & (zc > agent_height)] = KIND_CEILING
    return kind


def rasterize_triangles(spec: GridSpec, tri: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells that triangles (T, 3, 3) in world metres (or (T, 3, 2) x, y) cover top-down, as
    (rows, cols, triangle index) triples; a cell appears once per triangle covering it.

    A triangle covers the cells whose centre lies inside it or on its border (as
    :func:`dipp.geometry.grid.rasterize_polygon`), so a tessellated surface covers the cells of its outline
    polygon. A triangle narrower than a cell seen from above (a vertical face, a sliver) also covers
    the cells along its edges, so walls and thin objects are never lost. A steep face marks its
    projection (its longest edge) moved half a cell against its normal and shortened by half a cell
    at each end: faces point out of the solid they bound, so this picks the cells whose centre lies
    inside the solid (a closed box gives exactly the outline of its footprint, not one grown by the
    cells its sides touch)."""
    tri = np.asarray(tri, dtype=np.float64)
    tri = tri.reshape(-1, 3, tri.shape[-1])
    # Continuous cell coordinates with cell centres at integers: (col, row).
    p = (tri[:, :, :2] - np.asarray(spec.origin)) / spec.resolution - 0.5
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    area2 = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0])
    longest = np.max(np.linalg.norm(p - np.roll(p, -1, axis=1), axis=2), axis=1)
    thin = np.abs(area2) < longest  # height over the longest edge below one cell
    out = [_fill(spec, p, area2)]
    if thin.any():
        idx = np.nonzero(thin)[0]
        steep = np.zeros(len(idx), bool)
        if tri.shape[-1] == 3:
            n = face_normals(tri[idx])
            nxy = np.linalg.norm(n[:, :2], axis=1)
            steep = nxy > 0.5 * np.sqrt(3)  # normal within 30 degrees of horizontal
        flat_idx = idx[~steep]
        if len(flat_idx):
            seg = np.stack([p[flat_idx], np.roll(p[flat_idx], -1, axis=1)], axis=2).reshape(-1, 2, 2)
            r, cc, e = _segments(spec, seg, shrink=False)
            out.append((r, cc, flat_idx[e // 3]))
        steep_idx = idx[steep]
        if len(steep_idx):
            # A steep thin face projects to (nearly) its longest edge: take that segment alone, so
            # its vertical edges (points from above) do not mark cells beyond the shortened ends.
            q = p[steep_idx]
            q_next = np.roll(q, -1, axis=1)
            k = np.argmax(np.linalg.norm(q_next - q, axis=2), axis=1)
            rows_k = np.arange(len(q))
            shift = -_HALF_IN * n[steep, :2] / nxy[steep, None]
            seg = np.stack([q[rows_k, k], q_next[rows_k, k]], axis=1) + shift[:, None, :]
            r, cc, e = _segments(spec, seg, shrink=True)
            out.append((r, cc, steep_idx[e]))
    rows, cols, tris = (np.concatenate(x) for x in zip(*out))
    return rows, cols, tris


def _fill(spec: GridSpec, p: np.ndarray, area2: np.ndarray):
    """Cells whose centre is inside each non-degenerate triangle (edge functions over bbox cells)."""
    rows_n, cols_n = spec.shape
    live = np.nonzero(area2 != 0)[0]
    empty = (np.zeros(0, np.int64),) * 3
    if len(live) == 0:
        return empty
    q = p[live]
    lo = np.ceil(q.min(axis=1) - ON_LINE).astype(np.int64)
    hi = np.floor(q.max(axis=1) + ON_LINE).astype(np.int64)
    lo = np.maximum(lo, 0)
    hi = np.minimum(hi, [cols_n - 1, rows_n - 1])
    w = hi[:, 0] - lo[:, 0] + 1
    h = hi[:, 1] - lo[:, 1] + 1
    count = np.where((w > 0) & (h > 0), w * h, 0)
    sign = np.sign(area2[live])
    parts = []
    ends = np.cumsum(count)
    start = 0
    while start < len(live):
        # As many triangles as fit in one batch of candidate cells (at least one).
        base = ends[start - 1] if start else 0
        stop = max(start + 1, int(np.searchsorted(ends, base + _CHUNK, side="right")))
        n = count[start:stop]
        total = int(n.sum())
        start_of = np.repeat(np.arange(start, stop), n)
        if total == 0:
            start = stop
            continue
        k = np.arange(total) - np.repeat(np.cumsum(n) - n, n)
        cc = lo[start_of, 0] + k % w[start_of]
        rr = lo[start_of, 1] + k // w[start_of]
        tq = q[start_of]
        inside = np.ones(total, bool)
        for i in range(3):
            a, b = tq[:, i], tq[:, (i + 1) % 3]
            e = (b[:, 0] - a[:, 0]) * (rr - a[:, 1]) - (b[:, 1] - a[:, 1]) * (cc - a[:, 0])
            # e is the centre's distance from the edge times the edge's length
            inside &= e * sign[start_of] >= -ON_LINE * np.linalg.norm(b - a, axis=1)
        parts.append((rr[inside], cc[inside], live[start_of[inside]]))
        start = stop
    if not parts:
        return empty
    return tuple(np.concatenate(x) for x in zip(*parts))


def _segments(spec: GridSpec, seg: np.ndarray, shrink: bool):
    """Cells that segments (S, 2, 2) in cell units pass through, sampled every quarter cell, and the
    segment each cell came from; with ``shrink`` each loses half a cell at both ends first (one
    shorter than a cell shrinks to its middle)."""
    rows_n, cols_n = spec.shape
    a, b = seg[:, 0], seg[:, 1]
    length = np.linalg.norm(b - a, axis=1)
    if shrink:
        cut = np.minimum(_HALF_IN, length / 2)
        u = np.divide(b - a, length[:, None], out=np.zeros_like(a), where=length[:, None] > 0)
        a, b = a + u * cut[:, None], b - u * cut[:, None]
        length = length - 2 * cut
    n = np.ceil(length * 4).astype(np.int64) + 1
    e = np.repeat(np.arange(len(a)), n)
    s = (np.arange(n.sum()) - np.repeat(np.cumsum(n) - n, n)) / np.maximum(n[e] - 1, 1)
    pts = a[e] + (b[e] - a[e]) * s[:, None]
    cc = np.floor(pts[:, 0] + 0.5).astype(np.int64)
    rr = np.floor(pts[:, 1] + 0.5).astype(np.int64)
    ok = (rr >= 0) & (rr < rows_n) & (cc >= 0) & (cc < cols_n)
    return rr[ok], cc[ok], e[ok]


def band_faces(tri: np.ndarray, lo: float, hi: float, resolution: float) -> tuple[np.ndarray, np.ndarray]:
    """The parts of triangles (F, 3, 3) that lie between heights lo and hi: (T, 3, 3) triangles and
    the face (T,) each came from. A face reaching out of the band is kept whole when its top-down
    projection is small (vertical faces: the projection is the same either way) and is otherwise
    subdivided to ``resolution``-sized pieces of which those in the band are kept, so a large sloped
    face marks only the cells where it is in the band (to within a cell)."""
    tri = np.asarray(tri, dtype=np.float64)
    z = tri[:, :, 2]
    zmin, zmax = z.min(axis=1), z.max(axis=1)
    touch = (zmax > lo) & (zmin < hi)
    xy = tri[:, :, :2]
    ab, ac = xy[:, 1] - xy[:, 0], xy[:, 2] - xy[:, 0]
    proj = np.abs(ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]) / 2
    big = touch & ((zmin < lo) | (zmax > hi)) & (proj > resolution ** 2)
    keep = np.nonzero(touch & ~big)[0]
    out_tri, out_src = [tri[keep]], [keep]
    if big.any():
        import trimesh.remesh

        idx = np.nonzero(big)[0]
        v, f, src = trimesh.remesh.subdivide_to_size(
            tri[idx].reshape(-1, 3), np.arange(3 * len(idx)).reshape(-1, 3), max_edge=resolution,
            return_index=True)
        sub = v[f]
        sz = sub[:, :, 2]
        inside = (sz.max(axis=1) > lo) & (sz.min(axis=1) < hi)
        out_tri.append(sub[inside])
        out_src.append(idx[src[inside]])
    return np.concatenate(out_tri), np.concatenate(out_src)


# ------------------------------------------------------------------------------------------ grids
def mesh_grids(mesh: SceneMesh, instance_categories: list[str], grid: GridConfig | None = None,
               task: TaskConfig | None = None, sensor: SensorConfig | None = None,
               spec: GridSpec | None = None, *, step_height: float = STEP_HEIGHT,
               agent_height: float = AGENT_HEIGHT) -> SceneGrids:
    """Top-down grids of a labelled mesh, in the layout of :func:`dipp.sim.grid.scene_grids`.

    Heights are measured from the floor level (:func:`floor_level`). floor: cells under upward
    structural faces within ``step_height`` of it. walls: cells where structure rises into
    (step_height, agent_height); objects there block too. free = floor less walls and blocking
    objects; navigable = free cells at least ``task.agent_radius`` from any non-free cell.
    semantic_map: obstacle = cells with any geometry in [grid.obstacle_min_height,
    sensor.camera_height + grid.obstacle_max_height_margin], explored = floor | walls, and per
    category the cells of its instances' geometry in that band. instance_map: each object's whole
    top-down footprint, lower objects first so one standing on another owns the cells it covers.
    An object's cells are its faces' cells with enclosed holes filled (a closed box seen from
    above is its whole footprint); enclosed gaps under MAX_HOLE_AREA in structure are filled too.
    """
    grid, task, sensor = grid or GridConfig(), task or TaskConfig(), sensor or SensorConfig()
    n_inst = mesh.num_instances
    if len(instance_categories) < n_inst:
        raise ValueError(f"mesh_grids: the mesh has {n_inst} instances but {len(instance_categories)} "
                         "categories were given")
    for i, c in enumerate(instance_categories):
        if not is_known_kind(c):
            raise ValueError(f"mesh_grids: instance_categories[{i}] = {c!r} is not a category or obstacle kind")
    if not 0 <= step_height < agent_height:
        raise ValueError(f"mesh_grids: need 0 <= step_height < agent_height, got {step_height}, {agent_height}")
    tri = mesh.triangles()
    z_floor = floor_level(tri)
    if spec is None:
        lo, hi = mesh.bounds()
        spec = GridSpec.covering((lo[0], lo[1], hi[0], hi[1]), grid.resolution)
    res = spec.resolution
    inst = mesh.face_instance
    hole_cells = MAX_HOLE_AREA / res ** 2

    kind = structure_kinds(tri, z_floor, step_height, agent_height)
    floor_faces = (inst < 0) & (kind == KIND_FLOOR)
    floor = _cells(spec, tri[floor_faces])

    def layer(lo_h: float, hi_h: float) -> tuple[np.ndarray, dict[int, tuple]]:
        """Structure cells and per-instance cells of the geometry between two heights."""
        bt, src = band_faces(tri, z_floor + lo_h, z_floor + hi_h, res)
        labels = inst[src]
        structure = _fill_small_holes(_cells(spec, bt[labels < 0]), hole_cells)
        return structure, _instance_cells(spec, bt, labels)

    walls, blocking = layer(step_height, agent_height)
    band_lo = grid.obstacle_min_height
    band_hi = sensor.camera_height + grid.obstacle_max_height_margin
    obstacle, in_band = layer(band_lo, band_hi)

    blocked = walls.copy()
    for sl, m in blocking.values():
        blocked[sl] |= m
    floor &= ~walls
    free = floor & ~blocked
    # Distance (m) from each free cell centre to the nearest non-free cell edge (as scene_grids).
    clearance = ndimage.distance_transform_edt(free) * res - res / 2
    navigable = free & (clearance >= task.agent_radius)

    semantic = np.zeros((NUM_MAP_CHANNELS,) + spec.shape, dtype=np.uint8)
    for i, (sl, m) in in_band.items():
        obstacle[sl] |= m
        if instance_categories[i] in CATEGORIES:
            semantic[category_channel(instance_categories[i])][sl] |= m.astype(np.uint8)
    semantic[CH_OBSTACLE] = obstacle
    semantic[CH_EXPLORED] = floor | walls

    instance_map = np.full(spec.shape, -1, dtype=np.int32)
    footprints = _instance_cells(spec, tri, inst)
    zmin = np.full(max(n_inst, 1), np.inf)
    np.minimum.at(zmin, inst[inst >= 0], tri[inst >= 0][:, :, 2].min(axis=1))
    for i in sorted(footprints, key=lambda k: (zmin[k], k)):
        sl, m = footprints[i]
        instance_map[sl][m] = i
    return SceneGrids(spec, floor, walls, free, navigable, semantic, instance_map)


def _cells(spec: GridSpec, tri: np.ndarray) -> np.ndarray:
    mask = np.zeros(spec.shape, dtype=bool)
    if len(tri):
        r, c, _ = rasterize_triangles(spec, tri)
        mask[r, c] = True
    return mask


def _instance_cells(spec: GridSpec, tri: np.ndarray, labels: np.ndarray) -> dict[int, tuple]:
    """Per instance label >= 0: (bounding-box slice, filled mask in it) of its triangles' cells."""
    sel = np.nonzero(labels >= 0)[0]
    out: dict[int, tuple] = {}
    if len(sel) == 0:
        return out
    r, c, t = rasterize_triangles(spec, tri[sel])
    lab = labels[sel][t]
    order = np.argsort(lab, kind="stable")
    r, c, lab = r[order], c[order], lab[order]
    bounds = np.flatnonzero(np.diff(lab)) + 1
    for rr, cc, ll in zip(np.split(r, bounds), np.split(c, bounds), np.split(lab, bounds)):
        if len(rr) == 0:
            continue
        r0, c0 = rr.min(), cc.min()
        m = np.zeros((rr.max() - r0 + 1, cc.max() - c0 + 1), dtype=bool)
        m[rr - r0, cc - c0] = True
        out[int(ll[0])] = ((slice(r0, r0 + m.shape[0]), slice(c0, c0 + m.shape[1])), ndimage.binary_fill_holes(m))
    return out


def _fill_small_holes(mask: np.ndarray, max_cells: float) -> np.ndarray:
    holes = ndimage.binary_fill_holes(mask) & ~mask
    if not holes.any():
        return mask
    labels, n = ndimage.label(holes)
    sizes = np.bincount(labels.ravel())
    small = sizes < max_cells
    small[0] = False
    return mask | small[labels]
