"""The program (which rooms a house needs) and the five layouts that place them as rectangles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dipp.config import ProcgenConfig
from dipp.sim.procgen.floorplan import PlacedRoom, RoomSpec, uniform
from dipp.sim.procgen.priors import (
    ENSUITE_AREA,
    HALL_WIDTH,
    MASTER_AREA,
    PRIVATE,
    PUBLIC,
    ROOM_PRIORS,
    WINGS_HALL_WIDTH,
    Rect,
    U,
)


def sample_program(rng: np.random.Generator, cfg: ProcgenConfig) -> list[RoomSpec]:
    nbed = int(rng.choice(6, p=list(cfg.bedroom_probs)))
    if nbed <= 1:
        nbath = 1
    elif nbed == 2:
        nbath = 1 + int(rng.random() < 0.5)
    else:
        nbath = 2 + int(nbed >= 4 and rng.random() < 0.4)
    office = rng.random() < min(0.6, 0.15 + 0.1 * nbed)
    dining = rng.random() < min(0.75, 0.25 + 0.12 * nbed)

    scale = uniform(rng, *cfg.size_scale)  # roomy or cramped houses, not only roomy or cramped rooms
    if cfg.scale_tail_p > 0 and rng.random() < cfg.scale_tail_p:  # the long tail of large houses
        scale = uniform(rng, *cfg.scale_tail)

    def room(t: str, role: str = "") -> RoomSpec:
        lo, hi = ROOM_PRIORS[t].area
        if role == "master":
            lo, hi = MASTER_AREA
        elif role == "ensuite":
            lo, hi = ENSUITE_AREA
        return RoomSpec(t, min(uniform(rng, lo, hi) * scale, 0.95 * _limit_hi(t, cfg)), role)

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
        specs.append(RoomSpec("hallway", 0.0))
    return specs


def _limit_hi(t: str, cfg: ProcgenConfig) -> float:
    """The largest accepted area of a room type (m²): its prior's, scaled by the config."""
    return ROOM_PRIORS[t].limits[1] * cfg.room_limit_scale


def _droppable(specs: list[RoomSpec], t: str) -> bool:
    n = sum(s.type == t for s in specs)
    return n > (1 if t == "bathroom" else 0)


def _q(m: float) -> int:
    return int(round(m / U))


def _width_for(area_m2: float, depth_u: int, min_side: float) -> int:
    return max(_q(min_side), int(round(area_m2 / (depth_u * U * U))))


@dataclass
class _Wing:
    rooms: list[PlacedRoom]
    hall: PlacedRoom
    length: int
    depth: int
    corridor: tuple[int, int]  # y-range of the corridor (and foyer) at the open east end


def _wing(rng: np.random.Generator, specs: list[RoomSpec], double: bool, cfg: ProcgenConfig,
          hall_width: tuple[float, float] = HALL_WIDTH) -> _Wing | None:
    """Private rooms along a corridor that runs west to east in y in [dS, dS + wc]; the east end
    (x = length) stays open for the public zone."""
    wc = _q(uniform(rng, *hall_width))
    d_s = _q(uniform(rng, *cfg.side_depth))
    d_n = _q(uniform(rng, *cfg.side_depth)) if double else 0
    depth = d_s + wc + d_n
    specs = list(specs)
    placed: list[PlacedRoom] = []
    master = next((s for s in specs if s.role == "master"), None)
    ensuite = next((s for s in specs if s.role == "ensuite"), None)
    end_w = 0
    beds = [s for s in specs if s.type == "bedroom"]
    if beds and len(specs) >= 2 and rng.random() < 0.35:  # a bedroom across the corridor's far end
        end = master or beds[0]
        w = _width_for(end.area, depth, ROOM_PRIORS["bedroom"].min_side)
        if w * depth * U * U <= _limit_hi("bedroom", cfg):
            end_w = w
            placed.append(PlacedRoom(end, [(0, 0, w, depth)]))
            specs.remove(end)
    # Units keep the master and its ensuite side by side so that they share a wall.
    units: list[list[RoomSpec]] = []
    for s in specs:
        if s is ensuite and master in specs:
            continue
        units.append([s, ensuite] if (s is master and ensuite is not None) else [s])
    if not units:
        return None
    side_depth = {"S": d_s, "N": d_n}
    sides: dict[str, list[list[RoomSpec]]] = {"S": [], "N": []}
    lens = {"S": 0, "N": 0}
    widths: dict[int, int] = {}
    for unit in sorted(units, key=lambda u: -sum(s.area for s in u)):
        side = "S" if (not double or lens["S"] <= lens["N"]) else "N"
        sides[side].append(unit)
        for s in unit:
            widths[id(s)] = _width_for(s.area, side_depth[side], ROOM_PRIORS[s.type].min_side)
            lens[side] += widths[id(s)]
    rows: dict[str, list[RoomSpec]] = {}
    for side, us in sides.items():
        order = [us[k] for k in rng.permutation(len(us))]
        first = [u for u in order if u[0] is ensuite]  # next to the master across the end
        rest = [u for u in order if u[0] is not ensuite]
        flat: list[RoomSpec] = []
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
            placed.append(PlacedRoom(s, [(x, y0, x + widths[id(s)], y1)]))
            x += widths[id(s)]
    hall_rects = [(end_w, d_s, end_w + length, d_s + wc)]
    corridor = (d_s, d_s + wc)
    if foyer is not None:
        hall_rects.append(foyer)
        corridor = (min(corridor[0], foyer[1]), max(corridor[1], foyer[3]))
    hall = PlacedRoom(RoomSpec("hallway", 0.0), hall_rects)
    return _Wing(placed, hall, end_w + length, depth, corridor)


def _cut(rect: Rect, frac: float, along_x: bool) -> tuple[Rect, Rect]:
    """Split a rectangle by a line across its x (along_x) or y extent; the first part is low."""
    x0, y0, x1, y1 = rect
    if along_x:
        c = x0 + int(round((x1 - x0) * frac))
        return (x0, y0, c, y1), (c, y0, x1, y1)
    c = y0 + int(round((y1 - y0) * frac))
    return (x0, y0, x1, c), (x0, c, x1, y1)


def _split_public(rng: np.random.Generator, rect: Rect, specs: list[RoomSpec], attach: str) -> list[PlacedRoom]:
    """Treemap split of the public zone; ``attach`` ("W" or "S") is the side the hallway arrives at,
    where the living room goes with p 0.65 when the cut allows a choice."""
    if len(specs) == 1:
        return [PlacedRoom(specs[0], [rect])]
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
    out = [PlacedRoom(living, [lrect])]
    if len(rest) == 1:
        out.append(PlacedRoom(rest[0], [rrect]))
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
    out.append(PlacedRoom(dining, [low if dining_low else high]))
    out.append(PlacedRoom(other[0], [high if dining_low else low]))
    return out


def draw_layout(rng: np.random.Generator, program: list[RoomSpec],
                cfg: ProcgenConfig) -> tuple[list[PlacedRoom] | None, str]:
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
    suite: list[RoomSpec] = []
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
        dq = int(round(depth * uniform(rng, 0.65, 1.45)))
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
        ds = _q(uniform(rng, 3.2, 4.2))
        hs = [_width_for(s.area, ds, ROOM_PRIORS[s.type].min_side) for s in suite]
        ys = yq if rng.random() < 0.5 else yq + dq - sum(hs)
        xe = x0 + lq
        for s, hgt in zip(suite, hs):
            rooms.append(PlacedRoom(s, [(xe, ys, xe + ds, ys + hgt)]))
            ys += hgt
    return rooms, kind


def _layout_side(rng, public, private, a_pub, cfg: ProcgenConfig) -> list[PlacedRoom] | None:
    wing = _wing(rng, private, False, cfg)
    if wing is None:
        return None
    dq = _q(uniform(rng, 3.6, 6.5))
    lq = int(round(a_pub / dq))
    x0 = 0 if rng.random() < 0.5 else wing.length - lq
    corridor_x0 = wing.hall.rects[0][0]
    if min(x0 + lq, wing.length) - max(x0, corridor_x0) < _q(1.6):
        return None
    y0 = wing.depth
    return wing.rooms + [wing.hall] + _split_public(rng, (x0, y0, x0 + lq, y0 + dq), public, "S")


def _layout_wings(rng, public, private, a_pub, cfg: ProcgenConfig) -> list[PlacedRoom] | None:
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
    groups: list[list[RoomSpec]] = [[], []]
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
    dq = int(round(max(a.depth, b.depth) * uniform(rng, 0.7, 1.2)))
    lo_q, hi_q = a.corridor[1] + m - dq, a.corridor[0] - m
    if hi_q < lo_q:
        return None
    yq = int(round(uniform(rng, lo_q, hi_q)))
    lo_b, hi_b = yq + m - b.corridor[0], yq + dq - m - b.corridor[1]
    if hi_b < lo_b:
        return None
    opts = [y for y in (yq, yq + dq - b.depth, 0, a.depth - b.depth) if lo_b <= y <= hi_b]
    yb = opts[int(rng.integers(len(opts)))] if opts and rng.random() < 0.7 else int(round(uniform(rng, lo_b, hi_b)))
    lq = int(round(a_pub / dq))
    x0 = a.length
    xe = x0 + lq + b.length  # wing b mirrored: its open end faces the public zone

    def mirrored(r: Rect) -> Rect:
        return (xe - r[2], r[1] + yb, xe - r[0], r[3] + yb)

    b_rooms = [PlacedRoom(p.spec, [mirrored(q) for q in p.rects]) for p in b.rooms + [b.hall]]
    return a.rooms + [a.hall] + b_rooms + _split_public(rng, (x0, yq, x0 + lq, yq + dq), public, "W")


def _layout_compact(rng, public, private, a_pub) -> list[PlacedRoom] | None:
    bed = any(s.type == "bedroom" for s in private)
    dp = _q(uniform(rng, 3.0, 4.0) if bed else uniform(rng, 2.4, 3.2))
    order = [private[k] for k in rng.permutation(len(private))]
    rooms, x = [], 0
    for s in order:
        w = _width_for(s.area, dp, ROOM_PRIORS[s.type].min_side)
        rooms.append(PlacedRoom(s, [(x, 0, x + w, dp)]))
        x += w
    ls = x
    lq = ls
    dq = int(round(a_pub / lq)) if lq else 0
    x0 = 0
    if rng.random() >= 0.6 or not _q(3.2) <= dq <= _q(8.0):
        dq = _q(uniform(rng, 3.6, 7.0))
        lq = int(round(a_pub / dq))
        x0 = 0 if rng.random() < 0.5 else ls - lq
    return rooms + _split_public(rng, (x0, dp, x0 + lq, dp + dq), public, "S")


def fits_limits(rooms: list[PlacedRoom], cfg: ProcgenConfig) -> bool:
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


def transform(rooms: list[PlacedRoom], turns: int, mirror: bool) -> None:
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
