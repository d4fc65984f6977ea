import json
import math

import numpy as np
import pytest
import trimesh

from dipp.categories import CH_OBSTACLE, NO_CATEGORY, category_channel, category_index
from dipp.config import SensorConfig
from dipp.geometry.grid import GridSpec, rasterize_polygon
from dipp.sim.grid import scene_grids
from dipp.sim.mesh import KIND_CEILING, KIND_FLOOR, KIND_OBJECT, KIND_WALL, SceneMesh, prisms, scene_mesh
from dipp.sim.mesh_import import (
    MeshImportError,
    band_faces,
    category_from_name,
    floor_level,
    load_glb,
    load_mesh,
    load_mesh_scene,
    load_ply,
    mesh_grids,
    rasterize_triangles,
    sidecar_path,
)
from dipp.sim.scene import scene_from_dict
from dipp.sim.sensor import Sensor
from tests.conftest import box_room_dict

# Object faces off the lattice of cell centres: files store float32, which would break ties either way.
CHAIR = {"category": "chair", "center": [2.51, 1.52], "size": [0.45, 0.45, 0.9]}
PLANT = {"category": "potted_plant", "center": [1.01, 2.38], "size": [0.4, 0.4, 1.1]}
SCENE = box_room_dict(4.0, 3.0, objects=[CHAIR, PLANT])  # the dipp scene the meshes below model


def _box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents, transform=trimesh.transformations.translation_matrix(centre))


def room_parts() -> list[tuple[str, trimesh.Trimesh]]:
    """The 4 m x 3 m room with a chair and a plant, built by hand (z up, floor at 0)."""
    floor = trimesh.Trimesh([[0, 0, 0], [4, 0, 0], [4, 3, 0], [0, 3, 0]], [[0, 1, 2], [0, 2, 3]], process=False)
    ceiling = trimesh.Trimesh(floor.vertices + [0, 0, 2.5], [[0, 2, 1], [0, 3, 2]], process=False)
    return [
        ("floor", floor), ("ceiling", ceiling),
        # walls 10 cm thick centred on the borders, long enough to close the corners
        ("wall_s", _box((4.1, 0.1, 2.5), (2, 0, 1.25))), ("wall_n", _box((4.1, 0.1, 2.5), (2, 3, 1.25))),
        ("wall_w", _box((0.1, 3.1, 2.5), (0, 1.5, 1.25))), ("wall_e", _box((0.1, 3.1, 2.5), (4, 1.5, 1.25))),
        ("chair", _box(CHAIR["size"], CHAIR["center"] + [CHAIR["size"][2] / 2])),
        ("potted_plant", _box(PLANT["size"], PLANT["center"] + [PLANT["size"][2] / 2])),
    ]


def write_ply(path, z_offset: float = 0.0, binary: bool = False) -> None:
    """PLY with a per-face object_id: chair 12, plant 40, ceiling 99 (unlabelled), rest -1. The ASCII
    file writes the floor as one quad to exercise polygon triangulation."""
    ids = {"chair": 12, "potted_plant": 40, "ceiling": 99}
    verts, faces = [], []
    for name, m in room_parts():
        base = len(verts)
        verts.extend((m.vertices + [0, 0, z_offset]).tolist())
        oid = ids.get(name, -1)
        if name == "floor" and not binary:
            faces.append(([base + 0, base + 1, base + 2, base + 3], oid))
        else:
            faces.extend(([base + int(i) for i in f], oid) for f in m.faces)
    header = ["ply", f"format {'binary_little_endian' if binary else 'ascii'} 1.0",
              f"element vertex {len(verts)}", "property float x", "property float y", "property float z",
              f"element face {len(faces)}", "property list uchar int vertex_indices", "property int object_id",
              "end_header"]
    if binary:
        rec = np.zeros(len(faces), np.dtype([("n", "u1"), ("v", "<i4", (3,)), ("id", "<i4")]))
        rec["n"] = 3
        rec["v"] = [f for f, _ in faces]
        rec["id"] = [oid for _, oid in faces]
        path.write_bytes(("\n".join(header) + "\n").encode() + np.asarray(verts, "<f4").tobytes() + rec.tobytes())
        return
    lines = header + [f"{x:.6f} {y:.6f} {z:.6f}" for x, y, z in verts]
    lines += [f"{len(f)} {' '.join(map(str, f))} {oid}" for f, oid in faces]
    path.write_text("\n".join(lines) + "\n")


def write_sidecar(path, objects: dict) -> None:
    path.write_text(json.dumps({"format": "dipp-mesh-objects/1", "objects": objects}))


# dipp (x, y, z) -> glTF (x, z, -y): the files below are Y-up as glTF prescribes.
Z_TO_Y_UP = np.array([[1, 0, 0, 0], [0, 0, 1, 0], [0, -1, 0, 0], [0, 0, 0, 1]], float)


def write_glb(path) -> None:
    scene = trimesh.Scene()
    names = {"chair": "chair_2", "potted_plant": "potted_plant.001"}
    for name, m in room_parts():
        m = m.copy()
        m.apply_transform(Z_TO_Y_UP)
        if name == "chair":  # nested: an empty "chair_2" node owns an unnamed seat mesh
            scene.graph.update(frame_to="chair_2", frame_from=scene.graph.base_frame, matrix=np.eye(4))
            scene.add_geometry(m, geom_name="Mesh.003", node_name="seat", parent_node_name="chair_2")
        else:
            scene.add_geometry(m, geom_name=names.get(name, name), node_name=names.get(name, name))
    path.write_bytes(scene.export(file_type="glb"))


def _iou(a, b) -> float:
    return float((a & b).sum() / max((a | b).sum(), 1))


def _check_against_scene(imported) -> None:
    """The imported room renders the chair ahead and grids like the equivalent dipp scene."""
    cats = imported.instance_categories
    assert sorted(cats) == ["chair", "potted_plant"]
    chair, plant = cats.index("chair"), cats.index("potted_plant")
    mesh = imported.mesh
    assert mesh.triangles()[..., 2].min() == pytest.approx(0.0, abs=1e-6)  # floor at z = 0
    obs = Sensor(mesh, SensorConfig()).render(1.0, 1.52, 0.0)
    assert obs["instance"][59, 79] == chair and obs["semantic"][59, 79] == category_index("chair")
    assert obs["depth"][59, 79] == pytest.approx(2.51 - 0.225 - 1.0, abs=0.01)
    assert (obs["instance"] == chair).sum() > 200

    scene = scene_from_dict(SCENE)
    gt = scene_grids(scene)
    got = mesh_grids(mesh, cats, spec=gt.spec)
    # The brief asks for IoU > 0.9; off cell-centre ties the two rasterisations agree exactly.
    assert _iou(got.navigable, gt.navigable) > 0.98
    assert _iou(got.free, gt.free) > 0.98
    assert _iou(got.instance_map == chair, gt.instance_map == 0) > 0.98
    assert _iou(got.instance_map == plant, gt.instance_map == 1) > 0.98
    for c in ("chair", "potted_plant"):
        ch = category_channel(c)
        assert _iou(got.semantic_map[ch] > 0, gt.semantic_map[ch] > 0) > 0.98
    assert _iou(got.semantic_map[CH_OBSTACLE] > 0, gt.semantic_map[CH_OBSTACLE] > 0) > 0.98


def test_ply_with_sidecar_round_trip(tmp_path):
    ply = tmp_path / "room.ply"
    write_ply(ply, z_offset=0.3)  # a scan whose floor is not at 0
    write_sidecar(sidecar_path(ply), {"12": "chair", "40": "potted_plant", "77": "tv"})
    imported = load_ply(ply)
    assert imported.instance_categories == ["chair", "potted_plant"]  # ordered by object id
    assert imported.instance_names == ["12", "40"] and imported.floor_offset == pytest.approx(0.3)
    m = imported.mesh
    kinds = np.bincount(m.face_kind, minlength=4)
    assert kinds[KIND_FLOOR] == 2 and kinds[KIND_CEILING] == 2 and kinds[KIND_WALL] == 4 * 12
    assert kinds[KIND_OBJECT] == 24
    assert set(m.face_category[m.face_instance == 1].tolist()) == {category_index("potted_plant")}
    assert set(m.face_category[m.face_instance == -1].tolist()) == {NO_CATEGORY}
    _check_against_scene(imported)
    assert load_mesh_scene(ply).instance_categories == imported.instance_categories
    binary = tmp_path / "room_bin.ply"
    write_ply(binary, binary=True)
    imported_bin = load_ply(binary, objects=sidecar_path(ply))
    assert imported_bin.mesh.num_faces == m.num_faces and imported_bin.floor_offset == pytest.approx(0.0)
    assert np.array_equal(imported_bin.mesh.face_instance, m.face_instance)


def test_glb_with_named_nodes(tmp_path):
    glb = tmp_path / "room.glb"
    write_glb(glb)
    imported = load_glb(glb)
    assert set(imported.instance_names) == {"chair_2", "potted_plant.001"}
    assert imported.floor_offset == pytest.approx(0.0, abs=1e-9)
    _check_against_scene(imported)
    # Read as Z-up, the same file lies on its side: the room's 3.1 m depth becomes its height.
    sideways = load_glb(glb, up="z")
    lo, hi = sideways.mesh.bounds()
    assert hi[2] - lo[2] == pytest.approx(3.1, abs=1e-6)


def test_scene_mesh_grids_match_scene_grids(example_scene_path):
    from dipp.sim.scene import load_scene

    scene = load_scene(example_scene_path)
    gt = scene_grids(scene)
    got = mesh_grids(scene_mesh(scene), [o.category for o in scene.objects], spec=gt.spec)
    for name in ("floor", "walls", "free", "navigable"):
        assert _iou(getattr(got, name), getattr(gt, name)) > 0.99, name
    assert (got.instance_map == gt.instance_map).mean() > 0.995
    assert got.semantic_map.shape == gt.semantic_map.shape and got.semantic_map.dtype == np.uint8


def test_import_errors_name_the_file_and_problem(tmp_path):
    ply = tmp_path / "scan.ply"
    write_ply(ply)
    with pytest.raises(MeshImportError, match=r"scan\.objects\.json.*missing object sidecar"):
        load_ply(ply)
    write_sidecar(sidecar_path(ply), {"12": "chair", "40": "spaceship"})
    with pytest.raises(MeshImportError, match=r"scan\.objects\.json.*'40'.*unknown category 'spaceship'"):
        load_ply(ply)
    write_sidecar(sidecar_path(ply), {"12": "chair"})
    with pytest.raises(MeshImportError, match=r"scan\.ply.*no 'label' property"):
        load_ply(ply, face_property="label")
    (tmp_path / "bad.objects.json").write_text('{"format": "other", "objects": {}}')
    with pytest.raises(MeshImportError, match="format must be"):
        load_ply(ply, objects=tmp_path / "bad.objects.json")
    with pytest.raises(MeshImportError, match="no such file"):
        load_glb(tmp_path / "missing.glb")
    with pytest.raises(MeshImportError, match="unsupported"):
        load_mesh(tmp_path / "scan.obj")
    with pytest.raises(MeshImportError, match="up must be"):
        load_ply(ply, up="x")
    imported = load_ply(ply)
    assert imported.instance_categories == ["chair"]  # id 40 has no sidecar entry: structure
    with pytest.raises(ValueError, match="instances"):
        mesh_grids(imported.mesh, [])


def test_category_from_name():
    assert category_from_name("chair") == "chair"
    assert category_from_name("chair_2") == "chair"
    assert category_from_name("potted_plant.001") == "potted_plant"
    assert category_from_name("Potted Plant") == "potted_plant"
    assert category_from_name("Cabinet.002_1") == "cabinet"
    assert category_from_name("wall_3") is None and category_from_name("Mesh.003") is None
    assert category_from_name("bed_frame") is None


def test_floor_level_ignores_stray_and_raised_surfaces():
    rng = np.random.default_rng(0)
    v, f = prisms(np.array([[[0, 0], [5, 0], [5, 5], [0, 5]]], float), -0.2, 0.12)  # floor slab, top 0.12
    table_v, table_f = prisms(np.array([[[1, 1], [3, 1], [3, 2], [1, 2]]], float), 0.7, 0.75)
    stray = np.array([[0, 0, -0.6], [0.1, 0, -0.6], [0, 0.1, -0.6]]) + rng.uniform(0, 1, (1, 3)) * [1, 1, 0]
    tri = np.concatenate([v[f], table_v[table_f], stray[None]])
    assert floor_level(tri) == pytest.approx(0.12)
    with pytest.raises(ValueError, match="no floor"):
        floor_level(np.array([[[0, 0, 0], [1, 0, 0], [0, 0, 1]]], float))


def test_rasterized_box_is_its_footprint():
    spec = GridSpec((0.0, 0.0), 0.05, (40, 40))
    corners = np.array([[0.31, 0.42], [1.22, 0.42], [1.22, 1.03], [0.31, 1.03]])
    want = rasterize_polygon(spec, corners)
    v, f = prisms(corners[None], 0.0, 1.0)
    tri = v[f]
    for faces in (slice(None), slice(4, 12)):  # whole box; sides only (its outline)
        r, c, _ = rasterize_triangles(spec, tri[faces])
        got = np.zeros(spec.shape, bool)
        got[r, c] = True
        if faces != slice(None):
            from scipy import ndimage

            got = ndimage.binary_fill_holes(got)
        assert np.array_equal(got, want)
    # A rotated box: the outline of its sides fills to the polygon's cells, give or take the
    # cells its edges graze.
    yaw = 0.6
    rot = np.array([[math.cos(yaw), -math.sin(yaw)], [math.sin(yaw), math.cos(yaw)]])
    rc = (corners - corners.mean(0)) @ rot.T + corners.mean(0)
    v, f = prisms(rc[None], 0.0, 1.0)
    r, c, _ = rasterize_triangles(spec, v[f])
    got = np.zeros(spec.shape, bool)
    got[r, c] = True
    assert _iou(got, rasterize_polygon(spec, rc)) > 0.9
    # A lone vertical panel is never lost.
    panel = np.array([[[0.5, 0.5, 0.0], [1.5, 0.5, 0.0], [1.5, 0.5, 1.0]]])
    r, c, _ = rasterize_triangles(spec, panel)
    assert len(set(zip(r.tolist(), c.tolist()))) >= 19


def test_band_faces_cut_large_slopes():
    ramp = np.array([[[0, 0, 0], [2, 0, 2], [2, 1, 2]], [[0, 0, 0], [2, 1, 2], [0, 1, 0]]], float)
    wall = np.array([[[3, 0, 0], [3, 1, 0], [3, 1, 2.5]]], float)
    tri = np.concatenate([ramp, wall])
    sub, src = band_faces(tri, 0.5, 1.0, 0.05)
    on_ramp = src < 2
    assert set(src.tolist()) == {0, 1, 2}
    x = sub[on_ramp][..., 0]
    assert x.min() > 0.5 - 0.1 and x.max() < 1.0 + 0.1  # z = x on the ramp
    assert np.array_equal(sub[~on_ramp], wall)  # a vertical face is kept whole
    mesh = SceneMesh(tri.reshape(-1, 3), np.arange(9).reshape(3, 3), [-1] * 3, [-1] * 3, [1] * 3)
    assert mesh.num_instances == 0
