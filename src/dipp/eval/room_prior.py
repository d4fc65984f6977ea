"""Privileged references for the off-map prior: what knowing the unseen rooms would give.

Where the goal is not yet on the map, a model's only lead is a prior over where such objects are.
The houses are furnished by room type (docs/houses.md: beds in bedrooms, toilets in bathrooms), so
the strongest prior one could learn from the map alone is bounded by what knowing the room types
themselves gives. These references are handed what no model sees, the house's rooms beyond the map,
and are scored on the same pairs and with the same hit test as ``dipp model quality``:

- ``room_type``: knows the type of every room and how often rooms of each type hold the goal category
  in the TRAINING houses (``room_type_rates``), not what this house's rooms hold. It picks the room
  with unseen traversable cells whose type most often holds the goal (the nearest one on a tie) and,
  in it, the unseen traversable cell farthest from the room's border (its middle). Its field for the
  ranking figure is that rate painted on every cell of a room of that type;
- ``goal_room``: knows which rooms hold an instance of the goal; picks the middle of the nearest one
  with unseen traversable cells. A room-level oracle: the most any room prior could give a one-cell
  guess, and how much is lost to where in the room the object stands.

Pure functions over arrays and scenes; ``benchmarks/bench_room_prior.py`` runs them over a dataset.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
import shapely
from scipy import ndimage

from dipp.categories import GOAL_CATEGORIES, ROOM_TYPES
from dipp.geometry.grid import GridSpec
from dipp.sim.scene import Scene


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


def room_raster(scene: Scene, spec: GridSpec) -> np.ndarray:
    """(rows, cols) int: the index into ``scene.rooms`` of the room each cell centre lies in, -1 outside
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


def goal_rooms(scene: Scene, goal: int) -> set[int]:
    """Indices of the rooms holding an instance of goal category ``goal`` (by footprint centre)."""
    name = GOAL_CATEGORIES[int(goal)]
    out = set()
    for o in scene.objects:
        if o.category == name:
            room = scene.room_of(o.center)
            if room is not None:
                out.add(scene.rooms.index(room))
    return out


def room_middle(rooms: np.ndarray, room: int, candidates: np.ndarray) -> tuple[int, int]:
    """The cell of ``candidates`` in ``room`` farthest from the room's border; of those, the one nearest
    the room's centroid (then first in row order)."""
    inside = rooms == room
    depth = ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1]
    r, c = np.nonzero(inside & candidates)
    deepest = depth[r, c] == depth[r, c].max()
    r, c = r[deepest], c[deepest]
    cr, cc = (float(v.mean()) for v in np.nonzero(inside))
    k = int(np.argmin(np.hypot(r - cr, c - cc)))
    return int(r[k]), int(c[k])


def nearest_room(rooms: np.ndarray, choices: Sequence[int], candidates: np.ndarray,
                 agent_cell: tuple[int, int]) -> int:
    """Of ``choices``, the room whose nearest ``candidates`` cell is closest (straight line) to the agent."""
    ar, ac = agent_cell

    def distance(room: int) -> float:
        r, c = np.nonzero((rooms == room) & candidates)
        return float(np.min(np.hypot(r - ar, c - ac)))

    return min(choices, key=lambda room: (distance(room), room))


def room_type_pick(rooms: np.ndarray, types: Sequence[str], rates: np.ndarray, candidates: np.ndarray,
                   agent_cell: tuple[int, int]) -> tuple[int, int] | None:
    """``room_type``'s guess: the middle of the open room whose type most often holds the goal (``rates``:
    one goal's row of ``room_type_rates``), nearest first on a tie; None when no room has a candidate cell."""
    open_rooms = [int(i) for i in np.unique(rooms[candidates]) if i >= 0]
    if not open_rooms:
        return None
    best = max(rates[ROOM_TYPES.index(types[i])] for i in open_rooms)
    tied = [i for i in open_rooms if rates[ROOM_TYPES.index(types[i])] == best]
    return room_middle(rooms, nearest_room(rooms, tied, candidates, agent_cell), candidates)


def goal_room_pick(rooms: np.ndarray, holding: set[int], candidates: np.ndarray,
                   agent_cell: tuple[int, int]) -> tuple[int, int] | None:
    """``goal_room``'s guess: the middle of the nearest room that holds the goal and has a candidate cell."""
    open_rooms = [int(i) for i in np.unique(rooms[candidates]) if i in holding]
    if not open_rooms:
        return None
    return room_middle(rooms, nearest_room(rooms, open_rooms, candidates, agent_cell), candidates)


def room_type_field(rooms: np.ndarray, types: Sequence[str], rates: np.ndarray) -> np.ndarray:
    """``room_type``'s field: each cell scored by how often rooms of its room's type hold the goal (0 outside)."""
    per_room = np.array([rates[ROOM_TYPES.index(t)] for t in types] + [0.0])
    return per_room[rooms]  # index -1 reads the trailing 0
