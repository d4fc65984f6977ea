"""Which Û_nav a model that imagines the layout should read, and its export that reads it.

A model with layout heads (the twin's ``RegressorConfig.layout_head``, Topo-Diff's ``ModelConfig.layout``)
gives, in one decision (a diffusion model at its checkpoint's decision setting), the goal head's U_nav
(Topo-Diff: the denoised one), every goal's U_nav (``nav_all``) and the room-class probabilities of
every cell. Off the map, the room probabilities times the goal-in-room rates (``dipp.eval.layout_quality``:
how often a traversable cell of each class lies near the goal's zone in the training pairs) is a third
field. ``layout_fields`` scores each candidate and the blends (``nav_source = "blend"``: the goal head
where the goal is marked on the map, else the every-goal field mixed with the rates field) with ``dipp
model quality``'s tests: the argmax hit on and off the map (off the map with its one-sided binomial p
against the pairs' own chance) and the off-map ranking of the goal's cells among the unseen ones (ROC
area). Choose on the train split, read the choice on val (houses never trained on).

``export_blend`` writes a checkpoint's inference export whose decisions read U_nav as one blend, with
the rates stored in its config (``goal_room_rates``). ``choose_weight`` is ``--weight auto``: the blend
with the most off-map hits among those whose off-map ROC is within ``ROC_SLACK`` of the best blend's
(ties: the higher ROC). The ranking and the argmax hit are both asked of the model, and a plateau-topped
rates field ranks well yet puts its argmax anywhere in the likeliest room.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from dipp.categories import CH_EXPLORED, goal_on_map
from dipp.config import PotentialsConfig
from dipp.eval.field_scores import near_zone, ranking_auc, traversable
from dipp.eval.layout_quality import fit_layout_stats, rates_field
from dipp.eval.model_quality import LAYOUT_FIT_PAIRS, pair_indices

BLEND_WEIGHTS = (0.25, 0.5, 0.75, 1.0)
ROC_SLACK = 0.01  # the auto weight: blends this close to the best off-map ROC count as ranking as well


def choose_weight(res: dict[str, dict]) -> float:
    """The blend weight of the auto choice from a split's scores (module docstring)."""
    blends = {w: res[f"blend {w:g}"] for w in BLEND_WEIGHTS}
    best = max(b["goal_auc_off_map"] for b in blends.values())
    ok = [w for w, b in blends.items() if b["goal_auc_off_map"] >= best - ROC_SLACK]
    return max(ok, key=lambda w: (blends[w]["off_map_hits"], blends[w]["goal_auc_off_map"]))


def candidates(out: dict, goal: int, rates: np.ndarray, seen: bool) -> dict[str, np.ndarray]:
    """The candidate Û_nav fields of one pair (the pair's grid). ``seen``: the goal is marked on the map,
    which the agent sees too; the "blend" candidates read the goal head then (``nav_source``)."""
    rooms = rates_field(out["rooms"], rates[goal])
    top = float(rooms.max())
    rooms_n = rooms / top if top > 0 else rooms
    fields = {"goal head": out["nav"], "every-goal head": out["nav_all"][goal], "rooms x rates": rooms_n}
    for w in BLEND_WEIGHTS:
        fields[f"blend {w:g}"] = out["nav"] if seen else (1 - w) * out["nav_all"][goal] + w * rooms_n
    return fields


def score(fields: dict[str, np.ndarray], item: dict, cutoff: float) -> dict[str, dict]:
    """Each candidate's hit and off-map ranking on one pair, with the pair's chance rates."""
    target = np.asarray(item["target"])
    near, trav = near_zone(target[1], cutoff), traversable(target)
    explored = np.asarray(item["map"])[CH_EXPLORED] > 0
    unseen = trav & ~explored
    on_map = goal_on_map(item["map"], int(item["goal"]))
    chance = float(near[trav].mean()) if trav.any() else 0.0
    unseen_chance = float(near[unseen].mean()) if unseen.any() else chance
    rows = {}
    for name, f in fields.items():
        r, c = np.unravel_index(int(np.argmax(f)), f.shape)
        row = {"on_map": on_map, "hit": bool(near[r, c]), "chance": chance, "unseen_chance": unseen_chance,
               "auc": float("nan")}
        if not on_map and explored.any():
            row["auc"] = ranking_auc(f, near, unseen)
        rows[name] = row
    return rows


def summarize(rows: list[dict]) -> dict:
    """One candidate's figures over the pairs."""
    on = [r for r in rows if r["on_map"]]
    off = [r for r in rows if not r["on_map"]]
    hits = sum(r["hit"] for r in off)
    chance = float(np.mean([r["chance"] for r in off])) if off else 0.0
    unseen = float(np.mean([r["unseen_chance"] for r in off])) if off else 0.0
    auc = np.array([r["auc"] for r in off], dtype=float)
    return {"goal_hit_on_map": float(np.mean([r["hit"] for r in on])) if on else None,
            "goal_hit_off_map": hits / len(off) if off else None, "off_map_hits": int(hits),
            "off_map_pairs": len(off), "chance_off_map": chance, "unseen_chance_off_map": unseen,
            "p_off_map": float(stats.binomtest(hits, len(off), chance, "greater").pvalue) if off else None,
            "p_off_map_unseen": float(stats.binomtest(hits, len(off), unseen, "greater").pvalue) if off else None,
            "goal_auc_off_map": float(np.nanmean(auc)) if np.isfinite(auc).any() else None}


def layout_fields(checkpoint: str | Path, data: str | Path, pairs: int = 400, split: str = "val",
                  progress: Callable[[int, int], None] | None = None) -> dict[str, Any]:
    """Every candidate's figures on ``pairs`` pairs of ``split``; also the goal-in-room rates, counted over
    the training pairs, that an export stores (``rates``, goals x room classes)."""
    import torch

    from dipp.data.dataset import SPLITS, PairDataset
    from dipp.data.shards import DatasetError
    from dipp.model.inference import decision_setting, has_layout, load_model, predict_layout

    if split not in SPLITS:
        raise ValueError(f"split must be 'val' or 'train', not {split!r}")
    torch.set_num_threads(1)
    model = load_model(checkpoint)
    if not has_layout(model):
        raise ValueError(f"{checkpoint}: not a model with layout heads (presets cpu-layout, regress-layout-cpu)")
    decision = decision_setting(model)  # a diffusion model's decision setting; nothing for the twin
    train = PairDataset(data, split="train", augment=False)
    ds = train if split == "train" else PairDataset(data, split=split, augment=False)
    if len(ds) == 0 or len(train) == 0:
        raise DatasetError(f"{data}: no {split if len(ds) == 0 else 'train'} pairs; build them with "
                           f"'dipp dataset build --scenes S --out {data}'")
    cfg = ds.manifests[0].get("config", {})
    mpc = float(cfg.get("cell_size", 0.25))
    cutoff = float(cfg.get("potentials", {}).get("cutoff_nav", PotentialsConfig().cutoff_nav))
    t0 = time.perf_counter()
    rates = fit_layout_stats(train, pair_indices(len(train), LAYOUT_FIT_PAIRS), mpc, cutoff).rates()
    per: dict[str, list[dict]] = {}
    chosen = pair_indices(len(ds), pairs)
    for k, i in enumerate(chosen):
        item = {key: np.asarray(v) for key, v in ds[int(i)].items()}
        out = predict_layout(model, item["map"], int(item["goal"]), out_size=item["map"].shape[-1], seed=int(i),
                             **decision)
        seen = goal_on_map(item["map"], int(item["goal"]))
        for name, row in score(candidates(out, int(item["goal"]), rates, seen), item, cutoff).items():
            per.setdefault(name, []).append(row)
        if progress is not None:
            progress(k + 1, len(chosen))
    return {"checkpoint": str(checkpoint), "data": str(data), "split": split, "pairs": len(chosen),
            "seconds": round(time.perf_counter() - t0, 1),
            "candidates": {name: summarize(rows) for name, rows in per.items()}, "rates": np.asarray(rates).tolist()}


def field_lines(res: dict[str, Any]) -> list[str]:
    """``layout_fields``' figures as a table."""
    cands = res["candidates"]
    first = next(iter(cands.values()))
    lines = [f"{res['split']} pairs of {res['data']}, {res['checkpoint']} ({res['seconds']:.0f} s)",
             f"off the map: chance {first['chance_off_map']:.3f} (a random traversable cell), unseen chance "
             f"{first['unseen_chance_off_map']:.3f} (a random unseen one, privileged); p: one-sided binomial",
             f"{'U_nav read as':28s}{'on map':>8s}{'off map':>9s}{'hits':>9s}{'p chance':>10s}{'p unseen':>10s}"
             f"{'ROC off':>9s}"]

    def f(v, width: int, spec: str) -> str:
        return f"{'-':>{width}s}" if v is None else f"{v:{width}{spec}}"

    for name, s in cands.items():
        lines.append(f"{name:28s}{f(s['goal_hit_on_map'], 8, '.3f')}{f(s['goal_hit_off_map'], 9, '.3f')}"
                     f"{s['off_map_hits']:>5d}/{s['off_map_pairs']:<3d}{f(s['p_off_map'], 10, '.1e')}"
                     f"{f(s['p_off_map_unseen'], 10, '.1e')}{f(s['goal_auc_off_map'], 9, '.3f')}")
    return lines


def export_blend(checkpoint: str | Path, out: str | Path, weight: float, rates: Any,
                 card: str | None = None) -> Path:
    """The inference export of ``checkpoint`` whose decisions read U_nav as the blend of ``weight`` (in
    [0, 1]) with ``rates`` (goals x room classes) stored; written atomically, checked by loading it."""
    from dipp.config import ModelConfig, RegressorConfig, from_dict, to_dict
    from dipp.model.checkpoint import export_inference, read_config, resolve_checkpoint
    from dipp.model.inference import load_model
    from dipp.model.regressor import KIND as REGRESSION

    if not 0.0 <= float(weight) <= 1.0:
        raise ValueError(f"the blend weight must be in [0, 1], got {weight!r}")
    source = resolve_checkpoint(Path(checkpoint))
    kind = RegressorConfig if read_config(source).get("kind") == REGRESSION else ModelConfig
    table = tuple(tuple(round(float(v), 6) for v in row) for row in np.asarray(rates, dtype=float))

    def blended(raw: dict[str, Any]) -> dict[str, Any]:
        cfg = dataclasses.replace(from_dict(kind, raw), nav_source="blend", nav_rooms_weight=float(weight),
                                  goal_room_rates=table)
        return to_dict(cfg)

    out = export_inference(source, Path(out), card, model=blended)
    load_model(out)  # it loads as it is written
    return out
