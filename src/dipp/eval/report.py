"""``dipp report``: markdown tables like the paper's Tables I-III, our numbers beside the paper's.

The report reads evaluation folders (``summary.json``, or ``episodes.jsonl`` when the summary is
missing; the episodes, where a folder has them, to compare runs on the episodes they share), sorts
the runs into the paper's tables by agent and settings, and checks the paper's orderings and the
project's targets on the paired differences. Everything but the file reading and the figure is a
pure function of the loaded records, so the tables are easy to test without running a simulation.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import date
from pathlib import Path

from dipp.agents.registry import AGENTS
from dipp.categories import GOAL_CATEGORIES
from dipp.eval.report_agents import stalls_section
from dipp.eval.report_common import (
    MET,
    NOT_CHECKED,
    NOT_MET,
    NOT_SHOWN,
    Claim,
    RunRecord,
    fmt,
    fmt_ci,
    fmt_n,
    interval_verdict,
    load_run,
    markdown_table,
)
from dipp.eval.report_model import quality_section, sampling_section
from dipp.eval.report_pairs import fmt_diff, paired_difference, pairs_section

# ---------------------------------------------------------------------------- the paper's numbers
#: Table I (Gibson ObjectNav val): (SR, SPL, DTS). The paper has no oracle row.
PAPER_TABLE1: dict[str, tuple[float, float, float]] = {
    "fbe": (0.643, 0.283, 1.78),  # "Frontier Exploration [25]"
    "dipp-fusion": (0.748, 0.454, 1.18),  # "DIPP (Potential Fusion)"
    "dipp-hier": (0.807, 0.476, 1.08),  # "DIPP (Hierarchical System)"
}
#: Table II: the reactive (fusion) planner's alpha sweep, (SR, SPL, DTS).
PAPER_TABLE2: dict[float, tuple[float, float, float]] = {
    0.0: (0.641, 0.347, 1.98),
    0.3: (0.701, 0.412, 1.49),
    0.5: (0.748, 0.454, 1.18),
    0.7: (0.724, 0.435, 1.24),
}
#: Table III: the training curriculum, fusion planner at alpha 0.5, (SR, SPL, DTS).
PAPER_TABLE3: dict[str, tuple[float, float, float]] = {
    "stage1+2": (0.748, 0.454, 1.18),  # "Ours (Stage 1 + Stage 2)"
    "stage2-only": (0.542, 0.291, 2.53),  # "Ours (Only Stage 2)"
}
#: Node Recall at 1.5 m (Sec. V-B-1, text beside Table I).
PAPER_NODE_RECALL: dict[str, float] = {"dipp-hier": 0.61, "random-nodes": 0.11, "frontier-nodes": 0.22}

#: The targets this reproduction set itself, in SR / SPL points (hundredths).
TARGET_HIER_VS_FBE_SR = 16.0
TARGET_HIER_VS_FBE_SPL = 19.0
TARGET_HIER_VS_FUSION_SR = 6.0
TARGET_NODE_RECALL = 0.61

METHOD_NAMES: dict[str, str] = {name: spec.title for name, spec in AGENTS.items()}
CURRICULUM_NAMES = {"stage1+2": "Stage 1 + Stage 2", "stage2-only": "Only Stage 2"}
MAIN_ALPHA = 0.5
_EPS = 1e-9
_METRICS = ("sr", "spl", "dts", "node_recall")


# ---------------------------------------------------------------------------------- classifying
@dataclass(frozen=True)
class Classified:
    """The runs sorted into the report's slots (each slot may hold several runs, in input order)."""

    hier: list[RunRecord]  # dipp-hier, any model (Table I, Node Recall)
    fusion_by_alpha: dict[float, list[RunRecord]]  # dipp-fusion on the model of Table I (Table II)
    fusion_by_curriculum: dict[str, list[RunRecord]]  # dipp-fusion at alpha 0.5 (Table III)
    fbe: list[RunRecord]
    regress: list[RunRecord]  # dipp-regress: the hierarchical agent on the regression twin (Table I)
    oracle: list[RunRecord]
    oracle_rooms: list[RunRecord]  # the ceiling of a room-level prior (not in the paper)
    random_nodes: list[RunRecord]
    frontier_nodes: list[RunRecord]
    other: list[RunRecord]

    @property
    def fusion(self) -> list[RunRecord]:
        """Table I's fusion row: alpha 0.5, the hierarchical runs' model."""
        return self.fusion_by_alpha.get(MAIN_ALPHA, [])


def curriculum_key(run: RunRecord) -> str:
    """Table III's row: the model's curriculum, or its checkpoint when the summary does not say."""
    if run.curriculum is not None:
        return run.curriculum
    return f"checkpoint {run.settings.get('checkpoint') or '?'}"


def main_hier(hier: Sequence[RunRecord]) -> RunRecord | None:
    """The hierarchical run the claims are checked on: a Stage 1+2 one first, else any."""
    return pick([r for r in hier if r.main_model] or list(hier))


def _main_model(hier: Sequence[RunRecord]):
    """The model of Tables I and II: the one of ``main_hier``, so a fusion run on that model sits
    beside it whatever its curriculum."""
    run = main_hier(hier)
    if run is None:
        return lambda r: r.main_model

    def same(r: RunRecord) -> bool:
        ck, main_ck = r.settings.get("checkpoint"), run.settings.get("checkpoint")
        return r.curriculum == run.curriculum and (ck is None or main_ck is None or ck == main_ck
                                                   or _same_weights(r.settings, run.settings))

    return same


def _same_weights(a: dict, b: dict) -> bool:
    """Two runs' settings name the same weights from two checkouts: the checkpoint folder's name and the
    model record (stage, step, curriculum, init) the run wrote agree (the path before it may differ)."""
    ma, mb = a.get("model"), b.get("model")
    return bool(ma) and ma == mb and Path(str(a["checkpoint"])).name == Path(str(b["checkpoint"])).name


def classify(runs: Iterable[RunRecord]) -> Classified:
    """Sort runs by agent and settings into the tables' slots."""
    runs = list(runs)
    is_main = _main_model([r for r in runs if r.agent == "dipp-hier"])
    by_agent: dict[str, list[RunRecord]] = {}
    by_alpha: dict[float, list[RunRecord]] = {}
    by_curr: dict[str, list[RunRecord]] = {}
    other: list[RunRecord] = []
    for r in runs:
        if r.agent == "dipp-fusion":
            a = r.alpha
            if a is not None and is_main(r):
                by_alpha.setdefault(round(a, 6), []).append(r)
            if a is not None and abs(a - MAIN_ALPHA) < _EPS:
                by_curr.setdefault(curriculum_key(r), []).append(r)
        elif r.agent in METHOD_NAMES:
            by_agent.setdefault(r.agent, []).append(r)
        else:
            other.append(r)
    return Classified(hier=by_agent.get("dipp-hier", []), fusion_by_alpha=dict(sorted(by_alpha.items())),
                      fusion_by_curriculum=by_curr, fbe=by_agent.get("fbe", []),
                      regress=by_agent.get("dipp-regress", []),
                      oracle=by_agent.get("oracle-potential", []), oracle_rooms=by_agent.get("oracle-rooms", []),
                      random_nodes=by_agent.get("random-nodes", []),
                      frontier_nodes=by_agent.get("frontier-nodes", []), other=other)


def pick(runs: Sequence[RunRecord]) -> RunRecord | None:
    """The run a claim is checked on when a slot holds several: complete first, then the most episodes."""
    if not runs:
        return None
    return max(runs, key=lambda r: (r.complete is not False, r.n))


# ----------------------------------------------------------------------------------- formatting
def _paper(values: tuple[float, float, float] | None) -> list[str]:
    return ["—"] * 3 if values is None else [fmt(values[0]), fmt(values[1]), fmt(values[2], 2)]


def _metric_row(label: str, run: RunRecord | None, paper: tuple[float, float, float] | None) -> list[str]:
    if run is None:
        return [label, "not run", "—", "—", "—", "—", *_paper(paper)]
    return [label, f"`{run.name}`", fmt_ci(run, "sr"), fmt_ci(run, "spl"), fmt_ci(run, "dts"), fmt_n(run),
            *_paper(paper)]


_METRIC_HEADER = ["Run", "SR", "SPL", "DTS", "n", "paper SR", "paper SPL", "paper DTS"]


def _rows(label: str, runs: Sequence[RunRecord], paper: tuple[float, float, float] | None) -> list[list[str]]:
    return [_metric_row(label, r, paper) for r in runs] or [_metric_row(label, None, paper)]


def _dipp_rows(label: str, runs: Sequence[RunRecord], paper: tuple[float, float, float] | None) -> list[list[str]]:
    """Rows of a DIPP planner: a run on an Only Stage 2 model says so, as Table III would file it,
    and a run with the paper's planner says that."""
    rows = []
    for r in runs:
        name = label
        if not r.main_model:
            name += f" ({CURRICULUM_NAMES['stage2-only']})"
        if r.paper_planner:
            name += " (the paper's planner)"
        rows.append(_metric_row(name, r, paper))
    return rows or [_metric_row(label, None, paper)]


# --------------------------------------------------------------------------------------- tables
def table1(c: Classified) -> list[str]:
    """Table I: main results, the two DIPP planners beside FBE and the oracle potential."""
    title = "## Table I: main results (SR / SPL / DTS, 95 % CI)"
    if not (c.hier or c.fusion or c.fbe or c.oracle or c.regress):
        return [title, "", "No runs for Table I (agents dipp-hier, dipp-fusion at alpha 0.5, fbe, oracle-potential)."]
    rows = _dipp_rows(METHOD_NAMES["dipp-hier"], c.hier, PAPER_TABLE1["dipp-hier"])
    rows += _dipp_rows("DIPP (fusion, α 0.5)", c.fusion, PAPER_TABLE1["dipp-fusion"])
    rows += _rows("FBE", c.fbe, PAPER_TABLE1["fbe"])
    rows += _dipp_rows(METHOD_NAMES["dipp-regress"], c.regress, None)  # not in the paper
    if c.oracle_rooms:  # between FBE and the oracle: what knowing the rooms, not the goal, gives
        rows += _rows("Oracle rooms (privileged)", c.oracle_rooms, None)
    rows += _rows("Oracle potential", c.oracle, None)
    return [title, "", *markdown_table(["Method", *_METRIC_HEADER], rows, "llrrrrrrr")]


def table2(c: Classified) -> list[str]:
    """Table II: the fusion planner's alpha sweep (the hierarchical runs' model, see ``classify``)."""
    title = "## Table II: fusion weight α (reactive planner, the model of Table I)"
    if not c.fusion_by_alpha:
        return [title, "", "No runs for Table II (agent dipp-fusion on the model of Table I)."]
    rows: list[list[str]] = []
    for a in sorted(set(c.fusion_by_alpha) | set(PAPER_TABLE2)):
        paper = next((v for k, v in PAPER_TABLE2.items() if abs(k - a) < _EPS), None)
        rows += _rows(f"{a:.1f}", c.fusion_by_alpha.get(a, []), paper)
    return [title, "", *markdown_table(["α", *_METRIC_HEADER], rows, "llrrrrrrr")]


def table3(c: Classified) -> list[str]:
    """Table III: the two-stage curriculum against Stage 2 only (fusion planner, alpha 0.5)."""
    title = "## Table III: training curriculum (fusion planner, α 0.5)"
    if not c.fusion_by_curriculum:
        return [title, "", "No runs for Table III (agent dipp-fusion at alpha 0.5)."]
    keys = ["stage1+2", "stage2-only"] + [k for k in c.fusion_by_curriculum if k not in PAPER_TABLE3]
    rows: list[list[str]] = []
    for k in keys:
        rows += _rows(CURRICULUM_NAMES.get(k, k), c.fusion_by_curriculum.get(k, []), PAPER_TABLE3.get(k))
    return [title, "", *markdown_table(["Training", *_METRIC_HEADER], rows, "llrrrrrrr")]


def table_node_recall(c: Classified) -> list[str]:
    """Node Recall at 1.5 m: DIPP's generated nodes against random and frontier node placement."""
    title = "## Node Recall (1.5 m)"
    slots = [("DIPP (hierarchical)", c.hier, "dipp-hier"), ("Random nodes", c.random_nodes, "random-nodes"),
             ("Frontier nodes", c.frontier_nodes, "frontier-nodes")]
    if not any(runs for _, runs, _ in slots):
        return [title, "", "No runs for Node Recall (agents dipp-hier, random-nodes, frontier-nodes)."]
    rows: list[list[str]] = []
    for label, runs, key in slots:
        paper = fmt(PAPER_NODE_RECALL[key], 2)
        rows += [[label, f"`{r.name}`", fmt_ci(r, "node_recall"), fmt_n(r), paper] for r in runs]
        if not runs:
            rows.append([label, "not run", "—", "—", paper])
    return [title, "", *markdown_table(["Method", "Run", "Node Recall", "n", "paper"], rows, "llrrr")]


def table_per_category(c: Classified) -> list[str]:
    """SR / SPL per goal category for the hierarchical DIPP run and FBE."""
    title = "## Per goal category (SR / SPL)"
    runs = [(METHOD_NAMES["dipp-hier"], main_hier(c.hier)), ("FBE", pick(c.fbe))]
    present = [(label, r) for label, r in runs if r is not None and r.per_category]
    if not present:
        return [title, "", "No per-category results (dipp-hier or fbe runs with per_category)."]
    cats = {k for _, r in present for k in r.per_category}
    order = [k for k in GOAL_CATEGORIES if k in cats] + sorted(cats - set(GOAL_CATEGORIES))
    header = ["Category"]
    for label, _ in present:
        header += [f"{label} SR", "SPL", "n"]
    rows = []
    for k in order:
        row = [k]
        for _, r in present:
            s = r.per_category.get(k)
            row += ["—", "—", "0"] if s is None else [fmt(s.sr), fmt(s.spl), str(s.n)]
        rows.append(row)
    note = "Runs: " + ", ".join(f"{label} `{r.name}`" for label, r in present)
    return [title, "", note, "", *markdown_table(header, rows)]


# --------------------------------------------------------------------------------------- claims
@dataclass(frozen=True)
class Side:
    """A run a claim compares: its short name in the claim, and the table row it is, in that table's
    words (named when it was not run)."""

    name: str
    run: RunRecord | None
    row: str


def claim_sides(c: Classified) -> dict[str, Side]:
    """The runs the claims are checked on, one per slot (see ``pick`` and ``main_hier``)."""
    hier = main_hier(c.hier)
    by_curr = c.fusion_by_curriculum
    table3 = "fusion at α 0.5 on {} model (Table III)"
    return {s.name: s for s in (
        Side("hier", hier, "DIPP (hierarchical) (Table I)"),
        Side("fusion", pick(c.fusion), "DIPP fusion at α 0.5 (Table I)"),
        Side("α 0.0", pick(c.fusion_by_alpha.get(0.0, [])), "DIPP fusion at α 0.0 (Table II)"),
        Side("FBE", pick(c.fbe), "FBE (Table I)"),
        Side("Stage 1+2", pick(by_curr.get("stage1+2", [])), table3.format("a Stage 1 + Stage 2")),
        Side("Only Stage 2", pick(by_curr.get("stage2-only", [])), table3.format("an Only Stage 2")),
        Side("DIPP", hier, "DIPP (hierarchical) (Node Recall)"),
        Side("frontier", pick(c.frontier_nodes), "Frontier nodes (Node Recall)"),
        Side("random", pick(c.random_nodes), "Random nodes (Node Recall)"))}


def _not_run(text: str, sides: Sequence[Side]) -> Claim | None:
    absent = [s.row for s in sides if s.run is None]
    return Claim(text, NOT_CHECKED, "not run: " + ", ".join(absent), "—") if absent else None


def _all_of(verdicts: Sequence[str]) -> str:
    """A claim made of several comparisons: met when each is, NOT met when one is."""
    if all(v == MET for v in verdicts):
        return MET
    return NOT_MET if NOT_MET in verdicts else NOT_SHOWN


def claim_beats(text: str, pairs: Sequence[tuple[Side, Side]], metric: str, margin_points: float = 0.0,
                seed: int = 0) -> Claim:
    """In each pair the first run beats the second on ``metric`` by more than ``margin_points``
    (hundredths), decided on their paired difference over the shared episodes."""
    # named in the claim's order: each pair's leader, then the runs they lead
    sides = list({s.name: s for s in [a for a, _ in pairs] + [b for _, b in pairs]}.values())
    missing = _not_run(text, sides)
    if missing is not None:
        return missing
    ours = ", ".join(f"{s.name} {fmt(s.run.value(metric))}" for s in sides if s.run is not None)
    diffs = [(a, b, paired_difference(a.run, b.run, metric, seed)) for a, b in pairs
             if a.run is not None and b.run is not None]  # all of them, past _not_run
    apart = [f"{a.name}/{b.name}" for a, b, d in diffs if d.n == 0]
    if apart:
        return Claim(text, NOT_CHECKED, ours, f"no shared episodes with {metric} in both: " + ", ".join(apart))
    verdict = _all_of([interval_verdict(d.lo, d.hi, margin_points / 100.0) for _, _, d in diffs
                       if d.lo is not None and d.hi is not None])
    note = "; ".join(f"{a.name} − {b.name} {fmt_diff(d)}, {d.n} shared" for a, b, d in diffs)
    return Claim(text, verdict, ours, note)


def claim_at_least(text: str, side: Side, metric: str, target: float) -> Claim:
    """The run's ``metric`` reaches ``target``, decided on the run's own 95 % interval."""
    missing = _not_run(text, [side])
    if missing is not None:
        return missing
    assert side.run is not None
    v, ci = side.run.value(metric), side.run.ci.get(metric)
    if v is None or ci is None:
        return Claim(text, NOT_CHECKED, fmt(v), f"no {metric} interval for {side.name}")
    return Claim(text, interval_verdict(ci[0], ci[1], target), fmt(v), f"{side.name} [{ci[0]:.2f}, {ci[1]:.2f}]")


def claims(c: Classified, seed: int = 0) -> list[Claim]:
    """The paper's orderings and the project's targets, checked on our numbers."""
    s = claim_sides(c)
    h, f, fbe, s12, s2 = s["hier"], s["fusion"], s["FBE"], s["Stage 1+2"], s["Only Stage 2"]
    return [
        claim_beats("SR: hierarchical > fusion (α 0.5) > fusion α 0.0", [(h, f), (f, s["α 0.0"])], "sr", seed=seed),
        claim_beats("SR: every DIPP planner > FBE", [(h, fbe), (f, fbe)], "sr", seed=seed),
        claim_beats("SPL: every DIPP planner > FBE", [(h, fbe), (f, fbe)], "spl", seed=seed),
        claim_beats("SR: Stage 1+2 > Only Stage 2", [(s12, s2)], "sr", seed=seed),
        claim_beats("SPL: Stage 1+2 > Only Stage 2", [(s12, s2)], "spl", seed=seed),
        claim_beats("NR: DIPP > frontier nodes > random nodes",
                    [(s["DIPP"], s["frontier"]), (s["frontier"], s["random"])], "node_recall", seed=seed),
        claim_beats(f"target: hier − FBE ≥ +{TARGET_HIER_VS_FBE_SR:g} SR points", [(h, fbe)], "sr",
                    TARGET_HIER_VS_FBE_SR, seed),
        claim_beats(f"target: hier − FBE ≥ +{TARGET_HIER_VS_FBE_SPL:g} SPL points", [(h, fbe)], "spl",
                    TARGET_HIER_VS_FBE_SPL, seed),
        claim_beats(f"target: hier − fusion ≥ +{TARGET_HIER_VS_FUSION_SR:g} SR points", [(h, f)], "sr",
                    TARGET_HIER_VS_FUSION_SR, seed),
        claim_at_least(f"target: DIPP Node Recall ≥ {TARGET_NODE_RECALL:g}", s["DIPP"], "node_recall",
                       TARGET_NODE_RECALL),
    ]


def compared_pairs(runs: Sequence[RunRecord], c: Classified) -> list[tuple[RunRecord, RunRecord]]:
    """The paired-differences table's rows: each run against FBE, then the pairs the SR and SPL
    claims compare, each pair once."""
    s = claim_sides(c)
    fbe = s["FBE"].run
    candidates = [(r, fbe) for r in runs]
    candidates += [(s[a].run, s[b].run) for a, b in (("hier", "fusion"), ("fusion", "α 0.0"),
                                                       ("Stage 1+2", "Only Stage 2"))]
    out: list[tuple[RunRecord, RunRecord]] = []
    seen: set[frozenset[int]] = set()
    for a, b in candidates:
        if a is None or b is None or a is b or frozenset((id(a), id(b))) in seen:
            continue
        seen.add(frozenset((id(a), id(b))))
        out.append((a, b))
    return out


def claims_section(c: Classified, seed: int = 0) -> list[str]:
    cl = claims(c, seed)
    counts = {v: sum(x.verdict == v for x in cl) for v in (MET, NOT_SHOWN, NOT_MET, NOT_CHECKED)}
    rows = [[x.text, x.ours, f"**{x.verdict}**" if x.verdict == NOT_MET else x.verdict, x.note] for x in cl]
    return ["## Claims", "",
            f"{counts[MET]} met, {counts[NOT_SHOWN]} not shown, {counts[NOT_MET]} NOT met, {counts[NOT_CHECKED]} "
            "not checked (a run missing, or no shared episodes).", "",
            "A claim that one run beats another is decided on their paired difference over the episodes both ran "
            "(the table above; in points): met when its 95 % interval lies above zero, or above the margin a target "
            "names; NOT met when it lies below; not shown when it holds it. The Node Recall target reads the run's "
            "own interval.", "",
            *markdown_table(["Claim", "Ours", "Result", "95 % interval"], rows, "llll")]


# ---------------------------------------------------------------------------------------- report
def _settings_note(r: RunRecord) -> str:
    s = r.settings
    parts = [f"{k} {s[k]}" for k in ("sampler", "steps", "guidance") if s.get(k) is not None]
    if r.alpha is not None:
        parts.append(f"α {r.alpha:g}")
    if r.curriculum:
        parts.append(CURRICULUM_NAMES.get(r.curriculum, r.curriculum))
    if r.paper_planner:
        parts.append("paper's planner")
    if r.model.get("step") is not None:
        parts.append(f"step {r.model['step']}")
    if r.source != "summary.json":
        parts.append(f"recomputed from {r.source}")
    return ", ".join(parts)


def header(runs: Sequence[RunRecord], today: str, c: Classified) -> list[str]:
    lines = ["# DIPP evaluation report", "", f"Date: {today}. Runs read: {len(runs)}.", ""]
    rows = [[f"`{r.path}`", r.agent, fmt_n(r), _settings_note(r) or "—"] for r in runs]
    lines += markdown_table(["Folder", "Agent", "n", "Settings"], rows, "llrl")
    if c.other:
        lines += ["", "Not in any table (unknown agent): " + ", ".join(f"`{r.name}` ({r.agent})" for r in c.other)]
    lines += ["", "Ours: mean [95 % bootstrap CI]. Paper: Gibson ObjectNav val (the paper's Tables I–III, Sec. V); "
              "our houses are procedural, so compare orderings, not absolute values."]
    return lines


def render(runs: Sequence[RunRecord], today: str, sampling: Path | None = None, figure_dir: Path | None = None,
           report_dir: Path | None = None, quality: Sequence[Path] = (), seed: int = 0) -> str:
    """The markdown for loaded runs (pure, except the sampling and quality files and the figure);
    ``seed`` drives the paired differences' bootstrap."""
    c = classify(runs)
    sections = [header(runs, today, c), table1(c), table2(c), table3(c), table_node_recall(c),
                table_per_category(c), pairs_section(compared_pairs(runs, c), seed), claims_section(c, seed)]
    stalls = stalls_section(runs)
    if stalls:
        sections.append(stalls)
    if quality:
        sections.append(quality_section(quality))
    if sampling is not None:
        sections.append(sampling_section(sampling, figure_dir, report_dir))
    return "\n\n".join("\n".join(s) for s in sections) + "\n"


def build_report(dirs: list[Path], sampling: Path | None = None, figure_dir: Path | None = None, *,
                 report_dir: Path | None = None, seed: int = 0, today: str | None = None,
                 quality: Sequence[Path] = ()) -> str:
    """Read the evaluation folders and return the markdown report. The sampler figure goes to
    ``figure_dir`` (linked relative to ``report_dir`` when given); ``seed`` drives recomputed CIs and
    the paired differences;
    ``quality``: ``dipp model quality --out`` files, shown as a table with the model targets."""
    if not dirs:
        raise ValueError("no evaluation folders given")
    from dipp.eval.report_lifelong import is_lifelong_folder, lifelong_section

    lifelong = [Path(d) for d in dirs if is_lifelong_folder(Path(d))]  # their own section, not Tables I-III
    runs = [load_run(Path(d), seed=seed) for d in dirs if Path(d) not in lifelong]
    today = today or date.today().isoformat()
    report_dir = report_dir if report_dir is not None else figure_dir
    text = (render(runs, today, sampling, figure_dir, report_dir, quality, seed) if runs
            else f"# DIPP evaluation report\n\nDate: {today}. Lifelong runs read: {len(lifelong)}.\n")
    if lifelong:
        text += "\n" + "\n".join(lifelong_section(lifelong, figure_dir, report_dir, seed)) + "\n"
    return text
