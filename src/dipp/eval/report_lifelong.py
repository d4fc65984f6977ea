"""The report's lifelong section: lifelong evaluation folders (``dipp eval --lifelong``) as a table
per agent and memory setting, the paired differences that say what memory is worth (SPL of the
subtasks after the first, per sequence, setting (a) against (b) and (c) on the sequences both ran),
a plot of SPL against the subtask's index, and the picture of one sequence. Everything but the file
reading and the figures is a pure function of the loaded records."""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dipp.agents.registry import AGENTS
from dipp.eval.lifelong import MEMORY, MEMORY_TITLES, later_spl, summarize_lifelong
from dipp.eval.metrics import bootstrap_ci, paired_bootstrap_ci
from dipp.eval.report_common import MET, NOT_MET, fmt, interval_verdict, load_json, markdown_table
from dipp.eval.report_pairs import points
from dipp.fileio import atomic_write_png
from dipp.seeding import derive_seed

#: GOAT-Bench (Khanna et al., CVPR 2024; HM3D, its own agents and goal kinds), quoted for scale only.
GOAT_NOTE = ("For scale only (another benchmark: GOAT-Bench, Khanna et al., CVPR 2024, 5-10 goals per HM3D house, "
             "500 actions per subtask): there a modular agent that drops its map between subtasks falls from SPL "
             "17.6 to 9.4 (SR 26.4 to 21.2), and its SPL rises from 12.4 on the first subtask to 18.7 by the third.")


@dataclass(frozen=True)
class LifelongRun:
    path: Path
    agent: str
    memory: str
    summary: dict[str, Any]
    records: list[dict[str, Any]]  # one per sequence, its first record, in file order
    episodes: str | None  # the lifelong file it ran (config.json), for the pictures

    @property
    def label(self) -> str:
        title = AGENTS[self.agent].title if self.agent in AGENTS else self.agent
        return f"{title}, {MEMORY_TITLES.get(self.memory, self.memory)}"


def is_lifelong_folder(folder: Path) -> bool:
    """Whether an evaluation folder holds a lifelong run (its summary or config says which setting)."""
    for name in ("summary.json", "config.json"):
        path = Path(folder) / name
        if path.is_file():
            try:
                doc = json.loads(path.read_text())
            except (ValueError, UnicodeDecodeError):
                return False
            return isinstance(doc, dict) and doc.get("lifelong") is not None
    return False


def load_lifelong_run(folder: Path, seed: int = 0) -> LifelongRun:
    """A lifelong folder's sequences and summary (recomputed from episodes.jsonl when summary.json is
    missing)."""
    from dipp.eval.runner import first_records

    folder = Path(folder)
    records = list(first_records(folder / "episodes.jsonl").values())
    for i, r in enumerate(records, 1):
        if not isinstance(r.get("subtasks"), list) or not r["subtasks"]:
            raise ValueError(f"{folder / 'episodes.jsonl'}: record {i} ({r.get('id')!r}) has no subtasks: not a "
                             "lifelong record")
    config = load_json(folder / "config.json") if (folder / "config.json").is_file() else {}
    if (folder / "summary.json").is_file():
        summary = load_json(folder / "summary.json")
    elif records:
        summary = summarize_lifelong(records, seed=seed, agent=records[0].get("agent"),
                                     settings=records[0].get("settings"))
    else:
        raise ValueError(f"{folder}: no summary.json and no finished sequences")
    agent = summary.get("agent") or config.get("agent")
    memory = summary.get("lifelong") or config.get("lifelong")
    if not isinstance(agent, str) or memory not in MEMORY:
        raise ValueError(f"{folder}: not a lifelong evaluation (agent {agent!r}, lifelong {memory!r})")
    return LifelongRun(folder, agent, memory, summary, records, config.get("episodes"))


def _ci_text(value, ci) -> str:
    if value is None:
        return "—"
    return fmt(value) + (f" [{fmt(ci[0])}, {fmt(ci[1])}]" if ci else "")


def _order(runs: Sequence[LifelongRun]) -> list[LifelongRun]:
    agents = list(dict.fromkeys(r.agent for r in runs))
    return sorted(runs, key=lambda r: (agents.index(r.agent), MEMORY.index(r.memory)))


def lifelong_table(runs: Sequence[LifelongRun]) -> list[str]:
    rows = []
    for r in _order(runs):
        s, ci, q = r.summary, r.summary.get("ci") or {}, r.summary.get("sequences") or {}
        n = f"{s['n']}" + ("" if s.get("complete") else f" of {s.get('total')}")
        rows.append([r.label, n, str(s.get("n_subtasks")), _ci_text(s.get("sr"), ci.get("sr")),
                     _ci_text(s.get("spl"), ci.get("spl")), _ci_text((s.get("later") or {}).get("spl"),
                                                                     ci.get("later_spl")),
                     fmt(s.get("dts")), fmt(q.get("subtasks_completed"), 2), fmt(q.get("length_ratio"), 2)])
    return markdown_table(["Agent, memory", "Sequences", "Subtasks", "SR", "SPL", "SPL after the first goal", "DTS",
                           "Subtasks completed / sequence", "Path / shortest"], rows, "lrrllllrr")


@dataclass(frozen=True)
class MemoryDiff:
    agent: str
    a: str  # memory settings compared, a minus b
    b: str
    n: int  # sequences both ran with subtasks after the first
    diff: float | None
    lo: float | None
    hi: float | None


def memory_differences(runs: Sequence[LifelongRun], seed: int = 0) -> list[MemoryDiff]:
    """Per agent, each pair of its memory settings ((a) - (b), (a) - (c), (b) - (c)): the paired
    difference of the sequences' mean SPL over their subtasks after the first, over the sequences
    both runs finished, with a 95 % bootstrap interval over those sequences."""
    out = []
    for agent in dict.fromkeys(r.agent for r in runs):
        by_memory = {r.memory: r for r in runs if r.agent == agent}
        for i, a in enumerate(MEMORY):
            for b in MEMORY[i + 1:]:
                if a not in by_memory or b not in by_memory:
                    continue
                va = {r["id"]: later_spl(r) for r in by_memory[a].records}
                vb = {r["id"]: later_spl(r) for r in by_memory[b].records}
                shared = sorted(k for k in va.keys() & vb.keys() if va[k] is not None and vb[k] is not None)
                if not shared:
                    out.append(MemoryDiff(agent, a, b, 0, None, None, None))
                    continue
                xa, xb = [va[k] for k in shared], [vb[k] for k in shared]
                lo, hi = paired_bootstrap_ci(xa, xb, seed=derive_seed(seed, agent, a, b))
                out.append(MemoryDiff(agent, a, b, len(shared), sum(xa) / len(xa) - sum(xb) / len(xb), lo, hi))
    return out


def differences_table(diffs: Sequence[MemoryDiff]) -> list[str]:
    if not diffs:
        return ["No agent has two memory settings among the folders given: nothing to compare."]
    rows = []
    for d in diffs:
        title = AGENTS[d.agent].title if d.agent in AGENTS else d.agent
        if d.diff is None:
            rows.append([title, f"{MEMORY_TITLES[d.a]} − {MEMORY_TITLES[d.b]}", "0", "—", "not checked"])
            continue
        verdict = {MET: "helps", NOT_MET: "hurts"}.get(interval_verdict(d.lo, d.hi), "not shown")
        rows.append([title, f"{MEMORY_TITLES[d.a]} − {MEMORY_TITLES[d.b]}", str(d.n),
                     f"{points(d.diff)} [{points(d.lo)}, {points(d.hi)}]", verdict])
    return markdown_table(["Agent", "Settings", "Sequences", "Δ SPL after the first goal (points) [95 %]",
                           "Keeping more"], rows, "llrll")


def index_curves(runs: Sequence[LifelongRun], seed: int = 0) -> dict[str, list[tuple[int, float, float, float, int]]]:
    """SPL by the subtask's index (1-based), per run label: (index, mean, lo, hi, n), the interval a
    bootstrap over the sequences that reached that index."""
    out = {}
    for r in _order(runs):
        longest = max(len(rec["subtasks"]) for rec in r.records) if r.records else 0
        curve = []
        for k in range(longest):
            v = [float(rec["subtasks"][k]["spl"]) for rec in r.records if len(rec["subtasks"]) > k]
            lo, hi = bootstrap_ci(v, seed=derive_seed(seed, r.agent, r.memory, k))
            curve.append((k + 1, sum(v) / len(v), lo, hi, len(v)))
        out[r.label] = curve
    return out


def index_figure(curves: dict[str, list[tuple[int, float, float, float, int]]], out: Path) -> Path:
    """SPL against the subtask's index: a line per agent and setting, its 95 % interval shaded."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    for i, (label, curve) in enumerate(curves.items()):
        if not curve:
            continue
        k, m, lo, hi, _ = zip(*curve)
        offset = (i - (len(curves) - 1) / 2) * 0.04  # lines side by side at each index, not on top of each other
        x = [v + offset for v in k]
        ax.plot(x, m, "-o", color=f"C{i}", ms=3, lw=1.2, label=label)
        ax.fill_between(x, lo, hi, color=f"C{i}", alpha=0.12)
    ax.set_xlabel("subtask in the sequence")
    ax.set_ylabel("SPL")
    ax.set_ylim(bottom=0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title("Lifelong: SPL by the subtask's place in the sequence (95 % intervals)", fontsize=9)
    fig.tight_layout()
    atomic_write_png(out, fig)
    plt.close(fig)
    return out


def _picture(runs: Sequence[LifelongRun], out: Path) -> tuple[Path, LifelongRun, dict] | None:
    """The first sequence of the run with the most graph (a DIPP agent keeping all, if any), drawn."""
    from dipp.sim.lifelong import read_lifelong_file
    from dipp.sim.scene import load_scene
    from dipp.viz.lifelong_plot import plot_sequence

    candidates = [r for r in _order(runs) if r.records and r.episodes and Path(r.episodes).is_file()]
    if not candidates:
        return None
    run = max(candidates, key=lambda r: (r.memory == "all", bool(r.records[0]["subtasks"][-1].get("nodes"))))
    record = run.records[0]
    seqs, _ = read_lifelong_file(run.episodes)
    seq = next((s for s in seqs if s.episode_id == record["id"]), None)
    if seq is None or not seq.scene_path or not Path(seq.scene_path).is_file():
        return None
    plot_sequence(load_scene(seq.scene_path), record, out, f"{run.label}: sequence {record['id']}")
    return out, run, record


def lifelong_section(folders: Sequence[Path], figure_dir: Path | None = None, report_dir: Path | None = None,
                     seed: int = 0) -> list[str]:
    runs = [load_lifelong_run(Path(f), seed) for f in folders]
    lines = ["## Lifelong: several goals per house without reset", "",
             "Each sequence runs its goals in turn in one house; a subtask ends at STOP or after its step limit and "
             "the next goal starts where the agent stands. Memory: (a) everything kept (map, graph), (b) the map "
             "kept, the graph rebuilt per goal, (c) everything reset per goal (ordinary ObjectNav from there). SPL "
             "per subtask from where it began; intervals resample whole sequences.", "",
             *lifelong_table(runs), "", "### What memory is worth (the same sequences)", "",
             *differences_table(memory_differences(runs, seed)), "", GOAT_NOTE]
    if figure_dir is None:
        return lines + ["", "(No figures: give a figure folder, `--figures DIR` or `--out FILE`.)"]
    figure_dir = Path(figure_dir)
    figure_dir.mkdir(parents=True, exist_ok=True)

    def link(p: Path) -> str:
        return Path(os.path.relpath(p, report_dir) if report_dir is not None else p).as_posix()

    png = index_figure(index_curves(runs, seed), figure_dir / "lifelong_spl_by_index.png")
    lines += ["", f"![SPL against the subtask's index]({link(png)})"]
    pic = _picture(runs, figure_dir / "lifelong_sequence.png")
    if pic is not None:
        path, run, record = pic
        lines += ["", f"One sequence ({record['id']}, {run.label}), after each subtask: its path in colour, the "
                      "earlier ones dotted, the goal's instances ringed, the graph as it stood then.", "",
                  f"![A lifelong sequence, subtask by subtask]({link(path)})"]
    return lines
