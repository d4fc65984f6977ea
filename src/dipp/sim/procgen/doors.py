"""Doors between the rooms of a plan: which room opens onto which, open-plan joins, loops, and
enough doors that every room is reachable."""

from __future__ import annotations

import math

import numpy as np

from dipp.config import ProcgenConfig
from dipp.sim.procgen.floorplan import PlacedRoom, PlannedDoor, uniform
from dipp.sim.procgen.priors import HALL_TO, OPEN_PLAN_P, OPENS_ONTO, PRIVATE, PUBLIC, U

Piece = tuple[str, int, int, int]  # axis, coord, lo, hi (units)


def border_pieces(a: PlacedRoom, b: PlacedRoom) -> list[Piece]:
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


DOOR_WIDTHS = {"private": (0.8, 0.95), "bath": (0.8, 0.9), "hall": (0.9, 1.3), "wide": (0.9, 1.6)}  # m


class _Doors:
    """The doors of one plan as they are added: each pair of touching rooms gets at most one."""

    def __init__(self, rng: np.random.Generator, rooms: list[PlacedRoom], cfg: ProcgenConfig):
        self.rng, self.rooms, self.cfg = rng, rooms, cfg
        self.n = len(rooms)
        self.types = [r.spec.type for r in rooms]
        self.pieces: dict[tuple[int, int], list[Piece]] = {}
        for i in range(self.n):
            for j in range(i + 1, self.n):
                p = border_pieces(rooms[i], rooms[j])
                if p:
                    self.pieces[(i, j)] = p
        self.doors: list[PlannedDoor] = []

    @staticmethod
    def key(i: int, j: int) -> tuple[int, int]:
        return (min(i, j), max(i, j))

    def longest(self, i: int, j: int) -> float:
        k = self.key(i, j)
        return max(p[3] - p[2] for p in self.pieces[k]) * U if k in self.pieces else 0.0

    def add(self, i: int, j: int, kind: str) -> bool:
        """A door of ``kind`` (a DOOR_WIDTHS key, or "open": the whole common border) between i and j."""
        k, cfg, rng = self.key(i, j), self.cfg, self.rng
        if k not in self.pieces or any(d.rooms == k for d in self.doors):
            return False
        ps = self.pieces[k]
        axis, coord, lo, hi = max(ps, key=lambda p: p[3] - p[2])
        length, margin = (hi - lo) * U, cfg.door_corner_margin
        if kind == "open":
            if len(ps) != 1 or length < cfg.min_door_width + 2 * margin:
                return False
            self.doors.append(PlannedDoor(k, axis, coord, lo * U, hi * U, True))
            return True
        width = min(max(cfg.min_door_width, uniform(rng, *DOOR_WIDTHS[kind])), length - 2 * margin)
        width = math.floor(width * 100 + 1e-6) / 100  # whole cm, never wider than the wall allows
        if width < cfg.min_door_width:
            return False
        a, b = lo * U + margin + width / 2, hi * U - margin - width / 2
        b = max(a, b)
        r = rng.random()  # doors sit near one end of their wall more often than not
        c = round(a if r < 0.3 else b if r < 0.6 else uniform(rng, a, b), 2)
        self.doors.append(PlannedDoor(k, axis, coord, c - width / 2, c + width / 2, False))
        return True

    def join_public(self) -> None:
        """Touching public rooms: open-plan, else with p 0.5 a wide door."""
        pub = [i for i in range(self.n) if self.types[i] in PUBLIC]
        for a in pub:
            for b in pub:
                if a < b and self.key(a, b) in self.pieces:
                    p_open = OPEN_PLAN_P.get(frozenset((self.types[a], self.types[b])), 0.3)
                    if self.rng.random() < p_open and self.add(a, b, "open"):
                        continue
                    if self.rng.random() < 0.5:
                        self.add(a, b, "wide")

    def open_hallways(self) -> bool:
        """Each hallway onto the public zone (False: one cannot, the plan is redrawn), maybe a second door."""
        pub = [i for i in range(self.n) if self.types[i] in PUBLIC]
        for h in (i for i in range(self.n) if self.types[i] == "hallway"):
            cands = sorted((p for p in pub if self.key(h, p) in self.pieces),
                           key=lambda p: (HALL_TO.index(self.types[p]), -self.longest(h, p)))
            for p in cands:
                if self.longest(h, p) <= 2.0 and self.rng.random() < 0.4 and self.add(h, p, "open"):
                    break
                if self.add(h, p, "hall"):
                    break
            else:  # a hallway that does not open onto the public zone is no spine
                return False
            for p in cands:
                if self.types[p] != "living_room" and self.rng.random() < 0.25:
                    self.add(h, p, "hall")
        return True

    def open_private(self) -> None:
        """Private rooms onto their preferred neighbour (an ensuite onto its master bedroom)."""
        priv = [i for i in range(self.n) if self.types[i] in PRIVATE]
        master = next((i for i in priv if self.rooms[i].spec.role == "master"), None)
        for i in priv:
            kind = "bath" if self.types[i] == "bathroom" else "private"
            if self.rooms[i].spec.role == "ensuite" and master is not None and self.add(i, master, kind):
                continue
            for t in OPENS_ONTO[self.types[i]]:
                cands = sorted((j for j in range(self.n) if self.types[j] == t and j != i),
                               key=lambda j: -self.longest(i, j))
                if any(self.add(i, j, kind) for j in cands):
                    break

    def join_components(self) -> bool:
        """Join what is still apart: any pair the rules allow, from the living room's component."""
        types = self.types
        while True:
            comp = _components(self.n, [d.rooms for d in self.doors])
            if len(set(comp)) == 1:
                return True
            added = False
            for (i, j) in self.pieces:
                if comp[i] != comp[j] and comp[0] in (comp[i], comp[j]) and _may_join(types[i], types[j]):
                    if self.add(i, j, "bath" if "bathroom" in (types[i], types[j]) else "private"):
                        added = True
                        break
            if not added:
                return False

    def add_loops(self) -> None:
        """Second ways between rooms (loops through the house), with p ``loop_door_p`` per pair."""
        for (i, j) in sorted(self.pieces):
            a, b = self.types[i], self.types[j]
            if (_may_join(a, b) and "bathroom" not in (a, b) and not any(d.rooms == (i, j) for d in self.doors)
                    and self.rng.random() < self.cfg.loop_door_p):
                self.add(i, j, "private")


def connect_rooms(rng: np.random.Generator, rooms: list[PlacedRoom], cfg: ProcgenConfig) -> list[PlannedDoor] | None:
    """The plan's doors (docs/houses.md), or None when the rules cannot connect every room."""
    d = _Doors(rng, rooms, cfg)
    d.join_public()
    if not d.open_hallways():
        return None
    d.open_private()
    if not d.join_components():
        return None
    if cfg.loop_door_p > 0:
        d.add_loops()
    return d.doors


def _may_join(a: str, b: str) -> bool:
    if a in PUBLIC and b in PUBLIC or "hallway" in (a, b):
        return True
    return b in OPENS_ONTO.get(a, ()) or a in OPENS_ONTO.get(b, ())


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
