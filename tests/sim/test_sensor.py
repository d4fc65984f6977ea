import math
import pickle

import numpy as np
import pytest

from dipp.categories import CATEGORIES, NO_CATEGORY, category_index
from dipp.config import SensorConfig
from dipp.sim.grid import scene_grids
from dipp.sim.mesh import KIND_FLOOR, SceneMesh, scene_mesh
from dipp.sim.scene import load_scene, scene_from_dict
from dipp.sim.sensor import Sensor
from tests.conftest import box_room_dict

CFG = SensorConfig(width=64, height=48)  # small frames: the geometry is the same at any size


def _pixel_dirs(sensor: Sensor, yaw: float) -> np.ndarray:
    """World direction of every pixel, scaled to unit forward component, from the intrinsics alone."""
    fx, fy, cx, cy = sensor.intrinsics
    h, w = sensor.cfg.height, sensor.cfg.width
    u, v = np.meshgrid(np.arange(w), np.arange(h))
    xc, yc = (u - cx) / fx, (v - cy) / fy
    fwd = np.array([math.cos(yaw), math.sin(yaw), 0.0])
    right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])
    down = np.array([0.0, 0.0, -1.0])
    return fwd + xc[..., None] * right + yc[..., None] * down


def _box_zdepth(origin, dirs, lo, hi) -> np.ndarray:
    """Ray parameter where rays from inside an axis-aligned box leave it; with a unit forward
    component that is the z-depth."""
    o = np.asarray(origin, float)
    with np.errstate(divide="ignore", invalid="ignore"):
        t_hi = (np.asarray(hi) - o) / dirs
        t_lo = (np.asarray(lo) - o) / dirs
    t = np.where(dirs > 0, t_hi, np.where(dirs < 0, t_lo, np.inf))
    return t.min(axis=-1)


def test_intrinsics():
    s = Sensor(scene_mesh(scene_from_dict(box_room_dict())), SensorConfig())
    fx, fy, cx, cy = s.intrinsics
    assert fx == fy == pytest.approx(80 / math.tan(math.radians(39.5)))
    assert (cx, cy) == (79.5, 59.5)


@pytest.mark.parametrize("pose", [(2.0, 2.0, 0.0), (2.0, 2.0, 0.7), (1.1, 2.9, 2.4), (3.2, 0.8, -1.9),
                                  (2.5, 1.5, math.pi / 2)])
def test_depth_is_analytic_z_depth_in_a_box_room(pose):
    scene = scene_from_dict(box_room_dict(4.0, 4.0))
    sensor = Sensor(scene_mesh(scene), CFG)
    x, y, yaw = pose
    obs = sensor.render(x, y, yaw)
    lo, hi = (0.05, 0.05, 0.0), (3.95, 3.95, 2.5)  # inner faces of walls 10 cm thick on the borders
    expected = np.clip(_box_zdepth((x, y, CFG.camera_height), _pixel_dirs(sensor, yaw), lo, hi),
                       CFG.min_depth, CFG.max_depth)
    assert obs["depth"].dtype == np.float32 and obs["depth"].shape == (48, 64)
    assert np.abs(obs["depth"] - expected).max() < 0.01
    assert (obs["semantic"] == NO_CATEGORY).all() and (obs["instance"] == -1).all()


def test_zdepth_is_constant_across_a_facing_wall():
    sensor = Sensor(scene_mesh(scene_from_dict(box_room_dict(4.0, 4.0))), SensorConfig())
    d = sensor.render(2.0, 2.0, 0.0)["depth"]
    # Rows 59/60 straddle the horizon; every column of them hits the east wall (x = 3.95) head on,
    # so z-depth is 1.95 m at the centre and at the image edges (Euclidean would reach 2.5 m).
    for row in (59, 60):
        assert np.allclose(d[row], 1.95, atol=0.01)
    assert np.allclose(d[59, [0, 40, 79, 80, 120, 159]], 1.95, atol=0.01)


def test_unprojected_pixels_lie_on_the_room_surfaces():
    sensor = Sensor(scene_mesh(scene_from_dict(box_room_dict(4.0, 3.0))), CFG)
    x, y, yaw = 1.3, 1.1, 0.9
    depth = sensor.render(x, y, yaw)["depth"]
    fx, fy, cx, cy = sensor.intrinsics
    v, u = np.mgrid[0:48, 0:64]
    ok = (depth > CFG.min_depth) & (depth < CFG.max_depth)
    z = depth[ok]
    xc, yc = (u[ok] - cx) / fx * z, (v[ok] - cy) / fy * z  # camera frame: x right, y down, z forward
    wx = x + z * math.cos(yaw) + xc * math.sin(yaw)
    wy = y + z * math.sin(yaw) - xc * math.cos(yaw)
    wz = CFG.camera_height - yc
    gap = np.min(np.abs(np.stack([wx - 0.05, wx - 3.95, wy - 0.05, wy - 2.95, wz, wz - 2.5])), axis=0)
    assert ok.mean() > 0.9 and gap.max() < 0.01


def test_semantic_and_instance_of_the_object_ahead():
    scene = scene_from_dict(box_room_dict(6.0, 4.0, objects=[
        {"category": "cabinet", "center": [1.0, 3.5], "size": [0.8, 0.4, 1.0]},
        {"category": "chair", "center": [3.0, 2.0], "size": [0.5, 0.5, 1.0]},
        {"category": "bed", "center": [4.5, 1.0], "size": [1.4, 1.2, 0.5]}]))
    sensor = Sensor(scene_mesh(scene), SensorConfig())
    obs = sensor.render(1.0, 2.0, 0.0)
    centre = (59, 79)
    assert obs["semantic"][centre] == category_index("chair")
    assert obs["instance"][centre] == 1
    assert obs["depth"][centre] == pytest.approx(3.0 - 0.25 - 1.0, abs=0.01)
    chair = obs["instance"] == 1
    assert (obs["semantic"][chair] == category_index("chair")).all()
    # Looking north-east the bed is in view and the cabinet (an obstacle kind) behind, to the left.
    obs2 = sensor.render(1.0, 2.0, math.radians(90))
    assert (obs2["instance"] == 0).any() and (obs2["semantic"][obs2["instance"] == 0] == NO_CATEGORY).all()
    obs3 = sensor.render(3.0, 3.2, math.radians(-60))
    assert (obs3["semantic"][obs3["instance"] == 2] == category_index("bed")).all()
    assert (obs3["instance"] == 2).sum() > 100
    assert obs["rgb"].dtype == np.uint8 and obs["rgb"].shape == (120, 160, 3)
    assert not np.array_equal(obs["rgb"][chair][0], obs["rgb"][~chair][0])


def test_depth_clipping_and_rays_that_hit_nothing():
    near = Sensor(scene_mesh(scene_from_dict(box_room_dict(4.0, 4.0))), CFG)
    d = near.render(3.65, 2.0, 0.0)["depth"]  # 0.3 m from the east wall
    assert d.min() == pytest.approx(CFG.min_depth) and d[24, 32] == pytest.approx(CFG.min_depth)
    far = Sensor(scene_mesh(scene_from_dict(box_room_dict(20.0, 20.0))), CFG)
    d = far.render(1.0, 10.0, 0.0)["depth"]
    assert d.max() == pytest.approx(CFG.max_depth) and (d[22:26] == CFG.max_depth).all()
    # A lone floor square: rays above the horizon leave the scene.
    v = np.array([[-9, -9, 0], [9, -9, 0], [9, 9, 0], [-9, 9, 0]], float)
    floor = SceneMesh(v, np.array([[0, 1, 2], [0, 2, 3]]), [-1, -1], [-1, -1], [KIND_FLOOR] * 2)
    obs = Sensor(floor, CFG).render(0.0, 0.0, 0.3)
    assert (obs["depth"][:24] == CFG.max_depth).all() and (obs["instance"] == -1).all()
    sky = obs["rgb"][:24].reshape(-1, 3)
    assert (sky == sky[0]).all() and sky[0].sum() < obs["rgb"][-1, 32].sum()  # one dark background


def _two_chair_scene():
    return scene_from_dict(box_room_dict(6.0, 4.0, objects=[
        {"category": "chair", "center": [3.0, 1.5], "size": [0.5, 0.5, 1.0]},
        {"category": "couch", "center": [3.0, 2.7], "size": [0.6, 1.2, 1.0]},
        {"category": "tv", "center": [5.7, 2.0], "size": [0.1, 1.0, 0.8], "elevation": 0.6}]))


def test_segmentation_noise_is_seeded_and_changes_labels():
    mesh = scene_mesh(_two_chair_scene())
    gt = Sensor(mesh, SensorConfig()).render(1.0, 2.0, 0.0)
    assert set(np.unique(gt["instance"])) == {-1, 0, 1, 2}
    noisy = Sensor(mesh, SensorConfig(seg_noise=True, seg_miss_prob=0.5, seg_confusion_prob=0.5,
                                      seg_erode_px=0))
    a = noisy.render(1.0, 2.0, 0.0, rng=np.random.default_rng(7))
    b = noisy.render(1.0, 2.0, 0.0, rng=np.random.default_rng(7))
    assert np.array_equal(a["semantic"], b["semantic"])
    assert np.array_equal(a["instance"], gt["instance"]) and np.array_equal(a["depth"], gt["depth"])
    # With miss + confusion = 1 every visible object loses its true label, whatever the seed.
    for seed in range(5):
        s = noisy.render(1.0, 2.0, 0.0, rng=np.random.default_rng(seed))["semantic"]
        for i in (0, 1, 2):
            mask = gt["instance"] == i
            labels = np.unique(s[mask])
            assert len(labels) == 1 and labels[0] != gt["semantic"][mask][0]
    seen = {tuple(noisy.render(1.0, 2.0, 0.0, rng=np.random.default_rng(seed))["semantic"][gt["instance"] >= 0][:1])
            for seed in range(20)}
    assert len(seen) > 2  # different seeds give different corruptions


def test_segmentation_erosion_and_defaults():
    mesh = scene_mesh(_two_chair_scene())
    gt = Sensor(mesh, SensorConfig()).render(1.0, 2.0, 0.0, rng=np.random.default_rng(0))
    eroded = Sensor(mesh, SensorConfig(seg_noise=True, seg_miss_prob=0.0, seg_confusion_prob=0.0,
                                       seg_erode_px=2)).render(1.0, 2.0, 0.0, rng=np.random.default_rng(0))
    for i in (0, 1):
        mask = gt["instance"] == i
        kept = mask & (eroded["semantic"] == gt["semantic"])
        assert 0 < kept.sum() < mask.sum()
        assert (eroded["semantic"][mask & ~kept] == NO_CATEGORY).all()
        rows, cols = np.nonzero(mask)
        # A pixel two rows inside the top edge of the mask survives; the edge row does not.
        top = rows.min()
        col = int(np.median(cols[rows == top]))
        assert eroded["semantic"][top, col] == NO_CATEGORY and kept[top + 2, col]
    with pytest.raises(ValueError, match="rng"):
        Sensor(mesh, SensorConfig(seg_noise=True)).render(1.0, 2.0, 0.0)


def test_pickle_and_config_errors():
    sensor = Sensor(scene_mesh(_two_chair_scene()), CFG)
    clone = pickle.loads(pickle.dumps(sensor))
    a, b = sensor.render(1.0, 2.0, 0.4), clone.render(1.0, 2.0, 0.4)
    assert all(np.array_equal(a[k], b[k]) for k in a)
    with pytest.raises(ValueError, match="hfov"):
        Sensor(sensor.mesh, SensorConfig(hfov_deg=200))
    with pytest.raises(ValueError, match="depth range"):
        Sensor(sensor.mesh, SensorConfig(min_depth=3.0, max_depth=2.0))
    with pytest.raises(ValueError, match="finite"):
        sensor.render(float("nan"), 0.0, 0.0)


def test_example_scene_smoke(example_scene_path):
    scene = load_scene(example_scene_path)
    grids = scene_grids(scene)
    rows, cols = np.nonzero(grids.navigable)
    rng = np.random.default_rng(3)
    sensor = Sensor(scene_mesh(scene), SensorConfig())
    seen = set()
    for k in rng.choice(len(rows), 8, replace=False):
        x, y = grids.spec.cell_to_world((rows[k], cols[k]))
        obs = sensor.render(float(x), float(y), float(rng.uniform(-math.pi, math.pi)))
        assert obs["rgb"].shape == (120, 160, 3) and obs["semantic"].dtype == np.int16
        assert obs["instance"].dtype == np.int32
        assert ((obs["depth"] >= 0.5) & (obs["depth"] <= 5.0)).all()
        assert obs["rgb"].std() > 5  # shaded, not flat
        seen |= set(np.unique(obs["semantic"]).tolist())
        cats = obs["semantic"][obs["instance"] >= 0]
        inst = obs["instance"][obs["instance"] >= 0]
        for i in np.unique(inst):  # each instance pixel carries its object's category
            o = scene.objects[i]
            want = category_index(o.category) if o.category in CATEGORIES else NO_CATEGORY
            assert (cats[inst == i] == want).all()
    assert len(seen - {-1}) >= 2
    big = Sensor(sensor.mesh, SensorConfig(width=640, height=480)).render(4.5, 3.7, 1.57)
    assert big["depth"].shape == (480, 640) and big["rgb"].shape == (480, 640, 3)
