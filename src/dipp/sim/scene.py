"""The scene model and its JSON format, ``dipp-scene/1`` (schema in docs/scene-format.md).

A scene is rooms (simple polygons), doors (gaps in the wall on the common border of two rooms)
and objects (oriented boxes). Loading validates everything a later stage relies on and refuses a
bad file with the file and the field that is wrong.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import shapely
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union

from dipp.categories import CATEGORIES, OBSTACLE_KINDS, ROOM_TYPES
from dipp.fileio import atomic_write_text
from dipp.validation import Fields, InputError, no_gc, read_json

FORMAT = "dipp-scene/1"
DEFAULT_WALL_HEIGHT = 2.5
DEFAULT_WALL_THICKNESS = 0.1
DOOR_TOLERANCE = 0.05  # a door centre may sit this far from the common border (metres)
OVERLAP_TOLERANCE = 1e-3  # m² of box overlap below which two objects do not overlap
# Physical limits (docs/scene-format.md): a house spans at most MAX_EXTENT_M along x and y (the
# agent's map covers 24 m; Gibson's largest houses are well under 100 m), so its grids stay a few
# million cells; coordinates stay within MAX_COORD_M of the origin.
MAX_EXTENT_M = 100.0
MAX_COORD_M = 10_000.0
MAX_WALL_HEIGHT = 10.0
MAX_WALL_THICKNESS = 1.0
MAX_YAW = 1000.0  # radians; any angle is some turn, but a larger value is a unit mistake
# Bounds on what a reader takes on: a valid 450,000-object house is about 50 MB.
MAX_FILE_BYTES = 256 * 2**20
MAX_ROOMS = 10_000
MAX_DOORS = 10_000
MAX_POLYGON_POINTS = 10_000
MAX_OBJECTS = 1_000_000
MAX_CONTAINERS = 4 * MAX_OBJECTS + 4 * MAX_ROOMS + 2 * MAX_DOORS + 10_000


class SceneError(InputError):
    """A scene that is not valid ``dipp-scene/1``; the message names the source and the field."""

    def __init__(self, source: str, field_path: str, problem: str):
        super().__init__(source, field_path, problem)
        self.field_path = self.field


@dataclass(frozen=True)
class Room:
    id: str
    type: str
    polygon: tuple[tuple[float, float], ...]

    @property
    def shape(self) -> Polygon:
        return Polygon(self.polygon)


@dataclass(frozen=True)
class Door:
    rooms: tuple[str, str]
    center: tuple[float, float]
    width: float


@dataclass(frozen=True)
class SceneObject:
    category: str
    center: tuple[float, float]
    size: tuple[float, float, float]  # width along own x, depth along own y, height
    yaw: float = 0.0
    elevation: float = 0.0

    @property
    def top(self) -> float:
        return self.elevation + self.size[2]

    def corners(self) -> np.ndarray:
        """Footprint corners (4, 2) in world metres, counter-clockwise."""
        w, d = self.size[0] / 2, self.size[1] / 2
        local = np.array([[-w, -d], [w, -d], [w, d], [-w, d]])
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        rot = np.array([[c, -s], [s, c]])
        return local @ rot.T + np.asarray(self.center)

    @property
    def footprint(self) -> Polygon:
        return Polygon(self.corners())


@dataclass(frozen=True)
class Scene:
    name: str
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...] = ()
    objects: tuple[SceneObject, ...] = ()
    wall_height: float = DEFAULT_WALL_HEIGHT
    wall_thickness: float = DEFAULT_WALL_THICKNESS
    extras: dict[str, Any] = field(default_factory=dict, compare=False)

    # ----------------------------------------------------------------------------- derived geometry
    def room(self, room_id: str) -> Room:
        for r in self.rooms:
            if r.id == room_id:
                return r
        raise KeyError(room_id)

    @property
    def footprint(self) -> Polygon:
        """The union of all rooms: the house's floor."""
        return unary_union([r.shape for r in self.rooms])

    def bounds(self) -> tuple[float, float, float, float]:
        """(xmin, ymin, xmax, ymax) of the floor plus half a wall."""
        xmin, ymin, xmax, ymax = self.footprint.bounds
        h = self.wall_thickness / 2
        return xmin - h, ymin - h, xmax + h, ymax + h

    def walls(self) -> list[LineString]:
        """Wall centre lines: every room border less the door gaps, each shared border once."""
        borders = unary_union([r.shape.boundary for r in self.rooms])
        gaps = [door_gap(self, d) for d in self.doors]
        if gaps:
            borders = borders.difference(unary_union([g.buffer(1e-6, cap_style="flat") for g in gaps]))
        return _lines(borders)

    def area(self) -> float:
        return float(sum(r.shape.area for r in self.rooms))

    def instances_of(self, category: str) -> list[int]:
        return [i for i, o in enumerate(self.objects) if o.category == category]

    def room_of(self, xy: tuple[float, float]) -> Room | None:
        p = Point(xy)
        for r in self.rooms:
            if r.shape.covers(p):
                return r
        return None


def common_border(a: Room, b: Room) -> LineString | None:
    """The shared border of two rooms as one line, or None where they only touch at a point."""
    inter = a.shape.boundary.intersection(b.shape.boundary)
    lines = _lines(inter)
    if not lines:
        return None
    merged = unary_union(lines)
    from shapely.ops import linemerge

    merged = linemerge(merged) if merged.geom_type == "MultiLineString" else merged
    if merged.geom_type == "LineString":
        return merged
    return max(_lines(merged), key=lambda line: line.length)


def door_gap(scene: Scene, door: Door) -> LineString:
    """The stretch of the common border that the door opens (its width, centred on the door)."""
    border = common_border(scene.room(door.rooms[0]), scene.room(door.rooms[1]))
    assert border is not None, "validated scenes have a border under every door"
    s = border.project(Point(door.center))
    s0, s1 = max(0.0, s - door.width / 2), min(border.length, s + door.width / 2)
    from shapely.ops import substring

    return substring(border, s0, s1)


def _lines(geom) -> list[LineString]:
    if geom.is_empty:
        return []
    if geom.geom_type == "LineString":
        return [geom]
    if geom.geom_type in ("MultiLineString", "GeometryCollection"):
        out: list[LineString] = []
        for g in geom.geoms:
            out.extend(_lines(g))
        return out
    return []


# ------------------------------------------------------------------------------------------ JSON
def scene_to_dict(scene: Scene) -> dict[str, Any]:
    return {
        "format": FORMAT,
        "name": scene.name,
        "wall_height": scene.wall_height,
        "wall_thickness": scene.wall_thickness,
        "rooms": [{"id": r.id, "type": r.type, "polygon": [list(p) for p in r.polygon]} for r in scene.rooms],
        "doors": [{"rooms": list(d.rooms), "center": list(d.center), "width": d.width} for d in scene.doors],
        "objects": [
            {"category": o.category, "center": list(o.center), "size": list(o.size), "yaw": o.yaw,
             "elevation": o.elevation}
            for o in scene.objects
        ],
        **scene.extras,
    }


def save_scene(scene: Scene, path: str | os.PathLike) -> None:
    """Write a scene as JSON, atomically (a killed writer leaves the old file or none)."""
    path = Path(path)
    text = json.dumps(scene_to_dict(scene), indent=1, sort_keys=False) + "\n"
    atomic_write_text(path, text)


def load_scene(path: str | os.PathLike) -> Scene:
    """Load and validate a ``dipp-scene/1`` file; raises SceneError naming the file and field."""
    path = Path(path)
    try:
        data = read_json(path, max_bytes=MAX_FILE_BYTES, max_containers=MAX_CONTAINERS, what="scene file")
    except InputError as e:
        raise SceneError(e.source, e.field, e.problem) from None
    return scene_from_dict(data, source=str(path))


def scene_from_dict(data: Any, source: str = "<scene>") -> Scene:
    """Parse and validate a scene dict."""
    p = _Parser(source)
    p.obj(data, "<root>")
    p.format(data, FORMAT, "dipp-scene")
    name = p.string(data, "name", max_len=1000)
    wall_height = p.number(data, "wall_height", default=DEFAULT_WALL_HEIGHT, positive=True, hi=MAX_WALL_HEIGHT,
                           unit=" m")
    wall_thickness = p.number(data, "wall_thickness", default=DEFAULT_WALL_THICKNESS, positive=True,
                              hi=MAX_WALL_THICKNESS, unit=" m")
    rooms = tuple(p.room(r, f"rooms[{i}]")
                  for i, r in enumerate(p.array(data, "rooms", min_len=1, max_len=MAX_ROOMS)))
    p.extent(rooms)
    doors = tuple(p.door(d, f"doors[{i}]")
                  for i, d in enumerate(p.array(data, "doors", default=[], max_len=MAX_DOORS)))
    objects = p.objects(p.array(data, "objects", default=[], max_len=MAX_OBJECTS), wall_height)
    known = {"format", "name", "wall_height", "wall_thickness", "rooms", "doors", "objects"}
    extras = {k: v for k, v in data.items() if k not in known}
    scene = Scene(name, rooms, doors, objects, wall_height, wall_thickness, extras)
    validate_scene(scene, source)
    return scene


def validate_scene(scene: Scene, source: str = "<scene>") -> None:
    """Check the geometric rules of the format; raises SceneError on the first violation.

    Pair tests (room against room, object against object, object against the walls) go through a
    spatial index (shapely's STRtree), so a scene of hundreds of thousands of objects is checked in
    seconds; the first violation reported is the one a pairwise loop in file order would meet first."""
    first_index: dict[str, int] = {}
    shapes = [r.shape for r in scene.rooms]
    for i, r in enumerate(scene.rooms):
        if first_index.setdefault(r.id, i) != i:
            raise SceneError(source, f"rooms[{i}].id", f"duplicate room id {r.id!r}")
        if not shapes[i].is_valid or shapes[i].area <= 0:
            raise SceneError(source, f"rooms[{i}].polygon", "self-intersecting or degenerate polygon")
    pairs = _overlapping_pairs(np.asarray(shapes, dtype=object))
    if len(pairs):
        i, j = pairs[0]
        raise SceneError(source, f"rooms[{j}].polygon", f"overlaps room {scene.rooms[i].id!r}")
    for i, d in enumerate(scene.doors):
        f = f"doors[{i}]"
        for k, rid in enumerate(d.rooms):
            if rid not in first_index:
                raise SceneError(source, f"{f}.rooms[{k}]", f"unknown room {rid!r}")
        if d.rooms[0] == d.rooms[1]:
            raise SceneError(source, f"{f}.rooms", "a door joins two different rooms")
        border = common_border(scene.rooms[first_index[d.rooms[0]]], scene.rooms[first_index[d.rooms[1]]])
        if border is None:
            raise SceneError(source, f"{f}.rooms", f"rooms {d.rooms[0]!r} and {d.rooms[1]!r} share no wall")
        if border.distance(Point(d.center)) > DOOR_TOLERANCE:
            raise SceneError(source, f"{f}.center", "not on the wall between its two rooms")
        if d.width > border.length + DOOR_TOLERANCE:
            raise SceneError(source, f"{f}.width",
                             f"{d.width:.2f} m does not fit on a {border.length:.2f} m wall")
    _check_connected(scene, source)
    if scene.objects:
        _check_objects(scene, source)


def _overlapping_pairs(geoms: np.ndarray, tolerance: float = OVERLAP_TOLERANCE) -> np.ndarray:
    """(i, j) pairs, i < j, whose intersection area exceeds ``tolerance``, sorted by (i, j)."""
    if len(geoms) < 2:
        return np.zeros((0, 2), dtype=np.int64)
    tree = shapely.STRtree(geoms)
    a, b = tree.query(geoms, predicate="intersects")
    keep = a < b
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return np.zeros((0, 2), dtype=np.int64)
    area = shapely.area(shapely.intersection(geoms[a], geoms[b]))
    hit = area > tolerance
    out = np.stack([a[hit], b[hit]], axis=1)
    return out[np.lexsort((out[:, 1], out[:, 0]))] if len(out) else out


def object_corners(objects: tuple[SceneObject, ...]) -> np.ndarray:
    """Footprint corners of all objects at once, (N, 4, 2) world metres (as SceneObject.corners)."""
    centre = np.array([o.center for o in objects], dtype=float).reshape(-1, 2)
    size = np.array([o.size[:2] for o in objects], dtype=float).reshape(-1, 2) / 2
    yaw = np.array([o.yaw for o in objects], dtype=float)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=float)[None] * size[:, None, :]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    x = local[..., 0] * c - local[..., 1] * s + centre[:, None, 0]
    y = local[..., 0] * s + local[..., 1] * c + centre[:, None, 1]
    return np.stack([x, y], axis=-1)


def object_footprints(objects: tuple[SceneObject, ...]) -> np.ndarray:
    """Footprint polygons of all objects at once (an array of shapely Polygons)."""
    return shapely.polygons(object_corners(objects))


def _check_objects(scene: Scene, source: str) -> None:
    n = len(scene.objects)
    feet = object_footprints(scene.objects)
    floor = scene.footprint.buffer(1e-6)
    shapely.prepare(floor)
    outside = ~shapely.covers(floor, feet)
    walls = scene.walls()
    against_wall = np.zeros(n, dtype=bool)
    if walls:
        band = unary_union(walls).buffer(scene.wall_thickness / 2, cap_style="flat")
        parts = np.asarray(getattr(band, "geoms", [band]), dtype=object)
        tree = shapely.STRtree(feet)
        near = np.unique(tree.query(parts, predicate="intersects")[1])
        if len(near):
            area = shapely.area(shapely.intersection(feet[near], band))
            against_wall[near[area > OVERLAP_TOLERANCE]] = True
    top = np.array([o.elevation + o.size[2] for o in scene.objects])
    too_tall = top > scene.wall_height
    bad = np.flatnonzero(outside | against_wall | too_tall)
    if len(bad):
        i = int(bad[0])
        f = f"objects[{i}]"
        if outside[i]:
            raise SceneError(source, f"{f}.center", "object lies (partly) outside the house")
        if against_wall[i]:
            raise SceneError(source, f"{f}.center", "object overlaps a wall")
        raise SceneError(source, f"{f}.size", "object is taller than the walls")
    pairs = _overlapping_pairs(feet)
    if len(pairs):
        elev = np.array([o.elevation for o in scene.objects])
        a, b = pairs[:, 0], pairs[:, 1]
        stacked = (np.abs(elev[b] - top[a]) < 0.02) | (np.abs(elev[a] - top[b]) < 0.02)
        wrong = np.flatnonzero(~stacked)
        if len(wrong):
            i, j = (int(v) for v in pairs[wrong[0]])
            raise SceneError(source, f"objects[{j}]",
                             f"overlaps objects[{i}] ({scene.objects[i].category}) without standing on it")


def _check_connected(scene: Scene, source: str) -> None:
    adj: dict[str, set[str]] = {r.id: set() for r in scene.rooms}
    for d in scene.doors:
        adj[d.rooms[0]].add(d.rooms[1])
        adj[d.rooms[1]].add(d.rooms[0])
    seen, stack = {scene.rooms[0].id}, [scene.rooms[0].id]
    while stack:
        for n in adj[stack.pop()] - seen:
            seen.add(n)
            stack.append(n)
    cut_off = [r for r in adj if r not in seen]
    if cut_off:
        raise SceneError(source, "doors", f"room(s) {cut_off} cannot be reached through doors")


class _Parser(Fields):
    error = SceneError

    def room(self, r: Any, where: str) -> Room:
        self.obj(r, where)
        rid = self.string(r, "id", where, max_len=1000)
        rtype = self.string(r, "type", where, choices=ROOM_TYPES, kind="room type")
        pts = self.array(r, "polygon", where, min_len=3, max_len=MAX_POLYGON_POINTS)
        poly = tuple(self.check_vec(pt, f"{where}.polygon[{k}]", 2, lo=-MAX_COORD_M, hi=MAX_COORD_M, unit=" m")
                     for k, pt in enumerate(pts))
        return Room(rid, rtype, poly)  # type: ignore[arg-type]

    def extent(self, rooms: tuple[Room, ...]) -> None:
        """The house within MAX_EXTENT_M: the first room that makes it wider is named."""
        lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
        for i, r in enumerate(rooms):
            pts = np.asarray(r.polygon, dtype=float)
            lo, hi = np.minimum(lo, pts.min(axis=0)), np.maximum(hi, pts.max(axis=0))
            span = hi - lo
            if span.max() > MAX_EXTENT_M:
                axis = "xy"[int(np.argmax(span))]
                self.fail(f"rooms[{i}].polygon", f"makes the house {span.max():.6g} m across along {axis}, more "
                          f"than the {MAX_EXTENT_M:g} m a house may span")

    def door(self, d: Any, where: str) -> Door:
        self.obj(d, where)
        rooms = self.array(d, "rooms", where)
        if len(rooms) != 2 or not all(isinstance(x, str) for x in rooms):
            self.fail(f"{where}.rooms", "must be a list of two room ids")
        center = self.vec(d, "center", 2, where, lo=-MAX_COORD_M, hi=MAX_COORD_M, unit=" m")
        width = self.number(d, "width", where, positive=True, hi=MAX_EXTENT_M, unit=" m")
        return Door((rooms[0], rooms[1]), center, width)  # type: ignore[arg-type]

    def objects(self, items: list, wall_height: float) -> tuple[SceneObject, ...]:
        with no_gc():
            fast = _objects_fast(items, wall_height)
            if fast is not None:
                return fast
            # something is wrong somewhere: the field-by-field pass names the first bad field
            return tuple(self.obj_(o, f"objects[{i}]", wall_height) for i, o in enumerate(items))

    def obj_(self, o: Any, where: str, wall_height: float) -> SceneObject:
        self.obj(o, where)
        cat = self.string(o, "category", where, choices=CATEGORIES + OBSTACLE_KINDS, kind="category")
        center = self.vec(o, "center", 2, where, lo=-MAX_COORD_M, hi=MAX_COORD_M, unit=" m")
        size = self.vec(o, "size", 3, where, hi=MAX_EXTENT_M, unit=" m")
        if min(size) <= 0:
            self.fail(f"{where}.size", "every size must be positive")
        yaw = self.number(o, "yaw", where, default=0.0, lo=-MAX_YAW, hi=MAX_YAW, unit=" rad")
        elevation = self.number(o, "elevation", where, default=0.0, lo=0.0, hi=wall_height, unit=" m")
        return SceneObject(cat, center, size, yaw, elevation)  # type: ignore[arg-type]


_NUMBER_TYPES = {int, float}
_OBJECT_KINDS = frozenset(CATEGORIES + OBSTACLE_KINDS)


def _objects_fast(items: list, wall_height: float) -> tuple[SceneObject, ...] | None:
    """The objects checked in bulk (the same rules as _Parser.obj_, array at a time), or None when
    any of them breaks one, so the field-by-field pass can name it. A 450,000-object house parses
    in a few seconds this way."""
    if not items:
        return ()
    try:
        if set(map(type, items)) != {dict}:
            return None
        cats = [o["category"] for o in items]
        centers = [o["center"] for o in items]
        sizes = [o["size"] for o in items]
        yaws = [o.get("yaw", 0.0) for o in items]
        elevations = [o.get("elevation", 0.0) for o in items]
        if set(map(type, cats)) != {str} or not set(cats) <= _OBJECT_KINDS:
            return None
        for vecs, n in ((centers, 2), (sizes, 3)):
            if set(map(type, vecs)) != {list} or set(map(len, vecs)) != {n}:
                return None
            if not set(map(type, itertools.chain.from_iterable(vecs))) <= _NUMBER_TYPES:
                return None
        if not (set(map(type, yaws)) | set(map(type, elevations))) <= _NUMBER_TYPES:
            return None
        c, sz = np.array(centers, dtype=float), np.array(sizes, dtype=float)
        yaw, elev = np.array(yaws, dtype=float), np.array(elevations, dtype=float)
    except (KeyError, TypeError, OverflowError, ValueError):
        return None
    ok = (np.isfinite(c).all() and np.isfinite(sz).all() and np.isfinite(yaw).all() and np.isfinite(elev).all()
          and np.abs(c).max() <= MAX_COORD_M and sz.min() > 0 and sz.max() <= MAX_EXTENT_M
          and np.abs(yaw).max() <= MAX_YAW and elev.min() >= 0 and elev.max() <= wall_height)
    if not ok:
        return None
    return tuple(SceneObject(k, (x, y), (w, d, h), a, e) for k, (x, y), (w, d, h), a, e in
                 zip(cats, c.tolist(), sz.tolist(), yaw.tolist(), elev.tolist()))
