"""Which room each cell of a grid lies in: the scene's layout as rasters (the dense layout targets of
the training pairs, ``dipp.data.pairs``, and the room-level references, ``dipp.eval.room_prior``),
and how often rooms of each type hold each goal category over a set of houses (the goal-in-room
rates; those of the training houses ship as assets/room_rates.json, ``dipp scenes rates`` remakes
them)."""

from __future__ import annotations

import json
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import shapely

from dipp.categories import GOAL_CATEGORIES, ROOM_TYPES
from dipp.geometry.grid import GridSpec
from dipp.sim.scene import Scene

RATES_FORMAT = "dipp-room-rates/1"


def room_raster(scene: Scene, spec: GridSpec) -> np.ndarray:
    """(rows, cols) int32: the index into ``scene.rooms`` of the room each cell centre lies in, -1 outside
    every room (a centre on a wall line, which the 0.05 m layout units make rare, counts to neither)."""
    rows, cols = spec.shape
    x = spec.origin[0] + (np.arange(cols) + 0.5) * spec.resolution
    y = spec.origin[1] + (np.arange(rows) + 0.5) * spec.resolution
    xx, yy = np.meshgrid(x, y)
    out = np.full(spec.shape, -1, dtype=np.int32)
    for i, room in enumerate(scene.rooms):
        inside = shapely.contains_xy(room.shape, xx, yy) & (out < 0)
        out[inside] = i
    return out


def room_type_rates(scenes: Iterable[Scene]) -> np.ndarray:
    """(goals, room types) share of the rooms of each type that hold at least one instance of each
    goal category (an object belongs to the room its footprint centre lies in); 0 for a type never seen."""
    holds = np.zeros((len(GOAL_CATEGORIES), len(ROOM_TYPES)))
    rooms = np.zeros(len(ROOM_TYPES))
    for scene in scenes:
        for room in scene.rooms:
            t = ROOM_TYPES.index(room.type)
            rooms[t] += 1
            inside = {o.category for o in scene.objects if room.shape.covers(shapely.Point(o.center))}
            for g, name in enumerate(GOAL_CATEGORIES):
                holds[g, t] += name in inside
    return np.divide(holds, rooms, out=np.zeros_like(holds), where=rooms > 0)


def room_rates_doc(rates: np.ndarray, houses: int, source: str) -> dict[str, Any]:
    """The JSON document of a rates table (rows GOAL_CATEGORIES, columns ROOM_TYPES)."""
    return {"format": RATES_FORMAT, "houses": int(houses), "source": source, "goals": list(GOAL_CATEGORIES),
            "room_types": list(ROOM_TYPES), "rates": [[round(float(v), 6) for v in row] for row in rates]}


def load_room_rates(path: str | Path | None = None) -> tuple[np.ndarray, str]:
    """(rates (goals, room types), where they came from) of a rates file; the shipped training houses'
    (assets/room_rates.json) by default. ValueError naming the file and the field when it is not one."""
    if path is None:
        ref = resources.files("dipp") / "assets" / "room_rates.json"
        text, name = ref.read_text(), "assets/room_rates.json"
    else:
        try:
            text, name = Path(path).read_text(), str(path)
        except OSError as e:
            raise ValueError(f"{path}: cannot read the room rates ({e.strerror or e})") from None
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{name}: not JSON ({e.msg}, line {e.lineno})") from None
    if not isinstance(doc, dict) or doc.get("format") != RATES_FORMAT:
        raise ValueError(f"{name}: format: must be {RATES_FORMAT!r}")
    if doc.get("goals") != list(GOAL_CATEGORIES) or doc.get("room_types") != list(ROOM_TYPES):
        raise ValueError(f"{name}: goals / room_types: must list dipp.categories' goals and room types in order")
    try:
        rates = np.asarray(doc["rates"], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise ValueError(f"{name}: rates: must be a table of numbers") from None
    if rates.shape != (len(GOAL_CATEGORIES), len(ROOM_TYPES)) or not (np.isfinite(rates).all()
                                                                      and (rates >= 0).all() and (rates <= 1).all()):
        raise ValueError(f"{name}: rates: must be {len(GOAL_CATEGORIES)} rows of {len(ROOM_TYPES)} shares in [0, 1]")
    return rates, f"{name} ({doc.get('source', '?')})"
