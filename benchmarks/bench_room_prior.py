"""How strong a room prior could be off the map: privileged references on ``dipp model quality``'s pairs.

On the pairs where the goal is not yet on the map (the same pairs ``dipp model quality --pairs N``
scores), each reference of ``dipp.eval.room_prior`` guesses one cell and is scored with the same hit
test (within 0.5 m of the success zone), beside the chance rates:

- ``room_type`` knows every room's type and how often each type holds the goal in the training
  houses: what a room-type prior that read the unseen rooms' types perfectly would give;
- ``goal_room`` knows which rooms hold the goal: a room-level oracle guessing the room's middle;
- "random cell of the room": the same room choice with a uniformly random unseen cell of it instead of
  the middle (its expected hit rate), how much the guess's place in the room matters.

Where a reference has no room to pick (say the goal's rooms are all explored and the goal is still
not marked), it guesses a random unseen traversable cell, scored by its expected hit (the pair's
unseen chance); ``*_no_room`` is the share of pairs where that happened.

``room_type``'s field (the rate painted on each room) is also ranked like ``goal_auc_off_map``.

    python benchmarks/bench_room_prior.py --data ds50k --scenes scenes-train [--pairs 400] [--split val]
        [--out room_prior.json] [--figure room_prior.png [--checkpoint CK] [--rows 4]]

``--figure`` draws the first off-map pairs: the house with the explored area, the room-type field
with both references' guesses, and (with ``--checkpoint``) the model's Û_nav with its argmax.

``--scenes`` is the folder the dataset was built from (``dipp dataset build --scenes``): the pairs
name their scene, and the rates are counted over the dataset's training scenes only.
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
from dipp.eval import room_prior as rp
from dipp.eval.model_quality import near_zone, pair_indices, ranking_auc, traversable
from dipp.geometry.grid import GridSpec
from dipp.sim.scene import load_scene


def _room_mean(near: np.ndarray, rooms: np.ndarray, pick, candidates: np.ndarray) -> float:
    """Expected hit of a uniformly random candidate cell of the picked cell's room."""
    cells = (rooms == rooms[pick]) & candidates
    return float(near[cells].mean())


def score_off_map(item: dict, info: dict, scene, rates: np.ndarray, cutoff_nav: float) -> dict:
    """The references' figures on one pair whose goal is not on the map (``_draw`` holds what the figure
    needs)."""
    target, explored = item["target"], item["map"][CH_EXPLORED] > 0
    size = target.shape[-1]
    spec = GridSpec(info["map_origin"], info["cell_size"], (size, size))
    rooms = rp.room_raster(scene, spec)
    near, trav = near_zone(target[1], cutoff_nav), traversable(target)
    unseen = trav & ~explored
    agent = tuple(int(v) for v in np.clip(spec.world_to_cell(info["pose"][:2]), 0, size - 1))
    goal = int(item["goal"])
    types = [r.type for r in scene.rooms]
    holding = rp.goal_rooms(scene, goal)
    row = {"chance": float(near[trav].mean()), "unseen_chance": float(near[unseen].mean()) if unseen.any() else None,
           "in_rooms": float((rooms[trav] >= 0).mean()),
           "goal_room_unseen": bool(holding) and not any(explored[rooms == i].any() for i in holding)}
    picks = {"room_type": rp.room_type_pick(rooms, types, rates[goal], unseen, agent),
             "goal_room": rp.goal_room_pick(rooms, holding, unseen, agent)}
    fallback = row["chance"] if row["unseen_chance"] is None else row["unseen_chance"]
    for name, pick in picks.items():  # no room to pick: a random unseen cell, scored by its expected hit
        row[name] = fallback if pick is None else float(near[pick])
        row[name + "_random_cell"] = fallback if pick is None else _room_mean(near, rooms, pick, unseen)
        row[name + "_no_room"] = pick is None
    field = rp.room_type_field(rooms, types, rates[goal])
    row["room_type_auc"] = ranking_auc(field, near, unseen) if unseen.any() else float("nan")
    row["_draw"] = {"spec": spec, "field": np.where(unseen, field, np.nan), "near": near, "explored": explored,
                    "picks": picks, "unseen": unseen}
    return row


def _cell_xy(spec: GridSpec, rc) -> tuple[float, float]:
    """World (x, y) of a cell's centre."""
    return spec.origin[0] + (rc[1] + 0.5) * spec.resolution, spec.origin[1] + (rc[0] + 0.5) * spec.resolution


def plot_rows(rows: list[dict], out: Path, model=None, decision: dict | None = None) -> None:
    """One row per off-map pair: the house and what is explored, the room-type field with both guesses,
    and the model's Û_nav with its argmax (when a model is given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dipp.categories import GOAL_CATEGORIES
    from dipp.viz.scene_plot import draw_scene

    cols = 3 if model is not None else 2
    fig, axes = plt.subplots(len(rows), cols, figsize=(4.2 * cols, 3.8 * len(rows)), squeeze=False)
    for ax_row, row in zip(axes, rows, strict=True):
        d, item, info, scene = row["_draw"], row["_item"], row["_info"], row["_scene"]
        spec = d["spec"]
        res, (x0, y0) = spec.resolution, spec.origin
        extent = (x0, x0 + spec.shape[1] * res, y0, y0 + spec.shape[0] * res)
        xs = x0 + (np.arange(spec.shape[1]) + 0.5) * res
        ys = y0 + (np.arange(spec.shape[0]) + 0.5) * res

        fields = [None, d["field"]]
        titles = [f"{info['scene']}: goal {GOAL_CATEGORIES[int(item['goal'])]}, explored area grey",
                  f"room-type rates on the unseen cells (ROC area {row['room_type_auc']:.2f})"]
        if model is not None:
            from dipp.model.inference import predict_fields

            _, nav = predict_fields(model, item["map"], int(item["goal"]), out_size=spec.shape[0], **(decision or {}))
            nav = np.asarray(nav)
            fields.append(np.where(d["unseen"] | d["explored"], nav, np.nan))
            titles.append(f"the model's U_nav (ROC area {ranking_auc(nav, d['near'], d['unseen']):.2f})")
        for k, ax in enumerate(ax_row):
            draw_scene(ax, scene, label_rooms=(k == 0), objects=(k == 0))
            if fields[k] is not None:
                ax.imshow(fields[k], origin="lower", extent=extent, cmap="magma", vmin=0,
                          vmax=np.nanmax(fields[k]) or 1, interpolation="nearest", alpha=0.85, zorder=2)
            else:
                ax.contourf(xs, ys, d["explored"].astype(float), levels=[0.5, 1.5], colors=["0.55"], alpha=0.45,
                            zorder=2)
            ax.contour(xs, ys, d["near"].astype(float), levels=[0.5], colors="cyan", linewidths=1.0, zorder=4)
            ax.plot(*info["pose"][:2], marker="o", ms=5, color=(0.08, 0.35, 0.86), zorder=5)
            if k == 1:
                for name, marker in (("room_type", "x"), ("goal_room", "+")):
                    if d["picks"][name] is not None:
                        ax.plot(*_cell_xy(spec, d["picks"][name]), marker=marker, ms=10, mew=2.5, color="lime",
                                zorder=6)
            if k == 2:
                r, c = np.unravel_index(int(np.nanargmax(fields[2])), fields[2].shape)
                ax.plot(*_cell_xy(spec, (r, c)), marker="*", ms=12, color="lime", mec="k", zorder=6)
            xmin, ymin, xmax, ymax = scene.bounds()
            ax.set_xlim(xmin - 0.3, xmax + 0.3)
            ax.set_ylim(ymin - 0.3, ymax + 0.3)
            ax.set_aspect("equal")
            ax.tick_params(labelsize=6)
            ax.set_title(titles[k], fontsize=8)
    fig.suptitle("goal off the map: cyan = within 0.5 m of the success zone; x room-type guess, + goal-room guess, "
                 "* the model's argmax", fontsize=8)
    fig.tight_layout(rect=(0, 0, 1, 0.98))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)


def summarize(rows: list[dict]) -> dict:
    rows = [{k: v for k, v in r.items() if not k.startswith("_")} for r in rows]

    def mean(key):
        x = np.array([r[key] for r in rows if r[key] is not None], dtype=float)  # unseen_chance: None = no cell
        x = x[np.isfinite(x)]
        return float(x.mean()) if len(x) else None

    def count(key):
        return int(sum(1 for r in rows if r[key] is not None and r[key] > 0.5))

    out = {"off_map_pairs": len(rows)}
    for key in ("chance", "unseen_chance", "room_type", "room_type_random_cell", "goal_room",
                "goal_room_random_cell", "room_type_auc", "in_rooms", "goal_room_unseen", "room_type_no_room",
                "goal_room_no_room"):
        out[key] = mean(key)
    for key in ("room_type", "goal_room"):
        k, n = count(key), len(rows)
        out[key + "_hits"] = k
        # one-sided binomial test of the hits against the pairs' own chance rate
        test = stats.binomtest(k, n, out["chance"], alternative="greater") if n else None
        out[key + "_p_vs_chance"] = float(test.pvalue) if test else None
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", required=True, help="dataset folder (dipp dataset build)")
    ap.add_argument("--scenes", required=True, help="the scene folder the dataset was built from")
    ap.add_argument("--pairs", type=int, default=400, help="pairs spread over the split, as dipp model quality")
    ap.add_argument("--split", default="val", choices=("val", "train"))
    ap.add_argument("--out", type=Path, help="write the figures as JSON")
    ap.add_argument("--figure", type=Path, help="draw the first off-map pairs to this PNG")
    ap.add_argument("--rows", type=int, default=4, help="off-map pairs in the figure")
    ap.add_argument("--checkpoint", help="a model to draw beside the references (the figure only)")
    args = ap.parse_args()
    if args.rows < 1:
        raise SystemExit(f"--rows must be >= 1, got {args.rows}")

    t0 = time.perf_counter()
    manifest = json.loads((Path(args.data) / "manifest.json").read_text())
    scenes_dir = Path(args.scenes)
    train_names = manifest["splits"]["train"]["scenes"]
    missing = [n for n in train_names if not (scenes_dir / n).exists()]
    if missing:
        raise SystemExit(f"{scenes_dir}: {len(missing)} of the dataset's training scenes are missing "
                         f"(first: {missing[0]}); pass the folder the dataset was built from")
    rates = rp.room_type_rates(load_scene(scenes_dir / n) for n in train_names)
    cutoff = float(manifest.get("config", {}).get("potentials", {}).get("cutoff_nav", PotentialsConfig().cutoff_nav))

    ds = PairDataset(args.data, split=args.split, augment=False)
    scenes: dict[str, object] = {}
    rows = []
    idx = pair_indices(len(ds), args.pairs)
    for i in idx:
        item = {k: np.asarray(v) for k, v in ds[int(i)].items()}
        if goal_on_map(item["map"], int(item["goal"])):
            continue
        info = ds.info(int(i))
        if info["scene"] not in scenes:
            scenes[info["scene"]] = load_scene(scenes_dir / info["scene"])
        row = score_off_map(item, info, scenes[info["scene"]], rates, cutoff)
        if args.figure and len(rows) < args.rows:  # kept for the figure only
            row.update(_item=item, _info=info, _scene=scenes[info["scene"]])
        else:
            row.pop("_draw")
        rows.append(row)
    res = {"pairs": len(idx), **summarize(rows), "train_scenes": len(train_names),
           "setting": {"data": args.data, "scenes": args.scenes, "split": args.split},
           "room_type_rates": {"rows": "goals", "cols": "room types", "values": rates.round(4).tolist()},
           "seconds": round(time.perf_counter() - t0, 1)}

    def f(v):
        return "-" if v is None else f"{v:.3f}"

    n = res["off_map_pairs"]
    print(f"{res['pairs']} {args.split} pairs, {n} with the goal off the map "
          f"({res['train_scenes']} training houses for the rates, {res['seconds']} s)")
    print(f"{'off the map':40s}{'goal hit':>10s}{'hits':>7s}{'p vs chance':>13s}")
    print(f"{'chance (any traversable cell)':40s}{f(res['chance']):>10s}")
    print(f"{'unseen chance (privileged)':40s}{f(res['unseen_chance']):>10s}")
    for key, label in (("room_type", "room type known, its middle"), ("goal_room", "goal's room known, its middle")):
        print(f"{label:40s}{f(res[key]):>10s}{res[key + '_hits']:>7d}{res[key + '_p_vs_chance']:>13.2g}")
        print(f"{'  a random unseen cell of that room':40s}{f(res[key + '_random_cell']):>10s}")
    print(f"room type known, ranking of the unseen cells (ROC area): {f(res['room_type_auc'])} (chance 0.500)")
    print(f"goal's rooms not yet seen at all in {f(res['goal_room_unseen'])} of the pairs; "
          f"{f(res['in_rooms'])} of the traversable cells fall in a room")
    if args.out:
        from dipp.fileio import atomic_write_text
        atomic_write_text(args.out, json.dumps(res, indent=1) + "\n")
    if args.figure:
        model = decision = None
        if args.checkpoint:
            from dipp.model.inference import decision_setting, load_model

            model = load_model(args.checkpoint)
            decision = decision_setting(model)
        plot_rows([r for r in rows if "_item" in r], args.figure, model, decision)
        print(f"figure: {args.figure}")


if __name__ == "__main__":
    main()
