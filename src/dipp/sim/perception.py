"""A detector-realism model: what a learned detector does to the semantic image of real scans.

The simulator's semantic image is ground truth. ``Detector.apply`` turns it into what a trained
instance-segmentation model would report, with the errors that matter for ObjectNav (see
docs/perception.md for the numbers and why they were chosen):

- recall that falls with the object's apparent size and its distance: an instance with ``n``
  visible pixels (scaled to a 640-pixel-wide image, ``s = sqrt(n)``) at mean depth ``d`` is
  detected with ``recall_max * s² / (s² + size_half_px²) * exp(-max(0, d - distance_free_m) /
  distance_scale_m)``;
- temporal flicker: each instance keeps its detection draw from frame to frame and redraws it with
  ``redraw_prob`` per frame, so detections come and go over a few frames while the per-frame recall
  stays the formula's;
- confusion between look-alike goals (chair, couch, bed): with ``confusion_prob`` an instance is,
  for the whole episode, taken for another of the three (drawn once, when it is first seen: a
  detector that mistakes a piece from its appearance does so from every view);
- false positives on non-goal objects that look like a goal (``LOOKALIKES``: a tv cabinet, a
  dresser or an oven as a tv, a sink, a bathtub or a washing machine as a toilet, a vase as a
  potted plant, a desk or a nightstand as a chair): with ``false_positive_prob`` a look-alike is,
  for the whole episode, mistaken for that goal (drawn once, when first seen), and reported as it
  whenever its detection draw passes and it shows at least ``fp_min_pixels`` pixels;
- masks that bleed or shrink: each detection's mask grows into its surroundings (pixels of no
  other detection that lie behind it: the wall or floor beyond its silhouette) or shrinks at its
  edge by ``mask_edge_px`` pixels, either with p 0.5 per frame.

Pixels of no instance (walls, floor) keep their label; instances the detector misses read -1.
Every draw comes from the generator given at construction (one per episode), so a seeded episode
repeats exactly.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from dipp.categories import CATEGORIES, NO_CATEGORY, category_index
from dipp.config import PerceptionConfig

REFERENCE_WIDTH = 640  # apparent sizes are counted at Habitat's 640-pixel-wide image
CONFUSABLE = ("chair", "couch", "bed")
LOOKALIKES: dict[str, str] = {
    "cabinet": "tv", "dresser": "tv", "oven": "tv",
    "sink": "toilet", "bathtub": "toilet", "washing_machine": "toilet",
    "vase": "potted_plant",
    "desk": "chair", "nightstand": "chair",
}
_CONFUSABLE_IDX = np.array([category_index(c) for c in CONFUSABLE], dtype=np.int16)


def recall(cfg: PerceptionConfig, pixels: np.ndarray, depth: np.ndarray, width: int) -> np.ndarray:
    """The detection probability of instances with ``pixels`` visible pixels at mean ``depth`` (m) in
    an image ``width`` pixels wide (see the module docstring)."""
    s2 = np.asarray(pixels, dtype=float) * (REFERENCE_WIDTH / width) ** 2
    size = s2 / (s2 + cfg.size_half_px ** 2) if cfg.size_half_px > 0 else np.ones_like(s2)
    far = np.maximum(0.0, np.asarray(depth, dtype=float) - cfg.distance_free_m)
    return cfg.recall_max * size * np.exp(-far / cfg.distance_scale_m)


class Detector:
    """The detector of one episode: ``instance_kinds`` names the category or obstacle kind of each
    object index (``World.instance_categories``); ``rng`` draws everything."""

    def __init__(self, instance_kinds: Sequence[str], cfg: PerceptionConfig, rng: np.random.Generator):
        self.cfg, self.rng = cfg, rng
        kinds = list(instance_kinds)
        self._category = np.array([CATEGORIES.index(k) if k in CATEGORIES else NO_CATEGORY for k in kinds],
                                  dtype=np.int16)
        self._lookalike = np.array([category_index(LOOKALIKES[k]) if k in LOOKALIKES else NO_CATEGORY
                                    for k in kinds], dtype=np.int16)
        n = len(kinds)
        self._u = np.full(n, np.nan)  # persistent detection draw per instance (nan: not seen yet)
        self._v = np.full(n, np.nan)  # the episode's confusion / false-positive draw per instance

    def apply(self, semantic: np.ndarray, instance: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """The detector's semantic image for one frame (int16, -1 where nothing is reported)."""
        cfg, rng = self.cfg, self.rng
        semantic, instance, depth = np.asarray(semantic), np.asarray(instance), np.asarray(depth)
        counts = np.bincount(instance.ravel() + 1)[1:]
        ids = np.flatnonzero(counts)
        out = np.where(instance >= 0, NO_CATEGORY, semantic).astype(np.int16)
        if len(ids) == 0:
            return out
        if ids[-1] >= len(self._u):
            raise ValueError(f"Detector: instance {ids[-1]} beyond the {len(self._u)} instance kinds given")
        pixels = counts[ids]
        mean_depth = np.bincount(instance.ravel() + 1, weights=depth.ravel().astype(float))[1:][ids] / pixels
        # flicker: redraw the persistent draws of new instances and of a redraw_prob share of the rest
        new = np.isnan(self._v[ids])
        self._v[ids[new]] = rng.random(int(new.sum()))
        redraw = np.isnan(self._u[ids]) | (rng.random(len(ids)) < cfg.redraw_prob)
        self._u[ids[redraw]] = rng.random(int(redraw.sum()))
        u, v = self._u[ids], self._v[ids]
        cat, look = self._category[ids], self._lookalike[ids]
        label = np.full(len(ids), NO_CATEGORY, np.int16)
        hit = (cat >= 0) & (u < recall(cfg, pixels, mean_depth, instance.shape[1]))
        label[hit] = cat[hit]
        # look-alike goals: the share confusion_prob of detections becomes another of the group
        conf = hit & np.isin(cat, _CONFUSABLE_IDX) & (v < cfg.confusion_prob)
        if conf.any():
            pos = np.searchsorted(_CONFUSABLE_IDX, cat[conf])  # _CONFUSABLE_IDX is increasing
            step = 1 + (v[conf] < cfg.confusion_prob / 2)  # which of the other two, from the same draw
            label[conf] = _CONFUSABLE_IDX[(pos + step) % len(_CONFUSABLE_IDX)]
        # false positives: mistaken look-alikes, reported when their detection draw passes
        fp = (look >= 0) & (pixels >= cfg.fp_min_pixels) & (v < cfg.false_positive_prob) & (u < cfg.recall_max)
        label[fp] = look[fp]
        lut = np.full(int(ids[-1]) + 2, NO_CATEGORY, np.int16)  # last entry: instance -1
        lut[ids] = label
        inst_label = np.where(instance >= 0, lut[instance], NO_CATEGORY)
        out = np.where(instance >= 0, inst_label, out).astype(np.int16)
        k = cfg.mask_edge_px
        detected = ids[label >= 0]
        if k > 0 and len(detected):
            grow = np.zeros(int(ids[-1]) + 2, bool)
            grow[detected[rng.random(len(detected)) < 0.5]] = True
            size = 2 * k + 1
            shrinking = (inst_label >= 0) & ~grow[instance]
            if shrinking.any():  # a pixel survives when its whole window is its own instance
                keep = (ndimage.maximum_filter(instance, size=size, mode="nearest")
                        == ndimage.minimum_filter(instance, size=size, mode="nearest"))
                out[shrinking & ~keep] = NO_CATEGORY
            if grow[:-1].any():  # bleed: the label spreads onto what is behind the object, unclaimed
                src = np.where((inst_label >= 0) & grow[instance], inst_label, -1).astype(np.int16)
                spread = ndimage.maximum_filter(src, size=size, mode="nearest")
                near = ndimage.minimum_filter(np.where(src >= 0, depth, np.inf), size=size, mode="nearest")
                bleed = (spread >= 0) & (inst_label < 0) & (depth >= near)
                out[bleed] = spread[bleed]
        return out
