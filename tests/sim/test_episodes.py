import gzip
import json
import math

import numpy as np
import pytest

from dipp.geometry.grid import GridSpec
from dipp.sim.episodes import EpisodeError, generate_episodes, load_episodes, save_episodes
from dipp.sim.scene import load_scene
from dipp.sim.world import world_from_scene
from tests.conftest import EXAMPLE_SCENE


@pytest.fixture(scope="module")
def world():
    return world_from_scene(load_scene(EXAMPLE_SCENE))


def test_generated_episodes_meet_the_task_rules(world):
    eps = generate_episodes(world, "flat-2bed.json", 20, seed=3, map_size_cells=480)
    assert len(eps) == 20
    assert len({e.object_category for e in eps}) >= 4  # spread over the goals the house has
    for e in eps:
        assert world.is_navigable(*e.start_position)
        rc = world.grids.spec.world_to_cell(e.start_position)
        assert not world.success_zone(e.object_category)[rc[0], rc[1]]
        assert 1.0 <= e.geodesic_distance <= 30.0
        assert math.isclose(e.geodesic_distance, world.distance_to_goal(e.object_category)[rc[0], rc[1]],
                            abs_tol=1e-3)
        # the whole house lies in the agent's map window centred on the start
        win = GridSpec.centred(e.start_position, 0.05, 480)
        nav = world.grids.spec.cell_to_world(np.argwhere(world.grids.navigable))
        assert win.contains_cell(win.world_to_cell(nav)).all()


def test_same_seed_same_episodes(world):
    a = generate_episodes(world, "flat-2bed.json", 5, seed=1)
    b = generate_episodes(world, "flat-2bed.json", 5, seed=1)
    c = generate_episodes(world, "flat-2bed.json", 5, seed=2)
    assert a == b and a != c


def test_file_round_trip_in_habitat_layout(tmp_path, world):
    eps = generate_episodes(world, "flat-2bed.json", 4, seed=0)
    out = tmp_path / "eps" / "val.json.gz"
    save_episodes(out, eps, EXAMPLE_SCENE.parent)
    doc = json.loads(gzip.decompress(out.read_bytes()))
    e0 = doc["episodes"][0]
    assert {"episode_id", "scene_id", "start_position", "start_rotation", "object_category", "info"} <= set(e0)
    assert "geodesic_distance" in e0["info"]
    back = load_episodes(out)
    assert [b.episode_id for b in back] == [e.episode_id for e in eps]
    for b, e in zip(back, eps):
        assert np.allclose(b.start_position, e.start_position) and math.isclose(b.start_yaw, e.start_yaw,
                                                                                abs_tol=1e-9)
        assert b.scene_path == str(EXAMPLE_SCENE)


def test_start_not_navigable_is_refused_at_load(tmp_path, world):
    eps = generate_episodes(world, "flat-2bed.json", 1, seed=0)
    out = tmp_path / "bad.json.gz"
    save_episodes(out, eps, EXAMPLE_SCENE.parent)
    doc = json.loads(gzip.decompress(out.read_bytes()))
    doc["episodes"][0]["start_position"] = [4.4, 3.0, 0.0]  # in a wall
    out.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(EpisodeError, match=r"episodes\[0\].start_position"):
        load_episodes(out)
    doc["episodes"][0]["object_category"] = "sofa"
    out.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(EpisodeError, match="not a goal category"):
        load_episodes(out)


def test_no_goal_no_episode():
    from dipp.sim.scene import scene_from_dict
    from tests.conftest import box_room_dict

    w = world_from_scene(scene_from_dict(box_room_dict(objects=[
        {"category": "desk", "center": [1, 1], "size": [1, 0.6, 0.75]}])))
    assert generate_episodes(w, "box.json", 3, seed=0) == []
