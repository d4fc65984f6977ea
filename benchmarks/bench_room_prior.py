"""How strong a room prior could be off the map: privileged references on ``dipp model quality``'s pairs.

On the pairs where the goal is not yet on the map (the same pairs ``dipp model quality --pairs N``
scores), the references of ``dipp.eval.room_prior`` (its docstring says what each is handed) guess
one cell each and are scored with the same hit test (within 0.5 m of the success zone), beside the
chance rates, with the hits' one-sided binomial p against the pairs' own chance rate; a random
unseen cell of each reference's room is scored beside its middle, and the room-type field is
ranked like ``goal_auc_off_map``. ``dipp model quality --scenes`` reports the same references beside
a model; this script adds the p-values and a picture.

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
from dipp.eval.model_quality import pair_indices, ranking_auc
from dipp.geometry.grid import GridSpec


def score_off_map(g: rp.RoomGuesses) -> dict:
    """The references' figures on one pair whose goal is not on the map, beside its chance rates."""
    row = {"chance": float(g.near[g.traversable].mean()),
           "unseen_chance": float(g.near[g.unseen].mean()) if g.unseen.any() else None, "in_rooms": g.in_rooms}
    row.update(rp.score_guesses(g, row["chance"] if row["unseen_chance"] is None else row["unseen_chance"]))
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
        g, item, info, scene = row["_guesses"], row["_item"], row["_info"], row["_scene"]
        spec = g.spec
        res, (x0, y0) = spec.resolution, spec.origin
        extent = (x0, x0 + spec.shape[1] * res, y0, y0 + spec.shape[0] * res)
        xs = x0 + (np.arange(spec.shape[1]) + 0.5) * res
        ys = y0 + (np.arange(spec.shape[0]) + 0.5) * res
        explored = item["map"][CH_EXPLORED] > 0

        fields = [None, np.where(g.unseen, g.field, np.nan)]
        titles = [f"{info['scene']}: goal {GOAL_CATEGORIES[int(item['goal'])]}, explored area grey",
                  f"room-type rates on the unseen cells (ROC area {row['room_type_auc']:.2f})"]
        if model is not None:
            from dipp.model.inference import predict_fields

            _, nav = predict_fields(model, item["map"], int(item["goal"]), out_size=spec.shape[0], **(decision or {}))
            nav = np.asarray(nav)
            fields.append(np.where(g.unseen | explored, nav, np.nan))
            titles.append(f"the model's U_nav (ROC area {ranking_auc(nav, g.near, g.unseen):.2f})")
        for k, ax in enumerate(ax_row):
            draw_scene(ax, scene, label_rooms=(k == 0), objects=(k == 0))
            if fields[k] is not None:
                ax.imshow(fields[k], origin="lower", extent=extent, cmap="magma", vmin=0,
                          vmax=np.nanmax(fields[k]) or 1, interpolation="nearest", alpha=0.85, zorder=2)
            else:
                ax.contourf(xs, ys, explored.astype(float), levels=[0.5, 1.5], colors=["0.55"], alpha=0.45,
                            zorder=2)
            ax.contour(xs, ys, g.near.astype(float), levels=[0.5], colors="cyan", linewidths=1.0, zorder=4)
            ax.plot(*info["pose"][:2], marker="o", ms=5, color=(0.08, 0.35, 0.86), zorder=5)
            if k == 1:
                for name, marker in (("room_type", "x"), ("goal_room", "+")):
                    if g.picks[name] is not None:
                        ax.plot(*_cell_xy(spec, g.picks[name]), marker=marker, ms=10, mew=2.5, color="lime",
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
    for key in ("chance", "unseen_chance", "room_type_hit", "room_type_room_mean", "goal_room_hit",
                "goal_room_room_mean", "room_type_auc", "in_rooms", "goal_room_unseen", "room_type_no_room",
                "goal_room_no_room"):
        out[key] = mean(key)
    for key in ("room_type_hit", "goal_room_hit"):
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
    ds = PairDataset(args.data, split=args.split, augment=False)
    manifest = ds.manifests[0]
    cutoff = float(manifest.get("config", {}).get("potentials", {}).get("cutoff_nav", PotentialsConfig().cutoff_nav))
    refs = rp.RoomReferences(args.data, args.scenes, ds.info, cutoff)
    rows = []
    idx = pair_indices(len(ds), args.pairs)
    for i in idx:
        item = {k: np.asarray(v) for k, v in ds[int(i)].items()}
        if goal_on_map(item["map"], int(item["goal"])):
            continue
        g = refs.guesses(item, int(i))
        row = score_off_map(g)
        if args.figure and len(rows) < args.rows:  # kept for the figure only
            info = ds.info(int(i))
            row.update(_guesses=g, _item=item, _info=info, _scene=refs.scene(info["scene"], int(i)))
        rows.append(row)
    res = {"pairs": len(idx), **summarize(rows), "train_scenes": len(manifest["splits"]["train"]["scenes"]),
           "setting": {"data": args.data, "scenes": args.scenes, "split": args.split},
           "room_type_rates": {"rows": "goals", "cols": "room types", "values": refs.rates.round(4).tolist()},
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
        print(f"{label:40s}{f(res[key + '_hit']):>10s}{res[key + '_hit_hits']:>7d}"
              f"{res[key + '_hit_p_vs_chance']:>13.2g}")
        print(f"{'  a random unseen cell of that room':40s}{f(res[key + '_room_mean']):>10s}")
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
