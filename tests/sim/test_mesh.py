import time

import numpy as np
import pytest
import trimesh

from dipp.categories import CATEGORIES, NO_CATEGORY, category_index
from dipp.sim.mesh import (
    KIND_CEILING,
    KIND_FLOOR,
    KIND_OBJECT,
    KIND_WALL,
    SceneMesh,
    concatenate,
    prisms,
    scene_mesh,
    triangulate_polygon,
)
from dipp.sim.scene import load_scene, scene_from_dict
from dipp.sim.synthetic import grid_house
from tests.conftest import box_room_dict


def _volume(mesh: SceneMesh, faces: np.ndarray) -> float:
    """Signed volume of a closed part of the mesh (positive when its faces point outward)."""
    return trimesh.Trimesh(mesh.vertices, mesh.faces[faces], process=False).volume


def test_box_room_mesh_layout_and_winding():
    scene = scene_from_dict(box_room_dict(4.0, 3.0, objects=[
        {"category": "chair", "center": [2.0, 1.5], "size": [0.5, 0.4, 0.9], "yaw": 0.3},
        {"category": "cabinet", "center": [1.0, 1.0], "size": [0.6, 0.4, 1.0]},
        {"category": "cup", "center": [1.0, 1.0], "size": [0.1, 0.1, 0.1], "elevation": 1.0}]))
    m = scene_mesh(scene)
    kinds = np.bincount(m.face_kind, minlength=4)
    assert kinds[KIND_FLOOR] == 2 and kinds[KIND_CEILING] == 2  # a rectangle is two triangles
    assert kinds[KIND_WALL] == 4 * 12 and kinds[KIND_OBJECT] == 3 * 12
    assert m.num_instances == 3
    lo, hi = m.bounds()
    assert np.allclose(lo, [-0.05, -0.05, 0.0]) and np.allclose(hi, [4.05, 3.05, 2.5])

    n = m.face_normals()
    assert np.allclose(n[m.face_kind == KIND_FLOOR], [0, 0, 1])
    assert np.allclose(n[m.face_kind == KIND_CEILING], [0, 0, -1])
    for i, o in enumerate(scene.objects):
        faces = np.nonzero(m.face_instance == i)[0]
        assert len(faces) == 12
        assert _volume(m, faces) == pytest.approx(np.prod(o.size), rel=1e-9)  # closed and outward
        tri = m.vertices[m.faces[faces]]
        assert tri[..., 2].min() == pytest.approx(o.elevation) and tri[..., 2].max() == pytest.approx(o.top)
    assert set(m.face_category[m.face_instance == 0]) == {category_index("chair")}
    assert set(m.face_category[m.face_instance == 1]) == {NO_CATEGORY}  # obstacle-only kind
    assert set(m.face_category[m.face_instance == 2]) == {category_index("cup")}
    assert set(m.face_instance[m.face_kind != KIND_OBJECT]) == {-1}
    walls = np.nonzero(m.face_kind == KIND_WALL)[0]
    # Four closed wall boxes, each as long as its border plus a wall thickness (corners close).
    assert _volume(m, walls) == pytest.approx(2 * 4.1 * 0.1 * 2.5 + 2 * 3.1 * 0.1 * 2.5, rel=1e-9)


def test_example_scene_mesh(example_scene_path):
    scene = load_scene(example_scene_path)
    m = scene_mesh(scene)
    assert m.num_instances == len(scene.objects)
    for i, o in enumerate(scene.objects):
        cats = set(m.face_category[m.face_instance == i].tolist())
        assert cats == {category_index(o.category) if o.category in CATEGORIES else NO_CATEGORY}
    tri = m.triangles()
    ab, ac = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = np.linalg.norm(np.cross(ab, ac), axis=1) / 2
    assert area[m.face_kind == KIND_FLOOR].sum() == pytest.approx(scene.area(), rel=1e-9)
    assert area[m.face_kind == KIND_CEILING].sum() == pytest.approx(scene.area(), rel=1e-9)
    with pytest.raises(ValueError):
        m.vertices[0, 0] = 1.0  # read-only arrays: a frozen mesh stays what the sensor was built on


def test_twelve_room_house_is_fast():
    scene = scene_from_dict(grid_house(4, 3))
    scene_mesh(scene)  # warm caches of shapely and numpy
    t0 = time.perf_counter()
    m = scene_mesh(scene)
    dt = time.perf_counter() - t0
    assert m.num_instances == 24 and np.count_nonzero(m.face_kind == KIND_FLOOR) == 2 * 12
    assert dt < 0.5, f"scene_mesh took {dt * 1e3:.0f} ms on a 12-room house"


def test_prisms_accept_either_orientation_and_concatenate():
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    v1, f1 = prisms(square[None], 0.0, 2.0)
    v2, f2 = prisms(square[::-1][None], 0.0, 2.0)
    for v, f in ((v1, f1), (v2, f2)):
        assert trimesh.Trimesh(v, f, process=False).volume == pytest.approx(2.0)
    a = SceneMesh(v1, f1, np.full(12, -1), np.full(12, -1), np.full(12, KIND_WALL))
    b = SceneMesh(v2 + 5, f2, np.zeros(12), np.full(12, 3), np.full(12, KIND_OBJECT))
    c = concatenate([a, b])
    assert c.num_faces == 24 and c.num_instances == 1
    assert np.allclose(c.vertices[c.faces[12:]], b.vertices[b.faces])


def test_triangulate_concave_polygon():
    ell = np.array([[0, 0], [3, 0], [3, 1], [1, 1], [1, 3], [0, 3]], float)
    tri = triangulate_polygon(ell)
    ab, ac = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cross = ab[:, 0] * ac[:, 1] - ab[:, 1] * ac[:, 0]
    assert (cross > 0).all() and cross.sum() / 2 == pytest.approx(5.0)
    with pytest.raises(ValueError, match="self-intersecting"):
        triangulate_polygon(np.array([[0, 0], [1, 1], [1, 0], [0, 1]], float))


def test_scene_mesh_validation():
    v = np.zeros((3, 3))
    f = np.array([[0, 1, 2]])
    ok = dict(face_instance=[-1], face_category=[-1], face_kind=[0])
    with pytest.raises(ValueError, match="index vertices"):
        SceneMesh(v, np.array([[0, 1, 3]]), **ok)
    with pytest.raises(ValueError, match="face_kind"):
        SceneMesh(v, f, face_instance=[-1], face_category=[-1], face_kind=[7])
    with pytest.raises(ValueError, match="face_category"):
        SceneMesh(v, f, face_instance=[-1], face_category=[15], face_kind=[0])
    with pytest.raises(ValueError, match="shape"):
        SceneMesh(v[:, :2], f, **ok)
    m = SceneMesh(v, f, **ok)
    assert m.faces.dtype == np.int32 and m.face_category.dtype == np.int16 and m.face_kind.dtype == np.uint8
