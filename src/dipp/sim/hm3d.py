"""HM3D-style scene files: a y-up ``.glb`` stage, a ``.semantic.glb`` in which every instance is
painted in its own colour, and a ``.semantic.txt`` naming each colour's instance.

``<name>.semantic.txt`` (HM3D's annotation table)::

    HM3D Semantic Annotations
    1,9A2A3E,"chair",0
    2,1B5FA7,"sofa",1

one line per instance: its id (an integer >= 1), its colour (6 hex digits, no ``#``), its raw
category name (free text in HM3D) and the id of the region (room) it is in.

Raw names become dipp categories through :data:`RAW_CATEGORIES` (see :func:`raw_to_dipp`); names
it does not know (walls, floors, doors, pictures, ...) are structure: their geometry still blocks
the agent and is seen by the depth camera, but carries no label. Colours are read from the
semantic mesh's vertex colours, or from its texture at each face's centre.

Frames: HM3D (glTF) is y-up with -z forward; dipp is z-up. A point (x, y, z) of dipp is
(x, z, -y) in the file (a rotation of -90 degrees about x), the inverse of what
:mod:`dipp.sim.mesh_import` applies to every GLB it reads.
"""

from __future__ import annotations

import csv
import io
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dipp.categories import CATEGORIES, OBSTACLE_KINDS, is_known_kind
from dipp.geometry.grid import GridSpec
from dipp.sim.mesh import KIND_CEILING, KIND_FLOOR, KIND_WALL, SceneMesh
from dipp.sim.mesh_import import MeshImportError, floor_level
from dipp.sim.scene import Scene

SEMANTIC_HEADER = "HM3D Semantic Annotations"
MAX_SEMANTIC_BYTES = 64 * 2**20
MAX_INSTANCES = 1_000_000

#: HM3D's ObjectNav goal names (its episode files' ``object_category``) for the six dipp goals, in
#: the order of HM3D's ``category_to_task_category_id``.
HABITAT_GOALS: dict[str, str] = {"chair": "chair", "bed": "bed", "plant": "potted_plant", "toilet": "toilet",
                                  "tv_monitor": "tv", "sofa": "couch"}
DIPP_TO_HABITAT_GOAL: dict[str, str] = {v: k for k, v in HABITAT_GOALS.items()}

#: Raw category names (as normalised by :func:`normalise_name`) -> dipp category or obstacle kind.
#: The six goals follow HM3D's ObjectNav mapping (chair, sofa, plant, bed, toilet, tv_monitor and
#: their raw synonyms); every dipp category and obstacle kind also maps from its own name.
RAW_CATEGORIES: dict[str, str] = {
    **{k: k for k in CATEGORIES + OBSTACLE_KINDS},
    **HABITAT_GOALS,
    # goals: the raw names HM3D's annotators used for them
    "chairs": "chair", "armchair": "chair", "office_chair": "chair", "dining_chair": "chair",
    "desk_chair": "chair", "sofa_chair": "chair", "rocking_chair": "chair",
    "couch": "couch", "sofa_set": "couch", "sectional_sofa": "couch", "loveseat": "couch",
    "plant": "potted_plant", "plants": "potted_plant", "flower_pot": "potted_plant",
    "pot_plant": "potted_plant", "houseplant": "potted_plant", "flowerpot": "potted_plant",
    "bed": "bed", "double_bed": "bed", "single_bed": "bed", "bunk_bed": "bed", "baby_bed": "bed",
    "toilet": "toilet", "toilet_seat": "toilet",
    "tv": "tv", "television": "tv", "tv_screen": "tv", "tv_monitor": "tv", "monitor": "tv",
    "computer_monitor": "tv",
    # the other map categories
    "dining_room_table": "dining_table", "oven_and_stove": "oven",
    "kitchen_sink": "sink", "bathroom_sink": "sink", "fridge": "refrigerator", "books": "book",
    "wall_clock": "clock", "mug": "cup",
    # obstacle-only furniture
    "bookshelf": "shelf", "shelves": "shelf", "kitchen_cabinet": "cabinet", "cupboard": "cabinet",
    "tub": "bathtub", "closet": "wardrobe", "kitchen_counter": "counter", "countertop": "counter",
    "bedside_table": "nightstand", "chest_of_drawers": "dresser", "washer": "washing_machine",
}

#: The raw name dipp writes for each of its categories and kinds (read back by RAW_CATEGORIES).
EXPORT_NAMES: dict[str, str] = {**{k: k.replace("_", " ") for k in CATEGORIES + OBSTACLE_KINDS},
                                **{v: k.replace("_", " ") for k, v in HABITAT_GOALS.items()}}
EXPORT_NAMES["tv"] = "tv"


def normalise_name(raw: str) -> str:
    """Lower case, runs of spaces, hyphens and slashes as one underscore, no trailing digits."""
    s = re.sub(r"[\s\-/]+", "_", raw.strip().lower())
    return re.sub(r"([._]\d+)+$", "", s)


def raw_to_dipp(raw: str) -> str | None:
    """The dipp category or obstacle kind of an HM3D raw category name, or None (structure)."""
    kind = RAW_CATEGORIES.get(normalise_name(raw))
    return kind if kind is not None and is_known_kind(kind) else None


@dataclass(frozen=True)
class SemanticObject:
    """One line of a ``.semantic.txt``: instance id, colour (6 upper-case hex digits), raw name, region."""

    id: int
    colour: str
    name: str
    region: int


def instance_colour(instance_id: int) -> str:
    """A distinct colour per id (an odd multiplier is a bijection on 24-bit values), never black."""
    v = (instance_id * 0x9E3779) % (1 << 24)
    return f"{v:06X}"


def semantic_paths(stage: str | os.PathLike) -> tuple[Path, Path]:
    """The ``.semantic.glb`` and ``.semantic.txt`` beside a stage ``<name>.glb`` (or HM3D's
    ``<name>.basis.glb``)."""
    stage = Path(stage)
    stem = stage.name
    for suffix in (".basis.glb", ".semantic.glb", ".glb"):
        if stem.endswith(suffix):
            stem = stem[: -len(suffix)]
            break
    return stage.with_name(stem + ".semantic.glb"), stage.with_name(stem + ".semantic.txt")


# ------------------------------------------------------------------------------------------ reading
def read_semantic_txt(path: str | os.PathLike) -> dict[int, SemanticObject]:
    """The instances of a ``.semantic.txt`` by id; MeshImportError names the line that is wrong."""
    path = Path(path)
    if not path.is_file():
        raise MeshImportError(path, "missing semantic annotation table (.semantic.txt)")
    if path.stat().st_size > MAX_SEMANTIC_BYTES:
        raise MeshImportError(path, f"larger than {MAX_SEMANTIC_BYTES} bytes")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise MeshImportError(path, "is not UTF-8 text") from None
    lines = text.splitlines()
    start = 1 if lines and lines[0].strip() == SEMANTIC_HEADER else 0
    out: dict[int, SemanticObject] = {}
    colours: dict[str, int] = {}
    for n, row in enumerate(csv.reader(io.StringIO("\n".join(lines[start:]))), start=start + 1):
        if not row or not "".join(row).strip():
            continue
        where = f"line {n}"
        if len(row) != 4:
            raise MeshImportError(path, f"{where}: expected 4 fields (id,colour,\"name\",region), got {len(row)}")
        sid, colour, name, region = (x.strip() for x in row)
        if not re.fullmatch(r"\d{1,9}", sid) or int(sid) < 1:
            raise MeshImportError(path, f"{where}: instance id {sid!r} must be an integer >= 1")
        if not re.fullmatch(r"[0-9A-Fa-f]{6}", colour):
            raise MeshImportError(path, f"{where}: colour {colour!r} must be 6 hex digits")
        if not re.fullmatch(r"-?\d{1,9}", region):
            raise MeshImportError(path, f"{where}: region {region!r} must be an integer")
        obj = SemanticObject(int(sid), colour.upper(), name, int(region))
        if obj.id in out:
            raise MeshImportError(path, f"{where}: instance id {obj.id} appears twice")
        if obj.colour in colours:
            raise MeshImportError(path, f"{where}: colour {obj.colour} is already instance {colours[obj.colour]}")
        if len(out) >= MAX_INSTANCES:
            raise MeshImportError(path, f"more than {MAX_INSTANCES} instances")
        out[obj.id] = obj
        colours[obj.colour] = obj.id
    if not out:
        raise MeshImportError(path, "names no instances")
    return out


@dataclass(frozen=True, eq=False)
class SemanticMesh:
    """An HM3D-style scene read in the dipp frame: vertices (z up, floor at z = 0), faces, the
    instance id each face is painted with (-1: a colour the table does not name), the table and the
    height (metres, in the file's frame) of the floor that was moved to 0."""

    vertices: np.ndarray
    faces: np.ndarray
    face_ids: np.ndarray
    objects: dict[int, SemanticObject]
    floor_offset: float


def read_semantic_mesh(stage: str | os.PathLike) -> SemanticMesh:
    """Read the semantic mesh and table beside ``stage`` (see :func:`semantic_paths`)."""
    import trimesh

    glb, txt = semantic_paths(stage)
    objects = read_semantic_txt(txt)
    if not glb.is_file():
        raise MeshImportError(glb, "missing semantic mesh (.semantic.glb)")
    try:
        scene = trimesh.load_scene(glb, process=False)
    except Exception as e:  # trimesh raises many types on malformed files
        raise MeshImportError(glb, f"not a readable glTF file ({e})") from None
    by_colour = {int(o.colour, 16): o.id for o in objects.values()}
    verts, faces, ids = [], [], []
    offset = 0
    for node in scene.graph.nodes_geometry:
        matrix, name = scene.graph[node]
        geom = scene.geometry.get(name)
        if not isinstance(geom, trimesh.Trimesh) or len(geom.faces) == 0:
            continue
        rgb = _face_colours(geom, glb)
        key = (rgb[:, 0] << 16) | (rgb[:, 1] << 8) | rgb[:, 2]
        ids.append(_lookup(key, by_colour))
        v = trimesh.transform_points(np.asarray(geom.vertices, np.float64), matrix)
        verts.append(v)
        faces.append(np.asarray(geom.faces, np.int64) + offset)
        offset += len(v)
    if not faces:
        raise MeshImportError(glb, "contains no triangle geometry")
    v = np.concatenate(verts)
    v = np.stack([v[:, 0], -v[:, 2], v[:, 1]], axis=1)  # y-up file -> z-up dipp
    f = np.concatenate(faces)
    try:
        z0 = floor_level(v[f])
    except ValueError as e:
        raise MeshImportError(glb, f"{e} (the file must be y-up, as glTF prescribes)") from None
    v[:, 2] -= z0
    return SemanticMesh(v, f, np.concatenate(ids), objects, float(z0))


def _lookup(key: np.ndarray, by_colour: dict[int, int]) -> np.ndarray:
    """Instance id per packed colour, -1 for colours not in the table (vectorised)."""
    colours = np.array(sorted(by_colour), np.int64)
    if len(colours) == 0:
        return np.full(len(key), -1, np.int64)
    ids = np.array([by_colour[c] for c in colours], np.int64)
    pos = np.minimum(np.searchsorted(colours, key), len(colours) - 1)
    return np.where(colours[pos] == key, ids[pos], -1)


def _face_colours(geom, source: Path) -> np.ndarray:
    """(F, 3) int64 RGB of each face: the colour of its first vertex, or of the texture at the face's
    centre."""
    visual = geom.visual
    if getattr(visual, "kind", None) == "vertex":
        return np.asarray(visual.vertex_colors, np.int64)[geom.faces[:, 0], :3]
    if getattr(visual, "kind", None) == "texture" and visual.uv is not None:
        image = getattr(visual.material, "baseColorTexture", None) or getattr(visual.material, "image", None)
        if image is not None:
            img = np.asarray(image.convert("RGB"), np.int64)
            uv = np.asarray(visual.uv, np.float64)[geom.faces].mean(axis=1) % 1.0
            h, w = img.shape[:2]
            cols = np.clip((uv[:, 0] * w).astype(np.int64), 0, w - 1)
            rows = np.clip(((1.0 - uv[:, 1]) * h).astype(np.int64), 0, h - 1)  # glTF's v runs downwards
            return img[rows, cols]
    raise MeshImportError(source, "the semantic mesh has neither vertex colours nor a texture to read instances from")


# ------------------------------------------------------------------------------------------ writing
def scene_instances(scene: Scene, mesh: SceneMesh) -> tuple[np.ndarray, list[SemanticObject]]:
    """The HM3D instance of every face of a dipp scene's mesh and the table: object i is instance
    i + 1 (so the instances keep the scene's object order), then each room's floor and ceiling, then
    the walls. Regions are room indices; the walls, which border several rooms, are put in region 0."""
    objects = [SemanticObject(i + 1, instance_colour(i + 1), EXPORT_NAMES[o.category], _room_index(scene, o.center))
               for i, o in enumerate(scene.objects)]
    face_ids = np.where(mesh.face_instance >= 0, mesh.face_instance + 1, -1).astype(np.int64)
    centres = mesh.triangles()[:, :, :2].mean(axis=1)
    next_id = len(objects) + 1
    for kind, name in ((KIND_FLOOR, "floor"), (KIND_CEILING, "ceiling")):
        sel = np.nonzero((mesh.face_kind == kind) & (mesh.face_instance < 0))[0]
        rooms = np.array([_room_index(scene, c) for c in centres[sel]], np.int64)
        for r in np.unique(rooms):
            face_ids[sel[rooms == r]] = next_id
            objects.append(SemanticObject(next_id, instance_colour(next_id), name, int(r)))
            next_id += 1
    walls = (mesh.face_kind == KIND_WALL) & (mesh.face_instance < 0)
    if walls.any():
        face_ids[walls] = next_id
        objects.append(SemanticObject(next_id, instance_colour(next_id), "wall", 0))
    return face_ids, objects


def _room_index(scene: Scene, xy) -> int:
    room = scene.room_of(tuple(xy))
    return 0 if room is None else next(i for i, r in enumerate(scene.rooms) if r.id == room.id)


def write_semantic_txt(path: str | os.PathLike, objects: list[SemanticObject]) -> None:
    lines = [SEMANTIC_HEADER] + [f'{o.id},{o.colour},"{o.name}",{o.region}' for o in objects]
    Path(path).write_text("\n".join(lines) + "\n")


def write_hm3d_scene(scene: Scene, mesh: SceneMesh, folder: str | os.PathLike, name: str,
                     spec: GridSpec | None = None) -> Path:
    """``folder/name.glb`` (the stage: each face in its category's or surface's colour),
    ``name.semantic.glb`` and ``name.semantic.txt``, all y-up; returns the stage's path. With
    ``spec`` (the scene's grid) a vertex within a hair of a cell centre's line is moved off it to the
    side it lies on (:func:`off_cell_centres`), so that the float32 file keeps that side."""
    from dipp.sim.sensor import CATEGORY_COLOURS, KIND_COLOURS

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    face_ids, objects = scene_instances(scene, mesh)
    base = np.array([KIND_COLOURS[k] for k in range(4)], np.uint8)[mesh.face_kind]
    has_cat = mesh.face_category >= 0
    base[has_cat] = np.array([CATEGORY_COLOURS[c] for c in CATEGORIES], np.uint8)[mesh.face_category[has_cat]]
    colour_of = {o.id: [int(o.colour[k:k + 2], 16) for k in (0, 2, 4)] for o in objects}
    semantic = np.array([colour_of[i] for i in face_ids.tolist()], np.uint8)
    stage = folder / f"{name}.glb"
    glb, txt = semantic_paths(stage)
    tri = mesh.triangles()
    if spec is not None:
        tri = np.concatenate([off_cell_centres(tri[..., :2], spec), tri[..., 2:]], axis=-1)
    stage.write_bytes(_glb_bytes(tri, base))
    glb.write_bytes(_glb_bytes(tri, semantic))
    write_semantic_txt(txt, objects)
    return stage


# A coordinate this close to a cell centre's line (in cells) is moved to this distance from it: above
# float32's rounding of a house-sized coordinate (4e-5 cells at 25 m) and above the importer's tolerance
# for "on the line" (dipp.sim.mesh_import.ON_LINE), yet 50 micrometres at 5 cm cells.
_TIE_CELLS = 1e-3


def off_cell_centres(xy: np.ndarray, spec: GridSpec) -> np.ndarray:
    """Coordinates (..., 2) in metres with each one that lies within ``_TIE_CELLS`` of a cell centre's
    line of ``spec`` moved to that distance on its own side, the side computed as
    :func:`dipp.geometry.grid.rasterize_polygon` computes it. The scene's grid puts a wall end at
    2.2749999999999995 m just short of the centre at 2.275 m; written as float32 it would read
    2.2750001 m, past it, and the imported grid would gain a cell at that door jamb. A coordinate
    exactly on a line (a centre on a border: inside, here and in the importer) stays there."""
    xy = np.asarray(xy, np.float64)
    origin = np.asarray(spec.origin, np.float64)
    u = (xy - origin) / spec.resolution - 0.5
    k = np.round(u)
    frac = u - k
    tie = (frac != 0) & (np.abs(frac) < _TIE_CELLS)
    return np.where(tie, (k + np.sign(frac) * _TIE_CELLS + 0.5) * spec.resolution + origin, xy)


def _glb_bytes(tri: np.ndarray, face_rgb: np.ndarray) -> bytes:
    """A y-up GLB of triangles (F, 3, 3), z up, each face with its own three vertices in its colour."""
    import trimesh

    tri = tri.reshape(-1, 3)
    tri = np.stack([tri[:, 0], tri[:, 2], -tri[:, 1]], axis=1)  # z-up dipp -> y-up file
    rgba = np.concatenate([np.repeat(face_rgb, 3, axis=0), np.full((len(tri), 1), 255, np.uint8)], axis=1)
    m = trimesh.Trimesh(tri, np.arange(len(tri)).reshape(-1, 3), vertex_colors=rgba, process=False)
    return m.export(file_type="glb")
