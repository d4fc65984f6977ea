"""Procedural houses (``dipp scenes generate``): rectilinear floor plans with a corridor spine,
furnished by room-type priors, every one a valid ``dipp-scene/1`` scene.

``generate_house(seed)`` is a pure function of the seed and the config: the same seed gives the same
house, byte for byte after ``save_scene``. The scene is named ``proc-<seed>`` (at least 6 digits).

Two distributions, one config (``ProcgenConfig``; ``dipp scenes generate --preset``):

- ``gibson`` (the defaults): matched to the per-floor areas of Gibson's ObjectNav scenes
  (``dipp.sim.stats.GIBSON``; ``dipp scenes stats`` prints a set beside them). A house scales its
  room areas by a factor from ``size_scale`` (1.0 = the table below), or with p ``scale_tail_p``
  from ``scale_tail`` (the long tail of large houses), accepts rooms up to ``room_limit_scale``
  times the table's maximum, draws bedrooms by ``bedroom_probs`` and private rooms ``side_depth``
  deep; with p ``wings_p`` a house of four private rooms or more is a ``wings`` layout (below);
  touching rooms left without a door get one with p ``loop_door_p`` (two ways between rooms); every
  room gets Poisson(``clutter``) extra pieces (low cabinets and shelves along the walls, boxes
  standing free) that narrow its free space; optional pieces are ``furniture_density`` = 1.2 times
  as likely. Houses reach 450 m² and 30 m across. Measured on val-v2's 48 houses: area median
  135 m², p10 69, p90 220, max 296 (Gibson ObjectNav train: 136, 58, 270, max ~435; val: 111,
  43, 192).
- ``v1`` (``ProcgenConfig.v1()``): the distribution of the val-v1 benchmark, which it regenerates
  byte for byte: the table's sizes scaled by 0.85-1.5, four layouts, no loops or clutter, at most
  250 m² and 24 m across (val-v1: median 97 m², p90 114).

Floor plan
----------
Walls lie on a 5 cm lattice, so two rooms that touch share their border exactly. A house has a
*program* (the rooms it needs) and one of five *layouts*, all axis-aligned rectangles (the hallway
may be an L):

- ``end``: a private wing (bedrooms, bathrooms, office) on one or both sides of a corridor; the
  public zone (living room, kitchen, dining room) closes the corridor's open end. The public zone
  may be deeper or shallower than the wing, which makes the footprint an L. With p 0.35 a bedroom
  spans the wing's far end, where the corridor ends at its door.
- ``side``: a single-loaded corridor with the private rooms on one side and the public zone on the
  other (aligned to either end, so often an L).
- ``split``: ``end`` plus a master suite (bedroom, its bathroom, maybe an office) on the far side of
  the public zone, opening onto it.
- ``compact`` (flats without a hallway): the private rooms in a strip along the public zone and
  opening onto it.
- ``wings`` (gibson preset only): two private wings, each with its own corridor (1.45-1.8 m wide,
  its only way in), on opposite sides of the public zone, the corridors opening onto it. The zone
  is 0.7-1.2 times as deep as the deeper wing, and each wing is aligned with a side of the zone or
  with the other wing, which gives H, T and U footprints.

The public zone is split recursively (a treemap) into its rooms, the living room preferably on the
side where the hallway arrives. Where the two sides of a corridor differ in length, the shorter
side's rooms are stretched (up to their area limit) or the difference becomes an entrance foyer
of the hallway. The plan is then turned by a multiple of 90 degrees and maybe mirrored.

Doors (all at least ``min_door_width`` wide and ``door_corner_margin`` from the ends of their wall):
private rooms open onto the hallway (bedroom 0.80-0.95 m, bathroom 0.80-0.90 m), else onto the
living or dining room; an ensuite bathroom opens onto the master bedroom only. The hallway opens onto
the living room (else the dining room or kitchen) with a 0.9-1.3 m door, or (p 0.4, where their
common wall is at most 2 m, e.g. the corridor's end) an opening as wide as that wall; a plan whose
hallway cannot open onto the public zone is redrawn. Public rooms that touch are joined open-plan
(a door as wide as their whole common border: living-dining p 0.6, kitchen-dining p 0.5,
living-kitchen p 0.35) or else, with p 0.5, by a 0.9-1.6 m door; the hallway gets a second door to
the kitchen or dining room with p 0.25.
Doors are added (hallway or public rooms first) until every room is reachable.

Room priors (target area in m² sampled uniformly -> accepted range after layout; shortest side):

=============  =====================  ===========  ==========
room           target area            accepted     min. side
=============  =====================  ===========  ==========
living room    14-24 + 2 per bedroom  12-45        3.2 m
kitchen        7-12 (+4 without a     5-24         2.2 m
               dining room)
dining room    9-15                   7-22         2.7 m
bedroom        9-14 (master 12-18)    9-20         2.7 m
bathroom       3.5-6.5 (ensuite       2.8-10       1.6 m
               3.5-5)
office         7-11                   5.5-15       2.2 m
hallway        corridor 1.1-1.5 m wide
=============  =====================  ===========  ==========

In the v1 preset (the gibson preset's values are in ``ProcgenConfig`` and above): each house scales
all its target areas by one factor drawn from 0.85-1.5 (capped at 95% of the accepted maximum), so
there are roomy and cramped houses, not only roomy and cramped rooms. Private rooms are 3.0-4.2 m
deep (measured from the corridor). Program: 0-5 bedrooms (p 0.05, 0.20, 0.30, 0.25, 0.14, 0.06);
1 bathroom up to one bedroom, 1-2 with two, 2-3 from three
(the second is the master's ensuite with p 0.6); an office with p 0.15 + 0.1 per bedroom (at most
0.6); a dining room with p 0.25 + 0.12 per bedroom (at most 0.75); a hallway whenever there are 3
private rooms or more (p 0.6 with two). House: 3-12 rooms, 40-250 m², at most 24 m across.

Furniture (sizes [width, depth, height] in metres, each range sampled uniformly; "p" is the
probability of an optional piece, scaled by ``furniture_density``; "wall" pieces stand with their
back ``wall_gap`` from a wall, facing the room, and keep a strip in front of them free):

- bedroom: bed (always; double [1.4-1.8, 1.95-2.1, 0.45-0.65] in the master and with p 0.55,
  else single [0.9-1.0, 1.95-2.1, 0.45-0.65]), headboard on a wall, 0.55 m free at its foot;
  nightstands [0.4-0.5, 0.35-0.45, 0.45-0.6] beside the headboard (p 0.85 each side of a double,
  0.6 for a single); wardrobe [1.0-2.0, 0.55-0.65, 1.9-2.2] p 0.7; dresser [0.8-1.4, 0.42-0.5,
  0.75-1.0] p 0.35; desk with chair p 0.3 (0.15 in the master); potted plant p 0.25.
- bathroom: bathtub [1.5-1.75, 0.7-0.8, 0.5-0.6] along a wall, mostly in a corner, p 0.6 where
  the room is at least 2.3 m long; toilet [0.36-0.42, 0.62-0.72, 0.72-0.8] and sink vanity [0.5-0.8, 0.42-0.52,
  0.82-0.9] (always, 0.45 m free in front); washing machine [0.6, 0.6, 0.85] p 0.2; cabinet
  [0.4-0.6, 0.3-0.4, 0.6-0.9] p 0.3; potted plant p 0.1.
- kitchen: one counter run along a wall (split over two walls where needed) with the
  refrigerator [0.6-0.8, 0.65-0.75, 1.7-2.0], sink [0.6-0.9, 0.6, h], oven [0.6, 0.6, h] and 1-3
  counters [0.4-1.2, 0.6, h], h = 0.86-0.92 (always; 0.9 m aisle in front); the eating table when
  the house has no dining room (p 0.6 where the kitchen has 9 m² or more, else in the living room
  with p 0.85); potted plant p 0.2.
- dining room: dining table [1.2-2.0, 0.8-1.0, 0.73-0.77] (always) with chairs [0.42-0.5, 0.42-0.52,
  0.85-1.0] along both long sides (one per 0.6 m of table, 1-3, a hand of 0.1-0.2 m apart) and at
  the ends of a table of 1.5 m or more (p 0.5 each), at least two, all facing the table; sideboard
  (cabinet [1.0-1.6, 0.4-0.5, 0.75-0.9]) p 0.6; shelf p 0.2; potted plant p 0.4. A small eating
  table elsewhere is [0.8-1.2, 0.7-0.85, 0.73-0.77] with one chair on each long side.
- living room: couch [1.8-2.4, 0.85-1.0, 0.75-0.9] p 0.95 on a wall; coffee table [0.9-1.3, 0.5-0.7,
  0.38-0.46] 0.4 m in front of it p 0.7; tv [0.9-1.45, 0.06-0.12, 0.55-0.85] p 0.85 standing on a
  tv cabinet [1.2-1.8, 0.4-0.5, 0.45-0.6], facing the couch from the opposite wall where it fits;
  armchair (category chair) [0.7-0.85, 0.7-0.85, 0.8-0.95] beside the coffee table facing it p 0.4;
  shelf [0.6-1.2, 0.3-0.4, 0.8-2.0] p 0.5; potted plants p 0.6 (a second p 0.25).
- office: desk [1.0-1.6, 0.55-0.75, 0.72-0.76] on a wall with a desk chair [0.5-0.62, 0.5-0.62,
  0.85-1.1] facing it (always); shelf p 0.7; cabinet [0.4-0.8, 0.4-0.5, 0.6-1.0] p 0.4; potted plant
  p 0.4.
- hallway: shoe cabinet or shelf [0.6-1.2, 0.3-0.4, 0.8-1.1] p 0.35 where the hallway is at least
  1.4 m wide; potted plant p 0.3.
- potted plants [0.3-0.6, same, 0.4-1.6] stand in a room corner.

Small objects stand on the top of a support (elevation = the support's height, inside its footprint,
not overlapping each other): book [0.15-0.25, 0.11-0.18, 0.03-0.06], clock [0.15-0.3, 0.06-0.12,
0.15-0.3], vase [0.1-0.2, same, 0.2-0.4], cup [0.07-0.09, same, 0.08-0.11], bottle [0.06-0.09, same,
0.2-0.32]. Supports: nightstands (clock 0.4, book 0.45, cup 0.15, bottle 0.15, vase 0.1; at most 2),
dressers and sideboards (vase, clock, book, bottle), shelves (books, vase, clock), desks (book,
cup, clock, bottle), coffee tables (book, vase, cup), dining tables (vase 0.5, bottle 0.25, cup 0.3,
book 0.1), kitchen counters (cup 0.5, bottle 0.5, vase 0.15), bathroom sinks and cabinets (bottle,
cup) and hallway cabinets (vase, clock).

So goals are frequent but not certain: toilets are in every house, beds in all but studios, chairs
wherever there is a table or desk, while couches, tvs and potted plants are absent from some houses.

Furniture keeps clear of the walls, of a ``door_clearance`` zone on both sides of every door (the
whole width of an open-plan connection, 0.1 m wider than a door) and of the strips in front of other
pieces; a wall piece that would leave a gap under 0.6 m to a corner or its neighbour slides flush
(such gaps are pockets the agent cannot reach). Each furnished room must pass a local grid check
(its navigable space one piece that reaches through all its doors) or is furnished again. Then the
house-wide navigable grid (``scene_grids``, agent radius ``agent_radius``) must be one 8-connected
component that reaches into every room; rooms with stray pieces of navigable space are refurnished
(seeded, so deterministic), with only the required pieces in the later rounds, then the plan is
redrawn.
"""

from __future__ import annotations

import dataclasses
import math
import operator
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy import ndimage
from shapely.geometry import box as shapely_box
from shapely.ops import unary_union

from dipp.config import GridConfig, ProcgenConfig, TaskConfig, to_dict
from dipp.sim.grid import GridSpec, rasterize_polygon, scene_grids
from dipp.sim.scene import Door, Room, Scene, SceneError, SceneObject, save_scene, validate_scene

GENERATOR_VERSION = 1
U = 0.05  # metres per layout unit: every wall coordinate is a whole number of units

PUBLIC = ("living_room", "kitchen", "dining_room")
PRIVATE = ("bedroom", "bathroom", "office")
LAYOUTS = ("end", "side", "split", "compact", "wings")
DEFAULT_CONFIG = ProcgenConfig()


@dataclass(frozen=True)
class RoomPrior:
    area: tuple[float, float]  # target area range, m²
    limits: tuple[float, float]  # accepted area after layout, m²
    min_side: float  # m


ROOM_PRIORS: dict[str, RoomPrior] = {
    "living_room": RoomPrior((14.0, 24.0), (12.0, 45.0), 3.2),
    "kitchen": RoomPrior((7.0, 12.0), (5.0, 24.0), 2.2),
    "dining_room": RoomPrior((9.0, 15.0), (7.0, 22.0), 2.7),
    "bedroom": RoomPrior((9.0, 14.0), (9.0, 20.0), 2.7),
    "bathroom": RoomPrior((3.5, 6.5), (2.8, 10.0), 1.6),
    "office": RoomPrior((7.0, 11.0), (5.5, 15.0), 2.2),
}
MASTER_AREA = (12.0, 18.0)
ENSUITE_AREA = (3.5, 5.0)
HALL_WIDTH = (1.1, 1.5)
WINGS_HALL_WIDTH = (1.45, 1.8)  # a wing's corridor end is its only way in: wide enough for a door

# Which neighbour a room opens onto, by preference (the first type with a wall long enough wins).
_OPENS_ONTO = {
    "bedroom": ("hallway", "living_room", "dining_room"),
    "bathroom": ("hallway", "living_room", "bedroom", "dining_room"),
    "office": ("hallway", "living_room", "dining_room", "bedroom", "kitchen"),
}
_HALL_TO = ("living_room", "dining_room", "kitchen")
_OPEN_PLAN_P = {
    frozenset(("living_room", "dining_room")): 0.6,
    frozenset(("kitchen", "dining_room")): 0.5,
    frozenset(("living_room", "kitchen")): 0.35,
}
_SMALL_SIZES = {  # width, depth, height ranges; None depth = square footprint
    "book": ((0.15, 0.25), (0.11, 0.18), (0.03, 0.06)),
    "clock": ((0.15, 0.3), (0.06, 0.12), (0.15, 0.3)),
    "vase": ((0.1, 0.2), None, (0.2, 0.4)),
    "cup": ((0.07, 0.09), None, (0.08, 0.11)),
    "bottle": ((0.06, 0.09), None, (0.2, 0.32)),
}
SMALL_CATEGORIES = tuple(_SMALL_SIZES)

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 in layout units
Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres


def recorded_config(cfg: ProcgenConfig) -> dict:
    """The config as a scene records it: the size-distribution fields (added after val-v1 was
    made) are left out where they hold the ``v1`` preset's values, so a val-v1 house reads as it
    did, byte for byte."""
    out = to_dict(cfg)
    v1 = to_dict(ProcgenConfig.v1())
    for name in _DISTRIBUTION_FIELDS:
        if out[name] == v1[name]:
            del out[name]
    return out


_DISTRIBUTION_FIELDS = ("size_scale", "scale_tail_p", "scale_tail", "bedroom_probs", "side_depth", "room_limit_scale",
                        "wings_p", "loop_door_p", "clutter", "chair_keeps_doors")


def scene_name(seed: int) -> str:
    """The name (and file stem) of the house of ``seed``: ``proc-`` and at least 6 digits."""
    return f"proc-{_check_seed(seed):06d}"


def house_seed(seed: int, index: int) -> int:
    """Seed of house ``index`` of the set made from ``seed``: a SeedSequence child, so it does not
    depend on how many houses the set has (a resumed or extended set keeps its houses)."""
    ss = np.random.SeedSequence(_check_seed(seed), spawn_key=(operator.index(index),))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def _check_seed(seed) -> int:
    if isinstance(seed, bool):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    try:
        seed = operator.index(seed)
    except TypeError:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}") from None
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    return seed


# ============================================================================================ public
def generate_house(seed: int, cfg: ProcgenConfig = DEFAULT_CONFIG) -> Scene:
    """A furnished house for ``seed`` (a non-negative integer), named ``scene_name(seed)``.

    The scene passes ``validate_scene``, stays within the config's limits (rooms, area, extent),
    and its navigable grid (``scene_grids`` for an agent of ``cfg.agent_radius``) is one
    8-connected component that reaches into every room. ``extras["generator"]`` records the seed,
    the layout kind and the config. Raises ValueError on a bad seed or config and RuntimeError
    when no plan meets the limits in ``cfg.max_layout_attempts`` tries (only with tight limits).
    """
    seed = _check_seed(seed)
    if not isinstance(cfg, ProcgenConfig):
        raise ValueError(f"cfg must be a ProcgenConfig, got {type(cfg).__name__}")
    rng = np.random.default_rng(seed)
    name = scene_name(seed)
    task = TaskConfig(agent_radius=cfg.agent_radius)
    for _ in range(cfg.max_layout_attempts):
        plan = _plan(rng, cfg)
        if plan is None:
            continue
        shell = _scene(name, plan, [], cfg, seed)
        try:  # the plan's borders are built to the format's rules; the check guards rare ties
            validate_scene(shell, name)
        except SceneError:
            continue
        spaces = [_room_free_space(plan, i, cfg) for i in range(len(plan.rooms))]
        if not all(_room_connected(sp, [], cfg.agent_radius) for sp in spaces):
            continue  # a door or a room the agent cannot pass even empty: draw another plan
        spec = GridSpec.covering(shell.bounds(), GridConfig().resolution)  # the grid scene_grids makes
        masks = [rasterize_polygon(spec, np.asarray(r.polygon)) for r in shell.rooms]
        scene = _furnish_house(rng, plan, name, seed, cfg, task, masks, spaces)
        if scene is None:
            continue
        validate_scene(scene, name)  # a failure here is a bug in the generator, not bad luck
        return scene
    raise RuntimeError(
        f"seed {seed}: no house met the limits in {cfg.max_layout_attempts} floor plans (rooms "
        f"{cfg.min_rooms}..{cfg.max_rooms}, area {cfg.min_area}..{cfg.max_area} m², extent <= {cfg.max_extent} m)")


def generate_scenes(out_dir: str | os.PathLike, count: int, seed: int = 0, cfg: ProcgenConfig = DEFAULT_CONFIG,
                    progress: bool = True) -> list[Path]:
    """Write ``count`` houses into ``out_dir`` as ``proc-s<seed>-<i>.json`` and return their paths in
    order. House i is ``generate_house(house_seed(seed, i))`` renamed for the set (its own seed stays in
    ``extras["generator"]``); existing files are kept, so a killed run resumes."""
    from tqdm import tqdm

    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    seed = _check_seed(seed)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: not a directory")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in tqdm(range(count), desc="houses", unit="house", disable=not progress):
        name = f"proc-s{seed}-{i:05d}"
        path = out / f"{name}.json"
        if not path.exists():
            save_scene(dataclasses.replace(generate_house(house_seed(seed, i), cfg), name=name), path)
        paths.append(path)
    return paths


# ============================================================================================ program
@dataclass
class _Spec:
    type: str
    area: float  # target, m²
    role: str = ""  # "master" or "ensuite"


@dataclass
class _Placed:
    spec: _Spec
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
class _Door:
    rooms: tuple[int, int]
    axis: str  # "v": the wall is x = coord; "h": y = coord
    coord: int  # units
    lo: float  # gap along the wall, metres
    hi: float
    open_plan: bool


@dataclass
class _Plan:
    rooms: list[_Placed]
    doors: list[_Door]
    layout: str
    wall_height: float
    extras: dict = field(default_factory=dict)


def _uni(rng: np.random.Generator, lo: float, hi: float) -> float:
    """Uniform in [lo, hi]; an interval that rounding left a hair inverted gives lo."""
    return lo + max(0.0, hi - lo) * float(rng.random())


def _sample_program(rng: np.random.Generator, cfg: ProcgenConfig) -> list[_Spec]:
    nbed = int(rng.choice(6, p=list(cfg.bedroom_probs)))
    if nbed <= 1:
        nbath = 1
    elif nbed == 2:
        nbath = 1 + int(rng.random() < 0.5)
    else:
        nbath = 2 + int(nbed >= 4 and rng.random() < 0.4)
    office = rng.random() < min(0.6, 0.15 + 0.1 * nbed)
    dining = rng.random() < min(0.75, 0.25 + 0.12 * nbed)

    scale = _uni(rng, *cfg.size_scale)  # roomy or cramped houses, not only roomy or cramped rooms
    if cfg.scale_tail_p > 0 and rng.random() < cfg.scale_tail_p:  # the long tail of large houses
        scale = _uni(rng, *cfg.scale_tail)

    def room(t: str, role: str = "") -> _Spec:
        lo, hi = ROOM_PRIORS[t].area
        if role == "master":
            lo, hi = MASTER_AREA
        elif role == "ensuite":
            lo, hi = ENSUITE_AREA
        return _Spec(t, min(_uni(rng, lo, hi) * scale, 0.95 * _limit_hi(t, cfg)), role)

    specs = [room("living_room"), room("kitchen")]
    specs[0].area += 2.0 * nbed  # bigger households, bigger living rooms
    if dining:
        specs.append(room("dining_room"))
    else:
        specs[1].area += 4.0  # an eat-in kitchen
    master = nbed >= 2 or (nbed == 1 and rng.random() < 0.5)
    specs += [room("bedroom", "master" if master and k == 0 else "") for k in range(nbed)]
    ensuite = master and nbath >= 2 and rng.random() < 0.6
    specs += [room("bathroom", "ensuite" if ensuite and k == 1 else "") for k in range(nbath)]
    if office:
        specs.append(room("office"))

    def n_private() -> int:
        return sum(s.type in PRIVATE for s in specs)

    def hallway() -> bool:
        return n_private() >= 3

    hall = hallway() or (n_private() == 2 and rng.random() < 0.6)
    # Honour the room-count limits: grow with offices / bedrooms, shrink optional rooms first.
    while len(specs) + hall < cfg.min_rooms:
        specs.append(room("bedroom") if sum(s.type == "bedroom" for s in specs) < 6 else room("office"))
        hall = hall or hallway()
    for drop in ("office", "dining_room", "bathroom", "bedroom"):
        while len(specs) + hall > cfg.max_rooms and _droppable(specs, drop):
            specs.remove(next(s for s in reversed(specs) if s.type == drop))
            hall = hall and n_private() >= 2
    if len(specs) + hall > cfg.max_rooms:  # e.g. max_rooms = 3 with a program that needs a hallway
        hall = False
    if hall:
        specs.append(_Spec("hallway", 0.0))
    return specs


def _limit_hi(t: str, cfg: ProcgenConfig) -> float:
    """The largest accepted area of a room type (m²): its prior's, scaled by the config."""
    return ROOM_PRIORS[t].limits[1] * cfg.room_limit_scale


def _droppable(specs: list[_Spec], t: str) -> bool:
    n = sum(s.type == t for s in specs)
    return n > (1 if t == "bathroom" else 0)


# ============================================================================================= layout
def _q(m: float) -> int:
    return int(round(m / U))


def _width_for(area_m2: float, depth_u: int, min_side: float) -> int:
    return max(_q(min_side), int(round(area_m2 / (depth_u * U * U))))


@dataclass
class _Wing:
    rooms: list[_Placed]
    hall: _Placed
    length: int
    depth: int
    corridor: tuple[int, int]  # y-range of the corridor (and foyer) at the open east end


def _wing(rng: np.random.Generator, specs: list[_Spec], double: bool, cfg: ProcgenConfig,
          hall_width: tuple[float, float] = HALL_WIDTH) -> _Wing | None:
    """Private rooms along a corridor that runs west to east in y in [dS, dS + wc]; the east end
    (x = length) stays open for the public zone."""
    wc = _q(_uni(rng, *hall_width))
    d_s = _q(_uni(rng, *cfg.side_depth))
    d_n = _q(_uni(rng, *cfg.side_depth)) if double else 0
    depth = d_s + wc + d_n
    specs = list(specs)
    placed: list[_Placed] = []
    master = next((s for s in specs if s.role == "master"), None)
    ensuite = next((s for s in specs if s.role == "ensuite"), None)
    end_w = 0
    beds = [s for s in specs if s.type == "bedroom"]
    if beds and len(specs) >= 2 and rng.random() < 0.35:  # a bedroom across the corridor's far end
        end = master or beds[0]
        w = _width_for(end.area, depth, ROOM_PRIORS["bedroom"].min_side)
        if w * depth * U * U <= _limit_hi("bedroom", cfg):
            end_w = w
            placed.append(_Placed(end, [(0, 0, w, depth)]))
            specs.remove(end)
    # Units keep the master and its ensuite side by side so that they share a wall.
    units: list[list[_Spec]] = []
    for s in specs:
        if s is ensuite and master in specs:
            continue
        units.append([s, ensuite] if (s is master and ensuite is not None) else [s])
    if not units:
        return None
    side_depth = {"S": d_s, "N": d_n}
    sides: dict[str, list[list[_Spec]]] = {"S": [], "N": []}
    lens = {"S": 0, "N": 0}
    widths: dict[int, int] = {}
    for unit in sorted(units, key=lambda u: -sum(s.area for s in u)):
        side = "S" if (not double or lens["S"] <= lens["N"]) else "N"
        sides[side].append(unit)
        for s in unit:
            widths[id(s)] = _width_for(s.area, side_depth[side], ROOM_PRIORS[s.type].min_side)
            lens[side] += widths[id(s)]
    rows: dict[str, list[_Spec]] = {}
    for side, us in sides.items():
        order = [us[k] for k in rng.permutation(len(us))]
        first = [u for u in order if u[0] is ensuite]  # next to the master across the end
        rest = [u for u in order if u[0] is not ensuite]
        flat: list[_Spec] = []
        for u in first + rest:
            flat += u if len(u) == 1 or rng.random() < 0.5 else u[::-1]
        rows[side] = flat
    length = max(lens["S"], lens["N"])
    foyer: Rect | None = None
    for side in ("S", "N") if double else ():
        diff = length - lens[side]
        if diff <= 0:
            continue
        y0, y1 = (0, d_s) if side == "S" else (d_s + wc, depth)
        if not (diff >= _q(1.2) and diff <= _q(4.0) and rng.random() < 0.5):
            # stretch the rooms up to their area limit, widest first
            for s in sorted(rows[side], key=lambda s: -widths[id(s)]):
                cap = int(_limit_hi(s.type, cfg) / ((y1 - y0) * U * U)) - widths[id(s)]
                grow = max(0, min(cap, diff))
                widths[id(s)] += grow
                diff -= grow
            if 0 < diff < _q(1.0) or diff > _q(4.0):
                widths[id(max(rows[side], key=lambda s: widths[id(s)]))] += diff
                diff = 0
        if diff > 0:  # the rest is an entrance foyer, part of the hallway, at the open end
            foyer = (end_w + length - diff, y0, end_w + length, y1)
    for side, row in rows.items():
        x = end_w
        y0, y1 = (0, d_s) if side == "S" else (d_s + wc, depth)
        for s in row:
            placed.append(_Placed(s, [(x, y0, x + widths[id(s)], y1)]))
            x += widths[id(s)]
    hall_rects = [(end_w, d_s, end_w + length, d_s + wc)]
    corridor = (d_s, d_s + wc)
    if foyer is not None:
        hall_rects.append(foyer)
        corridor = (min(corridor[0], foyer[1]), max(corridor[1], foyer[3]))
    hall = _Placed(_Spec("hallway", 0.0), hall_rects)
    return _Wing(placed, hall, end_w + length, depth, corridor)


def _cut(rect: Rect, frac: float, along_x: bool) -> tuple[Rect, Rect]:
    """Split a rectangle by a line across its x (along_x) or y extent; the first part is low."""
    x0, y0, x1, y1 = rect
    if along_x:
        c = x0 + int(round((x1 - x0) * frac))
        return (x0, y0, c, y1), (c, y0, x1, y1)
    c = y0 + int(round((y1 - y0) * frac))
    return (x0, y0, x1, c), (x0, c, x1, y1)


def _split_public(rng: np.random.Generator, rect: Rect, specs: list[_Spec], attach: str) -> list[_Placed]:
    """Treemap split of the public zone; ``attach`` ("W" or "S") is the side the hallway arrives at,
    where the living room goes with p 0.65 when the cut allows a choice."""
    if len(specs) == 1:
        return [_Placed(specs[0], [rect])]
    living = next((s for s in specs if s.type == "living_room"), specs[0])
    rest = [s for s in specs if s is not living]
    w, h = rect[2] - rect[0], rect[3] - rect[1]
    along_x = (w >= h) if rng.random() < 0.8 else (w < h)
    total = sum(s.area for s in specs)
    living_low = rng.random() < 0.65
    if (attach == "W") != along_x:  # the cut runs toward the hallway: both parts touch it
        living_low = rng.random() < 0.5
    frac = living.area / total if living_low else 1 - living.area / total
    low, high = _cut(rect, frac, along_x)
    lrect, rrect = (low, high) if living_low else (high, low)
    out = [_Placed(living, [lrect])]
    if len(rest) == 1:
        out.append(_Placed(rest[0], [rrect]))
        return out
    # kitchen + dining: the dining room goes next to the living room with p 0.7
    rw, rh = rrect[2] - rrect[0], rrect[3] - rrect[1]
    r_along_x = rw >= rh
    dining = next((s for s in rest if s.type == "dining_room"), rest[0])
    other = [s for s in rest if s is not dining]
    if len(other) != 1:  # more public rooms than the program makes: keep splitting in halves
        return out + _split_public(rng, rrect, rest, attach)
    near_living_low = (lrect[0] < rrect[0]) if r_along_x else (lrect[1] < rrect[1])
    dining_low = near_living_low if rng.random() < 0.7 else not near_living_low
    frac = dining.area / (dining.area + other[0].area)
    low, high = _cut(rrect, frac if dining_low else 1 - frac, r_along_x)
    out.append(_Placed(dining, [low if dining_low else high]))
    out.append(_Placed(other[0], [high if dining_low else low]))
    return out


def _layout(rng: np.random.Generator, program: list[_Spec], cfg: ProcgenConfig) -> tuple[list[_Placed] | None, str]:
    public = [s for s in program if s.type in PUBLIC]
    private = [s for s in program if s.type in PRIVATE]
    has_hall = any(s.type == "hallway" for s in program)
    a_pub = sum(s.area for s in public) / (U * U)  # units²
    if not has_hall:
        return _layout_compact(rng, public, private, a_pub), "compact"
    nbed = sum(s.type == "bedroom" for s in private)
    if cfg.wings_p > 0 and len(private) >= 4 and rng.random() < cfg.wings_p:
        return _layout_wings(rng, public, private, a_pub, cfg), "wings"
    r = rng.random()
    if nbed >= 3 and r < 0.2:
        kind = "split"
    elif len(private) <= 4 and r < 0.5:
        kind = "side"
    else:
        kind = "end"
    if kind == "side":
        return _layout_side(rng, public, private, a_pub, cfg), kind
    suite: list[_Spec] = []
    if kind == "split":
        master = next(s for s in private if s.type == "bedroom")
        suite = [master] + [s for s in private if s.role == "ensuite"]
        if rng.random() < 0.3:
            suite += [s for s in private if s.type == "office"]
        private = [s for s in private if s not in suite]
    double = len(private) >= 4 or (len(private) == 3 and rng.random() < 0.4)
    wing = _wing(rng, private, double, cfg)
    if wing is None:
        return None, kind
    depth, (c0, c1) = wing.depth, wing.corridor
    m = _q(0.3)
    dq, yq = depth, 0
    if rng.random() >= 0.45:  # a public zone deeper or shallower than the wing: an L-shaped house
        dq = int(round(depth * _uni(rng, 0.65, 1.45)))
        if dq < depth:
            opts = [y for y in (0, depth - dq) if y <= c0 - m and y + dq >= c1 + m]
            if opts:
                yq = opts[int(rng.integers(len(opts)))]
            else:
                dq = depth
        elif dq > depth:
            yq = 0 if rng.random() < 0.5 else depth - dq
    lq = int(round(a_pub / dq))
    x0 = wing.length
    rooms = wing.rooms + [wing.hall] + _split_public(rng, (x0, yq, x0 + lq, yq + dq), public, "W")
    if suite:  # master suite beyond the public zone, a strip of rooms stacked along y
        ds = _q(_uni(rng, 3.2, 4.2))
        hs = [_width_for(s.area, ds, ROOM_PRIORS[s.type].min_side) for s in suite]
        ys = yq if rng.random() < 0.5 else yq + dq - sum(hs)
        xe = x0 + lq
        for s, hgt in zip(suite, hs):
            rooms.append(_Placed(s, [(xe, ys, xe + ds, ys + hgt)]))
            ys += hgt
    return rooms, kind


def _layout_side(rng, public, private, a_pub, cfg: ProcgenConfig) -> list[_Placed] | None:
    wing = _wing(rng, private, False, cfg)
    if wing is None:
        return None
    dq = _q(_uni(rng, 3.6, 6.5))
    lq = int(round(a_pub / dq))
    x0 = 0 if rng.random() < 0.5 else wing.length - lq
    corridor_x0 = wing.hall.rects[0][0]
    if min(x0 + lq, wing.length) - max(x0, corridor_x0) < _q(1.6):
        return None
    y0 = wing.depth
    return wing.rooms + [wing.hall] + _split_public(rng, (x0, y0, x0 + lq, y0 + dq), public, "S")


def _layout_wings(rng, public, private, a_pub, cfg: ProcgenConfig) -> list[_Placed] | None:
    """Two private wings, each with its own corridor, on opposite sides of the public zone: the
    corridors open onto it. Public and wing depths differ and the wings are aligned to either side
    of the zone or to each other, which gives H, T and U footprints."""
    master = next((s for s in private if s.role == "master"), None)
    ensuite = next((s for s in private if s.role == "ensuite"), None)
    units = [[s] for s in private if s is not master and s is not ensuite]
    if master is not None:
        units.append([master] + ([ensuite] if ensuite is not None else []))
    elif ensuite is not None:
        units.append([ensuite])
    units = [units[k] for k in rng.permutation(len(units))]
    groups: list[list[_Spec]] = [[], []]
    for u in units:  # the lighter wing takes the next unit
        groups[int(sum(s.area for s in groups[1]) < sum(s.area for s in groups[0]))] += u
    if min(len(g) for g in groups) < 2:
        return None
    wings = []
    for g in groups:
        # the master bedroom and its ensuite are one unit
        n_units = len(g) - (any(x is master for x in g) and any(x is ensuite for x in g))
        double = n_units >= 4 or (n_units >= 3 and rng.random() < 0.5)  # two sides left after an end room
        w = _wing(rng, g, double, cfg, WINGS_HALL_WIDTH)
        if w is None:
            return None
        wings.append(w)
    a, b = wings
    m = _q(0.3)
    dq = int(round(max(a.depth, b.depth) * _uni(rng, 0.7, 1.2)))
    lo_q, hi_q = a.corridor[1] + m - dq, a.corridor[0] - m
    if hi_q < lo_q:
        return None
    yq = int(round(_uni(rng, lo_q, hi_q)))
    lo_b, hi_b = yq + m - b.corridor[0], yq + dq - m - b.corridor[1]
    if hi_b < lo_b:
        return None
    opts = [y for y in (yq, yq + dq - b.depth, 0, a.depth - b.depth) if lo_b <= y <= hi_b]
    yb = opts[int(rng.integers(len(opts)))] if opts and rng.random() < 0.7 else int(round(_uni(rng, lo_b, hi_b)))
    lq = int(round(a_pub / dq))
    x0 = a.length
    xe = x0 + lq + b.length  # wing b mirrored: its open end faces the public zone

    def mirrored(r: Rect) -> Rect:
        return (xe - r[2], r[1] + yb, xe - r[0], r[3] + yb)

    b_rooms = [_Placed(p.spec, [mirrored(q) for q in p.rects]) for p in b.rooms + [b.hall]]
    return a.rooms + [a.hall] + b_rooms + _split_public(rng, (x0, yq, x0 + lq, yq + dq), public, "W")


def _layout_compact(rng, public, private, a_pub) -> list[_Placed] | None:
    bed = any(s.type == "bedroom" for s in private)
    dp = _q(_uni(rng, 3.0, 4.0) if bed else _uni(rng, 2.4, 3.2))
    order = [private[k] for k in rng.permutation(len(private))]
    rooms, x = [], 0
    for s in order:
        w = _width_for(s.area, dp, ROOM_PRIORS[s.type].min_side)
        rooms.append(_Placed(s, [(x, 0, x + w, dp)]))
        x += w
    ls = x
    lq = ls
    dq = int(round(a_pub / lq)) if lq else 0
    x0 = 0
    if rng.random() >= 0.6 or not _q(3.2) <= dq <= _q(8.0):
        dq = _q(_uni(rng, 3.6, 7.0))
        lq = int(round(a_pub / dq))
        x0 = 0 if rng.random() < 0.5 else ls - lq
    return rooms + _split_public(rng, (x0, dp, x0 + lq, dp + dq), public, "S")


def _fits_limits(rooms: list[_Placed], cfg: ProcgenConfig) -> bool:
    for r in rooms:
        if r.spec.type == "hallway":
            continue
        prior = ROOM_PRIORS[r.spec.type]
        x0, y0, x1, y1 = r.bbox
        if min(x1 - x0, y1 - y0) < _q(prior.min_side):
            return False
        if not prior.limits[0] <= r.area_m2 <= _limit_hi(r.spec.type, cfg):
            return False
    if not cfg.min_rooms <= len(rooms) <= cfg.max_rooms:
        return False
    area = sum(r.area_m2 for r in rooms)
    if not cfg.min_area <= area <= cfg.max_area:
        return False
    x0 = min(r.bbox[0] for r in rooms)
    y0 = min(r.bbox[1] for r in rooms)
    x1 = max(r.bbox[2] for r in rooms)
    y1 = max(r.bbox[3] for r in rooms)
    return max(x1 - x0, y1 - y0) * U + cfg.wall_thickness <= cfg.max_extent + 1e-9


def _transform(rooms: list[_Placed], turns: int, mirror: bool) -> None:
    """Turn the plan by ``turns`` x 90 degrees (after an optional mirror) and move it to x, y >= 0."""
    def tf(r: Rect) -> Rect:
        x0, y0, x1, y1 = r
        if mirror:
            x0, x1 = -x1, -x0
        for _ in range(turns):
            x0, y0, x1, y1 = -y1, x0, -y0, x1
        return (x0, y0, x1, y1)

    for r in rooms:
        r.rects = [tf(q) for q in r.rects]
    dx = min(q[0] for r in rooms for q in r.rects)
    dy = min(q[1] for r in rooms for q in r.rects)
    for r in rooms:
        r.rects = [(q[0] - dx, q[1] - dy, q[2] - dx, q[3] - dy) for q in r.rects]


def _plan(rng: np.random.Generator, cfg: ProcgenConfig) -> _Plan | None:
    program = _sample_program(rng, cfg)
    rooms, kind = _layout(rng, program, cfg)
    if rooms is None or not _fits_limits(rooms, cfg):
        return None
    _transform(rooms, int(rng.integers(4)), bool(rng.random() < 0.5))
    order = {t: k for k, t in enumerate(PUBLIC + ("hallway",) + PRIVATE)}
    rooms.sort(key=lambda r: order[r.spec.type])  # stable: the living room is rooms[0]
    counts: dict[str, int] = {}
    for r in rooms:
        counts[r.spec.type] = counts.get(r.spec.type, 0) + 1
        r.id = f"{r.spec.type}_{counts[r.spec.type]}"
    doors = _connect(rng, rooms, cfg)
    if doors is None:
        return None
    return _Plan(rooms, doors, kind, cfg.wall_height)


# ============================================================================================== doors
Piece = tuple[str, int, int, int]  # axis, coord, lo, hi (units)


def _border_pieces(a: _Placed, b: _Placed) -> list[Piece]:
    """Straight pieces of the common border of two rooms, restricted to the connected stretch that
    ``dipp.sim.scene.common_border`` uses (the longest); [] if none or ambiguous."""
    segs: list[Piece] = []
    for ra in a.rects:
        for rb in b.rects:
            for xa, xb in ((ra[2], rb[0]), (ra[0], rb[2])):
                if xa == xb:
                    lo, hi = max(ra[1], rb[1]), min(ra[3], rb[3])
                    if hi > lo:
                        segs.append(("v", xa, lo, hi))
            for ya, yb in ((ra[3], rb[1]), (ra[1], rb[3])):
                if ya == yb:
                    lo, hi = max(ra[0], rb[0]), min(ra[2], rb[2])
                    if hi > lo:
                        segs.append(("h", ya, lo, hi))
    if not segs:
        return []
    segs.sort()
    merged: list[Piece] = [segs[0]]
    for s in segs[1:]:
        p = merged[-1]
        if s[0] == p[0] and s[1] == p[1] and s[2] <= p[3]:
            merged[-1] = (p[0], p[1], p[2], max(p[3], s[3]))
        else:
            merged.append(s)
    # chains of pieces that share an end point (an L-shaped border is one line for shapely)
    def ends(p: Piece) -> set[tuple[int, int]]:
        return {(p[1], p[2]), (p[1], p[3])} if p[0] == "v" else {(p[2], p[1]), (p[3], p[1])}

    chains: list[list[Piece]] = []
    for p in merged:
        touching = [c for c in chains if any(ends(p) & ends(q) for q in c)]
        for c in touching:
            chains.remove(c)
        chains.append(sum(touching, []) + [p])
    lengths = sorted((sum(p[3] - p[2] for p in c) for c in chains), reverse=True)
    if len(lengths) > 1 and lengths[0] == lengths[1]:
        return []
    return max(chains, key=lambda c: sum(p[3] - p[2] for p in c))


def _connect(rng: np.random.Generator, rooms: list[_Placed], cfg: ProcgenConfig) -> list[_Door] | None:
    n = len(rooms)
    pieces: dict[tuple[int, int], list[Piece]] = {}
    for i in range(n):
        for j in range(i + 1, n):
            p = _border_pieces(rooms[i], rooms[j])
            if p:
                pieces[(i, j)] = p
    types = [r.spec.type for r in rooms]
    margin = cfg.door_corner_margin
    doors: list[_Door] = []

    def key(i: int, j: int) -> tuple[int, int]:
        return (min(i, j), max(i, j))

    def longest(i: int, j: int) -> float:
        return max(p[3] - p[2] for p in pieces[key(i, j)]) * U if key(i, j) in pieces else 0.0

    def add(i: int, j: int, kind: str) -> bool:
        k = key(i, j)
        if k not in pieces or any(d.rooms == k for d in doors):
            return False
        ps = pieces[k]
        axis, coord, lo, hi = max(ps, key=lambda p: p[3] - p[2])
        length = (hi - lo) * U
        if kind == "open":
            if len(ps) != 1 or length < cfg.min_door_width + 2 * margin:
                return False
            doors.append(_Door(k, axis, coord, lo * U, hi * U, True))
            return True
        wr = {"private": (0.8, 0.95), "bath": (0.8, 0.9), "hall": (0.9, 1.3), "wide": (0.9, 1.6)}[kind]
        width = min(max(cfg.min_door_width, _uni(rng, *wr)), length - 2 * margin)
        width = math.floor(width * 100 + 1e-6) / 100  # whole cm, never wider than the wall allows
        if width < cfg.min_door_width:
            return False
        a, b = lo * U + margin + width / 2, hi * U - margin - width / 2
        b = max(a, b)
        r = rng.random()  # doors sit near one end of their wall more often than not
        c = a if r < 0.3 else b if r < 0.6 else _uni(rng, a, b)
        c = round(c, 2)
        doors.append(_Door(k, axis, coord, c - width / 2, c + width / 2, False))
        return True

    pub = [i for i in range(n) if types[i] in PUBLIC]
    halls = [i for i in range(n) if types[i] == "hallway"]
    priv = [i for i in range(n) if types[i] in PRIVATE]
    for a in pub:
        for b in pub:
            if a < b and key(a, b) in pieces:
                if rng.random() < _OPEN_PLAN_P.get(frozenset((types[a], types[b])), 0.3) and add(a, b, "open"):
                    continue
                if rng.random() < 0.5:
                    add(a, b, "wide")
    for h in halls:
        cands = sorted((p for p in pub if key(h, p) in pieces),
                       key=lambda p: (_HALL_TO.index(types[p]), -longest(h, p)))
        for p in cands:
            if longest(h, p) <= 2.0 and rng.random() < 0.4 and add(h, p, "open"):
                break
            if add(h, p, "hall"):
                break
        else:  # a hallway that does not open onto the public zone is no spine: redraw the plan
            return None
        for p in cands:
            if types[p] != "living_room" and rng.random() < 0.25:
                add(h, p, "hall")
    master = next((i for i in priv if rooms[i].spec.role == "master"), None)
    for i in priv:
        kind = "bath" if types[i] == "bathroom" else "private"
        if rooms[i].spec.role == "ensuite" and master is not None and add(i, master, kind):
            continue
        for t in _OPENS_ONTO[types[i]]:
            cands = sorted((j for j in range(n) if types[j] == t and j != i), key=lambda j: -longest(i, j))
            if any(add(i, j, kind) for j in cands):
                break
    # Join what is still apart: any pair the rules allow, starting from the living room's component.
    while True:
        comp = _components(n, [d.rooms for d in doors])
        if len(set(comp)) == 1:
            break

        added = False
        for (i, j) in pieces:
            if comp[i] != comp[j] and (comp[i] == comp[0] or comp[j] == comp[0]) and _may_join(types[i], types[j]):
                kind = "bath" if "bathroom" in (types[i], types[j]) else "private"
                if add(i, j, kind):
                    added = True
                    break
        if not added:
            return None
    if cfg.loop_door_p > 0:  # second ways between rooms: loops through the house
        for (i, j) in sorted(pieces):
            if (_may_join(types[i], types[j]) and "bathroom" not in (types[i], types[j])
                    and not any(d.rooms == (i, j) for d in doors) and rng.random() < cfg.loop_door_p):
                add(i, j, "private")
    return doors


def _may_join(a: str, b: str) -> bool:
    if a in PUBLIC and b in PUBLIC or "hallway" in (a, b):
        return True
    return b in _OPENS_ONTO.get(a, ()) or a in _OPENS_ONTO.get(b, ())


def _components(n: int, edges: list[tuple[int, int]]) -> list[int]:
    parent = list(range(n))

    def find(x: int) -> int:
        while parent[x] != x:
            parent[x] = parent[parent[x]]
            x = parent[x]
        return x

    for a, b in edges:
        parent[find(a)] = find(b)
    return [find(i) for i in range(n)]


# ============================================================================================== scene
def _m(v: int) -> float:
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
    return tuple((_m(x), _m(y)) for x, y in pts)


def _scene_door(plan: _Plan, d: _Door) -> Door:
    c = round((d.lo + d.hi) / 2, 3)
    center = (_m(d.coord), c) if d.axis == "v" else (c, _m(d.coord))
    return Door((plan.rooms[d.rooms[0]].id, plan.rooms[d.rooms[1]].id), center, round(d.hi - d.lo, 3))


def _scene(name: str, plan: _Plan, objects: list[SceneObject], cfg: ProcgenConfig, seed: int) -> Scene:
    rooms = tuple(Room(r.id, r.spec.type, _room_polygon(r.rects)) for r in plan.rooms)
    doors = tuple(_scene_door(plan, d) for d in plan.doors)
    extras = {"generator": {"name": "dipp.sim.procgen", "version": GENERATOR_VERSION, "seed": seed,
                            "layout": plan.layout, "config": recorded_config(cfg)}}
    return Scene(name, rooms, doors, tuple(objects), cfg.wall_height, cfg.wall_thickness, extras)


# ========================================================================================== furniture
def _overlap(a: Box, b: Box, gap: float = 0.0) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _yaw_facing(fx: float, fy: float) -> float:
    """Yaw in (-pi, pi] that turns an object's own +y (its front) to the direction (fx, fy)."""
    yaw = math.atan2(-fx, fy)
    return math.pi if yaw <= -math.pi + 1e-12 else yaw  # atan2(-0.0, -1) is -pi


_FRONT = {"S": (0.0, 1.0), "N": (0.0, -1.0), "W": (1.0, 0.0), "E": (-1.0, 0.0)}


def _extents(w: float, d: float, yaw: float) -> tuple[float, float]:
    """World x and y extents of an axis-aligned box of own width w and depth d."""
    return (d, w) if abs(math.sin(yaw)) > 0.5 else (w, d)


def _obj_box(o: SceneObject) -> Box:
    ex, ey = _extents(o.size[0], o.size[1], o.yaw)
    return (o.center[0] - ex / 2, o.center[1] - ey / 2, o.center[0] + ex / 2, o.center[1] + ey / 2)


def _wall_box(r: Box, side: str, c: float, w: float, d: float) -> Box:
    x0, y0, x1, y1 = r
    if side == "S":
        return (c - w / 2, y0, c + w / 2, y0 + d)
    if side == "N":
        return (c - w / 2, y1 - d, c + w / 2, y1)
    if side == "W":
        return (x0, c - w / 2, x0 + d, c + w / 2)
    return (x1 - d, c - w / 2, x1, c + w / 2)


def _front_box(b: Box, side: str, depth: float, offset: float = 0.0) -> Box:
    """The strip of ``depth`` in front of a box standing against ``side``, ``offset`` away from it."""
    if side == "S":
        return (b[0], b[3] + offset, b[2], b[3] + offset + depth)
    if side == "N":
        return (b[0], b[1] - offset - depth, b[2], b[1] - offset)
    if side == "W":
        return (b[2] + offset, b[1], b[2] + offset + depth, b[3])
    return (b[0] - offset - depth, b[1], b[0] - offset, b[3])


def _centred_across(strip: Box, side: str, w: float) -> Box:
    """A part of ``w`` of a front strip, centred along the wall direction."""
    if side in "SN":
        c = (strip[0] + strip[2]) / 2
        return (c - w / 2, strip[1], c + w / 2, strip[3])
    c = (strip[1] + strip[3]) / 2
    return (strip[0], c - w / 2, strip[2], c + w / 2)


def _yaw_of(side: str) -> float:
    return _yaw_facing(*_FRONT[side])


_OPPOSITE = {"S": "N", "N": "S", "W": "E", "E": "W"}


class _Furnisher:
    """Places one room's furniture: axis-aligned boxes inside the room's interior rectangles, clear
    of each other and of the keep-free zones (doors, fronts of other pieces)."""

    def __init__(self, interiors: list[Box], keep: list[Box], rng: np.random.Generator, density: float,
                 minimal: bool, ceiling: float):
        self.interiors, self.keep, self.rng = interiors, list(keep), rng
        self.density, self.minimal = density, minimal
        self.max_top = ceiling - 0.05  # nothing touches the ceiling
        self.objects: list[SceneObject] = []
        self.boxes: list[Box] = []
        self.on_top: dict[int, list[Box]] = {}

    def chance(self, p: float) -> bool:
        return not self.minimal and self.rng.random() < min(1.0, p * self.density)

    def u(self, lo: float, hi: float) -> float:
        return round(_uni(self.rng, lo, hi), 2)

    def inside(self, b: Box) -> bool:
        e = 1e-9
        return any(r[0] - e <= b[0] and r[1] - e <= b[1] and b[2] <= r[2] + e and b[3] <= r[3] + e
                   for r in self.interiors)

    def free(self, b: Box, gap: float = 0.05) -> bool:
        return (self.inside(b) and not any(_overlap(b, o, gap) for o in self.boxes)
                and not any(_overlap(b, k) for k in self.keep))

    def clear_of_objects(self, b: Box) -> bool:
        return self.inside(b) and not any(_overlap(b, o) for o in self.boxes)

    def add(self, category: str, b: Box, yaw: float, w: float, d: float, h: float,
            elevation: float = 0.0) -> SceneObject:
        cx, cy = round((b[0] + b[2]) / 2, 3), round((b[1] + b[3]) / 2, 3)
        h = max(0.01, min(h, self.max_top - elevation))
        obj = SceneObject(category, (cx, cy), (round(w, 3), round(d, 3), round(h, 3)), round(yaw, 6),
                          round(elevation, 3))
        self.objects.append(obj)
        if elevation == 0.0:
            self.boxes.append(_obj_box(obj))
        return obj

    # ------------------------------------------------------------------------------- placements
    def against_wall(self, category: str, w: float, d: float, h: float, *, sides: str = "SNWE",
                     at: float | None = None, rect: int | None = None, front: float = 0.0,
                     corner_p: float = 0.3, tries: int = 16, gap: float = 0.05):
        """Back to a wall, facing the room; returns (object, side, rect index) or None."""
        rng = self.rng
        for _ in range(tries if at is None else 1):
            ri = int(rng.integers(len(self.interiors))) if rect is None else rect
            r = self.interiors[ri]
            side = sides[int(rng.integers(len(sides)))]
            lo, hi = (r[0], r[2]) if side in "SN" else (r[1], r[3])
            if hi - lo < w or (r[3] - r[1] if side in "SN" else r[2] - r[0]) < d:
                continue
            if at is not None:
                c = at
            elif rng.random() < corner_p:
                c = lo + w / 2 if rng.random() < 0.5 else hi - w / 2
            else:
                c = self._snap(r, side, _uni(rng, lo + w / 2, hi - w / 2), w, d)
            b = _wall_box(r, side, round(c, 3), w, d)
            fz = _front_box(b, side, front) if front > 0 else None
            if self.free(b, gap) and (fz is None or self.clear_of_objects(fz)):
                obj = self.add(category, b, _yaw_of(side), w, d, h)
                if fz is not None:
                    self.keep.append(fz)
                return obj, side, ri
        return None

    def _snap(self, r: Box, side: str, c: float, w: float, d: float, snap: float = 0.6) -> float:
        """Slide a wall piece along its wall to close a gap narrower than ``snap`` to the wall's end
        or to its neighbour: such gaps are pockets of navigable space the agent cannot reach."""
        lo, hi = (r[0], r[2]) if side in "SN" else (r[1], r[3])
        band = _wall_box(r, side, (lo + hi) / 2, hi - lo, d)
        a0, a1 = c - w / 2, c + w / 2
        left, right = [(lo, 0.0)], [(hi, 0.0)]
        for boxes, g in ((self.boxes, 0.06), (self.keep, 0.0)):
            for b in boxes:
                if _overlap(b, band):
                    s0, s1 = (b[0], b[2]) if side in "SN" else (b[1], b[3])
                    if s1 <= a0 + 1e-9:
                        left.append((s1 + g, 0.0))
                    elif s0 >= a1 - 1e-9:
                        right.append((s0 - g, 0.0))
        gl = a0 - max(e for e, _ in left)
        gr = min(e for e, _ in right) - a1
        if 0 < gl < snap and (gl <= gr or gr >= snap):
            return c - gl
        if 0 < gr < snap:
            return c + gr
        return c

    def corner(self, category: str, w: float, d: float, h: float, tries: int = 8) -> SceneObject | None:
        for _ in range(tries):
            r = self.interiors[int(self.rng.integers(len(self.interiors)))]
            k = int(self.rng.integers(4))
            x = r[0] if k in (0, 3) else r[2] - w
            y = r[1] if k in (0, 1) else r[3] - d
            b = (x, y, x + w, y + d)
            if self.free(b):
                return self.add(category, b, 0.0, w, d, h)
        return None

    def plant(self, max_height: float = 1.6) -> SceneObject | None:
        s = self.u(0.3, 0.6)
        return self.corner("potted_plant", s, s, self.u(0.4, max_height))

    def put_on(self, support: SceneObject, kinds: list[str], tries: int = 8) -> None:
        """Small objects on the support's top, inside its footprint with a 3 cm margin."""
        sb = _obj_box(support)
        taken = self.on_top.setdefault(id(support), [])
        m = 0.03
        for k in kinds:
            wr, dr, hr = _SMALL_SIZES[k]
            w = self.u(*wr)
            d = self.u(*dr) if dr else w
            h = self.u(*hr)
            ex, ey = _extents(w, d, support.yaw)
            if sb[2] - sb[0] < ex + 2 * m or sb[3] - sb[1] < ey + 2 * m:
                continue
            for _ in range(tries):
                cx = round(_uni(self.rng, sb[0] + m + ex / 2, sb[2] - m - ex / 2), 3)
                cy = round(_uni(self.rng, sb[1] + m + ey / 2, sb[3] - m - ey / 2), 3)
                b = (cx - ex / 2, cy - ey / 2, cx + ex / 2, cy + ey / 2)
                if not any(_overlap(b, o, 0.02) for o in taken):
                    self.add(k, b, support.yaw, w, d, h, elevation=support.top)
                    taken.append(b)
                    break

    def pick(self, probs: dict[str, float], max_n: int) -> list[str]:
        chosen = [k for k, p in probs.items() if self.chance(p)]
        return [chosen[i] for i in self.rng.permutation(len(chosen))][:max_n]


# ------------------------------------------------------------------------------------ room types
def _desk_with_chair(f: _Furnisher) -> bool:
    dw, dd, dh = f.u(1.0, 1.6), f.u(0.55, 0.75), f.u(0.72, 0.76)
    cw, cd, ch = f.u(0.5, 0.62), f.u(0.5, 0.62), f.u(0.85, 1.1)
    placed = f.against_wall("desk", dw, dd, dh, front=cd + 0.5, corner_p=0.4)
    if placed is None:
        return False
    desk, side, _ = placed
    b = _centred_across(_front_box(_obj_box(desk), side, cd, offset=0.03), side, cw)
    if f.chair_keeps_doors and any(_overlap(b, k) for k in f.keep[:f.n_door_zones]):
        f.objects.pop()  # no desk without its chair
        f.boxes.pop()
        f.keep.pop()
        return False
    fx, fy = _FRONT[side]
    f.add("chair", b, _yaw_facing(-fx, -fy), cw, cd, ch)  # inside the desk's kept strip, facing it
    f.put_on(desk, f.pick({"book": 0.6, "cup": 0.35, "clock": 0.15, "bottle": 0.2, "vase": 0.1}, 3))
    return True


def _dining_set(f: _Furnisher, small: bool) -> bool:
    if small:
        tw, td = f.u(0.8, 1.2), f.u(0.7, 0.85)
    else:
        tw, td = f.u(1.2, 2.0), f.u(0.8, 1.0)
    th = f.u(0.73, 0.77)
    cw, cd, ch = f.u(0.42, 0.5), f.u(0.42, 0.52), f.u(0.85, 1.0)
    per_side = max(1, min(3, int((tw + 0.1) / 0.6)))
    for _ in range(12):
        r = f.interiors[int(f.rng.integers(len(f.interiors)))]
        rw, rh = r[2] - r[0], r[3] - r[1]
        along_x = (rw >= rh) if f.rng.random() < 0.8 else (rw < rh)
        ex, ey = (tw, td) if along_x else (td, tw)
        reach = cd + 0.12 + 0.15  # chairs plus a little way round them (the grid check has the last word)
        sx, sy = rw - ex - 2 * reach, rh - ey - 2 * reach
        if sx < 0 or sy < 0:
            continue
        cx = (r[0] + r[2]) / 2 + _uni(f.rng, -sx / 2, sx / 2) * 0.6
        cy = (r[1] + r[3]) / 2 + _uni(f.rng, -sy / 2, sy / 2) * 0.6
        tb = (round(cx - ex / 2, 3), round(cy - ey / 2, 3), round(cx + ex / 2, 3), round(cy + ey / 2, 3))
        if not f.free(tb, gap=cd + 0.15):
            continue
        chairs = []
        off = round(_uni(f.rng, 0.05, 0.12), 3)
        # chairs on the two long sides a hand apart (gaps of agent width would be unreachable
        # pockets), centred on the table, then at the ends of a long table
        pitch = cw + round(_uni(f.rng, 0.1, 0.2), 3)
        for sgn in (-1, 1):
            for k in range(per_side):
                t = (k - (per_side - 1) / 2) * pitch
                if along_x:
                    x, y = cx + t, (tb[1] - off - cd / 2) if sgn < 0 else (tb[3] + off + cd / 2)
                    chairs.append(((x - cw / 2, y - cd / 2, x + cw / 2, y + cd / 2), (0.0, -sgn)))
                else:
                    x, y = (tb[0] - off - cd / 2) if sgn < 0 else (tb[2] + off + cd / 2), cy + t
                    chairs.append(((x - cd / 2, y - cw / 2, x + cd / 2, y + cw / 2), (-sgn, 0.0)))
        if not small and tw >= 1.5:
            for sgn in (-1, 1):
                if f.rng.random() < 0.5:
                    if along_x:
                        x, y = (tb[0] - off - cd / 2) if sgn < 0 else (tb[2] + off + cd / 2), cy
                        chairs.append(((x - cd / 2, y - cw / 2, x + cd / 2, y + cw / 2), (-sgn, 0.0)))
                    else:
                        x, y = cx, (tb[1] - off - cd / 2) if sgn < 0 else (tb[3] + off + cd / 2)
                        chairs.append(((x - cw / 2, y - cd / 2, x + cw / 2, y + cd / 2), (0.0, -sgn)))
        ok = [(b, fdir) for b, fdir in chairs if f.free(b, gap=0.05)]
        if len(ok) < (1 if small else 2):
            continue
        table = f.add("dining_table", tb, 0.0 if along_x else math.pi / 2, tw, td, th)
        for b, (fx, fy) in ok:
            f.add("chair", b, _yaw_facing(fx, fy), cw, cd, ch)
        bb = (min(b[0] for b, _ in ok + [(tb, None)]), min(b[1] for b, _ in ok + [(tb, None)]),
              max(b[2] for b, _ in ok + [(tb, None)]), max(b[3] for b, _ in ok + [(tb, None)]))
        f.keep.append((bb[0] - 0.4, bb[1] - 0.4, bb[2] + 0.4, bb[3] + 0.4))  # room to pull the chairs out
        f.put_on(table, f.pick({"vase": 0.5, "bottle": 0.25, "cup": 0.3, "book": 0.1}, 3))
        return True
    return False


def _bedroom(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    master = room.spec.role == "master"
    double = master or f.rng.random() < 0.55
    bw = f.u(1.4, 1.8) if double else f.u(0.9, 1.0)
    bl, bh = f.u(1.95, 2.1), f.u(0.45, 0.65)
    placed = f.against_wall("bed", bw, bl, bh, front=0.55, corner_p=0.0 if double else 0.5)
    if placed is None:
        return False
    bed, side, ri = placed
    along = bed.center[0] if side in "SN" else bed.center[1]
    for sgn in (-1, 1):
        if f.chance(0.85 if double else 0.6):
            nw, nd, nh = f.u(0.4, 0.5), f.u(0.35, 0.45), f.u(0.45, 0.6)
            at = along + sgn * (bw / 2 + 0.04 + nw / 2)
            ns = f.against_wall("nightstand", nw, nd, nh, sides=side, rect=ri, at=at, gap=0.02)
            if ns is not None:
                f.put_on(ns[0], f.pick({"clock": 0.4, "book": 0.45, "cup": 0.15, "bottle": 0.15, "vase": 0.1}, 2))
    if f.chance(0.7):
        f.against_wall("wardrobe", f.u(1.0, 2.0), f.u(0.55, 0.65), f.u(1.9, 2.2), front=0.6)
    if f.chance(0.35):
        dr = f.against_wall("dresser", f.u(0.8, 1.4), f.u(0.42, 0.5), f.u(0.75, 1.0), front=0.5)
        if dr is not None:
            f.put_on(dr[0], f.pick({"vase": 0.4, "clock": 0.3, "book": 0.3, "bottle": 0.2}, 3))
    if f.chance(0.15 if master else 0.3):
        _desk_with_chair(f)
    if f.chance(0.25):
        f.plant()
    return True


def _bathroom(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    x0, y0, x1, y1 = room.bbox
    if max(x1 - x0, y1 - y0) * U >= 2.3 and f.chance(0.6):  # along the long wall, toilet and sink beside it
        f.against_wall("bathtub", f.u(1.5, 1.75), f.u(0.7, 0.8), f.u(0.5, 0.6), corner_p=0.9)
    toilet = f.against_wall("toilet", f.u(0.36, 0.42), f.u(0.62, 0.72), f.u(0.72, 0.8), front=0.45, corner_p=0.2)
    sink = f.against_wall("sink", f.u(0.5, 0.8), f.u(0.42, 0.52), f.u(0.82, 0.9), front=0.45, corner_p=0.2)
    if toilet is None or sink is None:
        return False
    f.put_on(sink[0], f.pick({"bottle": 0.4, "cup": 0.2}, 2))
    if f.chance(0.2):
        f.against_wall("washing_machine", 0.6, 0.6, 0.85, front=0.5)
    if f.chance(0.3):
        cab = f.against_wall("cabinet", f.u(0.4, 0.6), f.u(0.3, 0.4), f.u(0.6, 0.9), front=0.4)
        if cab is not None:
            f.put_on(cab[0], f.pick({"bottle": 0.6, "cup": 0.2, "vase": 0.1}, 2))
    if f.chance(0.1):
        f.plant(max_height=1.0)
    return True


def _kitchen_run(f: _Furnisher, modules: list[tuple[str, float, float, float]], front: float = 0.9) -> list | None:
    """Modules side by side along one wall (1 cm apart), with a working aisle kept in front."""
    span = sum(m[1] for m in modules) + 0.01 * (len(modules) - 1)
    rng = f.rng
    for _ in range(16):
        ri = int(rng.integers(len(f.interiors)))
        r = f.interiors[ri]
        side = "SNWE"[int(rng.integers(4))]
        lo, hi = (r[0], r[2]) if side in "SN" else (r[1], r[3])
        depth_room = r[3] - r[1] if side in "SN" else r[2] - r[0]
        dmax = max(m[2] for m in modules)
        if hi - lo < span or depth_room < dmax + front:
            continue
        start = lo if rng.random() < 0.35 else hi - span if rng.random() < 0.5 else _uni(rng, lo, hi - span)
        boxes, s = [], start
        for _, w, d, _h in modules:
            boxes.append(_wall_box(r, side, round(s + w / 2, 3), w, d))
            s += w + 0.01
        bb = (min(b[0] for b in boxes), min(b[1] for b in boxes), max(b[2] for b in boxes), max(b[3] for b in boxes))
        aisle = _front_box(bb, side, front)
        if all(f.free(b) for b in boxes) and f.clear_of_objects(aisle):
            out = [f.add(cat, b, _yaw_of(side), w, d, h) for (cat, w, d, h), b in zip(modules, boxes)]
            f.keep.append(aisle)
            return out
    return None


def _kitchen(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    h = f.u(0.86, 0.92)
    fridge = ("refrigerator", f.u(0.6, 0.8), f.u(0.65, 0.75), f.u(1.7, 2.0))
    sink = ("sink", f.u(0.6, 0.9), 0.6, h)
    oven = ("oven", 0.6, 0.6, h)
    counters = [("counter", f.u(0.4, 1.2), 0.6, h) for _ in range(1 if f.minimal else int(f.rng.integers(1, 4)))]
    core = [sink, counters[0], oven] + counters[1:]
    if f.rng.random() < 0.5:
        core = core[::-1]
    run = [fridge] + core if f.rng.random() < 0.5 else core + [fridge]
    placed = _kitchen_run(f, run)
    if placed is None:  # a short kitchen: the refrigerator on another wall
        placed = _kitchen_run(f, core)
        if placed is None:
            placed = _kitchen_run(f, [sink, oven])
            if placed is None:
                return False
        fr = f.against_wall(*fridge, front=0.8, corner_p=0.6)
        if fr is None:
            return False
    for module in placed:
        if module.category == "counter":
            f.put_on(module, f.pick({"cup": 0.5, "bottle": 0.5, "vase": 0.15}, 2))
    if ctx.get("table_room") == room.id and not f.minimal:
        _dining_set(f, small=True)
    if f.chance(0.2):
        f.plant()
    return True


def _living(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    couch = None
    if f.chance(0.95):
        couch = f.against_wall("couch", f.u(1.8, 2.4), f.u(0.85, 1.0), f.u(0.75, 0.9), front=0.4, corner_p=0.2)
    cab_side = None
    if couch is not None:
        cobj, side, ri = couch
        cb = _obj_box(cobj)
        if f.chance(0.7):
            ctw, ctd = min(f.u(0.9, 1.3), cobj.size[0]), f.u(0.5, 0.7)
            tb = _centred_across(_front_box(cb, side, ctd, offset=0.4), side, ctw)
            if f.free(tb, gap=0.0):
                ct = f.add("coffee_table", tb, _yaw_of(side), ctw, ctd, f.u(0.38, 0.46))
                f.keep.append(_front_box(tb, side, 0.4))
                f.put_on(ct, f.pick({"book": 0.4, "vase": 0.3, "cup": 0.3, "bottle": 0.1}, 2))
                if f.chance(0.4):  # armchair beside the coffee table, facing it
                    aw = f.u(0.7, 0.85)
                    sgn = 1 if f.rng.random() < 0.5 else -1
                    tcx, tcy = (tb[0] + tb[2]) / 2, (tb[1] + tb[3]) / 2
                    if side in "SN":
                        x = tcx + sgn * ((tb[2] - tb[0]) / 2 + 0.35 + aw / 2)
                        ab, fdir = (x - aw / 2, tcy - aw / 2, x + aw / 2, tcy + aw / 2), (-sgn, 0.0)
                    else:
                        y = tcy + sgn * ((tb[3] - tb[1]) / 2 + 0.35 + aw / 2)
                        ab, fdir = (tcx - aw / 2, y - aw / 2, tcx + aw / 2, y + aw / 2), (0.0, -sgn)
                    if f.free(ab):
                        f.add("chair", ab, _yaw_facing(*fdir), aw, aw, f.u(0.8, 0.95))
        cab_side = (_OPPOSITE[side], ri, (cobj.center[0] if side in "SN" else cobj.center[1]))
    if f.chance(0.85):
        cw, cd, chh = f.u(1.2, 1.8), f.u(0.4, 0.5), f.u(0.45, 0.6)
        cab = None
        if cab_side is not None:  # facing the couch across the room
            s, ri, along = cab_side
            for jitter in (0.0, 0.3, -0.3):
                cab = f.against_wall("cabinet", cw, cd, chh, sides=s, rect=ri, at=along + jitter, front=0.5)
                if cab is not None:
                    break
        if cab is None:
            cab = f.against_wall("cabinet", cw, cd, chh, front=0.5)
        if cab is not None:
            cobj, s, _ = cab
            tw, td, th = min(f.u(0.9, 1.45), cw), f.u(0.06, 0.12), f.u(0.55, 0.85)
            tvb = _wall_box(_obj_box(cobj), s, cobj.center[0] if s in "SN" else cobj.center[1], tw, td)
            f.add("tv", tvb, cobj.yaw, tw, td, th, elevation=cobj.top)
            f.on_top[id(cobj)] = [tvb]
            f.put_on(cobj, f.pick({"vase": 0.2, "clock": 0.2, "book": 0.2}, 1))
    if f.chance(0.5):
        sh = f.against_wall("shelf", f.u(0.6, 1.2), f.u(0.3, 0.4), f.u(0.8, 2.0), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.7, "vase": 0.3, "clock": 0.2}, 3))
    if ctx.get("table_room") == room.id and not f.minimal:
        _dining_set(f, small=f.rng.random() < 0.5)
    if f.chance(0.6):
        f.plant()
        if f.chance(0.25):
            f.plant()
    return True


def _dining(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    if not _dining_set(f, small=False) and not _dining_set(f, small=True):
        return False
    if f.chance(0.6):
        sb = f.against_wall("cabinet", f.u(1.0, 1.6), f.u(0.4, 0.5), f.u(0.75, 0.9), front=0.4)
        if sb is not None:
            f.put_on(sb[0], f.pick({"vase": 0.5, "clock": 0.3, "bottle": 0.3, "book": 0.1}, 2))
    if f.chance(0.2):
        sh = f.against_wall("shelf", f.u(0.6, 1.2), f.u(0.3, 0.4), f.u(0.8, 2.0), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.6, "vase": 0.3}, 2))
    if f.chance(0.4):
        f.plant()
    return True


def _office(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    if not _desk_with_chair(f):
        return False
    if f.chance(0.7):
        sh = f.against_wall("shelf", f.u(0.6, 1.2), f.u(0.3, 0.4), f.u(0.8, 2.0), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.8, "vase": 0.2, "clock": 0.2}, 3))
    if f.chance(0.4):
        f.against_wall("cabinet", f.u(0.4, 0.8), f.u(0.4, 0.5), f.u(0.6, 1.0), front=0.4)
    if f.chance(0.4):
        f.plant()
    return True


def _hallway(f: _Furnisher, room: _Placed, ctx: dict) -> bool:
    wide = [i for i, r in enumerate(f.interiors) if min(r[2] - r[0], r[3] - r[1]) >= 1.4 - 0.16]
    if wide and f.chance(0.35):
        kind = "cabinet" if f.rng.random() < 0.6 else "shelf"
        cab = f.against_wall(kind, f.u(0.6, 1.2), f.u(0.3, 0.4), f.u(0.8, 1.1), front=0.8,
                             rect=wide[int(f.rng.integers(len(wide)))])
        if cab is not None:
            f.put_on(cab[0], f.pick({"vase": 0.4, "clock": 0.3}, 2))
    if f.chance(0.3):
        s = f.u(0.3, 0.4)
        f.corner("potted_plant", s, s, f.u(0.4, 1.2))
    return True


def _clutter(f: _Furnisher, n: int) -> None:
    """``n`` extra pieces that narrow a room's free space, with only a narrow strip kept in front:
    low cabinets and shelves along the walls, and boxes (a storage chest, a laundry basket, a side
    table) standing free in the room, 0.5-0.9 m from a wall."""
    for _ in range(n):
        r = f.rng.random()
        if r < 0.6:
            kind = "cabinet" if f.rng.random() < 0.6 else "shelf"
            f.against_wall(kind, f.u(0.4, 1.2), f.u(0.3, 0.55), f.u(0.5, 1.4), front=0.3, corner_p=0.2)
            continue
        w, d = f.u(0.35, 0.7), f.u(0.35, 0.6)
        for _try in range(8):
            ri = int(f.rng.integers(len(f.interiors)))
            x0, y0, x1, y1 = f.interiors[ri]
            if x1 - x0 < w + 1.0 or y1 - y0 < d + 1.0:
                continue
            cx = _uni(f.rng, x0 + 0.5 + w / 2, x1 - 0.5 - w / 2)
            cy = _uni(f.rng, y0 + 0.5 + d / 2, y1 - 0.5 - d / 2)
            b = (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
            if f.free(b, gap=0.1):
                f.add("cabinet", b, 0.0, w, d, f.u(0.4, 0.8))
                break


_FURNISH = {"bedroom": _bedroom, "bathroom": _bathroom, "kitchen": _kitchen, "living_room": _living,
            "dining_room": _dining, "office": _office, "hallway": _hallway}


def _keep_zones(plan: _Plan, cfg: ProcgenConfig) -> list[Box]:
    """Strips on both sides of every door gap (and of the seams inside an L-shaped room)."""
    depth = cfg.wall_thickness / 2 + cfg.door_clearance
    zones = []
    for d in plan.doors:
        c = d.coord * U
        lo, hi = d.lo - 0.1, d.hi + 0.1
        zones.append((c - depth, lo, c + depth, hi) if d.axis == "v" else (lo, c - depth, hi, c + depth))
    for r in plan.rooms:
        for k, a in enumerate(r.rects):
            for b in r.rects[k + 1:]:
                for axis, coord, lo, hi in _border_pieces(_Placed(r.spec, [a]), _Placed(r.spec, [b])):
                    c = coord * U
                    zones.append((c - depth, lo * U, c + depth, hi * U) if axis == "v"
                                 else (lo * U, c - depth, hi * U, c + depth))
    return zones


def _room_free_space(plan: _Plan, index: int, cfg: ProcgenConfig) -> list[Box]:
    """Boxes whose union is the room's floor less its walls, plus a band through each door gap that
    reaches 0.5 m into the next room: the space the room's furniture must leave connected."""
    t2 = cfg.wall_thickness / 2
    room = plan.rooms[index]
    space = [(_m(r[0]) + t2, _m(r[1]) + t2, _m(r[2]) - t2, _m(r[3]) - t2) for r in room.rects]
    for k, a in enumerate(room.rects):  # no wall on the seams inside an L-shaped room
        for b in room.rects[k + 1:]:
            for axis, coord, lo, hi in _border_pieces(_Placed(room.spec, [a]), _Placed(room.spec, [b])):
                c = coord * U
                space.append((c - t2, lo * U + t2, c + t2, hi * U - t2) if axis == "v"
                             else (lo * U + t2, c - t2, hi * U - t2, c + t2))
    for d in plan.doors:
        if index in d.rooms:
            c, reach = d.coord * U, t2 + 0.5
            # the walls beside a gap are drawn half a wall into it (grid.wall_rectangles)
            space.append((c - reach, d.lo + t2, c + reach, d.hi - t2) if d.axis == "v"
                         else (d.lo + t2, c - reach, d.hi - t2, c + reach))
    return space


def _cells(box: Box, origin: tuple[float, float], res: float) -> tuple[slice, slice]:
    """Rows and columns of the cells whose centres lie in a box (the grid module's convention)."""
    c0 = math.ceil((box[0] - origin[0]) / res - 0.5 - 1e-9)
    c1 = math.floor((box[2] - origin[0]) / res - 0.5 + 1e-9)
    r0 = math.ceil((box[1] - origin[1]) / res - 0.5 - 1e-9)
    r1 = math.floor((box[3] - origin[1]) / res - 0.5 + 1e-9)
    return slice(max(r0, 0), max(r1 + 1, 0)), slice(max(c0, 0), max(c1 + 1, 0))


def _room_connected(space: list[Box], objects: list[SceneObject], radius: float, res: float = 0.05) -> bool:
    """Whether a room's navigable space (for an agent of ``radius``) is one 8-connected piece that
    reaches through every door: a cheap local version of the house-wide grid check."""
    x0 = math.floor((min(b[0] for b in space) - res) / res) * res
    y0 = math.floor((min(b[1] for b in space) - res) / res) * res
    x1 = max(b[2] for b in space) + res
    y1 = max(b[3] for b in space) + res
    shape = (int(math.ceil((y1 - y0) / res)) + 1, int(math.ceil((x1 - x0) / res)) + 1)
    free = np.zeros(shape, dtype=bool)
    for b in space:
        free[_cells(b, (x0, y0), res)] = True
    for o in objects:
        if o.elevation < 1.5:  # grid.blocks_agent
            free[_cells(_obj_box(o), (x0, y0), res)] = False
    clearance = ndimage.distance_transform_edt(free) * res - res / 2
    nav = free & (clearance >= radius)
    labels, n = ndimage.label(nav, structure=np.ones((3, 3)))
    return n == 1


def _furnish_room(rng: np.random.Generator, plan: _Plan, index: int, keep: list[Box], cfg: ProcgenConfig,
                  ctx: dict, minimal: bool, space: list[Box]) -> list[SceneObject] | None:
    room = plan.rooms[index]
    inset = cfg.wall_thickness / 2 + cfg.wall_gap
    interiors = [(_m(r[0]) + inset, _m(r[1]) + inset, _m(r[2]) - inset, _m(r[3]) - inset) for r in room.rects]
    bb = room.bbox
    region = (_m(bb[0]), _m(bb[1]), _m(bb[2]), _m(bb[3]))
    keep = [z for z in keep if _overlap(z, region)]
    for _ in range(8):
        f = _Furnisher(interiors, keep, rng, cfg.furniture_density, minimal, cfg.wall_height)
        f.chair_keeps_doors, f.n_door_zones = cfg.chair_keeps_doors, len(keep)
        if not _FURNISH[room.spec.type](f, room, ctx):
            continue
        if cfg.clutter > 0 and not minimal:
            _clutter(f, int(rng.poisson(cfg.clutter)))
        if _room_connected(space, f.objects, cfg.agent_radius):
            return f.objects
    return None


def _bad_rooms(navigable: np.ndarray, masks: list[np.ndarray]) -> list[int]:
    """Rooms with no navigable cell in the house's main component, or with cells outside it."""
    labels, n = ndimage.label(navigable, structure=np.ones((3, 3)))
    if n == 0:
        return list(range(len(masks)))
    main = int(np.argmax(np.bincount(labels.ravel())[1:])) + 1
    bad = []
    for i, m in enumerate(masks):
        lab = labels[m]
        if not (lab == main).any() or ((lab != 0) & (lab != main)).any():
            bad.append(i)
    if n > 1 and not bad:  # a stray piece in no room's mask (e.g. inside a door gap)
        bad = list(range(len(masks)))
    return bad


def _furnish_house(rng: np.random.Generator, plan: _Plan, name: str, seed: int, cfg: ProcgenConfig,
                   task: TaskConfig, masks: list[np.ndarray], spaces: list[list[Box]]) -> Scene | None:
    keep = _keep_zones(plan, cfg)
    ctx: dict = {}
    types = [r.spec.type for r in plan.rooms]
    if "dining_room" not in types:  # the eating table goes to the kitchen or the living room
        kitchen = next((r for r in plan.rooms if r.spec.type == "kitchen"), None)
        living = next((r for r in plan.rooms if r.spec.type == "living_room"), None)
        if kitchen is not None and kitchen.area_m2 >= 9.0 and rng.random() < 0.6:
            ctx["table_room"] = kitchen.id
        elif living is not None and rng.random() < 0.85:
            ctx["table_room"] = living.id
    door_nbrs: dict[int, set[int]] = {i: set() for i in range(len(plan.rooms))}
    for d in plan.doors:
        door_nbrs[d.rooms[0]].add(d.rooms[1])
        door_nbrs[d.rooms[1]].add(d.rooms[0])
    per_room: list[list[SceneObject]] = [[] for _ in plan.rooms]
    todo = list(range(len(plan.rooms)))
    for attempt in range(cfg.max_furnish_attempts):
        minimal = attempt >= cfg.max_furnish_attempts // 2
        failed = []  # rooms whose required pieces did not fit this round
        for i in todo:
            objs = _furnish_room(rng, plan, i, keep, cfg, ctx, minimal, spaces[i])
            if objs is None:
                if minimal:  # not even the required pieces fit: the plan is at fault
                    return None
                failed.append(i)
            per_room[i] = objs or []
        scene = _scene(name, plan, [o for objs in per_room for o in objs], cfg, seed)
        bad = sorted(set(_bad_rooms(scene_grids(scene, task=task).navigable, masks)) | set(failed))
        if not bad:
            return scene
        todo = sorted(set(bad) | ({j for i in bad for j in door_nbrs[i]} if attempt >= 2 else set()))
    return None
