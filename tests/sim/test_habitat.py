"""Habitat interop: the frame conventions, a small export -> import round trip of val-v2, a
hand-made HM3D-style house with a Habitat episode file, and the import's one-line errors."""

from __future__ import annotations

import copy
import gzip
import json
import math
import subprocess
import sys

import numpy as np
import pytest
import trimesh

from dipp.eval.runner import evaluate
from dipp.sim.episodes import read_episode_file, save_episodes
from dipp.sim.habitat import (
    VIEW_RADIUS,
    export_habitat,
    from_habitat_position,
    habitat_rotation,
    to_habitat_position,
    yaw_from_habitat_rotation,
)
from dipp.sim.habitat_import import import_habitat, import_scene
from dipp.sim.hm3d import instance_colour, off_cell_centres, raw_to_dipp, read_semantic_txt, write_hm3d_scene
from dipp.sim.mesh_import import load_ply, read_sidecar
from dipp.sim.valsets import shipped
from dipp.sim.world import load_world
from dipp.validation import InputError

VAL_V2 = shipped("v2")


def _rotate(q, v):
    """v rotated by the [x, y, z, w] quaternion q."""
    u, w = np.asarray(q[:3]), q[3]
    v = np.asarray(v, float)
    return 2 * np.dot(u, v) * u + (w * w - np.dot(u, u)) * v + 2 * w * np.cross(u, v)


@pytest.mark.parametrize("yaw", [0.0, 0.5, math.pi / 2, 2.0, -2.9, math.pi])
def test_a_heading_turns_the_habitat_agent_the_same_way(yaw):
    q = habitat_rotation(yaw)
    forward = _rotate(q, [0.0, 0.0, -1.0])  # a Habitat agent at rest faces -z
    x, y, z = from_habitat_position(forward)
    assert (x, y, z) == pytest.approx((math.cos(yaw), math.sin(yaw), 0.0), abs=1e-12)
    assert math.remainder(yaw_from_habitat_rotation(q) - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
    up = from_habitat_position(_rotate(q, [0.0, 1.0, 0.0]))
    assert up == pytest.approx((0.0, 0.0, 1.0), abs=1e-12)


def test_positions_turn_about_x():
    assert to_habitat_position(1.0, 2.0, 3.0) == [1.0, 3.0, -2.0]
    assert from_habitat_position([1.0, 3.0, -2.0]) == (1.0, 2.0, 3.0)


def test_raw_names_map_to_dipp_categories():
    assert [raw_to_dipp(n) for n in ("sofa", "Office Chair", "plant", "tv_monitor", "TV", "chair 2", "toilet")] == [
        "couch", "chair", "potted_plant", "tv", "tv", "chair", "toilet"]
    assert raw_to_dipp("wall") is None and raw_to_dipp("lamp") is None
    assert raw_to_dipp("coffee table") == "coffee_table"


def _aligned(a, b):
    """Grid ``b`` (of an imported scene) cut to grid ``a``'s cells (the same lattice, another origin)."""
    dr, dc = (round((a.spec.origin[k] - b.spec.origin[k]) / a.spec.resolution) for k in (1, 0))
    return {k: getattr(b, k)[dr:dr + a.spec.shape[0], dc:dc + a.spec.shape[1]] for k in ("floor", "walls")}


@pytest.mark.parametrize("scene", ["proc-s2000-00010", "proc-s2000-00034"])
def test_a_wall_end_on_a_cell_centre_comes_back_on_its_side(scene, tmp_path):
    """Door jambs whose end the scene's grid puts a hair short of a cell centre (00010: 2.2749999999999995
    m) or, rounding, onto it (00034): the float32 export keeps the side, so the imported grid has the
    same walls and floor cell for cell; written without the grid's lattice, 00010's jamb gains a cell."""
    world = load_world(VAL_V2 / "scenes" / f"{scene}.json")

    def imported(folder, spec):
        stage = write_hm3d_scene(world.scene, world.mesh, tmp_path / folder, scene, spec)
        return load_world(import_scene(stage, {}, tmp_path / folder / "back").ply).grids

    for name, grid in _aligned(world.grids, imported("kept", world.grids.spec)).items():
        assert grid.shape == world.grids.spec.shape and np.array_equal(grid, getattr(world.grids, name)), name
    if scene == "proc-s2000-00010":
        assert not np.array_equal(_aligned(world.grids, imported("naive", None))["walls"], world.grids.walls)


def test_only_coordinates_next_to_a_cell_centre_move():
    spec = load_world(VAL_V2 / "scenes" / "proc-s2000-00010.json").grids.spec  # origin -0.55, 5 cm cells
    # a hair short of the centre at 2.275 m; past it (2.2750000000000004 m is, in cells, the centre
    # itself, as rasterize_polygon computes it); just past it; on it; mid-way between centres; 2 mm off
    xy = np.array([[2.2749999999999995, 2.2750000000000004], [2.2750000000000013, 2.275], [2.3, 2.277]])
    out = off_cell_centres(xy, spec)
    assert out[0, 0] == pytest.approx(2.275 - 5e-5, abs=1e-9) and out[0, 1] == xy[0, 1]
    assert out[1, 0] == pytest.approx(2.275 + 5e-5, abs=1e-9) and out[1, 1] == 2.275
    assert np.array_equal(out[2], xy[2]) and np.abs(out - xy).max() <= 5e-5 + 1e-9


# ------------------------------------------------------------------------------ val-v2, small
@pytest.fixture(scope="module")
def round_trip(tmp_path_factory):
    """The first val-v2 house's first four episodes exported and imported back."""
    root = tmp_path_factory.mktemp("habitat")
    eps, window = read_episode_file(VAL_V2 / "episodes.json.gz")
    eps = [e for e in eps if e.scene_id == eps[0].scene_id][:4]
    src = root / "src.json.gz"
    save_episodes(src, eps, VAL_V2 / "scenes", window)
    counts = export_habitat(src, root / "habitat", progress=False)
    imported = import_habitat(counts["file"], root / "habitat", root / "back", progress=False)
    return root, eps, counts, imported


def test_round_trip_keeps_the_episodes(round_trip):
    root, eps, counts, imported = round_trip
    assert counts["episodes"] == imported["episodes"] == len(eps) and not imported["skipped"]
    back, window = read_episode_file(root / "back" / "episodes.json.gz")
    assert window == {"size_cells": 1200, "resolution": 0.05}  # carried by the export's dipp record
    for a, b in zip(eps, back):
        assert (a.episode_id, a.object_category) == (b.episode_id, b.object_category)
        assert math.dist(a.start_position, b.start_position) < 0.01
        assert abs(math.remainder(a.start_yaw - b.start_yaw, 2 * math.pi)) < 1e-6
        assert b.geodesic_distance == pytest.approx(a.geodesic_distance, rel=0.02)
    # the same goal instances: HM3D instance id = dipp object index + 1
    orig = load_world(eps[0].scene_path)
    ply = load_ply(root / "back" / "scenes" / back[0].scene_id)
    for cat in {e.object_category for e in eps}:
        got = {int(ply.instance_names[i]) - 1 for i, c in enumerate(ply.instance_categories) if c == cat}
        assert got == set(orig.instance_ids(cat))


def test_export_is_habitat_objectnav_v1(round_trip):
    root, eps, counts, _ = round_trip
    top = json.loads(gzip.decompress((root / "habitat/objectnav/val/val.json.gz").read_bytes()))
    assert top["episodes"] == [] and top["category_to_task_category_id"]["sofa"] == 5
    assert top["category_to_task_category_id"] == top["category_to_scene_annotation_category_id"]
    stem = eps[0].scene_id.removesuffix(".json")
    doc = json.loads(gzip.decompress((root / f"habitat/objectnav/val/content/{stem}.json.gz").read_bytes()))
    world = load_world(eps[0].scene_path)
    for e, h in zip(eps, doc["episodes"]):
        assert h["scene_id"] == f"scenes/{stem}/{stem}.glb" and (root / "habitat" / h["scene_id"]).is_file()
        assert h["start_position"] == [e.start_position[0], 0.0, -e.start_position[1]]
        assert h["info"]["geodesic_distance"] == e.geodesic_distance
        goals = doc["goals_by_category"][f"{stem}.glb_{h['object_category']}"]
        assert [g["object_id"] - 1 for g in goals] == world.instance_ids(e.object_category)
    objects = read_semantic_txt(root / f"habitat/scenes/{stem}/{stem}.semantic.txt")
    assert len({o.colour for o in objects.values()}) == len(objects) and objects[1].colour == instance_colour(1)
    # view points: navigable, near the instance, facing it, with an IoU
    views = [(g, v) for gs in doc["goals_by_category"].values() for g in gs for v in g["view_points"]]
    assert len(views) == counts["view_points"] > 100
    for g, v in views:
        x, y, z = from_habitat_position(v["agent_state"]["position"])
        assert z == 0.0 and world.is_navigable(x, y) and 0.0 <= v["iou"] <= 1.0
        foot = np.argwhere(world.grids.instance_map == g["object_id"] - 1)
        nearest = np.min(np.linalg.norm(world.grids.spec.cell_to_world(foot) - [x, y], axis=1))
        assert nearest <= VIEW_RADIUS + 1e-6
        gx, gy, _ = from_habitat_position(g["position"])
        yaw = yaw_from_habitat_rotation(v["agent_state"]["rotation"])
        assert abs(math.remainder(yaw - math.atan2(gy - y, gx - x), 2 * math.pi)) < 1e-5
    assert max(v["iou"] for _, v in views) > 0.1


# ------------------------------------------------------------------------------ a hand-made house
# Three rooms in a row (dipp frame, z up), doors 0.9 m wide between them.
ROOMS = [(0.0, 4.0), (4.0, 7.0), (7.0, 10.0)]
DEPTH, WALL_H = 3.0, 2.5
# (id, raw name, region, centre x, y, size) of the furniture
FURNITURE = [(10, "sofa", 2, 8.8, 2.4, (1.8, 0.8, 0.8)), (11, "Office Chair", 1, 5.5, 2.5, (0.5, 0.5, 0.9)),
             (12, "chair", 0, 1.0, 2.5, (0.5, 0.5, 0.9)), (13, "lamp", 0, 3.5, 0.4, (0.3, 0.3, 1.6))]


def _box(lo, hi) -> trimesh.Trimesh:
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


def _quad(x0, x1, y0, y1, z, up=True) -> trimesh.Trimesh:
    faces = [[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]]
    return trimesh.Trimesh([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], faces, process=False)


def house_parts() -> list[tuple[int, str, int, trimesh.Trimesh]]:
    """(instance id, raw name, region, z-up mesh) of every part of the house."""
    parts = []
    for r, (x0, x1) in enumerate(ROOMS):
        parts.append((1 + r, "floor", r, _quad(x0, x1, 0, DEPTH, 0.0)))
        parts.append((4 + r, "ceiling", r, _quad(x0, x1, 0, DEPTH, WALL_H, up=False)))
    t = 0.05
    walls = [_box((-t, -t, 0), (10 + t, t, WALL_H)), _box((-t, DEPTH - t, 0), (10 + t, DEPTH + t, WALL_H)),
             _box((-t, -t, 0), (t, DEPTH + t, WALL_H)), _box((10 - t, -t, 0), (10 + t, DEPTH + t, WALL_H))]
    for x in (4.0, 7.0):  # inner walls with a door gap at y in [1.0, 1.9]
        walls += [_box((x - t, 0, 0), (x + t, 1.0, WALL_H)), _box((x - t, 1.9, 0), (x + t, DEPTH, WALL_H))]
    parts += [(7, "wall", 0, w) for w in walls]
    for oid, name, region, x, y, (w, d, h) in FURNITURE:
        parts.append((oid, name, region, _box((x - w / 2, y - d / 2, 0), (x + w / 2, y + d / 2, h))))
    return parts


def write_house(folder) -> None:
    """house.basis.glb, house.semantic.glb (vertex colours) and house.semantic.txt, y-up."""
    folder.mkdir(parents=True)
    to_y_up = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)
    stage, semantic, rows = trimesh.Scene(), trimesh.Scene(), {}
    for k, (oid, name, region, m) in enumerate(house_parts()):
        m = m.copy()
        m.apply_transform(to_y_up)
        m = trimesh.Trimesh(m.vertices[m.faces].reshape(-1, 3), np.arange(3 * len(m.faces)).reshape(-1, 3),
                            process=False)
        colour = instance_colour(oid)
        rgba = [int(colour[i:i + 2], 16) for i in (0, 2, 4)] + [255]
        semantic.add_geometry(trimesh.Trimesh(m.vertices, m.faces, vertex_colors=np.tile(rgba, (len(m.vertices), 1)),
                                              process=False), node_name=f"part{k}")
        stage.add_geometry(m, node_name=f"part{k}")
        rows[oid] = f'{oid},{colour},"{name}",{region}'
    (folder / "house.basis.glb").write_bytes(stage.export(file_type="glb"))
    (folder / "house.semantic.glb").write_bytes(semantic.export(file_type="glb"))
    (folder / "house.semantic.txt").write_text("HM3D Semantic Annotations\n" + "\n".join(rows.values()) + "\n")


def _goal(oid: int, category: str) -> dict:
    _, _, _, x, y, _ = next(f for f in FURNITURE if f[0] == oid)
    return {"position": to_habitat_position(x, y, 0.4), "radius": None, "object_id": oid, "object_category": category,
            "object_name": f"{category}_{oid}", "view_points": [
                {"agent_state": {"position": to_habitat_position(x - 1.0, y), "rotation": habitat_rotation(0.0)},
                 "iou": 0.3}]}


SCENE_ID = "data/scene_datasets/hand/house/house.basis.glb"
HABITAT_FILE = {
    "category_to_task_category_id": {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4, "sofa": 5},
    "category_to_scene_annotation_category_id": {"chair": 0, "bed": 1, "plant": 2, "toilet": 3, "tv_monitor": 4,
                                                 "sofa": 5},
    "episodes": [
        {"episode_id": 0, "scene_id": SCENE_ID, "start_position": to_habitat_position(1.0, 1.0),
         "start_rotation": habitat_rotation(0.0), "object_category": "sofa", "info": {"geodesic_distance": 7.0},
         "goals": []},
        {"episode_id": "1", "scene_id": SCENE_ID, "start_position": to_habitat_position(2.0, 1.5, 0.02),
         "start_rotation": habitat_rotation(math.pi / 2), "object_category": "chair", "goals": []}],
    "goals_by_category": {"house.basis.glb_sofa": [_goal(10, "sofa")], "house.basis.glb_chair": [_goal(11, "chair")]},
}


def _write_file(path, doc) -> None:
    path.write_bytes(gzip.compress(json.dumps(doc).encode()))


@pytest.fixture(scope="module")
def house(tmp_path_factory):
    root = tmp_path_factory.mktemp("hm3d")
    write_house(root / "scenes" / "hand" / "house")
    _write_file(root / "val.json.gz", HABITAT_FILE)
    return root


def test_hand_made_house_imports_and_runs_with_fbe(house, tmp_path):
    r = import_habitat(house / "val.json.gz", house / "scenes", tmp_path / "in", progress=False)
    assert (r["episodes"], r["scenes"], r["demoted"]) == (2, 1, 1)  # the unlisted chair in room 0
    assert read_sidecar(tmp_path / "in/scenes/house.objects.json") == {10: "couch", 11: "chair"}
    eps, _ = read_episode_file(r["file"])
    assert [(e.episode_id, e.object_category) for e in eps] == [("0", "couch"), ("1", "chair")]
    assert eps[0].start_position == pytest.approx((1.0, 1.0)) and eps[1].start_yaw == pytest.approx(math.pi / 2)
    world = load_world(eps[0].scene_path)
    assert world.instance_categories == ("couch", "chair")
    # the sofa's zone begins just inside the second door, 6 m along the floor from (1, 1); the office
    # chair's just beyond the first (the chair in the start room is no goal)
    assert 5.5 < eps[0].geodesic_distance < 6.5 and 1.5 < eps[1].geodesic_distance < 3.0
    s = evaluate("fbe", r["file"], tmp_path / "eval", progress=False, max_steps=300)
    assert s["n"] == 2 and s["n_errors"] == 0 and s["sr"] == 1.0


BAD = [  # (path into the file, new value, the field the error names)
    (("episodes",), {}, "episodes"),
    (("episodes", 0, "start_position"), [1.0, 0.0], "episodes[0].start_position"),
    (("episodes", 0, "start_position", 2), "x", "episodes[0].start_position[2]"),
    (("episodes", 0, "start_rotation"), [0.0, 0.0, 0.0, 0.5], "episodes[0].start_rotation"),
    (("episodes", 0, "start_rotation"), [0.7071068, 0.0, 0.0, 0.7071068], "episodes[0].start_rotation"),
    (("episodes", 0, "episode_id"), None, "episodes[0].episode_id"),
    (("episodes", 1, "episode_id"), 0, "episodes[1].episode_id"),
    (("episodes", 0, "scene_id"), "", "episodes[0].scene_id"),
    (("episodes", 0, "object_category"), 3, "episodes[0].object_category"),
    (("episodes", 0, "object_category"), "lamp", "episodes[0].object_category"),
    (("episodes", 0, "info", "geodesic_distance"), -1.0, "episodes[0].info.geodesic_distance"),
    (("episodes", 0, "goals"), "none", "episodes[0].goals"),
    (("goals_by_category",), [], "goals_by_category"),
    (("goals_by_category", "house.basis.glb_sofa"), {}, "goals_by_category.house.basis.glb_sofa"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "object_id"), "x",
     "goals_by_category.house.basis.glb_sofa[0].object_id"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "object_id"), 99,
     "goals_by_category.house.basis.glb_sofa[0].object_id"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "position"), None,
     "goals_by_category.house.basis.glb_sofa[0].position"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "view_points", 0, "agent_state", "rotation"), [0, 0, 1, 0],
     "goals_by_category.house.basis.glb_sofa[0].view_points[0].agent_state.rotation"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "view_points", 0, "iou"), 2.0,
     "goals_by_category.house.basis.glb_sofa[0].view_points[0].iou"),
    (("goals_by_category", "house.basis.glb_sofa", 0, "view_points", 0), [],
     "goals_by_category.house.basis.glb_sofa[0].view_points[0]"),
    (("category_to_task_category_id", "sofa"), "5", "category_to_task_category_id.sofa"),
    (("category_to_scene_annotation_category_id",), {"chair": 0}, "category_to_scene_annotation_category_id"),
]


def _mutated(doc, path, value):
    doc = copy.deepcopy(doc)
    d = doc
    for k in path[:-1]:
        d = d[k]
    d[path[-1]] = value
    return doc


@pytest.mark.parametrize("path,value,field", BAD, ids=[".".join(map(str, b[0])) + f"={b[1]!r}" for b in BAD])
def test_a_malformed_field_is_refused_in_one_line(house, tmp_path, path, value, field):
    bad = tmp_path / "bad.json.gz"
    _write_file(bad, _mutated(HABITAT_FILE, path, value))
    with pytest.raises(InputError) as e:
        import_habitat(bad, house / "scenes", tmp_path / "out", progress=False)
    assert e.value.field == field and e.value.source == str(bad) and "\n" not in str(e.value)


def test_a_missing_goal_entry_and_a_missing_map_are_refused(house, tmp_path):
    doc = copy.deepcopy(HABITAT_FILE)
    del doc["goals_by_category"]["house.basis.glb_chair"]
    del doc["category_to_scene_annotation_category_id"]
    bad = tmp_path / "bad.json.gz"
    _write_file(bad, doc)
    with pytest.raises(InputError, match="category_to_scene_annotation_category_id: missing"):
        import_habitat(bad, house / "scenes", tmp_path / "out", progress=False)
    doc["category_to_scene_annotation_category_id"] = HABITAT_FILE["category_to_scene_annotation_category_id"]
    _write_file(bad, doc)
    with pytest.raises(InputError, match=r"episodes\[1\].object_category: goals_by_category has no"):
        import_habitat(bad, house / "scenes", tmp_path / "out", progress=False)


def test_episodes_that_cannot_run_are_refused_or_left_out(house, tmp_path):
    doc = _mutated(HABITAT_FILE, ("episodes", 1, "start_position"), to_habitat_position(4.0, 0.5))  # in a wall
    doc["episodes"][0]["start_position"][1] = 2.6  # on a floor above
    bad = tmp_path / "bad.json.gz"
    _write_file(bad, doc)
    with pytest.raises(InputError, match=r"episodes\[0\].start_position: lies \+2.60 m off the floor.*2 episode"):
        import_habitat(bad, house / "scenes", tmp_path / "out", progress=False)
    doc["episodes"].append({**HABITAT_FILE["episodes"][0], "episode_id": "ok"})
    _write_file(bad, doc)
    r = import_habitat(bad, house / "scenes", tmp_path / "out", skip_invalid=True, progress=False)
    assert r["skipped"] == ["0", "1"] and r["episodes"] == 1


def test_the_command_line_says_one_line(house, tmp_path):
    bad = tmp_path / "bad.json.gz"
    _write_file(bad, _mutated(HABITAT_FILE, ("episodes", 0, "start_rotation"), [0, 0, 0, 0.5]))
    run = subprocess.run([sys.executable, "-m", "dipp.cli", "episodes", "import-habitat", "--episodes", str(bad),
                          "--scenes", str(house / "scenes"), "--out", str(tmp_path / "o")],
                         capture_output=True, text=True)
    assert run.returncode == 2
    assert run.stderr.strip().splitlines() == [
        f"error: {bad}: episodes[0].start_rotation: not a unit quaternion (|q| = 0.5)"]
