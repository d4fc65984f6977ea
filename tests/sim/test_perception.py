"""The detector model's rates on a scripted scene: what it reports is what its settings say."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dipp.categories import NO_CATEGORY, category_index
from dipp.config import PerceptionConfig, SensorConfig
from dipp.sim.mesh import scene_mesh
from dipp.sim.perception import Detector, recall
from dipp.sim.scene import scene_from_dict
from dipp.sim.sensor import Sensor
from tests.conftest import box_room_dict

CHAIR, COUCH, BED, TV = (category_index(c) for c in ("chair", "couch", "bed", "tv"))
FRAMES = 1500


def _scene():
    """A chair 3 m ahead of the camera and a cabinet (a tv look-alike) beside it."""
    return scene_from_dict(box_room_dict(6.0, 4.0, objects=[
        {"category": "chair", "center": [4.0, 2.0], "size": [0.5, 0.5, 0.9]},
        {"category": "cabinet", "center": [4.0, 3.2], "size": [1.0, 0.45, 0.8]},
    ]))


@pytest.fixture(scope="module")
def frame():
    scene = _scene()
    sensor = Sensor(scene_mesh(scene), SensorConfig())
    obs = sensor.render(1.0, 2.0, 0.0)
    kinds = [o.category for o in scene.objects]
    return obs, kinds


def _frames(obs, kinds, cfg, seed=0, n=FRAMES):
    det = Detector(kinds, cfg, np.random.default_rng(seed))
    return [det.apply(obs["semantic"], obs["instance"], obs["depth"]) for _ in range(n)]


def test_measured_recall_matches_its_setting(frame):
    obs, kinds = frame
    mask = obs["instance"] == 0
    pixels, depth = int(mask.sum()), float(obs["depth"][mask].mean())
    assert pixels > 50
    for cfg in (PerceptionConfig(enabled=True, redraw_prob=1.0, confusion_prob=0.0, mask_edge_px=0),
                PerceptionConfig(enabled=True, redraw_prob=1.0, confusion_prob=0.0, mask_edge_px=0,
                                 size_half_px=120.0, distance_free_m=1.0)):
        want = float(recall(cfg, np.array([pixels]), np.array([depth]), obs["semantic"].shape[1])[0])
        got = np.mean([np.any(f[mask] == CHAIR) for f in _frames(obs, kinds, cfg)])
        assert abs(got - want) <= 0.05, (got, want)
    # smaller and farther is found less often
    assert recall(cfg, np.array([400]), np.array([2.0]), 160)[0] > recall(cfg, np.array([40]), np.array([2.0]), 160)[0]
    assert recall(cfg, np.array([400]), np.array([2.0]), 160)[0] > recall(cfg, np.array([400]), np.array([6.0]), 160)[0]


def test_flicker_keeps_the_rate_and_correlates_frames(frame):
    obs, kinds = frame
    mask = obs["instance"] == 0
    base = dict(enabled=True, confusion_prob=0.0, mask_edge_px=0, size_half_px=120.0)
    seen = {}
    for redraw in (1.0, 0.2):
        hits = np.array([np.any(f[mask] == CHAIR) for f in _frames(obs, kinds, PerceptionConfig(redraw_prob=redraw,
                                                                                                 **base))])
        seen[redraw] = (hits.mean(), np.mean(hits[1:] != hits[:-1]))
    assert abs(seen[1.0][0] - seen[0.2][0]) <= 0.08  # the per-frame recall does not depend on the flicker
    assert seen[0.2][1] < 0.6 * seen[1.0][1]  # but detections change far less often from frame to frame


def test_confusion_and_false_positive_rates(frame):
    obs, kinds = frame
    chair, cab = obs["instance"] == 0, obs["instance"] == 1
    cfg = PerceptionConfig(enabled=True, recall_max=1.0, size_half_px=0.0, distance_free_m=10.0, redraw_prob=1.0,
                           confusion_prob=0.2, false_positive_prob=0.1, fp_min_pixels=1, mask_edge_px=0)
    # drawn once per instance and episode: one frame from each of many detectors (episodes)
    frames = [_frames(obs, kinds, cfg, seed=k, n=1)[0] for k in range(FRAMES)]
    labels = [set(np.unique(f[chair]).tolist()) - {NO_CATEGORY} for f in frames]
    confused = np.mean([bool(lab & {COUCH, BED}) for lab in labels])
    assert abs(confused - 0.2) <= 0.05
    assert np.mean([CHAIR in lab for lab in labels]) == pytest.approx(1 - confused, abs=1e-9)
    fp = np.mean([np.any(f[cab] == TV) for f in frames])
    assert abs(fp - 0.1) <= 0.05
    off = dataclasses.replace(cfg, false_positive_prob=0.0)
    assert not any(np.any(f[cab] == TV) for f in _frames(obs, kinds, off, n=200))
    one = _frames(obs, kinds, cfg, seed=11, n=50)  # within an episode a mistaken piece stays mistaken
    assert len({bool(np.any(f[cab] == TV)) for f in one}) == 1


def test_masks_bleed_or_shrink_and_walls_keep_their_label(frame):
    obs, kinds = frame
    cfg = PerceptionConfig(enabled=True, recall_max=1.0, size_half_px=0.0, distance_free_m=10.0, confusion_prob=0.0,
                           false_positive_prob=0.0, mask_edge_px=1, redraw_prob=1.0)
    chair = obs["instance"] == 0
    sizes = {int(np.sum(f == CHAIR)) for f in _frames(obs, kinds, cfg, n=60)}
    assert min(sizes) < chair.sum() < max(sizes)  # shrunk in some frames, bled in others
    none = PerceptionConfig(enabled=True, recall_max=0.0)
    f = _frames(obs, kinds, none, n=1)[0]
    assert np.all(f == np.where(obs["instance"] >= 0, NO_CATEGORY, obs["semantic"]))


def test_same_seed_same_reports(frame):
    obs, kinds = frame
    a = _frames(obs, kinds, PerceptionConfig.detector(), seed=3, n=20)
    b = _frames(obs, kinds, PerceptionConfig.detector(), seed=3, n=20)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
