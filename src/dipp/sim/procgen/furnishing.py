"""Furniture by room type, kept clear of doors and of each other, checked room by room and
house-wide so the navigable space stays one piece that reaches every room."""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from dipp.config import ProcgenConfig, TaskConfig
from dipp.sim.grid import scene_grids
from dipp.sim.procgen.doors import border_pieces
from dipp.sim.procgen.floorplan import FloorPlan, PlacedRoom, metres, plan_scene, uniform
from dipp.sim.procgen.priors import COUNTER_HEIGHT, FURNITURE, SMALL_SIZES, Box, U
from dipp.sim.scene import Scene, SceneObject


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
        return round(uniform(self.rng, lo, hi), 2)

    def dim(self, v: float | tuple[float, float]) -> float:
        """A size of FURNITURE: a range is drawn (rounded to the centimetre), a number is kept."""
        return self.u(*v) if isinstance(v, tuple) else v

    def size(self, piece: str) -> tuple[float, float, float]:
        """Width, depth and height of ``piece`` (drawn in that order; no depth: a square footprint)."""
        s = FURNITURE[piece]
        w = self.dim(s.width)
        return w, (w if s.depth is None else self.dim(s.depth)), self.dim(s.height)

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
                c = self._snap(r, side, uniform(rng, lo + w / 2, hi - w / 2), w, d)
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

    def plant(self, piece: str = "potted_plant") -> SceneObject | None:
        return self.corner("potted_plant", *self.size(piece))

    def put_on(self, support: SceneObject, kinds: list[str], tries: int = 8) -> None:
        """Small objects on the support's top, inside its footprint with a 3 cm margin."""
        sb = _obj_box(support)
        taken = self.on_top.setdefault(id(support), [])
        m = 0.03
        for k in kinds:
            wr, dr, hr = SMALL_SIZES[k]
            w = self.u(*wr)
            d = self.u(*dr) if dr else w
            h = self.u(*hr)
            ex, ey = _extents(w, d, support.yaw)
            if sb[2] - sb[0] < ex + 2 * m or sb[3] - sb[1] < ey + 2 * m:
                continue
            for _ in range(tries):
                cx = round(uniform(self.rng, sb[0] + m + ex / 2, sb[2] - m - ex / 2), 3)
                cy = round(uniform(self.rng, sb[1] + m + ey / 2, sb[3] - m - ey / 2), 3)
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
    dw, dd, dh = f.size("desk")
    cw, cd, ch = f.size("desk_chair")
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
    tw, td, th = f.size("eating_table" if small else "dining_table")
    cw, cd, ch = f.size("dining_chair")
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
        cx = (r[0] + r[2]) / 2 + uniform(f.rng, -sx / 2, sx / 2) * 0.6
        cy = (r[1] + r[3]) / 2 + uniform(f.rng, -sy / 2, sy / 2) * 0.6
        tb = (round(cx - ex / 2, 3), round(cy - ey / 2, 3), round(cx + ex / 2, 3), round(cy + ey / 2, 3))
        if not f.free(tb, gap=cd + 0.15):
            continue
        chairs = []
        off = round(uniform(f.rng, 0.05, 0.12), 3)
        # chairs on the two long sides a hand apart (gaps of agent width would be unreachable
        # pockets), centred on the table, then at the ends of a long table
        pitch = cw + round(uniform(f.rng, 0.1, 0.2), 3)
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


def _bedroom(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    master = room.spec.role == "master"
    double = master or f.rng.random() < 0.55
    bw, bl, bh = f.size("double_bed" if double else "single_bed")
    placed = f.against_wall("bed", bw, bl, bh, front=0.55, corner_p=0.0 if double else 0.5)
    if placed is None:
        return False
    bed, side, ri = placed
    along = bed.center[0] if side in "SN" else bed.center[1]
    for sgn in (-1, 1):
        if f.chance(0.85 if double else 0.6):
            nw, nd, nh = f.size("nightstand")
            at = along + sgn * (bw / 2 + 0.04 + nw / 2)
            ns = f.against_wall("nightstand", nw, nd, nh, sides=side, rect=ri, at=at, gap=0.02)
            if ns is not None:
                f.put_on(ns[0], f.pick({"clock": 0.4, "book": 0.45, "cup": 0.15, "bottle": 0.15, "vase": 0.1}, 2))
    if f.chance(0.7):
        f.against_wall("wardrobe", *f.size("wardrobe"), front=0.6)
    if f.chance(0.35):
        dr = f.against_wall("dresser", *f.size("dresser"), front=0.5)
        if dr is not None:
            f.put_on(dr[0], f.pick({"vase": 0.4, "clock": 0.3, "book": 0.3, "bottle": 0.2}, 3))
    if f.chance(0.15 if master else 0.3):
        _desk_with_chair(f)
    if f.chance(0.25):
        f.plant()
    return True


def _bathroom(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    x0, y0, x1, y1 = room.bbox
    if max(x1 - x0, y1 - y0) * U >= 2.3 and f.chance(0.6):  # along the long wall, toilet and sink beside it
        f.against_wall("bathtub", *f.size("bathtub"), corner_p=0.9)
    toilet = f.against_wall("toilet", *f.size("toilet"), front=0.45, corner_p=0.2)
    sink = f.against_wall("sink", *f.size("vanity"), front=0.45, corner_p=0.2)
    if toilet is None or sink is None:
        return False
    f.put_on(sink[0], f.pick({"bottle": 0.4, "cup": 0.2}, 2))
    if f.chance(0.2):
        f.against_wall("washing_machine", *f.size("washing_machine"), front=0.5)
    if f.chance(0.3):
        cab = f.against_wall("cabinet", *f.size("bathroom_cabinet"), front=0.4)
        if cab is not None:
            f.put_on(cab[0], f.pick({"bottle": 0.6, "cup": 0.2, "vase": 0.1}, 2))
    if f.chance(0.1):
        f.plant("bathroom_plant")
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
        start = lo if rng.random() < 0.35 else hi - span if rng.random() < 0.5 else uniform(rng, lo, hi - span)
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


def _kitchen(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    h = f.dim(COUNTER_HEIGHT)  # one worktop height for the run

    def module(category: str, piece: str) -> tuple[str, float, float, float]:
        size = FURNITURE[piece]
        return category, f.dim(size.width), f.dim(size.depth), h

    fridge = ("refrigerator", *f.size("refrigerator"))
    sink = module("sink", "kitchen_sink")
    oven = module("oven", "oven")
    counters = [module("counter", "counter") for _ in range(1 if f.minimal else int(f.rng.integers(1, 4)))]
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


def _living(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    couch = None
    if f.chance(0.95):
        couch = f.against_wall("couch", *f.size("couch"), front=0.4, corner_p=0.2)
    cab_side = None
    if couch is not None:
        cobj, side, ri = couch
        cb = _obj_box(cobj)
        if f.chance(0.7):
            table = FURNITURE["coffee_table"]
            ctw, ctd = min(f.dim(table.width), cobj.size[0]), f.dim(table.depth)
            tb = _centred_across(_front_box(cb, side, ctd, offset=0.4), side, ctw)
            if f.free(tb, gap=0.0):
                ct = f.add("coffee_table", tb, _yaw_of(side), ctw, ctd, f.dim(table.height))
                f.keep.append(_front_box(tb, side, 0.4))
                f.put_on(ct, f.pick({"book": 0.4, "vase": 0.3, "cup": 0.3, "bottle": 0.1}, 2))
                if f.chance(0.4):  # armchair beside the coffee table, facing it
                    aw = f.dim(FURNITURE["armchair"].width)  # square
                    sgn = 1 if f.rng.random() < 0.5 else -1
                    tcx, tcy = (tb[0] + tb[2]) / 2, (tb[1] + tb[3]) / 2
                    if side in "SN":
                        x = tcx + sgn * ((tb[2] - tb[0]) / 2 + 0.35 + aw / 2)
                        ab, fdir = (x - aw / 2, tcy - aw / 2, x + aw / 2, tcy + aw / 2), (-sgn, 0.0)
                    else:
                        y = tcy + sgn * ((tb[3] - tb[1]) / 2 + 0.35 + aw / 2)
                        ab, fdir = (tcx - aw / 2, y - aw / 2, tcx + aw / 2, y + aw / 2), (0.0, -sgn)
                    if f.free(ab):
                        f.add("chair", ab, _yaw_facing(*fdir), aw, aw, f.dim(FURNITURE["armchair"].height))
        cab_side = (_OPPOSITE[side], ri, (cobj.center[0] if side in "SN" else cobj.center[1]))
    if f.chance(0.85):
        cw, cd, chh = f.size("tv_cabinet")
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
            tw, td, th = f.size("tv")
            tw = min(tw, cw)
            tvb = _wall_box(_obj_box(cobj), s, cobj.center[0] if s in "SN" else cobj.center[1], tw, td)
            f.add("tv", tvb, cobj.yaw, tw, td, th, elevation=cobj.top)
            f.on_top[id(cobj)] = [tvb]
            f.put_on(cobj, f.pick({"vase": 0.2, "clock": 0.2, "book": 0.2}, 1))
    if f.chance(0.5):
        sh = f.against_wall("shelf", *f.size("shelf"), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.7, "vase": 0.3, "clock": 0.2}, 3))
    if ctx.get("table_room") == room.id and not f.minimal:
        _dining_set(f, small=f.rng.random() < 0.5)
    if f.chance(0.6):
        f.plant()
        if f.chance(0.25):
            f.plant()
    return True


def _dining(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    if not _dining_set(f, small=False) and not _dining_set(f, small=True):
        return False
    if f.chance(0.6):
        sb = f.against_wall("cabinet", *f.size("sideboard"), front=0.4)
        if sb is not None:
            f.put_on(sb[0], f.pick({"vase": 0.5, "clock": 0.3, "bottle": 0.3, "book": 0.1}, 2))
    if f.chance(0.2):
        sh = f.against_wall("shelf", *f.size("shelf"), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.6, "vase": 0.3}, 2))
    if f.chance(0.4):
        f.plant()
    return True


def _office(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    if not _desk_with_chair(f):
        return False
    if f.chance(0.7):
        sh = f.against_wall("shelf", *f.size("shelf"), front=0.4)
        if sh is not None:
            f.put_on(sh[0], f.pick({"book": 0.8, "vase": 0.2, "clock": 0.2}, 3))
    if f.chance(0.4):
        f.against_wall("cabinet", *f.size("office_cabinet"), front=0.4)
    if f.chance(0.4):
        f.plant()
    return True


def _hallway(f: _Furnisher, room: PlacedRoom, ctx: dict) -> bool:
    wide = [i for i, r in enumerate(f.interiors) if min(r[2] - r[0], r[3] - r[1]) >= 1.4 - 0.16]
    if wide and f.chance(0.35):
        kind = "cabinet" if f.rng.random() < 0.6 else "shelf"
        cab = f.against_wall(kind, *f.size("hall_cabinet"), front=0.8,
                             rect=wide[int(f.rng.integers(len(wide)))])
        if cab is not None:
            f.put_on(cab[0], f.pick({"vase": 0.4, "clock": 0.3}, 2))
    if f.chance(0.3):
        f.plant("hall_plant")
    return True


def _clutter(f: _Furnisher, n: int) -> None:
    """``n`` extra pieces that narrow a room's free space, with only a narrow strip kept in front:
    low cabinets and shelves along the walls, and boxes (a storage chest, a laundry basket, a side
    table) standing free in the room, 0.5-0.9 m from a wall."""
    for _ in range(n):
        r = f.rng.random()
        if r < 0.6:
            kind = "cabinet" if f.rng.random() < 0.6 else "shelf"
            f.against_wall(kind, *f.size("wall_clutter"), front=0.3, corner_p=0.2)
            continue
        _stand_free(f, FURNITURE["standing_clutter"])


def _low_clutter(f: _Furnisher, n: int) -> None:
    """``n`` low pieces (footstools, floor cushions) standing free in the room, lower than the
    mapper's obstacle band: the agent bumps into what its map does not show."""
    for _ in range(n):
        _stand_free(f, FURNITURE["low_clutter"])


def _stand_free(f: _Furnisher, box) -> None:
    """One piece of ``box``'s size standing free in the room, 0.5 m or more from a wall (8 tries)."""
    w, d = f.dim(box.width), f.dim(box.depth)
    for _try in range(8):
        ri = int(f.rng.integers(len(f.interiors)))
        x0, y0, x1, y1 = f.interiors[ri]
        if x1 - x0 < w + 1.0 or y1 - y0 < d + 1.0:
            continue
        cx = uniform(f.rng, x0 + 0.5 + w / 2, x1 - 0.5 - w / 2)
        cy = uniform(f.rng, y0 + 0.5 + d / 2, y1 - 0.5 - d / 2)
        b = (cx - w / 2, cy - d / 2, cx + w / 2, cy + d / 2)
        if f.free(b, gap=0.1):
            f.add("cabinet", b, 0.0, w, d, f.dim(box.height))
            return


_FURNISH = {"bedroom": _bedroom, "bathroom": _bathroom, "kitchen": _kitchen, "living_room": _living,
            "dining_room": _dining, "office": _office, "hallway": _hallway}


def _keep_zones(plan: FloorPlan, cfg: ProcgenConfig) -> list[Box]:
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
                for axis, coord, lo, hi in border_pieces(PlacedRoom(r.spec, [a]), PlacedRoom(r.spec, [b])):
                    c = coord * U
                    zones.append((c - depth, lo * U, c + depth, hi * U) if axis == "v"
                                 else (lo * U, c - depth, hi * U, c + depth))
    return zones


def room_free_space(plan: FloorPlan, index: int, cfg: ProcgenConfig) -> list[Box]:
    """Boxes whose union is the room's floor less its walls, plus a band through each door gap that
    reaches 0.5 m into the next room: the space the room's furniture must leave connected."""
    t2 = cfg.wall_thickness / 2
    room = plan.rooms[index]
    space = [(metres(r[0]) + t2, metres(r[1]) + t2, metres(r[2]) - t2, metres(r[3]) - t2) for r in room.rects]
    for k, a in enumerate(room.rects):  # no wall on the seams inside an L-shaped room
        for b in room.rects[k + 1:]:
            for axis, coord, lo, hi in border_pieces(PlacedRoom(room.spec, [a]), PlacedRoom(room.spec, [b])):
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


def room_connected(space: list[Box], objects: list[SceneObject], radius: float, res: float = 0.05) -> bool:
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


def _furnish_room(rng: np.random.Generator, plan: FloorPlan, index: int, keep: list[Box], cfg: ProcgenConfig,
                  ctx: dict, minimal: bool, space: list[Box]) -> list[SceneObject] | None:
    room = plan.rooms[index]
    inset = cfg.wall_thickness / 2 + cfg.wall_gap
    interiors = [(metres(r[0]) + inset, metres(r[1]) + inset, metres(r[2]) - inset, metres(r[3]) - inset)
                 for r in room.rects]
    bb = room.bbox
    region = (metres(bb[0]), metres(bb[1]), metres(bb[2]), metres(bb[3]))
    keep = [z for z in keep if _overlap(z, region)]
    for _ in range(8):
        f = _Furnisher(interiors, keep, rng, cfg.furniture_density, minimal, cfg.wall_height)
        f.chair_keeps_doors, f.n_door_zones = cfg.chair_keeps_doors, len(keep)
        if not _FURNISH[room.spec.type](f, room, ctx):
            continue
        if cfg.clutter > 0 and not minimal:
            _clutter(f, int(rng.poisson(cfg.clutter)))
        if cfg.low_obstacles > 0 and not minimal:
            _low_clutter(f, int(rng.poisson(cfg.low_obstacles)))
        if room_connected(space, f.objects, cfg.agent_radius):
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


def furnish_house(rng: np.random.Generator, plan: FloorPlan, name: str, seed: int, cfg: ProcgenConfig,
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
        scene = plan_scene(name, plan, [o for objs in per_room for o in objs], cfg, seed)
        bad = sorted(set(_bad_rooms(scene_grids(scene, task=task).navigable, masks)) | set(failed))
        if not bad:
            return scene
        todo = sorted(set(bad) | ({j for i in bad for j in door_nbrs[i]} if attempt >= 2 else set()))
    return None
