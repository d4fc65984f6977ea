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


def connect_rooms(rng: np.random.Generator, rooms: list[PlacedRoom], cfg: ProcgenConfig) -> list[PlannedDoor] | None:
    n = len(rooms)
    pieces: dict[tuple[int, int], list[Piece]] = {}
    for i in range(n):
        for j in range(i + 1, n):
            p = border_pieces(rooms[i], rooms[j])
            if p:
                pieces[(i, j)] = p
    types = [r.spec.type for r in rooms]
    margin = cfg.door_corner_margin
    doors: list[PlannedDoor] = []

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
            doors.append(PlannedDoor(k, axis, coord, lo * U, hi * U, True))
            return True
        wr = {"private": (0.8, 0.95), "bath": (0.8, 0.9), "hall": (0.9, 1.3), "wide": (0.9, 1.6)}[kind]
        width = min(max(cfg.min_door_width, uniform(rng, *wr)), length - 2 * margin)
        width = math.floor(width * 100 + 1e-6) / 100  # whole cm, never wider than the wall allows
        if width < cfg.min_door_width:
            return False
        a, b = lo * U + margin + width / 2, hi * U - margin - width / 2
        b = max(a, b)
        r = rng.random()  # doors sit near one end of their wall more often than not
        c = a if r < 0.3 else b if r < 0.6 else uniform(rng, a, b)
        c = round(c, 2)
        doors.append(PlannedDoor(k, axis, coord, c - width / 2, c + width / 2, False))
        return True

    pub = [i for i in range(n) if types[i] in PUBLIC]
    halls = [i for i in range(n) if types[i] == "hallway"]
    priv = [i for i in range(n) if types[i] in PRIVATE]
    for a in pub:
        for b in pub:
            if a < b and key(a, b) in pieces:
                if rng.random() < OPEN_PLAN_P.get(frozenset((types[a], types[b])), 0.3) and add(a, b, "open"):
                    continue
                if rng.random() < 0.5:
                    add(a, b, "wide")
    for h in halls:
        cands = sorted((p for p in pub if key(h, p) in pieces),
                       key=lambda p: (HALL_TO.index(types[p]), -longest(h, p)))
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
        for t in OPENS_ONTO[types[i]]:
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
