"""Which Û_nav to read from a model that imagines the layout: the candidates, scored the same way.

A model that imagines the layout (the twin's ``RegressorConfig.layout_head``, Topo-Diff's
``ModelConfig.layout``) gives, in one decision (a diffusion model at its checkpoint's decision
setting), the goal head's U_nav (Topo-Diff: the denoised one), every goal's U_nav (``nav_all``) and the
room-class probabilities of every cell. Off the map, the room
probabilities times the goal-in-room rates (``dipp.eval.layout_quality``: how often a traversable
cell of each class lies near the goal's zone in the training pairs) is a third field. This scores
each candidate, and the blends (``RegressorConfig.nav_source = "blend"``: the goal head where the goal
is marked on the map, else the every-goal field mixed with the rates field), with ``dipp model quality``'s
tests: the argmax hit on and off the map (off the map with its one-sided binomial p against the pairs'
own chance), and the off-map ranking of the goal's cells among the unseen ones (ROC area), on the
pairs of a split. Choose on ``--split train`` and read the choice on ``val`` (houses never trained on).

    python benchmarks/bench_layout_fields.py --checkpoint CK --data ds50k [--pairs 400] [--split val]
        [--out fields.json] [--export DIR --weight W [--card CARD.md]]

``--export`` writes CK's inference export (config and EMA weights, ``export_inference``) whose decisions
read U_nav as the blend of weight W (``nav_source = "blend"``, ``nav_rooms_weight = W``), with the
goal-in-room rates counted here over the training pairs stored in its config (``goal_room_rates``).
``--weight auto`` (with ``--split train`` only) takes the blend with the most off-map hits among those
whose off-map ROC is within ``ROC_SLACK`` of the best blend's (ties: the higher ROC): the ranking and
the argmax hit are both asked of the model, and a plateau-topped rates field ranks well yet puts its
argmax anywhere in the likeliest room.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy import stats

from dipp.categories import CH_EXPLORED, goal_on_map
from dipp.config import PotentialsConfig
from dipp.data.dataset import PairDataset
from dipp.eval.field_scores import near_zone, ranking_auc, traversable
from dipp.eval.layout_quality import fit_layout_stats, rates_field
from dipp.eval.model_quality import LAYOUT_FIT_PAIRS, pair_indices
from dipp.model.inference import decision_setting, has_layout, load_model, predict_layout

BLEND_WEIGHTS = (0.25, 0.5, 0.75, 1.0)
ROC_SLACK = 0.01  # --weight auto: blends this close to the best off-map ROC count as ranking as well


def choose_weight(res: dict[str, dict]) -> float:
    """The blend weight ``--weight auto`` takes from a split's scores (module docstring)."""
    blends = {w: res[f"blend {w:g}"] for w in BLEND_WEIGHTS}
    best = max(b["goal_auc_off_map"] for b in blends.values())
    ok = [w for w, b in blends.items() if b["goal_auc_off_map"] >= best - ROC_SLACK]
    return max(ok, key=lambda w: (blends[w]["off_map_hits"], blends[w]["goal_auc_off_map"]))


def candidates(out: dict, goal: int, rates: np.ndarray, seen: bool) -> dict[str, np.ndarray]:
    """The candidate Û_nav fields of one pair (the pair's grid). ``seen``: the goal is marked on the map,
    which the agent sees too; the "blend" candidates read the goal head then (RegressorConfig.nav_source)."""
    rooms = rates_field(out["rooms"], rates[goal])
    top = float(rooms.max())
    rooms_n = rooms / top if top > 0 else rooms
    fields = {"goal head": out["nav"], "every-goal head": out["nav_all"][goal], "rooms x rates": rooms_n}
    for w in BLEND_WEIGHTS:
        fields[f"blend {w:g}"] = out["nav"] if seen else (1 - w) * out["nav_all"][goal] + w * rooms_n
    return fields


def score(fields: dict[str, np.ndarray], item: dict, cutoff: float) -> dict[str, dict]:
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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--checkpoint", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--pairs", type=int, default=400)
    ap.add_argument("--split", default="val", choices=("val", "train"))
    ap.add_argument("--out", type=Path)
    ap.add_argument("--export", type=Path, help="write an inference export that reads U_nav as the blend")
    ap.add_argument("--weight", help="the export's nav_rooms_weight, or auto (chosen on --split train)")
    ap.add_argument("--card", type=Path, help="a MODEL_CARD.md for the export")
    a = ap.parse_args()
    if a.export is not None and a.weight is None:
        raise SystemExit("--export needs --weight")
    if a.weight == "auto" and a.split != "train":
        raise SystemExit("--weight auto chooses on training pairs: give --split train")
    import torch

    torch.set_num_threads(1)
    model = load_model(a.checkpoint)
    if not has_layout(model):
        raise SystemExit(f"{a.checkpoint}: not a model with layout heads")
    decision = decision_setting(model)  # a diffusion model's one-step decision; nothing for the twin
    train = PairDataset(a.data, split="train", augment=False)
    data = train if a.split == "train" else PairDataset(a.data, split=a.split, augment=False)
    cfg = data.manifests[0].get("config", {})
    mpc = float(cfg.get("cell_size", 0.25))
    cutoff = float(cfg.get("potentials", {}).get("cutoff_nav", PotentialsConfig().cutoff_nav))
    t0 = time.perf_counter()
    rates = fit_layout_stats(train, pair_indices(len(train), LAYOUT_FIT_PAIRS), mpc, cutoff).rates()
    per: dict[str, list[dict]] = {}
    for i in pair_indices(len(data), a.pairs):
        item = {k: np.asarray(v) for k, v in data[int(i)].items()}
        out = predict_layout(model, item["map"], int(item["goal"]), out_size=item["map"].shape[-1], seed=int(i),
                             **decision)
        seen = goal_on_map(item["map"], int(item["goal"]))
        for name, row in score(candidates(out, int(item["goal"]), rates, seen), item, cutoff).items():
            per.setdefault(name, []).append(row)
    res = {name: summarize(rows) for name, rows in per.items()}
    print(f"{a.split} pairs of {a.data}, {a.checkpoint} ({time.perf_counter() - t0:.0f} s)")
    first = next(iter(res.values()))
    print(f"off the map: chance {first['chance_off_map']:.3f} (a random traversable cell), unseen chance "
          f"{first['unseen_chance_off_map']:.3f} (a random unseen one, privileged); p: one-sided binomial")
    print(f"{'U_nav read as':28s}{'on map':>8s}{'off map':>9s}{'hits':>9s}{'p chance':>10s}{'p unseen':>10s}"
          f"{'ROC off':>9s}")
    for name, s in res.items():
        print(f"{name:28s}{s['goal_hit_on_map']:8.3f}{s['goal_hit_off_map']:9.3f}"
              f"{s['off_map_hits']:>5d}/{s['off_map_pairs']:<3d}{s['p_off_map']:10.1e}{s['p_off_map_unseen']:10.1e}"
              f"{s['goal_auc_off_map']:9.3f}")
    if a.out:
        a.out.write_text(json.dumps({"checkpoint": a.checkpoint, "data": a.data, "split": a.split,
                                     "pairs": a.pairs, "candidates": res}, indent=1) + "\n")
    if a.export is not None:
        weight = choose_weight(res) if a.weight == "auto" else float(a.weight)
        if a.weight == "auto":
            print(f"--weight auto: blend {weight:g} (the most off-map hits within {ROC_SLACK:g} of the best "
                  "off-map ROC)")
        export_blend(Path(a.checkpoint), a.export, weight, rates, a.card)


def export_blend(checkpoint: Path, out: Path, weight: float, rates: np.ndarray, card: Path | None) -> None:
    """The inference export of ``checkpoint`` whose decisions read U_nav as the blend of ``weight``."""
    import dataclasses

    from dipp.config import ModelConfig, RegressorConfig, from_dict, to_dict
    from dipp.model.checkpoint import CONFIG_NAME, export_inference
    from dipp.model.regressor import KIND as REGRESSION

    export_inference(checkpoint, out, None if card is None else card.read_text())
    path = out / CONFIG_NAME
    raw = json.loads(path.read_text())
    kind = RegressorConfig if raw.get("kind") == REGRESSION else ModelConfig
    cfg = dataclasses.replace(from_dict(kind, raw["model"]), nav_source="blend", nav_rooms_weight=weight,
                              goal_room_rates=tuple(tuple(round(float(v), 6) for v in row) for row in rates))
    raw["model"] = to_dict(cfg)
    path.write_text(json.dumps(raw, indent=2))
    load_model(out)  # it loads as it is written
    print(f"wrote {out}: U_nav read as the blend {weight:g}")


if __name__ == "__main__":
    main()
