"""``dipp model quality``: a potential model's fields against their targets on a dataset's val pairs,
beside two references measured on the same pairs.

Per val pair (map m_t, goal g, targets [U_topo, U_nav], ground-truth nodes), the model is asked for
its fields at the decision setting the agents use (the sampler, steps, guidance and samples given)
and scored on the pair's grid:

- ``goal_hit``: the argmax of Û_nav lies within 0.5 m (geodesic) of the true success zone, i.e. where
  the true U_nav >= 1 - 0.5 / d_cutoff^nav (Eq. 4);
- ``goal_hit_chance``: the share of traversable cells (true U_topo > 0 or U_nav > 0) that pass the
  same test: the hit rate of a uniformly random pick;
- ``corr_topo`` / ``corr_nav``: Pearson correlation of each field with its target;
- ``node_recall`` / ``node_precision`` / ``peaks_per_map``: the peaks of Û_topo (local maxima >= 0.5,
  2 cells apart) against the ground-truth nodes at 1.5 m (paper Sec. V-A), both ways;
- ``node_recall_seen`` / ``node_recall_unseen``: that recall for the ground-truth nodes on explored
  cells and for those beyond (``gt_nodes_seen_fraction`` of them are seen);
- ``node_pr``: the same at each peak height in ``NODE_THRESHOLDS`` (recall rises and precision falls as
  lower peaks count), and ``node_recall_at_precision``: the best recall among those heights whose
  precision is at least ``MIN_NODE_PRECISION``, with the height that gives it;
- ``goal_auc_off_map``: where the goal is not yet on the map, how Û_nav ranks the cells near the
  success zone against the other unseen traversable cells (the area under the ROC curve: 0.5 is a
  field that knows nothing of where the goal is, 1 one that ranks every near cell first). The argmax
  hit rewards only a committed guess; this reads the whole field's ordering of the unseen house,
  which is what an agent following the field's direction uses;
- ``seconds_per_decision``: wall time of one call (one map; one thread unless told otherwise).

Every figure is also given split by whether the goal is on the map (any cell of the goal's category
channel marked): ``on_map`` / ``off_map``, and flat as ``goal_hit_on_map``, ``goal_hit_off_map``,
``goal_hit_off_map_chance``. Off the map, a hit is the learned prior at work.

References on the same pairs:
- ``chance``: the random pick above (its goal hit is the chance rate; it has no fields);
- ``hand_rule``: when the goal is on the map, the seen free cell within 1 m of the goal's marks with
  the most clearance from obstacles (a random traversable cell when there is none); otherwise a random
  traversable cell. A random pick is scored by its expected hit rate (the chance rate), not a draw;
- ``unseen_chance``: a random traversable cell not yet explored, scored the same way. It is
  privileged (it knows the house's true extent beyond the map, which no model sees) and blind to the
  goal: off the map, it is what knowing where the house goes on would give without any room prior,
  a scale for ``goal_hit_off_map``;
- ``near_seen``: for ``goal_auc_off_map``, the unseen cells ranked by how close they are to the
  explored area (nearest first), a frontier explorer's order, blind to the goal;
- ``target_field``: the peaks of the true U_topo scored like Û_topo's: the most the peak readout can
  recall at each height;
- ``room_type`` / ``goal_room`` (with the scene folder the dataset was built from, ``--scenes``): off the
  map, a guess handed the unseen rooms' types, or which room holds the goal (``dipp.eval.room_prior``):
  what a room prior could give, a scale for ``goal_hit_off_map`` and ``goal_auc_off_map``.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from scipy import ndimage
from skimage.feature import peak_local_max

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, category_channel, goal_on_map
from dipp.config import PotentialsConfig
from dipp.eval.field_scores import near_zone, pearson, ranking_auc, traversable
from dipp.eval.layout_quality import LayoutStats, fit_layout_stats, layout_lines, score_layout, summarize_layout
from dipp.eval.metrics import node_recall

HAND_RULE_RADIUS_M = 1.0  # the hand rule looks this far from the goal's marks
PEAK_THRESHOLD = 0.5  # Û_topo peaks at least this high count as nodes
PEAK_MIN_DISTANCE = 2  # cells between peaks
NODE_THRESHOLDS = (0.01, 0.02, 0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9)  # peak heights of the sweep
MIN_NODE_PRECISION = 0.6  # the precision the sweep's recall is read at
LAYOUT_FIT_PAIRS = 2000  # training pairs the map-free layout references are counted over


# ------------------------------------------------------------------------------------ per pair
def hand_rule_pick(map_: np.ndarray, goal: int, metres_per_cell: float,
                   radius_m: float = HAND_RULE_RADIUS_M) -> tuple[int, int] | None:
    """The seen free cell within ``radius_m`` of the goal's marks with the most clearance from obstacles,
    or None when the goal is not on the map or no seen free cell is that near."""
    m = np.asarray(map_)
    marks = m[category_channel(int(goal))] > 0
    if not marks.any():
        return None
    obstacle = m[CH_OBSTACLE] > 0
    free = (m[CH_EXPLORED] > 0) & ~obstacle & ~marks
    near = ndimage.distance_transform_edt(~marks) * metres_per_cell <= radius_m
    candidates = free & near
    if not candidates.any():
        return None
    clearance = ndimage.distance_transform_edt(~obstacle)
    score = np.where(candidates, clearance, -1.0)
    r, c = np.unravel_index(int(np.argmax(score)), score.shape)
    return int(r), int(c)


def peaks(field: np.ndarray, threshold: float = PEAK_THRESHOLD) -> np.ndarray:
    return peak_local_max(field, min_distance=PEAK_MIN_DISTANCE, threshold_abs=threshold, exclude_border=False)


def node_counts(field: np.ndarray, gt_m: np.ndarray, metres_per_cell: float,
                thresholds: Sequence[float] = NODE_THRESHOLDS) -> list[tuple[float, float, int]]:
    """(ground-truth nodes recalled, peaks near a ground-truth node, peaks) at each peak height.

    The peaks are found once at the lowest height and cut at each higher one: a peak is removed only
    by a higher one within the minimum distance, so this is the set ``peaks(field, t)`` finds."""
    rc = peaks(field, min(thresholds))
    values = field[rc[:, 0], rc[:, 1]] if len(rc) else np.zeros(0)
    out = []
    for t in thresholds:
        pred = rc[values >= t] * metres_per_cell
        recalled = node_recall(gt_m, pred) * len(gt_m) if len(gt_m) else 0.0
        precise = node_recall(pred, gt_m) * len(pred) if len(pred) and len(gt_m) else 0.0
        out.append((recalled, precise, len(pred)))
    return out


def score_pair(topo: np.ndarray, nav: np.ndarray, item: dict[str, Any], metres_per_cell: float,
               cutoff_nav: float) -> dict[str, Any]:
    """The model's figures on one pair, with the chance and hand-rule goal hits on the same pair."""
    target = np.asarray(item["target"])
    near, trav = near_zone(target[1], cutoff_nav), traversable(target)
    chance = float(near[trav].mean()) if trav.any() else 0.0
    unseen = trav & ~(np.asarray(item["map"])[CH_EXPLORED] > 0)
    r, c = np.unravel_index(int(np.argmax(nav)), nav.shape)
    pick = hand_rule_pick(item["map"], int(item["goal"]), metres_per_cell)
    gt = np.asarray(item["nodes"], dtype=float).reshape(-1, 2) * metres_per_cell
    pred = peaks(topo) * metres_per_cell
    on_map = goal_on_map(item["map"], int(item["goal"]))
    explored = np.asarray(item["map"])[CH_EXPLORED] > 0
    cells = np.clip(np.rint(gt / metres_per_cell).astype(int), 0, np.array(explored.shape) - 1)
    seen_nodes = explored[cells[:, 0], cells[:, 1]] if len(gt) else np.zeros(0, bool)
    auc = auc_near_seen = float("nan")
    if not on_map and explored.any():  # the prior's ordering of the unseen house
        auc = ranking_auc(nav, near, unseen)
        auc_near_seen = ranking_auc(-ndimage.distance_transform_edt(~explored), near, unseen)
    return {"on_map": on_map, "hit": bool(near[r, c]), "chance": chance,
            "hand_rule_hit": chance if pick is None else float(near[pick]),
            "unseen_hit": float(near[unseen].mean()) if unseen.any() else chance,
            "corr_topo": pearson(topo, target[0]), "corr_nav": pearson(nav, target[1]),
            "gt_nodes": len(gt), "peaks": len(pred),
            "recalled": node_recall(gt, pred) * len(gt) if len(gt) else 0.0,
            "gt_nodes_seen": int(seen_nodes.sum()),
            "recalled_seen": node_recall(gt[seen_nodes], pred) * int(seen_nodes.sum()) if seen_nodes.any() else 0.0,
            "precise": node_recall(pred, gt) * len(pred) if len(pred) and len(gt) else 0.0,
            "node_counts": node_counts(topo, gt, metres_per_cell),
            "target_node_counts": node_counts(target[0], gt, metres_per_cell),
            "goal_auc": auc, "near_seen_auc": auc_near_seen}


# ------------------------------------------------------------------------------------- summary
def _nanmean(values: Sequence[float]) -> float | None:
    x = np.asarray(values, dtype=float)
    x = x[np.isfinite(x)]
    return float(x.mean()) if len(x) else None


def summarize_pairs(rows: Sequence[dict[str, Any]], seconds: Sequence[float] = ()) -> dict[str, Any]:
    """The figures of a set of scored pairs (score_pair's rows): the model's, then the references'."""
    if not rows:
        return {"pairs": 0}
    gt, n_peaks = sum(r["gt_nodes"] for r in rows), sum(r["peaks"] for r in rows)
    return {
        "pairs": len(rows),
        "goal_hit": _nanmean([r["hit"] for r in rows]), "goal_hit_chance": _nanmean([r["chance"] for r in rows]),
        "corr_topo": _nanmean([r["corr_topo"] for r in rows]), "corr_nav": _nanmean([r["corr_nav"] for r in rows]),
        "node_recall": sum(r["recalled"] for r in rows) / gt if gt else None,
        **_seen_split(rows),
        "node_precision": sum(r["precise"] for r in rows) / n_peaks if n_peaks else None,
        "peaks_per_map": n_peaks / len(rows), "gt_nodes_per_map": gt / len(rows),
        **node_sweep(rows, "node_counts"),
        "goal_auc_off_map": _nanmean([r["goal_auc"] for r in rows]),
        "seconds_per_decision": float(np.mean(seconds)) if len(seconds) else None,
    }


def _seen_split(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Node Recall of the ground-truth nodes on explored cells and of those beyond them (the prior's part)."""
    gt, seen = sum(r["gt_nodes"] for r in rows), sum(r.get("gt_nodes_seen", 0) for r in rows)
    rec, rec_seen = sum(r["recalled"] for r in rows), sum(r.get("recalled_seen", 0.0) for r in rows)
    return {"node_recall_seen": rec_seen / seen if seen else None,
            "node_recall_unseen": (rec - rec_seen) / (gt - seen) if gt > seen else None,
            "gt_nodes_seen_fraction": seen / gt if gt else None}


def node_sweep(rows: Sequence[dict[str, Any]], key: str, thresholds: Sequence[float] = NODE_THRESHOLDS,
               min_precision: float = MIN_NODE_PRECISION) -> dict[str, Any]:
    """``node_pr`` (recall, precision and peaks per map at each peak height, pooled over the pairs) and
    ``node_recall_at_precision`` (the best recall whose precision is at least ``min_precision``)."""
    gt = sum(r["gt_nodes"] for r in rows)
    curve = []
    for i, t in enumerate(thresholds):
        recalled = sum(r[key][i][0] for r in rows)
        precise = sum(r[key][i][1] for r in rows)
        n = sum(r[key][i][2] for r in rows)
        curve.append({"threshold": t, "node_recall": recalled / gt if gt else None,
                      "node_precision": precise / n if n else None,
                      "peaks_per_map": n / len(rows) if rows else None})
    ok = [c for c in curve if c["node_recall"] is not None and c["node_precision"] is not None
          and c["node_precision"] >= min_precision]
    best = max(ok, key=lambda c: (c["node_recall"], c["threshold"])) if ok else None
    at = {"min_precision": min_precision, "threshold": None, "node_recall": None, "node_precision": None}
    if best is not None:
        at.update(threshold=best["threshold"], node_recall=best["node_recall"], node_precision=best["node_precision"])
    return {"node_pr": curve, "node_recall_at_precision": at}


def _reference(rows: Sequence[dict[str, Any]], hit_key: str) -> dict[str, Any]:
    """A reference's figures: only its goal hits are defined (it produces no fields)."""
    def rate(sub):
        return _nanmean([r[hit_key] for r in sub]) if sub else None

    on = [r for r in rows if r["on_map"]]
    off = [r for r in rows if not r["on_map"]]
    return {"goal_hit": rate(rows), "goal_hit_on_map": rate(on), "goal_hit_off_map": rate(off),
            "pairs": len(rows), "corr_topo": None, "corr_nav": None, "node_recall": None, "node_precision": None,
            "peaks_per_map": None, "seconds_per_decision": None}


def summarize(rows: Sequence[dict[str, Any]], seconds: Sequence[float]) -> dict[str, Any]:
    """Overall figures, the on-map / off-map split (flat and nested) and the two references."""
    on = [i for i, r in enumerate(rows) if r["on_map"]]
    off = [i for i, r in enumerate(rows) if not r["on_map"]]
    whole = summarize_pairs(rows, seconds)
    split = {name: summarize_pairs([rows[i] for i in idx], [seconds[i] for i in idx] if seconds else ())
             for name, idx in (("on_map", on), ("off_map", off))}
    return {**whole,
            "goal_hit_on_map": split["on_map"].get("goal_hit"), "goal_hit_off_map": split["off_map"].get("goal_hit"),
            "goal_hit_on_map_chance": split["on_map"].get("goal_hit_chance"),
            "goal_hit_off_map_chance": split["off_map"].get("goal_hit_chance"),
            "on_map_fraction": len(on) / len(rows) if rows else None,
            **split,
            **({"layout": layout} if (layout := summarize_layout(rows)) is not None else {}),
            "references": {"chance": {**_reference(rows, "chance"),
                                      "goal_auc_off_map": 0.5 if off else None},
                           "hand_rule": _reference(rows, "hand_rule_hit"),
                           "unseen_chance": _reference(rows, "unseen_hit"),
                           "near_seen": {"goal_auc_off_map": _nanmean([r["near_seen_auc"] for r in rows]),
                                         "pairs": len(off)},
                           "target_field": {"pairs": len(rows), **node_sweep(rows, "target_node_counts")},
                           **_room_references([rows[i] for i in off])}}


def _room_references(off: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """The privileged room references' off-map figures, where the pairs were scored with them."""
    if not off or "room_type_hit" not in off[0]:
        return {}
    out = {}
    for name in ("room_type", "goal_room"):
        out[name] = {"goal_hit_off_map": _nanmean([r[f"{name}_hit"] for r in off]),
                     "goal_hit_off_map_room_mean": _nanmean([r[f"{name}_room_mean"] for r in off]),
                     "no_room": _nanmean([r[f"{name}_no_room"] for r in off]), "pairs": len(off)}
    out["room_type"]["goal_auc_off_map"] = _nanmean([r["room_type_auc"] for r in off])
    out["goal_room"]["goal_room_unseen"] = _nanmean([r["goal_room_unseen"] for r in off])
    return out


# ------------------------------------------------------------------------------------------ run
def pair_indices(n_total: int, n: int) -> np.ndarray:
    """``n`` val pairs spread evenly over the split (all of them when n >= n_total)."""
    return np.unique(np.linspace(0, n_total - 1, min(n, n_total)).round().astype(int))


def evaluate_model(predict: Callable[[Any, int, int], tuple], dataset, n: int,
                   metres_per_cell: float, cutoff_nav: float | None = None,
                   progress: Callable[[int, int], None] | None = None,
                   off_map_references: Callable[[dict[str, Any], int, float], dict[str, Any]] | None = None,
                   layout_stats: LayoutStats | None = None) -> dict[str, Any]:
    """Score ``predict(map, goal, k) -> (topo, nav)`` (fields on the pair's grid; k the pair's number,
    for seeding) on ``n`` of ``dataset``'s pairs. ``off_map_references(item, i, fallback)`` adds to the
    row of each pair whose goal is not on the map (``dipp.eval.room_prior.RoomReferences``; ``i`` the
    dataset index, ``fallback`` the pair's unseen chance). With ``layout_stats`` (pairs with room
    rasters), the room-type figures (``dipp.eval.layout_quality``) of the distance prior and, where
    ``predict`` returns a third item {"rooms", "nav_all"}, of the model's imagined layout."""
    cutoff = PotentialsConfig().cutoff_nav if cutoff_nav is None else cutoff_nav
    rows, seconds = [], []
    idx = pair_indices(len(dataset), n)
    for k, i in enumerate(idx):
        item = {key: np.asarray(v) for key, v in dataset[int(i)].items()}
        t0 = time.perf_counter()
        topo, nav, *layout = predict(item["map"], int(item["goal"]), k)
        seconds.append(time.perf_counter() - t0)
        row = score_pair(np.asarray(topo), np.asarray(nav), item, metres_per_cell, cutoff)
        if layout_stats is not None and "rooms" in item:
            extra = layout[0] if layout else {}
            row.update(score_layout(item, extra.get("rooms"), layout_stats, metres_per_cell, cutoff, row["on_map"],
                                    extra.get("nav_all")))
        if off_map_references is not None and not row["on_map"]:
            row.update(off_map_references(item, int(i), row["unseen_hit"]))
        rows.append(row)
        if progress is not None:
            progress(k + 1, len(idx))
    return summarize(rows, seconds)


def model_quality(checkpoint: str | Path, data: str | Path, pairs: int = 200, split: str = "val",
                  sampler: str | None = None,
                  steps: int | None = None, guidance: float | None | str = "checkpoint", samples: int | None = None,
                  seed: int = 0,
                  threads: int | None = 1, out: str | Path | None = None, progress: bool = True,
                  scenes: str | Path | None = None) -> dict[str, Any]:
    """``dipp model quality``: load the model and the dataset's val split, score, optionally write JSON.
    The sampler settings not given are the checkpoint's decision setting, as the agents use it. ``split="train"``
    scores pairs the model learned from instead: a figure at chance there too means the model does not fit what
    it was shown, where a val figure at chance alone means what it learned does not carry to new houses.
    ``scenes`` (the folder the dataset was built from) adds the privileged room references off the map."""
    import torch
    from tqdm.auto import tqdm

    from dipp.data.dataset import SPLITS, PairDataset
    from dipp.data.shards import DatasetError
    from dipp.fileio import atomic_write_text
    from dipp.model.inference import decision_setting, has_layout, load_model, model_kind, predict_fields
    from dipp.model.inference import predict_layout as predict_layout_of

    if split not in SPLITS:  # refused before the model is loaded
        raise ValueError(f"split must be 'val' or 'train', not {split!r}")
    if threads:
        torch.set_num_threads(threads)
    model = load_model(checkpoint)
    decision = decision_setting(model, sampler, steps, guidance, samples)
    ds = PairDataset(data, split=split, augment=False)
    if len(ds) == 0:
        state = "" if ds.manifests[0].get("complete", True) else " (its build has not finished)"
        flag = " --split val" if split == "val" else ""
        raise DatasetError(f"{data}: no {split} pairs to score{state}; build them with 'dipp dataset build --scenes S "
                           f"--out {data}{flag}'")
    cfg = ds.manifests[0].get("config", {})
    mpc = float(cfg.get("cell_size", 0.25))
    cutoff = float(cfg.get("potentials", {}).get("cutoff_nav", PotentialsConfig().cutoff_nav))
    rooms = None
    if scenes is not None:  # read before the first pair: a wrong folder fails at once
        from dipp.eval.room_prior import RoomReferences

        rooms = RoomReferences(data, scenes, ds.info, cutoff)

    layout_stats = None
    if ds.manifests[0].get("pair", {}).get("room_classes"):  # pairs with room rasters: the layout figures
        train = ds if split == "train" else PairDataset(data, split="train", augment=False)
        layout_stats = fit_layout_stats(train, pair_indices(len(train), LAYOUT_FIT_PAIRS), mpc, cutoff)

    def predict(m, g, k):  # the fields on the pair's own grid
        if has_layout(model):
            out = predict_layout_of(model, m, g, out_size=m.shape[-1], seed=seed + k, **decision)
            return out["topo"], out["nav"], out
        return predict_fields(model, m, g, seed=seed + k, out_size=m.shape[-1], **decision)

    bar = tqdm(total=min(pairs, len(ds)), desc="pairs", disable=not progress, dynamic_ncols=True)
    try:
        res = evaluate_model(predict, ds, pairs, mpc, cutoff, progress=lambda k, n: bar.update(1),
                             off_map_references=rooms, layout_stats=layout_stats)
    finally:
        bar.close()
    res["setting"] = {"checkpoint": str(model.checkpoint_info.get("path", checkpoint)), "kind": model_kind(model),
                      "data": str(data), "split": split, "sampler": None, "steps": None, "guidance": None,
                      "samples": None, **decision, "seed": seed, "threads": threads, "metres_per_cell": mpc,
                      "scenes": None if scenes is None else str(scenes)}
    if out is not None:
        atomic_write_text(Path(out), json.dumps(res, indent=1) + "\n")
    return res


def quality_lines(res: dict[str, Any]) -> list[str]:
    """A short table of the headline figures: the model beside the references, overall / on / off the map."""
    def f(v):
        return "-" if v is None else f"{v:.3f}"

    refs = res.get("references", {})
    split = res.get("setting", {}).get("split", "val")
    lines = [f"{res.get('pairs', 0)} {split} pairs, goal on the map in {f(res.get('on_map_fraction'))} of them",
             f"{'':22s}{'goal hit':>10s}{'on map':>10s}{'off map':>10s}{'corr topo':>11s}{'corr nav':>10s}"
             f"{'NR':>7s}{'prec':>7s}{'s/dec':>8s}",
             f"{'model':22s}{f(res.get('goal_hit')):>10s}{f(res.get('goal_hit_on_map')):>10s}"
             f"{f(res.get('goal_hit_off_map')):>10s}{f(res.get('corr_topo')):>11s}{f(res.get('corr_nav')):>10s}"
             f"{f(res.get('node_recall')):>7s}{f(res.get('node_precision')):>7s}"
             f"{f(res.get('seconds_per_decision')):>8s}"]
    for name, label in (("chance", "chance"), ("hand_rule", "hand rule"), ("unseen_chance", "unseen chance"),
                        ("room_type", "room types known"), ("goal_room", "goal's room known")):
        if name not in refs:
            continue
        r = refs[name]
        lines.append(f"{label:22s}{f(r.get('goal_hit')):>10s}{f(r.get('goal_hit_on_map')):>10s}"
                     f"{f(r.get('goal_hit_off_map')):>10s}")
    if "goal_auc_off_map" in res:
        room = refs.get("room_type", {}).get("goal_auc_off_map")
        lines.append(f"goal ranking off the map (ROC area among the unseen cells): model "
                     f"{f(res.get('goal_auc_off_map'))}, nearest the seen area first "
                     f"{f(refs.get('near_seen', {}).get('goal_auc_off_map'))}, chance 0.500"
                     + ("" if room is None else f", room types known {f(room)}"))
    if "room_type" in refs:
        lines.append("(unseen chance and the rooms known are privileged: they are handed the house beyond the map)")
    at = res.get("node_recall_at_precision")
    if at:
        target = refs.get("target_field", {}).get("node_recall_at_precision", {})
        lines.append(f"Node Recall at precision >= {at['min_precision']:g} (best peak height): model "
                     f"{f(at.get('node_recall'))} at {f(at.get('node_precision'))} (height {at.get('threshold')}), "
                     f"the true U_topo's peaks {f(target.get('node_recall'))} at {f(target.get('node_precision'))}")
    lines += layout_lines(res.get("layout"))
    if res.get("node_recall_seen") is not None:
        lines.append(f"Node Recall (peaks >= {PEAK_THRESHOLD:g}) of the nodes on explored cells "
                     f"{f(res['node_recall_seen'])}, beyond them {f(res.get('node_recall_unseen'))} "
                     f"({f(res.get('gt_nodes_seen_fraction'))} of the nodes are on explored cells)")
    return lines
