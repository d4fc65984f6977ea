"""Habitat's ObjectNav-v1 layout: the frame conventions and the export of dipp episodes and scenes.

Frames. dipp is z-up (x east, y north; yaw counter-clockwise from +x; an agent at yaw 0 faces +x).
Habitat is y-up, and an agent at the identity rotation faces -z; rotations are unit quaternions
written [x, y, z, w].

* Positions: Habitat's point is R p, with R the rotation of -90 degrees about x:
  (x, y, z) -> (x, z, -y), so dipp's north (+y) is Habitat's -z and the floor (z = 0) is y = 0.
* Rotations: R turns a rotation about dipp's z by yaw into one about Habitat's y by the same angle,
  and a Habitat agent at rest faces -z, dipp's yaw of 90 degrees. A heading yaw is therefore a turn
  of yaw - 90 degrees about +y: [0, sin(t/2), 0, cos(t/2)] with t = yaw - pi/2.

Export layout (``export_habitat``), every path relative to the output folder ``DIR``::

    objectnav/<split>/<split>.json.gz          the category maps, no episodes (Habitat's top file)
    objectnav/<split>/content/<scene>.json.gz  each scene's episodes and goals_by_category
    scenes/<scene>/<scene>.glb                 the stage, y-up (scene_id, relative to DIR)
    scenes/<scene>/<scene>.semantic.glb        every instance painted in its colour
    scenes/<scene>/<scene>.semantic.txt        colour -> instance, raw category, region (room)

Goals: every instance of the episode's category in the house, at the centre of its bounding box,
with its view points sampled as Habitat's generator does: navigable points within VIEW_RADIUS of
the instance's footprint, on a VIEW_SPACING lattice (so every such point lies within Habitat's
0.1 m success distance of one), from which the instance is seen by the ray-cast camera turned
towards it, each with its IoU (:func:`view_iou`). The file records dipp's own settings (the agent
map, the benchmark's detector model) under the top-level key ``dipp``, which habitat-lab ignores.
"""

from __future__ import annotations

import dataclasses
import gzip
import json
import math
import os
from pathlib import Path

import numpy as np
from scipy import ndimage

from dipp.config import SensorConfig
from dipp.fileio import atomic_write_bytes
from dipp.sim.hm3d import DIPP_TO_HABITAT_GOAL, EXPORT_NAMES, HABITAT_GOALS, write_hm3d_scene
from dipp.sim.sensor import Sensor
from dipp.sim.world import World

EXPORT_FORMAT = "dipp-habitat/1"  # the ``dipp`` record of an exported file
#: Habitat's category ids, in HM3D ObjectNav's order (the same ids for both maps).
CATEGORY_IDS: dict[str, int] = {name: i for i, name in enumerate(HABITAT_GOALS)}
VIEW_RADIUS = 1.0  # metres from the instance's footprint
VIEW_SPACING = 0.1  # metres between view points (two 5 cm cells)
# A small camera is enough to tell whether and how well an instance is seen.
VIEW_SENSOR = dataclasses.replace(SensorConfig(), width=64, height=48)
HABITAT_SCENE_PREFIX = "data/scene_datasets/"  # habitat-lab strips it before joining scenes_dir


# ------------------------------------------------------------------------------------------ frames
def to_habitat_position(x: float, y: float, z: float = 0.0) -> list[float]:
    """A dipp point (z up) in Habitat's frame (y up)."""
    return [float(x), float(z), float(-y)]


def from_habitat_position(p) -> tuple[float, float, float]:
    """A Habitat point (y up) in dipp's frame (z up)."""
    return float(p[0]), float(-p[2]), float(p[1])


def habitat_rotation(yaw: float) -> list[float]:
    """A dipp heading as Habitat's [x, y, z, w] rotation quaternion (module docstring)."""
    t = yaw - math.pi / 2
    return [0.0, math.sin(t / 2), 0.0, math.cos(t / 2)]


def yaw_from_habitat_rotation(q) -> float:
    """The dipp heading of a Habitat rotation about +y (the inverse of :func:`habitat_rotation`)."""
    yaw = 2 * math.atan2(q[1], q[3]) + math.pi / 2
    return math.atan2(math.sin(yaw), math.cos(yaw))


def habitat_scene_stem(scene_id: str) -> str:
    """The name of a Habitat scene: its file name without ``.basis.glb`` / ``.glb``."""
    name = os.path.basename(scene_id)
    for suffix in (".basis.glb", ".glb"):
        if name.endswith(suffix):
            return name[: -len(suffix)]
    return name


def goals_key(scene_id: str, category: str) -> str:
    """habitat-lab's key into goals_by_category: the scene's file name and the category."""
    return f"{os.path.basename(scene_id)}_{category}"


# ------------------------------------------------------------------------------------------ view points
def view_iou(instance_image: np.ndarray, instance: int) -> float:
    """IoU of the instance's pixels and the centre rectangle of the image (half its width and
    height): 1 when the instance fills exactly that rectangle, 0 when it is not seen there."""
    h, w = instance_image.shape
    mask = instance_image == instance
    centre = np.zeros_like(mask)
    centre[h // 4: h - h // 4, w // 4: w - w // 4] = True
    union = (mask | centre).sum()
    return float((mask & centre).sum() / union) if union else 0.0


def view_points(world: World, instance: int, sensor: Sensor) -> list[tuple[float, float, float, float]]:
    """(x, y, yaw, iou) of the instance's view points (module docstring), the camera turned towards
    the centre of the instance's bounding box; points from which it is not seen are left out."""
    grids = world.grids
    spec, res = grids.spec, grids.spec.resolution
    foot = grids.instance_map == instance
    if not foot.any():
        return []
    rows, cols = np.nonzero(foot)
    pad = int(math.ceil(VIEW_RADIUS / res)) + 1
    r0, c0 = max(rows.min() - pad, 0), max(cols.min() - pad, 0)
    win = (slice(r0, rows.max() + pad + 1), slice(c0, cols.max() + pad + 1))
    near = ndimage.distance_transform_edt(~foot[win]) * res <= VIEW_RADIUS
    step = max(int(round(VIEW_SPACING / res)), 1)
    rr, cc = np.nonzero(near & grids.navigable[win])
    rr, cc = rr + r0, cc + c0
    on_lattice = (rr % step == 0) & (cc % step == 0)
    centre = instance_centre(world, instance)
    out = []
    for r, c in zip(rr[on_lattice], cc[on_lattice]):
        x, y = spec.cell_to_world((r, c))
        yaw = math.atan2(centre[1] - y, centre[0] - x)
        seen = sensor.render(float(x), float(y), yaw, rgb=False)["instance"]
        iou = view_iou(seen, instance)
        if (seen == instance).any():
            out.append((round(float(x), 4), round(float(y), 4), round(yaw, 6), round(iou, 4)))
    return out


def instance_centre(world: World, instance: int) -> np.ndarray:
    """Centre (x, y, z) of the bounding box of an instance's faces."""
    mesh = world.mesh
    pts = mesh.vertices[mesh.faces[mesh.face_instance == instance]].reshape(-1, 3)
    return (pts.min(axis=0) + pts.max(axis=0)) / 2


# ------------------------------------------------------------------------------------------ export
def habitat_goal(world: World, instance: int, sensor: Sensor) -> dict:
    """One ObjectNav-v1 goal: the instance with its view points (HM3D id = dipp index + 1)."""
    category = world.instance_categories[instance]
    scene = world.scene
    centre = instance_centre(world, instance)
    room = scene.room_of(tuple(centre[:2])) if scene is not None else None
    oid = instance + 1
    return {
        "position": to_habitat_position(*(round(float(v), 4) for v in centre)),
        "radius": None,
        "object_id": oid,
        "object_name": f"{EXPORT_NAMES[category]}_{oid}",
        "object_name_id": oid,
        "object_category": DIPP_TO_HABITAT_GOAL[category],
        "room_id": None if room is None else room.id,
        "room_name": None if room is None else room.type,
        "view_points": [{"agent_state": {"position": to_habitat_position(x, y), "rotation": habitat_rotation(yaw)},
                         "iou": iou} for x, y, yaw, iou in view_points(world, instance, sensor)],
    }


def habitat_episode(ep, scene_id: str) -> dict:
    return {
        "episode_id": ep.episode_id,
        "scene_id": scene_id,
        "start_position": to_habitat_position(*ep.start_position),
        "start_rotation": habitat_rotation(ep.start_yaw),
        "info": {"geodesic_distance": ep.geodesic_distance},
        "goals": [],
        "start_room": None,
        "shortest_paths": None,
        "object_category": DIPP_TO_HABITAT_GOAL[ep.object_category],
    }


def category_maps() -> dict:
    return {"category_to_task_category_id": dict(CATEGORY_IDS),
            "category_to_scene_annotation_category_id": dict(CATEGORY_IDS)}


def _write_json_gz(path: Path, doc: dict) -> None:
    atomic_write_bytes(path, gzip.compress(json.dumps(doc, allow_nan=False).encode(), mtime=0))


def export_habitat(episodes_path: str | os.PathLike, out: str | os.PathLike, split: str = "val",
                   progress: bool = True) -> dict:
    """Write an episode file's episodes and scenes in Habitat's layout under ``out`` (module
    docstring); returns counts (episodes, scenes, goals, view_points) and the top file's path."""
    from tqdm import tqdm

    from dipp.sim.episodes import EpisodeError, episode_benchmark, read_episode_file
    from dipp.sim.world import load_world

    episodes_path, out = Path(episodes_path), Path(out)
    episodes, window = read_episode_file(episodes_path)
    if not episodes:
        raise EpisodeError(str(episodes_path), "episodes", "no episodes to export")
    by_scene: dict[str, list] = {}
    for ep in episodes:
        by_scene.setdefault(ep.scene_path or "", []).append(ep)
    split_dir = out / "objectnav" / split
    counts = {"episodes": len(episodes), "scenes": len(by_scene), "goals": 0, "view_points": 0}
    for path, eps in tqdm(by_scene.items(), desc="export", unit="scene", disable=not progress):
        world = load_world(path)
        if world.scene is None:
            raise EpisodeError(str(episodes_path), "scene_id", f"{path}: only dipp-scene/1 scenes are exported")
        stem = Path(path).stem
        write_hm3d_scene(world.scene, world.mesh, out / "scenes" / stem, stem, world.grids.spec)
        scene_id = f"scenes/{stem}/{stem}.glb"
        sensor = Sensor(world.mesh, VIEW_SENSOR)
        goals = {}
        for cat in sorted({e.object_category for e in eps}):
            goals[goals_key(scene_id, DIPP_TO_HABITAT_GOAL[cat])] = [
                habitat_goal(world, i, sensor) for i in world.instance_ids(cat)]
        counts["goals"] += sum(len(g) for g in goals.values())
        counts["view_points"] += sum(len(g["view_points"]) for gs in goals.values() for g in gs)
        _write_json_gz(split_dir / "content" / f"{stem}.json.gz",
                       {**category_maps(), "episodes": [habitat_episode(e, scene_id) for e in eps],
                        "goals_by_category": goals})
    record = {"format": EXPORT_FORMAT, "source": episodes_path.name, "map": window,
              "benchmark": episode_benchmark(episodes_path)}
    top = split_dir / f"{split}.json.gz"
    _write_json_gz(top, {**category_maps(), "episodes": [], "dipp": record})
    return {**counts, "file": str(top)}
