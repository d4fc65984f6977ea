"""Habitat ObjectNav-v1 episodes and HM3D-style scenes in: a dipp episode file and scenes that
``dipp eval`` runs.

Input: an ObjectNav-v1 file (``episodes``, ``goals_by_category``, the two category maps), and the
per-scene files of its ``content/`` folder when there is one (Habitat's layout: the top file then
usually holds no episodes); and a folder of scenes in which each episode's ``scene_id`` names a
stage ``<name>.glb`` (or ``<name>.basis.glb``) with ``<name>.semantic.glb`` and
``<name>.semantic.txt`` beside it (:mod:`dipp.sim.hm3d`). ``data/scene_datasets/`` at the start of
a scene_id is dropped, as habitat-lab does.

Output, under the folder OUT: ``episodes.json.gz`` (dipp-episodes/1) and ``scenes/<name>.ply`` with
its ``<name>.objects.json`` sidecar (:mod:`dipp.sim.mesh_import`): the semantic mesh in dipp's frame
(:mod:`dipp.sim.habitat`), each face carrying its HM3D instance id, and the categories of the
instances that have one.

Categories: an episode's category is HM3D's goal name (chair, sofa, plant, bed, toilet, tv_monitor)
or dipp's. Goals are taken by instance: every instance the episode's goals list is that category,
whatever its raw name; an instance whose raw name maps to that category but which the file does not
list is imported as unlabelled structure (Habitat would not count it as a goal). Other instances
take their category from :data:`dipp.sim.hm3d.RAW_CATEGORIES`.

Starts keep their position and heading; the geodesic distance is measured again on the imported
scene (to dipp's success zone: navigable points within 1 m of an instance, through the floor).
"""

from __future__ import annotations

import dataclasses
import math
import os
from pathlib import Path
from typing import Any

import numpy as np

from dipp.categories import GOAL_CATEGORIES
from dipp.sim.habitat import (
    EXPORT_FORMAT,
    HABITAT_SCENE_PREFIX,
    from_habitat_position,
    goals_key,
    habitat_scene_stem,
    yaw_from_habitat_rotation,
)
from dipp.sim.hm3d import HABITAT_GOALS, read_semantic_mesh, semantic_paths
from dipp.validation import Fields, InputError, join, read_json, show

MAX_FILE_BYTES = 512 * 2**20
MAX_CONTAINERS = 50_000_000
MAX_EPISODES = 1_000_000
MAX_COORD_M = 10_000.0
MAX_START_HEIGHT = 0.5  # metres a start may lie off the imported floor (dipp houses have one floor)
ROTATION_TOLERANCE = 1e-3  # as dipp's own episode files


class HabitatError(InputError):
    """A bad Habitat episode file or scene (the message names the file and the field)."""


@dataclasses.dataclass(frozen=True)
class HabitatEpisode:
    source: str  # the file it came from
    where: str  # its field path there
    episode_id: str
    scene_id: str
    position: tuple[float, float, float]  # Habitat's frame
    yaw: float  # dipp heading (radians)
    category: str | None  # dipp goal category; None: not one of the six goals
    raw_category: str


@dataclasses.dataclass(frozen=True)
class HabitatGoal:
    source: str
    where: str
    object_id: int


@dataclasses.dataclass
class HabitatFile:
    episodes: list[HabitatEpisode]
    goals: dict[str, list[HabitatGoal]]  # goals_by_category, plus the goals episodes carry themselves
    record: dict | None  # what a dipp export recorded (the agent map, the benchmark settings)


def goal_category(name: str) -> str | None:
    """The dipp goal of a Habitat category name (HM3D's or dipp's), or None."""
    return HABITAT_GOALS.get(name, name if name in GOAL_CATEGORIES else None)


class _HabitatFields(Fields):
    error = HabitatError

    def position(self, d: Any, key: str, where: str) -> tuple[float, float, float]:
        return self.vec(d, key, 3, where, lo=-MAX_COORD_M, hi=MAX_COORD_M)  # type: ignore[return-value]

    def rotation(self, d: Any, key: str, where: str) -> float:
        """A unit [x, y, z, w] quaternion turning about y only, as a dipp heading."""
        q = self.vec(d, key, 4, where, lo=-1.01, hi=1.01)
        norm = math.sqrt(sum(v * v for v in q))
        if abs(norm - 1.0) > ROTATION_TOLERANCE:
            self.fail(join(where, key), f"not a unit quaternion (|q| = {norm:.6g})")
        if max(abs(q[0]), abs(q[2])) > ROTATION_TOLERANCE:
            self.fail(join(where, key), "must turn about y (up) only ([0, sin(t/2), 0, cos(t/2)])")
        return yaw_from_habitat_rotation(q)

    def maps(self, doc: dict) -> dict[str, int] | None:
        """The category maps (both or neither, with the same keys); the task map."""
        names = ("category_to_task_category_id", "category_to_scene_annotation_category_id")
        if "category_to_mp3d_category_id" in doc and names[1] not in doc:  # older files' name for it
            names = (names[0], "category_to_mp3d_category_id")
        present = [n for n in names if n in doc]
        if not present:
            return None
        if len(present) == 1:
            self.fail(names[1 - names.index(present[0])], "missing (habitat-lab needs both category maps)")
        out = []
        for n in names:
            m = self.obj(doc[n], n)
            for k, v in m.items():
                self.check_integer(v, join(n, k), lo=0)
            out.append(m)
        if set(out[0]) != set(out[1]):
            self.fail(names[1], f"must have the same categories as {names[0]}")
        return out[0]

    def episode(self, d: Any, where: str, maps: dict | None) -> HabitatEpisode:
        self.obj(d, where)
        eid = self.get(d, "episode_id", where)
        if isinstance(eid, bool) or not isinstance(eid, (str, int)) or eid == "":
            self.fail(join(where, "episode_id"), f"must be a non-empty string or an integer, got {show(eid)}")
        scene_id = self.string(d, "scene_id", where, max_len=4096)
        pos = self.position(d, "start_position", where)
        yaw = self.rotation(d, "start_rotation", where)
        cat = self.string(d, "object_category", where, max_len=200)
        if maps is not None and cat not in maps:
            self.fail(join(where, "object_category"), f"{show(cat)} is not in category_to_task_category_id "
                      f"({', '.join(maps)})")
        info = self.get(d, "info", where, default=None)
        if info is not None:
            self.obj(info, join(where, "info"))
            if info.get("geodesic_distance") is not None:
                self.number(info, "geodesic_distance", join(where, "info"), lo=0.0, hi=MAX_COORD_M, unit=" m")
        for key in ("goals", "shortest_paths"):
            if d.get(key) is not None:
                self.check_array(d[key], join(where, key))
        return HabitatEpisode(self.source, where, str(eid), scene_id, pos, yaw, goal_category(cat), cat)

    def goal(self, g: Any, where: str) -> HabitatGoal:
        self.obj(g, where)
        self.position(g, "position", where)
        oid = self.get(g, "object_id", where)
        if isinstance(oid, str) and oid.isdigit():
            oid = int(oid)
        oid = self.check_integer(oid, join(where, "object_id"), lo=0)
        if g.get("object_category") is not None:
            self.string(g, "object_category", where, max_len=200)
        views = self.get(g, "view_points", where, default=None)
        if views is not None:
            for j, v in enumerate(self.check_array(views, join(where, "view_points"))):
                vw = f"{where}.view_points[{j}]"
                state = self.obj(self.get(v, "agent_state", vw), f"{vw}.agent_state")
                self.position(state, "position", f"{vw}.agent_state")
                if state.get("rotation") is not None:
                    self.rotation(state, "rotation", f"{vw}.agent_state")
                if v.get("iou") is not None:
                    self.number(v, "iou", vw, lo=0.0, hi=1.0)
        return HabitatGoal(self.source, where, oid)


def _read_one(path: Path, maps: dict | None, into: HabitatFile, top: bool) -> dict | None:
    """Add one file's episodes and goals to ``into``; its category maps (or the ones given)."""
    try:
        doc = read_json(path, max_bytes=MAX_FILE_BYTES, max_containers=MAX_CONTAINERS, gzip_allowed=True,
                        what="Habitat episode file")
    except InputError as e:
        raise HabitatError(e.source, e.field, e.problem) from None
    p = _HabitatFields(str(path))
    p.obj(doc, "<root>")
    maps = p.maps(doc) or maps
    if top and doc.get("dipp") is not None:
        into.record = _record(p, doc["dipp"])
    for key, goals in p.obj(doc.get("goals_by_category", {}), "goals_by_category").items():
        where = join("goals_by_category", key)
        into.goals.setdefault(key, []).extend(p.goal(g, f"{where}[{j}]")
                                              for j, g in enumerate(p.check_array(goals, where)))
    for i, d in enumerate(p.array(doc, "episodes", max_len=MAX_EPISODES)):
        ep = p.episode(d, f"episodes[{i}]", maps)
        own = d.get("goals") or []
        if own:  # a file without goals_by_category keeps each episode's goals with it
            key = goals_key(ep.scene_id, ep.raw_category)
            if key not in into.goals:
                into.goals[key] = [p.goal(g, f"episodes[{i}].goals[{j}]") for j, g in enumerate(own)]
        into.episodes.append(ep)
    return maps


def _record(p: _HabitatFields, rec: Any) -> dict:
    """The ``dipp`` record of an exported file: its map window and benchmark settings."""
    p.obj(rec, "dipp")
    p.format(rec, EXPORT_FORMAT, "dipp-habitat")
    window = rec.get("map")
    if window is not None:
        p.obj(window, "dipp.map")
        window = {"size_cells": p.integer(window, "size_cells", "dipp.map", lo=8, hi=100_000),
                  "resolution": p.number(window, "resolution", "dipp.map", positive=True, hi=1.0)}
    bench = rec.get("benchmark")
    if bench is not None:
        p.obj(bench, "dipp.benchmark")
    return {"map": window, "benchmark": bench}


def read_habitat_file(path: str | os.PathLike) -> HabitatFile:
    """An ObjectNav-v1 file with the files of its ``content/`` folder, every field checked."""
    path = Path(path)
    out = HabitatFile([], {}, None)
    maps = _read_one(path, None, out, top=True)
    content = path.parent / "content"
    if content.is_dir():
        for f in sorted(content.glob("*.json.gz")):
            _read_one(f, maps, out, top=False)
    if not out.episodes:
        raise HabitatError(str(path), "episodes", "no episodes (nor any in a content/ folder beside the file)")
    seen: dict[str, HabitatEpisode] = {}
    for ep in out.episodes:
        first = seen.setdefault(ep.episode_id, ep)
        if first is not ep:
            raise HabitatError(ep.source, f"{ep.where}.episode_id",
                               f"{ep.episode_id!r} appears twice (also {first.source}: {first.where})")
    return out


# ------------------------------------------------------------------------------------------ scenes
@dataclasses.dataclass(frozen=True)
class ImportedScene:
    ply: Path
    floor_offset: float  # height (Habitat's y) of the floor the importer uses
    demoted: int  # instances named like a goal but not listed among the goals


def import_scene(stage: Path, goals: dict[str, list[HabitatGoal]], out_dir: Path) -> ImportedScene:
    """The semantic mesh beside ``stage`` as ``out_dir/<name>.ply`` + sidecar; ``goals`` lists the
    goal instances of each dipp category in this scene (module docstring)."""
    from dipp.sim.hm3d import raw_to_dipp
    from dipp.sim.mesh_import import write_ply, write_sidecar

    sm = read_semantic_mesh(stage)
    glb, txt = semantic_paths(stage)
    kinds = {i: raw_to_dipp(o.name) for i, o in sm.objects.items()}
    painted = set(np.unique(sm.face_ids).tolist())
    listed: dict[int, str] = {}
    for cat, gs in goals.items():
        for g in gs:
            field = f"{g.where}.object_id"
            if g.object_id not in sm.objects:
                raise HabitatError(g.source, field, f"instance {g.object_id} is not in {txt}")
            if g.object_id not in painted:
                raise HabitatError(g.source, field, f"no face of {glb} is painted in instance {g.object_id}'s colour")
            if listed.setdefault(g.object_id, cat) != cat:
                raise HabitatError(g.source, field, f"instance {g.object_id} is a goal of both "
                                   f"{listed[g.object_id]} and {cat}")
    demoted = 0
    for i, kind in kinds.items():
        if i in listed:
            kinds[i] = listed[i]
        elif kind in goals:
            kinds[i] = None
            demoted += 1
    name = habitat_scene_stem(stage.name)
    out_dir.mkdir(parents=True, exist_ok=True)
    ply = out_dir / f"{name}.ply"
    write_ply(ply, sm.vertices, sm.faces, sm.face_ids)
    write_sidecar(ply.with_name(f"{name}.objects.json"), {i: k for i, k in kinds.items() if k and i in painted})
    return ImportedScene(ply, sm.floor_offset, demoted)


def scene_stage(scenes_dir: Path, scene_id: str) -> Path:
    if scene_id.startswith(HABITAT_SCENE_PREFIX):
        scene_id = scene_id[len(HABITAT_SCENE_PREFIX):]
    return scenes_dir / scene_id


# ------------------------------------------------------------------------------------------ import
class _CannotRun(Exception):
    def __init__(self, field: str, problem: str):
        super().__init__(problem)
        self.field, self.problem = field, problem


def _start(world, ep: HabitatEpisode, floor_offset: float) -> tuple[float, float, float]:
    """(x, y, geodesic distance) of an episode's start in the imported world; _CannotRun says why not."""
    x, y, z = from_habitat_position(ep.position)
    field = f"{ep.where}.start_position"
    if ep.category is None:
        raise _CannotRun(f"{ep.where}.object_category", f"{ep.raw_category!r} is not one of the six goals dipp runs "
                         f"({', '.join(HABITAT_GOALS)})")
    if abs(z - floor_offset) > MAX_START_HEIGHT:
        raise _CannotRun(field, f"lies {z - floor_offset:+.2f} m off the floor the scene was imported with (y = "
                         f"{floor_offset:.2f}); only the lowest floor of a house is imported")
    if not world.is_navigable(x, y):
        raise _CannotRun(field, f"[{x:g}, {y:g}] (dipp frame) is not navigable in the imported scene")
    if ep.category not in world.categories_present():
        raise _CannotRun(f"{ep.where}.object_category", f"the imported scene holds no {ep.category}")
    r, c = world.grids.spec.world_to_cell((x, y))
    d = float(world.distance_to_goal(ep.category)[r, c])
    if not math.isfinite(d):
        raise _CannotRun(f"{ep.where}.object_category", f"no {ep.category} can be reached from the start")
    if d <= 0:
        raise _CannotRun(field, f"already within the success distance of a {ep.category}")
    return x, y, d


def _scene_goals(hab: HabitatFile, scene_id: str, eps: list[HabitatEpisode]) -> dict[str, list[HabitatGoal]]:
    """The goal instances of each dipp category the scene's episodes ask for."""
    keys: dict[str, set[str]] = {}
    for ep in eps:
        key = goals_key(scene_id, ep.raw_category)
        if key not in hab.goals:
            raise HabitatError(ep.source, f"{ep.where}.object_category", f"goals_by_category has no {key!r} "
                               "(the goals of this scene and category)")
        if ep.category is not None:
            keys.setdefault(ep.category, set()).add(key)
    return {cat: [g for k in sorted(ks) for g in hab.goals[k]] for cat, ks in keys.items()}


def import_habitat(episodes_file: str | os.PathLike, scenes_dir: str | os.PathLike, out: str | os.PathLike,
                   skip_invalid: bool = False, progress: bool = True) -> dict:
    """Import (module docstring); returns counts and the episode file written. Episodes that cannot
    run here are refused in one line (all of them listed by id), or left out with ``skip_invalid``."""
    from tqdm import tqdm

    from dipp.sim.episodes import Episode, save_episodes
    from dipp.sim.world import load_world

    src, scenes_dir, out = Path(episodes_file), Path(scenes_dir), Path(out)
    hab = read_habitat_file(src)
    by_scene: dict[str, list[HabitatEpisode]] = {}
    stems: dict[str, str] = {}
    for ep in hab.episodes:
        stem = habitat_scene_stem(ep.scene_id)
        if stems.setdefault(stem, ep.scene_id) != ep.scene_id:
            raise HabitatError(ep.source, f"{ep.where}.scene_id", f"{ep.scene_id} and {stems[stem]} have the same "
                               "file name (habitat-lab tells scenes apart by it)")
        by_scene.setdefault(ep.scene_id, []).append(ep)
    episodes, problems, demoted = [], [], 0
    for scene_id, eps in tqdm(by_scene.items(), desc="import", unit="scene", disable=not progress):
        stage = scene_stage(scenes_dir, scene_id)
        scene = import_scene(stage, _scene_goals(hab, scene_id, eps), out / "scenes")
        demoted += scene.demoted
        world = load_world(scene.ply)
        for ep in eps:
            try:
                x, y, d = _start(world, ep, scene.floor_offset)
            except _CannotRun as e:
                problems.append((ep, e.field, e.problem))
                continue
            episodes.append(Episode(ep.episode_id, scene.ply.name, (round(x, 6), round(y, 6)), round(ep.yaw, 9),
                                    ep.category, round(d, 4)))
    if problems and not skip_invalid:
        ep, field, problem = problems[0]
        ids = ", ".join(p[0].episode_id for p in problems[:20]) + (" ..." if len(problems) > 20 else "")
        raise HabitatError(ep.source, field, f"{problem} ({ep.episode_id}); {len(problems)} episode(s) cannot run "
                           f"here: {ids}; pass --skip-invalid to leave them out")
    if not episodes:
        raise HabitatError(str(src), "episodes", "no episode can run here")
    record = hab.record or {}
    path = out / "episodes.json.gz"
    save_episodes(path, episodes, out / "scenes", record.get("map"), record.get("benchmark"))
    return {"episodes": len(episodes), "scenes": len(by_scene), "skipped": [p[0].episode_id for p in problems],
            "demoted": demoted, "file": str(path)}
