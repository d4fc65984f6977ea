"""Privileged references for the off-map prior: what knowing the unseen rooms would give.

Where the goal is not yet on the map, a model's only lead is a prior over where such objects are.
The houses are furnished by room type (docs/houses.md: beds in bedrooms, toilets in bathrooms), so
what knowing the unseen rooms' types gives is a scale for what a prior learned from the map could
give (not a strict bound: a guess could also use where in a room each object stands). These
references are handed what no model sees, the house's rooms beyond the map, and are scored on the
same pairs and with the same hit test as ``dipp model quality``:

- ``room_type``: knows the type of every room and how often rooms of each type hold the goal category
  in the TRAINING houses (``room_type_rates``), not what this house's rooms hold. It picks the room
  with unseen traversable cells whose type most often holds the goal (the nearest one on a tie) and,
  in it, the unseen traversable cell farthest from the room's border (its middle, ``room_middle``).
  Its field for the ranking figure is that rate painted on every cell of a room of that type;
- ``goal_room``: knows which rooms hold an instance of the goal; picks the middle of the nearest one
  with unseen traversable cells. A room-level oracle: how far knowing the goal's room takes a guess
  at the room's middle.

For each, a uniformly random unseen cell of the chosen room (its expected hit, ``*_room_mean``) is
scored beside the middle, since one cell per pair is a noisy guess. Where a reference has no room to
pick (the goal's rooms all explored and the goal still not marked), it guesses a random unseen
traversable cell, scored by its expected hit (the pair's unseen chance; ``*_no_room`` counts it).

``dipp model quality --scenes DIR`` adds both to its references; ``benchmarks/bench_room_prior.py``
also draws them. Pure functions over arrays and scenes, except the loaders at the end.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage

from dipp.categories import CH_EXPLORED, GOAL_CATEGORIES, ROOM_TYPES
from dipp.eval.field_scores import near_zone, ranking_auc, traversable
from dipp.geometry.grid import GridSpec
from dipp.sim.rooms import room_raster, room_type_rates
from dipp.sim.scene import Scene, load_scene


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


# ------------------------------------------------------------------------------------ per pair
MIN_IN_ROOMS = 0.95  # below this share of the traversable cells in the scene's rooms, scene and pair differ


@dataclass(frozen=True)
class RoomGuesses:
    """Both references on one pair, on the pair's grid."""

    spec: GridSpec
    rooms: np.ndarray  # room_raster
    traversable: np.ndarray  # by the targets
    unseen: np.ndarray  # traversable and not explored: where the guesses may go
    near: np.ndarray  # within 0.5 m of the success zone
    field: np.ndarray  # room_type_field
    picks: dict[str, tuple[int, int] | None]  # "room_type", "goal_room"
    goal_room_unseen: bool  # no cell of any room holding the goal is explored

    @property
    def in_rooms(self) -> float:
        """Share of the traversable cells inside a room: ~1 when scene and pair match."""
        return float((self.rooms[self.traversable] >= 0).mean()) if self.traversable.any() else 1.0


def room_guesses(item: dict[str, Any], info: dict[str, Any], scene: Scene, rates: np.ndarray,
                 cutoff_nav: float) -> RoomGuesses:
    """Place a pair (``PairDataset`` item and info: map, goal, target; map_origin, cell_size, pose) in its
    scene and make both references' guesses."""
    target = np.asarray(item["target"])
    explored = np.asarray(item["map"])[CH_EXPLORED] > 0
    shape = target.shape[-2:]
    spec = GridSpec(tuple(info["map_origin"]), float(info["cell_size"]), shape)
    rooms = room_raster(scene, spec)
    trav = traversable(target)
    near, unseen = near_zone(target[1], cutoff_nav), trav & ~explored
    agent = tuple(int(v) for v in np.clip(spec.world_to_cell(np.asarray(info["pose"])[:2]), 0, np.array(shape) - 1))
    goal = int(item["goal"])
    types = [r.type for r in scene.rooms]
    holding = goal_rooms(scene, goal)
    picks = {"room_type": room_type_pick(rooms, types, rates[goal], unseen, agent),
             "goal_room": goal_room_pick(rooms, holding, unseen, agent)}
    return RoomGuesses(spec, rooms, trav, unseen, near, room_type_field(rooms, types, rates[goal]), picks,
                       bool(holding) and not any(explored[rooms == i].any() for i in holding))


def check_scene_matches(g: RoomGuesses, scene_name: str, where: str) -> None:
    """Refuse a scene that does not lie under the pair (a scene folder other than the one the dataset
    was built from, with the same file names): its rooms would not cover the pair's traversable cells."""
    if g.in_rooms < MIN_IN_ROOMS:
        raise ValueError(f"{where}: scene {scene_name} does not match the pair: {g.in_rooms:.0%} of the pair's "
                         "traversable cells lie in its rooms; give the scene folder the dataset was built from")


def score_guesses(g: RoomGuesses, fallback: float) -> dict[str, Any]:
    """The references' figures on one pair: each guess's hit (``fallback``, the expected hit of a random
    unseen cell, where it has no room), the mean over its room's unseen cells, the field's ranking."""
    row: dict[str, Any] = {"goal_room_unseen": g.goal_room_unseen}
    for name, pick in g.picks.items():
        cells = None if pick is None else (g.rooms == g.rooms[pick]) & g.unseen
        row[f"{name}_hit"] = fallback if pick is None else float(g.near[pick])
        row[f"{name}_room_mean"] = fallback if cells is None else float(g.near[cells].mean())
        row[f"{name}_no_room"] = pick is None
    row["room_type_auc"] = ranking_auc(g.field, g.near, g.unseen) if g.unseen.any() else float("nan")
    return row


# -------------------------------------------------------------------------------------- loaders
def training_room_rates(data: str | Path, scenes: str | Path) -> np.ndarray:
    """``room_type_rates`` over the training scenes a dataset was built from (its manifest names them;
    ``scenes`` is the folder given to ``dipp dataset build --scenes``)."""
    manifest = json.loads((Path(data) / "manifest.json").read_text())
    names = manifest.get("splits", {}).get("train", {}).get("scenes") or []
    if not names:
        raise ValueError(f"{data}: the manifest names no training scenes to count the room-type rates over")
    folder = Path(scenes)
    missing = [n for n in names if not (folder / n).is_file()]
    if missing:
        raise FileNotFoundError(f"{folder}: {len(missing)} of the {len(names)} training scenes of {data} are not "
                                f"there (first: {missing[0]}); give the folder the dataset was built from")
    return room_type_rates(load_scene(folder / n) for n in names)


class RoomReferences:
    """Both references on a dataset's pairs: the rates counted once over its training scenes, each scene
    read once. ``refs(item, i, fallback)`` is ``dipp model quality``'s hook (``score_guesses`` of the
    dataset's pair ``i``, ``info(i)`` its ``PairDataset.info``); a scene whose rooms do not cover the pair
    (``check_scene_matches``) is refused."""

    def __init__(self, data: str | Path, scenes: str | Path, info: Callable[[int], dict[str, Any]],
                 cutoff_nav: float):
        self.data, self.folder, self.info, self.cutoff_nav = data, Path(scenes), info, cutoff_nav
        self.rates = training_room_rates(data, scenes)
        self._scenes: dict[str, Scene] = {}

    def scene(self, name: str, i: int) -> Scene:
        if name not in self._scenes:
            path = self.folder / name
            if not path.is_file():
                raise FileNotFoundError(f"{self.folder}: no scene {name} (pair {i} of {self.data} came from it)")
            self._scenes[name] = load_scene(path)
        return self._scenes[name]

    def guesses(self, item: dict[str, Any], i: int) -> RoomGuesses:
        meta = self.info(i)
        g = room_guesses(item, meta, self.scene(meta["scene"], i), self.rates, self.cutoff_nav)
        check_scene_matches(g, meta["scene"], f"pair {i} of {self.data}")
        return g

    def __call__(self, item: dict[str, Any], i: int, fallback: float) -> dict[str, Any]:
        return score_guesses(self.guesses(item, i), fallback)
