import copy
import json

import pytest

from dipp.sim.scene import SceneError, load_scene, save_scene, scene_from_dict, scene_to_dict
from tests.conftest import box_room_dict


def test_round_trip(tmp_path, example_scene_path):
    scene = load_scene(example_scene_path)
    out = tmp_path / "s.json"
    save_scene(scene, out)
    again = load_scene(out)
    assert again == scene
    assert scene_to_dict(again) == scene_to_dict(scene)
    save_scene(again, tmp_path / "t.json")
    assert (tmp_path / "t.json").read_bytes() == out.read_bytes()


def test_defaults_for_optional_fields():
    s = scene_from_dict(box_room_dict())
    assert s.wall_height == 2.5 and s.wall_thickness == 0.1


def _mutated(d, fn):
    d = copy.deepcopy(d)
    fn(d)
    return d


CASES = [
    ("missing name", lambda d: d.pop("name"), "name"),
    ("wrong format", lambda d: d.update(format="dipp-scene/0"), "format"),
    ("unknown category", lambda d: d["objects"][0].update(category="unicorn"), "objects[0].category"),
    ("unknown room type", lambda d: d["rooms"][0].update(type="garage"), "rooms[0].type"),
    ("self-intersecting room", lambda d: d["rooms"][0].update(polygon=[[0, 3], [9, 4.4], [9, 3], [0, 4.4]]),
     "rooms[0].polygon"),
    ("door off the wall", lambda d: d["doors"][0].update(center=[2.5, 5.0]), "doors[0].center"),
    ("door too wide", lambda d: d["doors"][2].update(width=9.0), "doors[2].width"),
    ("door between rooms that do not touch", lambda d: d["doors"][0].update(rooms=["bed1", "kitchen"]),
     "doors[0].rooms"),
    ("unknown room in door", lambda d: d["doors"][0].update(rooms=["hall", "attic"]), "doors[0].rooms[1]"),
    ("object outside", lambda d: d["objects"][0].update(center=[20.0, 20.0]), "objects[0].center"),
    ("object in a wall", lambda d: d["objects"][0].update(center=[2.0, 4.4]), "objects[0].center"),
    ("objects overlap", lambda d: d["objects"][5].update(center=[7.2, 7.0]), "objects[5]"),
    ("size not 3 numbers", lambda d: d["objects"][0].update(size=[1, 2]), "objects[0].size"),
    ("negative size", lambda d: d["objects"][0].update(size=[1, -2, 1]), "objects[0].size"),
    ("unreachable room", lambda d: d.update(doors=[x for x in d["doors"] if "bath" not in x["rooms"]]), "doors"),
    ("overlapping rooms", lambda d: d["rooms"][1].update(polygon=[[0, 4.0], [5.5, 4.0], [5.5, 9], [0, 9]]),
     "rooms[1].polygon"),
    ("NaN", lambda d: d["objects"][0].update(yaw=float("nan")), "objects[0].yaw"),
]


@pytest.mark.parametrize("label,mutate,field", CASES, ids=[c[0] for c in CASES])
def test_validation_names_file_and_field(tmp_path, example_scene_dict, label, mutate, field):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(_mutated(example_scene_dict, mutate)))
    with pytest.raises(SceneError) as err:
        load_scene(bad)
    assert err.value.field_path == field, str(err.value)
    assert str(bad) in str(err.value)


def test_not_json_and_missing_file(tmp_path):
    p = tmp_path / "x.json"
    p.write_text("{nope")
    with pytest.raises(SceneError, match="not JSON"):
        load_scene(p)
    with pytest.raises(SceneError, match="no such file"):
        load_scene(tmp_path / "absent.json")


def test_stacked_objects_are_allowed():
    d = box_room_dict(objects=[
        {"category": "dining_table", "center": [2, 1.5], "size": [1.2, 0.8, 0.75]},
        {"category": "cup", "center": [2, 1.5], "size": [0.1, 0.1, 0.12], "elevation": 0.75}])
    s = scene_from_dict(d)
    assert s.objects[1].elevation == 0.75
