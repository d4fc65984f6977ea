from __future__ import annotations

import pytest

from dipp.sim.procgen import generate_house
from dipp.sim.scene import SceneError, load_scene, save_scene, scene_from_dict
from dipp.sim.stats import GIBSON, format_stats, gibson_table, is_open_plan, scene_stats
from tests.conftest import box_room_dict


@pytest.fixture
def two_scenes(example_scene_path):
    """flat-2bed (6 rooms, 81 m², 5 doors of which living-kitchen is open-plan, 21 objects) and a
    4 m x 3 m living room with two chairs and a couch."""
    flat = load_scene(example_scene_path)
    chair = {"category": "chair", "size": [0.45, 0.45, 0.9]}
    box = scene_from_dict(box_room_dict(4.0, 3.0, [
        {**chair, "center": [1.0, 1.0]}, {**chair, "center": [3.0, 1.0]},
        {"category": "couch", "center": [2.0, 2.4], "size": [2.0, 0.8, 0.8]}]))
    return flat, box


def test_numbers_match_a_hand_count(two_scenes):
    s = scene_stats(two_scenes)
    assert s["houses"] == 2
    assert s["rooms_per_house"]["histogram"] == {1: 1, 6: 1}
    assert s["rooms_per_house"]["median"] == pytest.approx(3.5)
    rt = s["room_types"]
    assert (rt["living_room"]["count"], rt["living_room"]["houses"]) == (2, 1.0)
    assert rt["living_room"]["area"]["min"] == pytest.approx(12.0)
    assert rt["living_room"]["area"]["max"] == pytest.approx(5.5 * 4.6)
    assert (rt["bedroom"]["count"], rt["bedroom"]["houses"]) == (2, 0.5)
    assert rt["bedroom"]["area"]["median"] == pytest.approx((3.6 * 3 + 3.4 * 3) / 2)
    assert "office" not in rt and "dining_room" not in rt
    assert s["area_m2"]["min"] == pytest.approx(12.0)
    assert s["area_m2"]["max"] == pytest.approx(81.0)
    assert s["area_m2"]["median"] == pytest.approx(46.5)
    assert s["extent_m"]["min"] == pytest.approx(4.1)  # 4 m plus half a wall on each side
    assert s["extent_m"]["max"] == pytest.approx(9.1)
    assert s["doors_per_house"]["mean"] == pytest.approx(2.5)
    assert s["doors_per_house"]["open_plan_fraction"] == pytest.approx(1 / 5)
    assert (s["objects_per_house"]["min"], s["objects_per_house"]["max"]) == (3, 21)
    cats = s["categories"]
    assert cats["chair"] == {"mean_per_house": 2.5, "houses": 1.0}
    assert cats["couch"] == {"mean_per_house": 1.0, "houses": 1.0}
    assert cats["bed"] == {"mean_per_house": 1.0, "houses": 0.5}
    assert cats["sink"] == {"mean_per_house": 1.0, "houses": 0.5}
    assert cats["bathtub"] == {"mean_per_house": 0.5, "houses": 0.5}
    assert "cup" not in cats
    assert list(cats)[:6] == ["chair", "couch", "potted_plant", "bed", "toilet", "tv"]
    assert s["goal_presence"] == {"chair": 1.0, "couch": 1.0, "potted_plant": 0.5, "bed": 0.5, "toilet": 0.5,
                                  "tv": 0.5}
    assert s["goals_per_house"] == {2: 1, 6: 1}
    assert s["layouts"] == {}


def test_report_is_readable(two_scenes):
    text = format_stats(scene_stats(two_scenes))
    assert text.startswith("2 houses")
    assert "rooms per house: min 1.0, median 3.5, mean 3.5, max 6.0" in text
    assert "(20% open-plan)" in text
    bed = next(line for line in text.splitlines() if line.startswith("bed*"))
    assert bed.split()[1:] == ["1.00", "50.0%"]
    assert any(line.split()[:3] == ["6", "of", "6"] for line in text.splitlines())


def test_folders_files_and_scenes_give_the_same_stats(two_scenes, tmp_path):
    flat, box = two_scenes
    save_scene(flat, tmp_path / "flat.json")
    save_scene(box, tmp_path / "box.json")
    expected = scene_stats([flat, box])
    assert scene_stats(tmp_path) == expected
    assert scene_stats([tmp_path / "flat.json", tmp_path / "box.json"]) == expected


def test_generated_houses_report_their_layout():
    h = generate_house(3)
    s = scene_stats(h)
    assert s["layouts"] == {h.extras["generator"]["layout"]: 1}
    assert f"layouts: {h.extras['generator']['layout']} 1" in format_stats(s)


def test_open_plan_is_a_door_as_wide_as_the_border(two_scenes):
    flat, _ = two_scenes
    assert [is_open_plan(flat, d) for d in flat.doors] == [False, True, False, False, False]


def test_bad_input_is_refused(tmp_path):
    with pytest.raises(ValueError, match="no scenes"):
        scene_stats([])
    with pytest.raises(ValueError, match="no scene files"):
        scene_stats(tmp_path)
    (tmp_path / "bad.json").write_text('{"format": "dipp-scene/1"}')
    with pytest.raises(SceneError, match="bad.json: name"):
        scene_stats(tmp_path)


def test_quantiles_and_the_gibson_table_on_a_fixed_set():
    """Five box houses of 10, 20, 30, 40 and 100 m²: p10 and p90 interpolate linearly (numpy's rule)."""
    boxes = [scene_from_dict(box_room_dict(w, 2.0)) for w in (5.0, 10.0, 15.0, 20.0, 50.0)]
    s = scene_stats(boxes)
    a = s["area_m2"]
    assert (a["min"], a["median"], a["max"]) == pytest.approx((10.0, 30.0, 100.0))
    assert a["p10"] == pytest.approx(14.0) and a["p90"] == pytest.approx(76.0)
    assert s["rooms_per_house"]["p90"] == pytest.approx(1.0)
    lines = gibson_table(s)
    ours = next(line for line in lines if line.startswith("area m², these scenes")).split()[-4:]
    assert ours == ["14.0", "30.0", "76.0", "100.0"]
    train = next(line for line in lines if line.strip().startswith("Gibson train")).split()[-4:]
    assert [float(v) for v in train] == [GIBSON["train"]["area_m2"][q] for q in ("p10", "median", "p90", "max")]
    assert "beside Gibson" in format_stats(s)
