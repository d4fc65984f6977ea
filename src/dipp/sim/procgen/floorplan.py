"""A floor plan as the generator builds it (rooms as rectangles on the 5 cm lattice, door gaps),
and its conversion into a ``dipp-scene/1`` Scene."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from shapely.geometry import box as shapely_box
from shapely.ops import unary_union

from dipp.config import ProcgenConfig, to_dict
from dipp.sim.procgen.priors import Rect, U
from dipp.sim.scene import Door, Room, Scene, SceneObject

GENERATOR_VERSION = 1


def recorded_config(cfg: ProcgenConfig) -> dict:
    """The config as a scene records it: the size-distribution fields (added after val-v1 was
    made) are left out where they hold the ``v1`` preset's values, so a val-v1 house reads as it
    did, byte for byte."""
    out = to_dict(cfg)
    v1 = to_dict(ProcgenConfig.v1())
    for name in DISTRIBUTION_FIELDS:
        if out[name] == v1[name]:
            del out[name]
    return out


DISTRIBUTION_FIELDS = ("size_scale", "scale_tail_p", "scale_tail", "bedroom_probs", "side_depth", "room_limit_scale",
                        "wings_p", "loop_door_p", "clutter", "chair_keeps_doors", "low_obstacles")


@dataclass
class RoomSpec:
    type: str
    area: float  # target, m²
    role: str = ""  # "master" or "ensuite"


@dataclass
class PlacedRoom:
    spec: RoomSpec
    rects: list[Rect]
    id: str = ""

    @property
    def area_m2(self) -> float:
        return sum((r[2] - r[0]) * (r[3] - r[1]) for r in self.rects) * U * U

    @property
    def bbox(self) -> Rect:
        return (min(r[0] for r in self.rects), min(r[1] for r in self.rects),
                max(r[2] for r in self.rects), max(r[3] for r in self.rects))


@dataclass
class PlannedDoor:
    rooms: tuple[int, int]
    axis: str  # "v": the wall is x = coord; "h": y = coord
    coord: int  # units
    lo: float  # gap along the wall, metres
    hi: float
    open_plan: bool


@dataclass
class FloorPlan:
    rooms: list[PlacedRoom]
    doors: list[PlannedDoor]
    layout: str
    wall_height: float
    extras: dict = field(default_factory=dict)


def uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform in [lo, hi]; an interval that rounding left a hair inverted gives lo."""
    return lo + max(0.0, hi - lo) * float(rng.random())


def metres(v: int) -> float:
    return round(v * U, 2)


def _room_polygon(rects: list[Rect]) -> tuple[tuple[float, float], ...]:
    if len(rects) == 1:
        x0, y0, x1, y1 = rects[0]
        pts = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
    else:
        shape = unary_union([shapely_box(*r) for r in rects])
        if shape.geom_type != "Polygon" or shape.interiors:
            raise AssertionError("a room's rectangles must join into one simple polygon")
        raw = [(int(round(x)), int(round(y))) for x, y in shape.exterior.coords[:-1]]
        pts = [p for k, p in enumerate(raw)  # drop points in the middle of a straight edge
               if not (raw[k - 1][0] == p[0] == raw[(k + 1) % len(raw)][0]
                       or raw[k - 1][1] == p[1] == raw[(k + 1) % len(raw)][1])]
    return tuple((metres(x), metres(y)) for x, y in pts)


def _scene_door(plan: FloorPlan, d: PlannedDoor) -> Door:
    c = round((d.lo + d.hi) / 2, 3)
    center = (metres(d.coord), c) if d.axis == "v" else (c, metres(d.coord))
    return Door((plan.rooms[d.rooms[0]].id, plan.rooms[d.rooms[1]].id), center, round(d.hi - d.lo, 3))


def plan_scene(name: str, plan: FloorPlan, objects: list[SceneObject], cfg: ProcgenConfig, seed: int) -> Scene:
    rooms = tuple(Room(r.id, r.spec.type, _room_polygon(r.rects)) for r in plan.rooms)
    doors = tuple(_scene_door(plan, d) for d in plan.doors)
    extras = {"generator": {"name": "dipp.sim.procgen", "version": GENERATOR_VERSION, "seed": seed,
                            "layout": plan.layout, "config": recorded_config(cfg)}}
    return Scene(name, rooms, doors, tuple(objects), cfg.wall_height, cfg.wall_thickness, extras)
