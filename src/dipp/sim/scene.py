"""The scene model and its JSON format, ``dipp-scene/1`` (schema in docs/scene-format.md).

A scene is rooms (simple polygons), doors (gaps in the wall on the common border of two rooms)
and objects (oriented boxes). Loading validates everything a later stage relies on and refuses a
bad file with the file and the field that is wrong.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from shapely.geometry import LineString, Point, Polygon
from shapely.ops import unary_union

from dipp.categories import CATEGORIES, OBSTACLE_KINDS, ROOM_TYPES
from dipp.fileio import atomic_write_text

FORMAT = "dipp-scene/1"
DEFAULT_WALL_HEIGHT = 2.5
DEFAULT_WALL_THICKNESS = 0.1
DOOR_TOLERANCE = 0.05  # a door centre may sit this far from the common border (metres)
OVERLAP_TOLERANCE = 1e-3  # m² of box overlap below which two objects do not overlap


class SceneError(ValueError):
    """A scene that is not valid ``dipp-scene/1``; the message names the source and the field."""

    def __init__(self, source: str, field_path: str, problem: str):
        self.source, self.field_path, self.problem = source, field_path, problem
        super().__init__(f"{source}: {field_path}: {problem}")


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
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneError(str(path), "<file>", "no such file") from None
    except json.JSONDecodeError as e:
        raise SceneError(str(path), "<file>", f"not JSON ({e.msg} at line {e.lineno})") from None
    return scene_from_dict(data, source=str(path))


def scene_from_dict(data: Any, source: str = "<scene>") -> Scene:
    """Parse and validate a scene dict."""
    p = _Parser(source)
    if not isinstance(data, dict):
        p.fail("<root>", "must be a JSON object")
    if data.get("format") != FORMAT:
        p.fail("format", f"must be {FORMAT!r}, got {data.get('format')!r}")
    name = p.string(data, "name")
    wall_height = p.number(data, "wall_height", DEFAULT_WALL_HEIGHT, positive=True)
    wall_thickness = p.number(data, "wall_thickness", DEFAULT_WALL_THICKNESS, positive=True)
    rooms = tuple(p.room(r, f"rooms[{i}]") for i, r in enumerate(p.array(data, "rooms", min_len=1)))
    doors = tuple(p.door(d, f"doors[{i}]") for i, d in enumerate(p.array(data, "doors", default=[])))
    objects = tuple(p.obj(o, f"objects[{i}]") for i, o in enumerate(p.array(data, "objects", default=[])))
    known = {"format", "name", "wall_height", "wall_thickness", "rooms", "doors", "objects"}
    extras = {k: v for k, v in data.items() if k not in known}
    scene = Scene(name, rooms, doors, objects, wall_height, wall_thickness, extras)
    validate_scene(scene, source)
    return scene


def validate_scene(scene: Scene, source: str = "<scene>") -> None:
    """Check the geometric rules of the format; raises SceneError on the first violation."""
    ids = [r.id for r in scene.rooms]
    for i, r in enumerate(scene.rooms):
        if ids.index(r.id) != i:
            raise SceneError(source, f"rooms[{i}].id", f"duplicate room id {r.id!r}")
        shape = r.shape
        if not shape.is_valid or shape.area <= 0:
            raise SceneError(source, f"rooms[{i}].polygon", "self-intersecting or degenerate polygon")
    for i, a in enumerate(scene.rooms):
        for j in range(i + 1, len(scene.rooms)):
            b = scene.rooms[j]
            if a.shape.intersection(b.shape).area > OVERLAP_TOLERANCE:
                raise SceneError(source, f"rooms[{j}].polygon", f"overlaps room {a.id!r}")
    for i, d in enumerate(scene.doors):
        f = f"doors[{i}]"
        for k, rid in enumerate(d.rooms):
            if rid not in ids:
                raise SceneError(source, f"{f}.rooms[{k}]", f"unknown room {rid!r}")
        if d.rooms[0] == d.rooms[1]:
            raise SceneError(source, f"{f}.rooms", "a door joins two different rooms")
        border = common_border(scene.room(d.rooms[0]), scene.room(d.rooms[1]))
        if border is None:
            raise SceneError(source, f"{f}.rooms", f"rooms {d.rooms[0]!r} and {d.rooms[1]!r} share no wall")
        if border.distance(Point(d.center)) > DOOR_TOLERANCE:
            raise SceneError(source, f"{f}.center", "not on the wall between its two rooms")
        if d.width > border.length + DOOR_TOLERANCE:
            raise SceneError(source, f"{f}.width",
                             f"{d.width:.2f} m does not fit on a {border.length:.2f} m wall")
    _check_connected(scene, source)
    floor = scene.footprint
    half_wall = scene.wall_thickness / 2
    wall_band = unary_union(scene.walls()).buffer(half_wall, cap_style="flat") if scene.walls() else None
    feet = [o.footprint for o in scene.objects]
    for i, o in enumerate(scene.objects):
        f = f"objects[{i}]"
        fp = feet[i]
        if not floor.buffer(1e-6).covers(fp):
            raise SceneError(source, f"{f}.center", "object lies (partly) outside the house")
        if wall_band is not None and fp.intersection(wall_band).area > OVERLAP_TOLERANCE:
            raise SceneError(source, f"{f}.center", "object overlaps a wall")
        if o.elevation + o.size[2] > scene.wall_height:
            raise SceneError(source, f"{f}.size", "object is taller than the walls")
    for i, o in enumerate(scene.objects):
        for j in range(i + 1, len(scene.objects)):
            q = scene.objects[j]
            if feet[i].intersection(feet[j]).area <= OVERLAP_TOLERANCE:
                continue
            stacked = abs(q.elevation - o.top) < 0.02 or abs(o.elevation - q.top) < 0.02
            if not stacked:
                raise SceneError(source, f"objects[{j}]",
                                 f"overlaps objects[{i}] ({o.category}) without standing on it")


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


class _Parser:
    def __init__(self, source: str):
        self.source = source

    def fail(self, field_path: str, problem: str):
        raise SceneError(self.source, field_path, problem)

    def get(self, d: dict, key: str, where: str, default: Any = ...):
        if not isinstance(d, dict):
            self.fail(where or "<root>", "must be a JSON object")
        if key not in d:
            if default is ...:
                self.fail(_join(where, key), "missing")
            return default
        return d[key]

    def string(self, d: dict, key: str, where: str = "") -> str:
        v = self.get(d, key, where)
        if not isinstance(v, str) or not v:
            self.fail(_join(where, key), "must be a non-empty string")
        return v

    def number(self, d: dict, key: str, default: Any = ..., where: str = "", positive: bool = False) -> float:
        v = self.get(d, key, where, default)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            self.fail(_join(where, key), "must be a finite number")
        if positive and v <= 0:
            self.fail(_join(where, key), "must be positive")
        return float(v)

    def array(self, d: dict, key: str, default: Any = ..., min_len: int = 0, where: str = "") -> list:
        v = self.get(d, key, where, default)
        if not isinstance(v, list) or len(v) < min_len:
            self.fail(_join(where, key), f"must be a list of at least {min_len} item(s)")
        return v

    def vec(self, d: dict, key: str, n: int, where: str) -> tuple[float, ...]:
        v = self.get(d, key, where)
        ok = isinstance(v, list) and len(v) == n and all(
            isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x) for x in v)
        if not ok:
            self.fail(_join(where, key), f"must be a list of {n} numbers")
        return tuple(float(x) for x in v)

    def room(self, r: Any, where: str) -> Room:
        rid = self.string(r, "id", where)
        rtype = self.string(r, "type", where)
        if rtype not in ROOM_TYPES:
            self.fail(f"{where}.type", f"unknown room type {rtype!r}; expected one of {', '.join(ROOM_TYPES)}")
        pts = self.array(r, "polygon", min_len=3, where=where)
        poly = tuple(self.vec({"p": p}, "p", 2, f"{where}.polygon[{k}]") for k, p in enumerate(pts))
        return Room(rid, rtype, poly)  # type: ignore[arg-type]

    def door(self, d: Any, where: str) -> Door:
        rooms = self.array(d, "rooms", where=where)
        if len(rooms) != 2 or not all(isinstance(x, str) for x in rooms):
            self.fail(f"{where}.rooms", "must be a list of two room ids")
        center = self.vec(d, "center", 2, where)
        width = self.number(d, "width", where=where, positive=True)
        return Door((rooms[0], rooms[1]), center, width)  # type: ignore[arg-type]

    def obj(self, o: Any, where: str) -> SceneObject:
        cat = self.string(o, "category", where)
        if cat not in CATEGORIES and cat not in OBSTACLE_KINDS:
            self.fail(f"{where}.category",
                      f"unknown category {cat!r}; expected one of {', '.join(CATEGORIES + OBSTACLE_KINDS)}")
        center = self.vec(o, "center", 2, where)
        size = self.vec(o, "size", 3, where)
        if min(size) <= 0:
            self.fail(f"{where}.size", "every size must be positive")
        yaw = self.number(o, "yaw", 0.0, where)
        elevation = self.number(o, "elevation", 0.0, where)
        if elevation < 0:
            self.fail(f"{where}.elevation", "must be >= 0")
        return SceneObject(cat, center, size, yaw, elevation)  # type: ignore[arg-type]


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key
