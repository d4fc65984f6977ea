"""The distribution of a set of scenes (``dipp scenes stats DIR``): rooms per house, room types and
their areas, house areas and extents, doors, and object instances per category, so that a person can
judge whether a scene set looks like houses and how often each goal can be found.

``scene_stats`` returns plain dicts and numbers (JSON-ready); ``format_stats`` prints them as a
text table. Areas are sums of room polygons (m²); the extent is the longer side of the house's
bounding box with the walls (``Scene.bounds``), the figure ``ProcgenConfig.max_extent`` limits.
"""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from dipp.categories import CATEGORIES, GOAL_CATEGORIES, OBSTACLE_KINDS, ROOM_TYPES
from dipp.sim.scene import DOOR_TOLERANCE, Scene, common_border, load_scene


def _scenes(items: Iterable[str | os.PathLike | Scene]) -> Iterable[Scene]:
    if isinstance(items, (str, os.PathLike, Scene)):
        items = [items]
    for item in items:
        if isinstance(item, Scene):
            yield item
            continue
        path = Path(item)
        if path.is_dir():
            files = sorted(path.glob("*.json"))
            if not files:
                raise ValueError(f"{path}: no scene files (*.json)")
            for f in files:
                yield load_scene(f)
        else:
            yield load_scene(path)  # SceneError names the file and the field


# Gibson's ObjectNav scenes, per floor: from the scene metadata (data.json) in the source package of
# `gibson` 1.0.3 on PyPI, the 25 train and 5 val scenes of Habitat's ObjectNav split. Area in m²,
# rooms per floor. The targets the procedural houses (ProcgenConfig's defaults) are matched to.
GIBSON: dict[str, dict[str, dict[str, float]]] = {
    "train": {"area_m2": {"p10": 58.0, "median": 136.0, "p90": 270.0, "max": 435.0},
              "rooms": {"p10": 3.3, "median": 5.0, "p90": 7.0}},
    "val": {"area_m2": {"p10": 43.0, "median": 111.0, "p90": 192.0},
            "rooms": {"median": 5.3}},
}
QUANTILES = ("p10", "median", "p90", "max")


def _summary(values: list[float]) -> dict[str, float]:
    a = np.asarray(values, dtype=float)
    return {"min": float(a.min()), "p10": float(np.quantile(a, 0.1)), "median": float(np.median(a)),
            "mean": float(a.mean()), "p90": float(np.quantile(a, 0.9)), "max": float(a.max())}


def gibson_table(stats: dict[str, Any]) -> list[str]:
    """Area and room quantiles of a scene set beside Gibson's (``GIBSON``)."""
    out = [f"{'beside Gibson (per floor)':<27}" + "".join(f"{q:>9}" for q in QUANTILES)]
    for label, ours, key in (("area m², these scenes", stats["area_m2"], "area_m2"),
                             ("rooms, these scenes", stats["rooms_per_house"], "rooms")):
        out.append(f"{label:<27}" + "".join(f"{ours[q]:>9.1f}" for q in QUANTILES))
        for split in ("train", "val"):
            ref = GIBSON[split][key]
            out.append(f"{'  Gibson ' + split:<27}" + "".join(f"{ref[q]:>9.1f}" if q in ref else f"{'-':>9}"
                                                              for q in QUANTILES))
    out.append("(rooms here count hallways; Gibson: ObjectNav train 25 / val 5 scenes, gibson 1.0.3 data.json)")
    return out


def is_open_plan(scene: Scene, door) -> bool:
    """A door as wide as the whole common border of its two rooms (within the format's 5 cm)."""
    border = common_border(scene.room(door.rooms[0]), scene.room(door.rooms[1]))
    return border is not None and door.width >= border.length - DOOR_TOLERANCE


def scene_stats(items: Iterable[str | os.PathLike | Scene] | str | os.PathLike | Scene) -> dict[str, Any]:
    """Statistics of scenes given as Scene objects, scene files or folders of ``*.json`` files.

    Returns a dict with ``houses`` (count); ``rooms_per_house`` (``histogram`` {rooms: houses} and
    min/median/mean/max); ``room_types`` {type: ``count`` (rooms), ``houses`` (fraction of houses
    with one), ``area`` min/median/mean/max m²}; ``area_m2`` and ``extent_m`` (min/median/mean/max);
    ``doors_per_house`` (mean, and ``open_plan_fraction`` of all doors); ``objects_per_house``
    (min/median/mean/max); ``categories`` {category or obstacle kind: ``mean_per_house``, ``houses``
    (fraction containing one)} for every kind that occurs, goal categories first; ``goal_presence``
    {goal: fraction of houses}; ``goals_per_house`` {number of distinct goals present: houses}; and
    ``layouts`` {layout: houses} for generated scenes that record one.
    """
    n = 0
    rooms_n: list[int] = []
    areas: list[float] = []
    extents: list[float] = []
    doors_n: list[int] = []
    open_plan = 0
    objects_n: list[int] = []
    type_areas: dict[str, list[float]] = {t: [] for t in ROOM_TYPES}
    type_houses: Counter[str] = Counter()
    cat_total: Counter[str] = Counter()
    cat_houses: Counter[str] = Counter()
    goals_present: Counter[int] = Counter()
    layouts: Counter[str] = Counter()
    for scene in _scenes(items):
        n += 1
        rooms_n.append(len(scene.rooms))
        areas.append(scene.area())
        xmin, ymin, xmax, ymax = scene.bounds()
        extents.append(max(xmax - xmin, ymax - ymin))
        doors_n.append(len(scene.doors))
        open_plan += sum(is_open_plan(scene, d) for d in scene.doors)
        objects_n.append(len(scene.objects))
        for r in scene.rooms:
            type_areas[r.type].append(r.shape.area)
        type_houses.update({r.type for r in scene.rooms})
        cats = Counter(o.category for o in scene.objects)
        cat_total.update(cats)
        cat_houses.update(set(cats))
        goals_present[sum(g in cats for g in GOAL_CATEGORIES)] += 1
        layout = scene.extras.get("generator", {}).get("layout") if isinstance(scene.extras.get("generator"), dict) \
            else None
        if layout is not None:
            layouts[str(layout)] += 1
    if n == 0:
        raise ValueError("no scenes to summarise")
    order = [c for c in CATEGORIES + OBSTACLE_KINDS if c in cat_total]
    return {
        "houses": n,
        "rooms_per_house": {"histogram": dict(sorted(Counter(rooms_n).items())), **_summary(rooms_n)},
        "room_types": {
            t: {"count": len(type_areas[t]), "houses": type_houses[t] / n, "area": _summary(type_areas[t])}
            for t in ROOM_TYPES if type_areas[t]
        },
        "area_m2": _summary(areas),
        "extent_m": _summary(extents),
        "doors_per_house": {"mean": float(np.mean(doors_n)),
                            "open_plan_fraction": open_plan / max(1, sum(doors_n))},
        "objects_per_house": _summary(objects_n),
        "categories": {c: {"mean_per_house": cat_total[c] / n, "houses": cat_houses[c] / n} for c in order},
        "goal_presence": {g: cat_houses[g] / n for g in GOAL_CATEGORIES},
        "goals_per_house": dict(sorted(goals_present.items())),
        "layouts": dict(sorted(layouts.items())),
    }


def format_stats(stats: dict[str, Any]) -> str:
    """A readable text report of ``scene_stats``."""
    n = stats["houses"]
    out: list[str] = [f"{n} house{'s' if n != 1 else ''}"]

    def mmm(d: dict[str, float], fmt: str = ".1f") -> str:
        return (f"min {d['min']:{fmt}}, median {d['median']:{fmt}}, mean {d['mean']:{fmt}}, "
                f"max {d['max']:{fmt}}")

    def bar(count: int) -> str:
        return "#" * max(1, round(40 * count / n)) if count else ""

    r = stats["rooms_per_house"]
    out.append(f"rooms per house: {mmm(r)}")
    for k, c in r["histogram"].items():
        out.append(f"  {k:>3} rooms  {c:>6}  {bar(c)}")
    out.append(f"area (m²): {mmm(stats['area_m2'])}, p10 {stats['area_m2']['p10']:.1f}, "
               f"p90 {stats['area_m2']['p90']:.1f}")
    out.append(f"extent (m, walls included): {mmm(stats['extent_m'])}")
    d = stats["doors_per_house"]
    out.append(f"doors per house: mean {d['mean']:.1f} ({100 * d['open_plan_fraction']:.0f}% open-plan)")
    out.append(f"objects per house: {mmm(stats['objects_per_house'])}")
    if stats.get("layouts"):
        out.append("layouts: " + ", ".join(f"{k} {v}" for k, v in stats["layouts"].items()))
    out.append("")
    out.append(f"{'room type':<14}{'rooms':>7}{'in houses':>11}   area m² (min / median / max)")
    for t, s in stats["room_types"].items():
        a = s["area"]
        out.append(f"{t:<14}{s['count']:>7}{100 * s['houses']:>10.1f}%   "
                   f"{a['min']:.1f} / {a['median']:.1f} / {a['max']:.1f}")
    out.append("")
    out.append(f"{'category':<17}{'per house':>10}{'in houses':>11}")
    for c, s in stats["categories"].items():
        mark = "*" if c in GOAL_CATEGORIES else " "
        out.append(f"{c + mark:<17}{s['mean_per_house']:>10.2f}{100 * s['houses']:>10.1f}%")
    out.append("(* goal category; obstacle-only kinds have no semantic channel)")
    missing = [g for g, f in stats["goal_presence"].items() if f == 0]
    if missing:
        out.append(f"goal categories in no house: {', '.join(missing)}")
    out.append("")
    out.append("distinct goal categories per house:")
    for k, c in stats["goals_per_house"].items():
        out.append(f"  {k} of {len(GOAL_CATEGORIES)}  {c:>6}  {bar(c)}")
    out.append("")
    out += gibson_table(stats)
    return "\n".join(out)
