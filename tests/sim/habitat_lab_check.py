"""habitat-lab's own reader on a ``dipp export habitat`` folder. Run with the Python of a venv that
has habitat-lab (pinned in .ci/habitat-lab.txt), not the project's:

    python tests/sim/habitat_lab_check.py EXPORT_DIR DIPP_EPISODES.json.gz [--split val]

habitat-sim has no wheel for these machines, so its packages (habitat_sim, magnum, corrade) are
stood in for by inert modules whose every name is an empty placeholder, only so that habitat-lab
imports: nothing here simulates, renders or loads a scene. What is checked is that
``ObjectNavDatasetV1`` parses every exported file (the whole split, then each scene's file alone)
and that what it parsed matches the dipp episodes it came from: the episode count, categories, start
poses (through the frame rule of docs/habitat.md, written out again here), geodesic distances,
scene files, and each goal's object, position and view points as the files hold them.
Exits 1 with the first mismatches listed.
"""

from __future__ import annotations

import argparse
import gzip
import importlib.abc
import importlib.machinery
import json
import math
import os
import sys
import types

STOOD_IN = ("habitat_sim", "magnum", "corrade")
HM3D_NAMES = {"chair": "chair", "couch": "sofa", "potted_plant": "plant", "bed": "bed", "toilet": "toilet",
              "tv": "tv_monitor"}
HM3D_IDS = {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5}


class _Placeholder(type):
    """A class whose every attribute, call, item or union is itself (habitat-lab only names them)."""

    def __getattr__(cls, name):
        if name.startswith("__"):
            raise AttributeError(name)
        return _Placeholder(name, (), {})

    def __call__(cls, *args, **kwargs):
        return cls

    def __getitem__(cls, item):
        return cls

    def __or__(cls, other):
        return cls

    __ror__ = __or__


def _module_getattr(name):
    if name.startswith("__"):
        raise AttributeError(name)
    return _Placeholder(name, (), {})


class _StandIns(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path, target=None):
        if fullname.split(".")[0] in STOOD_IN:
            return importlib.machinery.ModuleSpec(fullname, self, is_package=True)
        return None

    def create_module(self, spec):
        module = types.ModuleType(spec.name)
        module.__path__ = []
        module.__getattr__ = _module_getattr
        return module

    def exec_module(self, module):
        pass


def habitat_pose(d: dict) -> tuple[list[float], list[float]]:
    """A dipp start (z up, [0, 0, sin(yaw/2), cos(yaw/2)]) in Habitat's frame: (x, y, z) -> (x, z, -y),
    and a turn of yaw - 90 degrees about +y."""
    x, y, z = (d["start_position"] + [0.0])[:3]
    q = d["start_rotation"]
    t = 2 * math.atan2(q[2], q[3]) - math.pi / 2
    return [x, z, -y], [0.0, math.sin(t / 2), 0.0, math.cos(t / 2)]


def close(a, b, tol=1e-6) -> bool:
    return len(a) == len(b) and all(abs(float(u) - float(v)) <= tol for u, v in zip(a, b))


def same_rotation(a, b) -> bool:
    return close(a, b) or close(a, [-v for v in b])


def read_gz(path: str) -> dict:
    with gzip.open(path, "rt") as f:
        return json.load(f)


def check(export: str, dipp_episodes: str, split: str) -> list[str]:
    from habitat.datasets.object_nav.object_nav_dataset import ObjectNavDatasetV1
    from omegaconf import OmegaConf

    def config(scenes):
        return OmegaConf.create({"type": "ObjectNav-v1", "split": split, "scenes_dir": export,
                                 "data_path": os.path.join(export, "objectnav", "{split}", "{split}.json.gz"),
                                 "content_scenes": scenes})

    bad: list[str] = []
    ours = {e["episode_id"]: e for e in read_gz(dipp_episodes)["episodes"]}
    data = ObjectNavDatasetV1(config(["*"]))
    scenes = ObjectNavDatasetV1.get_scenes_to_load(config(["*"]))
    content = os.path.join(export, "objectnav", split, "content")
    raw = []  # the files' episodes and goals, in the order habitat-lab read them (sorted scenes)
    for scene in scenes:
        doc = read_gz(os.path.join(content, f"{scene}.json.gz"))
        raw += [(e, doc["goals_by_category"]) for e in doc["episodes"]]
        alone = ObjectNavDatasetV1(config([scene]))
        if len(alone.episodes) != len(doc["episodes"]):
            bad.append(f"{scene}: read alone, {len(alone.episodes)} episodes, the file holds {len(doc['episodes'])}")
    if len(data.episodes) != len(ours) or len(raw) != len(ours):
        bad.append(f"habitat-lab read {len(data.episodes)} episodes, the files hold {len(raw)}, dipp's {len(ours)}")
    if data.category_to_task_category_id != HM3D_IDS or data.category_to_scene_annotation_category_id != HM3D_IDS:
        bad.append(f"category maps {data.category_to_task_category_id}, expected {HM3D_IDS}")
    views = 0
    for hab, (r, goals_by_category) in zip(data.episodes, raw):
        mine = ours.get(r["episode_id"])
        tag = f"episode {r['episode_id']}"
        if mine is None:
            bad.append(f"{tag}: not in {dipp_episodes}")
            continue
        position, rotation = habitat_pose(mine)
        stem = mine["scene_id"].removesuffix(".json")
        if hab.object_category != HM3D_NAMES[mine["object_category"]]:
            bad.append(f"{tag}: category {hab.object_category}, dipp's is {mine['object_category']}")
        if not close(hab.start_position, position) or not same_rotation(hab.start_rotation, rotation):
            bad.append(f"{tag}: start {hab.start_position} {hab.start_rotation}, expected {position} {rotation}")
        if not math.isclose(hab.info["geodesic_distance"], mine["info"]["geodesic_distance"]):
            bad.append(f"{tag}: geodesic_distance {hab.info['geodesic_distance']}, dipp's "
                       f"{mine['info']['geodesic_distance']}")
        glb = os.path.join(export, "scenes", stem, f"{stem}.glb")
        if hab.scene_id != glb or not all(os.path.isfile(glb.removesuffix(".glb") + s)
                                          for s in (".glb", ".semantic.glb", ".semantic.txt")):
            bad.append(f"{tag}: scene {hab.scene_id}, expected {glb} with its .semantic.glb and .semantic.txt")
        want = goals_by_category[f"{stem}.glb_{hab.object_category}"]
        if [g.object_id for g in hab.goals] != [g["object_id"] for g in want]:
            bad.append(f"{tag}: goals {[g.object_id for g in hab.goals]}, the file's "
                       f"{[g['object_id'] for g in want]}")
            continue
        for g, w in zip(hab.goals, want):
            got = [(v.agent_state.position, v.agent_state.rotation, v.iou) for v in g.view_points]
            exp = [(v["agent_state"]["position"], v["agent_state"]["rotation"], v["iou"]) for v in w["view_points"]]
            if not close(g.position, w["position"]) or len(got) != len(exp) or not all(
                    close(a[0], b[0]) and close(a[1], b[1]) and a[2] == b[2] for a, b in zip(got, exp)):
                bad.append(f"{tag}: goal {g.object_id}'s position or view points differ from the file's")
        if not any(g.view_points for g in hab.goals):
            bad.append(f"{tag}: no goal has a view point (Habitat could never count it a success)")
        views += sum(len(g.view_points) for g in hab.goals)
    print(f"habitat-lab {_version()}: ObjectNavDatasetV1 read {len(data.episodes)} episodes of {len(scenes)} scenes "
          f"({views} view points over the episodes' goals) from {export}; "
          f"{len(bad)} mismatch(es) with {os.path.basename(dipp_episodes)}")
    return bad


def _version() -> str:
    from importlib.metadata import version

    return version("habitat-lab")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("export")
    ap.add_argument("dipp_episodes")
    ap.add_argument("--split", default="val")
    args = ap.parse_args()
    sys.meta_path.insert(0, _StandIns())
    print(f"note: {', '.join(STOOD_IN)} are inert stand-in modules here, only so that habitat-lab imports; "
          "no simulator runs")
    bad = check(os.path.abspath(args.export), args.dipp_episodes, args.split)
    for line in bad[:20]:
        print("mismatch:", line)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
