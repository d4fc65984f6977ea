"""Small scenes and a tiny build config shared by the data tests (a few seconds per build)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pytest

from dipp.config import DataConfig, ProcgenConfig
from dipp.data import build_dataset
from dipp.sim.procgen import generate_house
from dipp.sim.scene import save_scene, scene_from_dict
from tests.conftest import box_room_dict

SMALL_HOUSES = ProcgenConfig(min_rooms=3, max_rooms=5, min_area=40, max_area=80)
# 2 snapshots in the first 20 steps, one trajectory per shard: many shards, little driving.
TINY = replace(DataConfig(), snapshots_per_trajectory=2, snapshot_steps=(4, 20), trajectories_per_shard=1,
               val_fraction=0.25)


def chair_room() -> dict:
    """One 4 x 3 m room holding a chair and nothing else of the goal categories."""
    d = box_room_dict(objects=[{"category": "chair", "center": [3.0, 1.5], "size": [0.5, 0.5, 0.9]},
                               {"category": "desk", "center": [1.0, 0.6], "size": [1.2, 0.6, 0.75]}])
    d["name"] = "chair-room"
    return d


def write_scenes(folder: Path) -> Path:
    """Two small generated houses (seeds 0 and 3), the chair-only room and a room with no goal at all."""
    folder.mkdir(parents=True, exist_ok=True)
    for seed in (0, 3):
        scene = generate_house(seed, SMALL_HOUSES)
        save_scene(scene, folder / f"{scene.name}.json")
    save_scene(scene_from_dict(chair_room(), "chair-room"), folder / "chair-room.json")
    empty = box_room_dict(objects=[{"category": "desk", "center": [1.0, 0.6], "size": [1.2, 0.6, 0.75]}])
    empty["name"] = "no-goals"
    save_scene(scene_from_dict(empty, "no-goals"), folder / "no-goals.json")
    return folder


@pytest.fixture(scope="session")
def scenes_dir(tmp_path_factory) -> Path:
    return write_scenes(tmp_path_factory.mktemp("scenes"))


@pytest.fixture(scope="session")
def built(tmp_path_factory, scenes_dir):
    """One complete build (40 pairs), shared by the read-only tests."""
    out = tmp_path_factory.mktemp("pairs")
    return build_dataset(scenes_dir, out, 40, seed=3, cfg=TINY, progress=False)


# 2 snapshots of one goal per trajectory, no val split: 4 pairs are 2 one-trajectory shards
ONE_ROOM = replace(TINY, val_fraction=0.0)


def chair_room_dataset(root: Path, samples: int = 4):
    """A dataset of the chair-only room under ``root`` (scenes/, data/): (scenes folder, BuildResult)."""
    scenes = root / "scenes"
    scenes.mkdir(parents=True, exist_ok=True)
    save_scene(scene_from_dict(chair_room(), "chair-room"), scenes / "chair-room.json")
    return scenes, build_dataset(scenes, root / "data", samples, cfg=ONE_ROOM, progress=False)
