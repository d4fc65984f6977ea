"""The report's sections on the model itself: the sampler trade-off (seconds per decision against
Node Recall, the paper's Fig. 4) and model quality (``dipp model quality`` files beside chance and
the hand rule, with the targets the shipped checkpoint is held to)."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dipp.eval.report_common import NOT_CHECKED, Claim, fmt, load_json, markdown_table, number_field, pass_fail
from dipp.fileio import atomic_write_png

_SAMPLER_COLOURS = {"ddpm": "tab:blue", "ddim": "tab:orange", "dpm++": "tab:green"}


# ------------------------------------------------------------------------------------- sampling
@dataclass(frozen=True)
class SamplingRow:
    sampler: str
    steps: int
    s_per_decision: float
    node_recall: float
    extra: dict[str, float | None]


def load_sampling(path: Path) -> tuple[str, list[SamplingRow]]:
    """Read a bench_sampling.py --out JSON: (label, rows)."""
    path = Path(path)
    d = load_json(path)
    if not isinstance(d, dict) or not isinstance(d.get("rows"), list) or not d["rows"]:
        raise ValueError(f"{path}: expected an object with a non-empty 'rows' list")
    rows = []
    for i, r in enumerate(d["rows"]):
        where = f"{path}: rows[{i}]"
        if not isinstance(r, dict) or not isinstance(r.get("sampler"), str):
            raise ValueError(f"{where}: missing 'sampler'")
        s = number_field(r, "s_per_decision", where)
        if s is None or s <= 0:
            raise ValueError(f"{where}: s_per_decision must be > 0")
        extra = {k: number_field(r, k, where, optional=True) for k in
                 ("precision", "peaks_per_map", "gt_nodes_per_map", "nr_vs_ddpm500", "speedup_vs_ddpm500")}
        rows.append(SamplingRow(r["sampler"], int(number_field(r, "steps", where)), s,  # type: ignore[arg-type]
                                number_field(r, "node_recall", where), extra))  # type: ignore[arg-type]
    return str(d.get("label", path.stem)), rows


def sampling_figure(rows: Sequence[SamplingRow], out: Path, label: str = "") -> Path:
    """Fig. 4 analog: Node Recall against seconds per decision (log x), a colour per sampler."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4), dpi=120)
    samplers = list(dict.fromkeys(r.sampler for r in rows))
    for i, name in enumerate(samplers):
        rs = sorted((r for r in rows if r.sampler == name), key=lambda r: r.steps)
        colour = _SAMPLER_COLOURS.get(name, f"C{(i + 3) % 10}")
        ax.plot([r.s_per_decision for r in rs], [r.node_recall for r in rs], "-o", color=colour, label=name,
                lw=0.8, ms=6)
        for r in rs:
            ax.annotate(f"{r.sampler} {r.steps}", (r.s_per_decision, r.node_recall), textcoords="offset points",
                        xytext=(4, 4), fontsize=7)
    ax.set_xscale("log")
    ax.margins(x=0.2, y=0.1)  # room for the labels at the edges
    ax.set_xlabel("seconds per decision (log)")
    ax.set_ylabel("Node Recall (1.5 m)")
    ax.set_title("Sampler trade-off" + (f" ({label})" if label else ""))
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    atomic_write_png(out, fig)
    plt.close(fig)
    return out


def sampling_section(path: Path, figure_dir: Path | None, report_dir: Path | None) -> list[str]:
    label, rows = load_sampling(path)
    lines = [f"## Sampling: seconds per decision and Node Recall (Fig. 4 analog; {label})", "",
             f"From `{path}`.", ""]
    trows = [[r.sampler, str(r.steps), fmt(r.s_per_decision), fmt(r.node_recall), fmt(r.extra["precision"]),
              fmt(r.extra["peaks_per_map"], 1), fmt(r.extra["gt_nodes_per_map"], 1), fmt(r.extra["nr_vs_ddpm500"]),
              fmt(r.extra["speedup_vs_ddpm500"], 1)] for r in rows]
    lines += markdown_table(["sampler", "steps", "s / decision", "Node Recall", "precision", "peaks / map",
                             "GT nodes / map", "NR / DDPM-500", "speed-up vs DDPM-500"], trows)
    if figure_dir is None:
        lines += ["", "(No figure: give a figure folder, `--figures DIR` or `--out FILE`.)"]
    else:
        png = sampling_figure(rows, Path(figure_dir) / "sampler_tradeoff.png", label)
        link = os.path.relpath(png, report_dir) if report_dir is not None else str(png)
        lines += ["", f"![Node Recall against seconds per decision]({Path(link).as_posix()})"]
    return lines


# -------------------------------------------------------------------------------- model quality
#: What the shipped diffusion checkpoint is meant to reach on the val split of an unseen-house
#: dataset (docs/model-recipe.md): the goal guess where the goal is not yet seen, the fields' fit,
#: the node peaks, and the time of one decision on one core.
QUALITY_OFF_MAP_HIT = 0.25
QUALITY_OFF_MAP_VS_CHANCE = 4.0
QUALITY_CORR = 0.85
QUALITY_NODE_RECALL = 0.75
QUALITY_NODE_PRECISION = 0.6
QUALITY_SECONDS = 0.5
_QUALITY_FIGURES = ("goal_hit", "goal_hit_on_map", "goal_hit_off_map", "corr_topo", "corr_nav", "node_recall",
                    "node_precision", "peaks_per_map", "seconds_per_decision")


#: the privileged references off the map (``dipp model quality --scenes``), with their row labels
ROOM_REFERENCES = {"room_type": "room types known (privileged)", "goal_room": "goal's room known (privileged)"}


@dataclass(frozen=True)
class QualityRecord:
    path: Path
    figures: dict[str, float | None]
    references: dict[str, dict[str, float | None]]  # chance, hand_rule; room_type, goal_room where scored
    setting: dict[str, Any]
    pairs: int
    on_map_fraction: float | None
    #: the figures beyond the argmax, in files written since they were added (empty in older ones):
    #: goal_auc_off_map, near_seen_auc (its reference), and the node sweep read at the precision
    #: floor for the model (node_*) and for the true U_topo's peaks (target_node_*)
    beyond: dict[str, float | None] = dataclasses.field(default_factory=dict)

    @property
    def kind(self) -> str:
        return str(self.setting.get("kind") or "diffusion")

    @property
    def on_train_pairs(self) -> bool:
        """Scored on pairs the model learned from (``--split train``): a fit, not a figure on unseen houses."""
        return self.setting.get("split") == "train"

    @property
    def data(self) -> str:
        name = f"`{Path(str(self.setting.get('data', '?'))).name}`"
        return f"{name} train pairs" if self.on_train_pairs else name

    @property
    def label(self) -> str:
        ck = Path(str(self.setting.get("checkpoint") or self.path.stem))
        # a run's periodic checkpoint (RUN/checkpoints/stageS-stepN) is named by its run; a shipped one
        # (src/dipp/assets/checkpoints/NAME) by itself
        in_run = ck.parent.name == "checkpoints" and ck.name.startswith("stage")
        name = ck.parent.parent.name if in_run else ck.name
        if self.kind == "regression":
            return f"`{name}` (regression, one pass)"
        how = [f"{self.setting.get('sampler')} {self.setting.get('steps')}", f"w {self.setting.get('guidance')}"]
        if (self.setting.get("samples") or 1) > 1:
            how.append(f"mean of {self.setting['samples']}")
        return f"`{name}` ({', '.join(how)})"


def load_quality(path: Path) -> QualityRecord:
    """Read a ``dipp model quality --out`` JSON."""
    path = Path(path)
    d = load_json(path)
    if not isinstance(d, dict) or not isinstance(d.get("references"), dict) or not isinstance(d.get("setting"), dict):
        raise ValueError(f"{path}: not a 'dipp model quality' file (needs 'references' and 'setting')")
    figures = {k: number_field(d, k, str(path), optional=True) for k in _QUALITY_FIGURES}
    refs = {}
    for name in ("chance", "hand_rule"):
        r = d["references"].get(name)
        if not isinstance(r, dict):
            raise ValueError(f"{path}: references: missing {name!r}")
        refs[name] = {k: number_field(r, k, f"{path}: references.{name}", optional=True)
                      for k in ("goal_hit", "goal_hit_on_map", "goal_hit_off_map")}
    for name in ROOM_REFERENCES:  # off the map only, in files scored with --scenes
        r = d["references"].get(name)
        if isinstance(r, dict):
            refs[name] = {k: number_field(r, k, f"{path}: references.{name}", optional=True)
                          for k in ("goal_hit_off_map", "goal_auc_off_map")}
    pairs = number_field(d, "pairs", str(path))
    return QualityRecord(path, figures, refs, d["setting"], int(pairs or 0),  # type: ignore[arg-type]
                         number_field(d, "on_map_fraction", str(path), optional=True), _beyond(d, str(path)))


def _beyond(d: dict[str, Any], where: str) -> dict[str, float | None]:
    if "goal_auc_off_map" not in d and "node_recall_at_precision" not in d:
        return {}
    refs = d["references"]
    out = {"goal_auc_off_map": number_field(d, "goal_auc_off_map", where, optional=True),
           "near_seen_auc": number_field(refs.get("near_seen") or {}, "goal_auc_off_map",
                                         f"{where}: references.near_seen", optional=True)}
    for prefix, at in (("node", d.get("node_recall_at_precision")),
                       ("target_node", (refs.get("target_field") or {}).get("node_recall_at_precision"))):
        at = at if isinstance(at, dict) else {}
        for k in ("min_precision", "threshold", "node_recall", "node_precision"):
            out[f"{prefix}_{k.removeprefix('node_')}"] = number_field(at, k, where, optional=True)
    return out


def quality_checks(q: QualityRecord) -> list[Claim]:
    """The shipped-model targets on one quality file (met / not met, with the numbers)."""
    f, chance = q.figures, q.references["chance"]
    hand = q.references["hand_rule"]

    def at_least(text: str, v: float | None, target: float | None) -> Claim:
        if v is None or target is None:
            return Claim(text, NOT_CHECKED, "not measured", "")
        return Claim(text, pass_fail(v >= target), f"{v:.3f} vs {target:.3f}", "")

    off, off_chance = f["goal_hit_off_map"], chance["goal_hit_off_map"]
    out = [at_least(f"goal hit off the map >= {QUALITY_OFF_MAP_HIT}", off, QUALITY_OFF_MAP_HIT),
           at_least(f"goal hit off the map >= {QUALITY_OFF_MAP_VS_CHANCE:g}x its chance", off,
                    None if off_chance is None else QUALITY_OFF_MAP_VS_CHANCE * off_chance),
           at_least("goal hit on the map >= the hand rule's", f["goal_hit_on_map"], hand["goal_hit_on_map"]),
           at_least(f"U_topo correlation >= {QUALITY_CORR}", f["corr_topo"], QUALITY_CORR),
           at_least(f"U_nav correlation >= {QUALITY_CORR}", f["corr_nav"], QUALITY_CORR)]
    nr, prec = f["node_recall"], f["node_precision"]
    b = q.beyond
    if b.get("node_min_precision") is not None:  # the sweep over peak heights, read at the precision floor
        nr, height = b.get("node_recall"), b.get("node_threshold")
        text = f"Node Recall >= {QUALITY_NODE_RECALL} at precision >= {b['node_min_precision']:g}"
        out.append(Claim(f"{text} (the best peak height)", pass_fail(None if nr is None else nr >= QUALITY_NODE_RECALL),
                         "no peak height reaches that precision" if nr is None else
                         f"{nr:.3f} at {b['node_precision']:.3f}, peaks >= {height:g}", ""))
    elif nr is None or prec is None:
        out.append(Claim("Node Recall / precision", NOT_CHECKED, "not measured", ""))
    else:
        out.append(Claim(f"Node Recall >= {QUALITY_NODE_RECALL} at precision >= {QUALITY_NODE_PRECISION}",
                         pass_fail(nr >= QUALITY_NODE_RECALL and prec >= QUALITY_NODE_PRECISION),
                         f"{nr:.3f} at {prec:.3f}", ""))
    sec = f["seconds_per_decision"]
    out.append(Claim(f"one decision <= {QUALITY_SECONDS} s", pass_fail(None if sec is None else sec <= QUALITY_SECONDS),
                     "not measured" if sec is None else f"{sec:.3f} s", ""))
    return out


def quality_section(paths: Sequence[Path]) -> list[str]:
    """Goal guess and field fit of each model on val pairs, beside chance and the hand rule."""
    records = [load_quality(p) for p in paths]
    lines = ["## Model quality (`dipp model quality`, val pairs of unseen houses)", "",
             "Goal hit: the argmax of Û_nav within 0.5 m of the success zone; on / off: whether the goal is "
             "already on the partial map. References on the same pairs: chance (a random traversable cell) and "
             "the hand rule (the seen free cell near the goal's marks with the most clearance; random off the "
             "map).", ""]
    header = ["model", "data", "pairs", "goal hit", "on map", "off map", "corr topo", "corr nav", "NR", "precision",
              "s / decision"]
    rows, seen_refs, seen_rooms = [], set(), set()
    for q in records:
        f = q.figures
        data = q.data
        rows.append([q.label, data, str(q.pairs), fmt(f["goal_hit"]), fmt(f["goal_hit_on_map"]),
                     fmt(f["goal_hit_off_map"]), fmt(f["corr_topo"]), fmt(f["corr_nav"]), fmt(f["node_recall"]),
                     fmt(f["node_precision"]), fmt(f["seconds_per_decision"])])
        key = (data, q.pairs)
        if key not in seen_refs:  # the references depend only on the pairs
            seen_refs.add(key)
            for name in ("chance", "hand_rule"):
                r = q.references[name]
                rows.append([name.replace("_", " "), data, str(q.pairs), fmt(r["goal_hit"]), fmt(r["goal_hit_on_map"]),
                             fmt(r["goal_hit_off_map"]), "", "", "", "", ""])
        if key not in seen_rooms and any(name in q.references for name in ROOM_REFERENCES):
            seen_rooms.add(key)  # from the first file of these pairs scored with --scenes
            for name, label in ROOM_REFERENCES.items():
                if name in q.references:
                    rows.append([label, data, str(q.pairs), "", "", fmt(q.references[name]["goal_hit_off_map"]),
                                 "", "", "", "", ""])
    lines += markdown_table(header, rows, "llr" + "r" * (len(header) - 3))
    lines += _beyond_table(records)
    lines += ["", "From " + ", ".join(f"quality file `{p}`" for p in paths) + "."]  # a rerun finds them here
    for q in records:
        if q.kind != "diffusion" or q.on_train_pairs:  # the targets are for houses the model never saw
            continue
        lines += ["", f"Targets for {q.label} on {q.data}:", ""]
        lines += [f"- {c.text}: **{c.verdict}** ({c.ours})" for c in quality_checks(q)]
    return lines


def _beyond_table(records: Sequence[QualityRecord]) -> list[str]:
    """The figures past the argmax, for the files that have them: how the field orders the unseen house
    when the goal is not yet seen, and Node Recall at the precision floor over peak heights."""
    have = [q for q in records if q.beyond]
    if not have:
        return []
    lines = ["", "Off the map, goal ranking: the ROC area of Û_nav for the cells near the success zone against the "
             "other unseen traversable cells (0.5 knows nothing); its reference orders the unseen cells nearest "
             "the explored area first. Node Recall at the precision floor: the best recall over Û_topo peak heights "
             "0.01-0.9 whose precision is at least the floor; beside it the true U_topo's peaks, the most the peak "
             "readout recalls.", ""]
    header = ["model", "data", "goal ranking off map", "nearest seen first", "NR at precision floor",
              "precision", "peak height", "true U_topo peaks"]
    rows, seen = [], set()
    for q in have:
        b = q.beyond
        height = b.get("node_threshold")
        target = "—" if b.get("target_node_recall") is None else \
            f"{b['target_node_recall']:.3f} at {b['target_node_precision']:.3f}"
        rows.append([q.label, q.data, fmt(b.get("goal_auc_off_map")),
                     fmt(b.get("near_seen_auc")), fmt(b.get("node_recall")), fmt(b.get("node_precision")),
                     "—" if height is None else f"{height:g}", target])
        if "room_type" in q.references and (q.data, q.pairs) not in seen:  # depends only on the pairs
            seen.add((q.data, q.pairs))
            rows.append([ROOM_REFERENCES["room_type"], q.data, fmt(q.references["room_type"]["goal_auc_off_map"]),
                         "", "", "", "", ""])
    return lines + markdown_table(header, rows, "ll" + "r" * (len(header) - 2))
