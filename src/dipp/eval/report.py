"""``dipp report``: markdown tables like the paper's Tables I-III, our numbers beside the paper's.

The report reads evaluation folders (``summary.json``, or ``episodes.jsonl`` when the summary is
missing), sorts the runs into the paper's tables by agent and settings, and checks the paper's
orderings and the issue's targets on our numbers. Everything but the file reading and the figure is
a pure function of the loaded records, so the tables are easy to test without running a simulation.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import date
from pathlib import Path

from dipp.agents.registry import AGENTS
from dipp.categories import GOAL_CATEGORIES
from dipp.eval.report_agents import stalls_section
from dipp.eval.report_common import Claim, RunRecord, fmt, fmt_ci, fmt_n, load_run, markdown_table
from dipp.eval.report_model import quality_section, sampling_section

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
        return r.curriculum == run.curriculum and (ck is None or main_ck is None or ck == main_ck)

    return same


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
                      oracle=by_agent.get("oracle-potential", []), random_nodes=by_agent.get("random-nodes", []),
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


# --------------------------------------------------------------------------------------- tables
def table1(c: Classified) -> list[str]:
    """Table I: main results, the two DIPP planners beside FBE and the oracle potential."""
    title = "## Table I: main results (SR / SPL / DTS, 95 % CI)"
    if not (c.hier or c.fusion or c.fbe or c.oracle or c.regress):
        return [title, "", "No runs for Table I (agents dipp-hier, dipp-fusion at alpha 0.5, fbe, oracle-potential)."]
    rows: list[list[str]] = []
    for r in c.hier or [None]:  # type: ignore[list-item]
        label = METHOD_NAMES["dipp-hier"]
        if r is not None and not r.main_model:
            label += f" ({CURRICULUM_NAMES.get(r.curriculum or '', r.curriculum)})"
        if r is not None and r.paper_planner:
            label += " (the paper's planner)"
        rows.append(_metric_row(label, r, PAPER_TABLE1["dipp-hier"]))
    rows += _rows("DIPP (fusion, α 0.5)", c.fusion, PAPER_TABLE1["dipp-fusion"])
    rows += _rows("FBE", c.fbe, PAPER_TABLE1["fbe"])
    rows += _rows(METHOD_NAMES["dipp-regress"], c.regress, None)  # not in the paper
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
def cis_overlap(a: RunRecord, b: RunRecord, metric: str) -> bool | None:
    """Whether the two runs' 95 % CIs of ``metric`` overlap (None when one is unknown)."""
    ca, cb = a.ci.get(metric), b.ci.get(metric)
    if ca is None or cb is None:
        return None
    return ca[0] <= cb[1] and cb[0] <= ca[1]


def _overlap_note(pairs: Sequence[tuple[str, RunRecord, str, RunRecord]], metric: str) -> str:
    parts = []
    for na, a, nb, b in pairs:
        o = cis_overlap(a, b, metric)
        parts.append(f"{na}/{nb}: {'unknown' if o is None else ('overlap' if o else 'disjoint')}")
    return "; ".join(parts)


def _missing(text: str, needed: dict[str, RunRecord | None]) -> Claim | None:
    absent = [k for k, v in needed.items() if v is None]
    return Claim(text, None, "missing: " + ", ".join(absent), "—") if absent else None


def claim_order(text: str, named: Sequence[tuple[str, RunRecord | None]], metric: str) -> Claim:
    """named[0] > named[1] > ... on ``metric`` (strictly)."""
    miss = _missing(text, dict(named))
    if miss is not None:
        return miss
    runs = [(n, r) for n, r in named if r is not None]
    vals = [r.value(metric) for _, r in runs]
    if any(v is None for v in vals):
        return Claim(text, None, f"no {metric} for " + ", ".join(n for (n, _), v in zip(runs, vals) if v is None), "—")
    met = all(x > y for x, y in zip(vals, vals[1:]))  # type: ignore[operator]
    ours = " > ".join(fmt(v) for v in vals) if met else " vs ".join(fmt(v) for v in vals)
    pairs = [(runs[i][0], runs[i][1], runs[i + 1][0], runs[i + 1][1]) for i in range(len(runs) - 1)]
    return Claim(text, met, ours, _overlap_note(pairs, metric))


def claim_all_above(text: str, tops: Sequence[tuple[str, RunRecord | None]], base: tuple[str, RunRecord | None],
                    metric: str) -> Claim:
    """Every run in ``tops`` beats ``base`` on ``metric``."""
    miss = _missing(text, {**dict(tops), base[0]: base[1]})
    if miss is not None:
        return miss
    b = base[1]
    assert b is not None
    vb = b.value(metric)
    vals = [(n, r, r.value(metric)) for n, r in tops if r is not None]
    if vb is None or any(v is None for _, _, v in vals):
        return Claim(text, None, f"no {metric}", "—")
    met = all(v > vb for _, _, v in vals)  # type: ignore[operator]
    ours = ", ".join(f"{n} {fmt(v)}" for n, _, v in vals) + f" vs {base[0]} {fmt(vb)}"
    return Claim(text, met, ours, _overlap_note([(n, r, base[0], b) for n, r, _ in vals], metric))


def claim_gap(text: str, a: tuple[str, RunRecord | None], b: tuple[str, RunRecord | None], metric: str,
              points: float) -> Claim:
    """a - b >= ``points`` hundredths on ``metric``."""
    miss = _missing(text, {a[0]: a[1], b[0]: b[1]})
    if miss is not None:
        return miss
    ra, rb = a[1], b[1]
    assert ra is not None and rb is not None
    va, vb = ra.value(metric), rb.value(metric)
    if va is None or vb is None:
        return Claim(text, None, f"no {metric}", "—")
    gap = 100.0 * (va - vb)
    return Claim(text, gap >= points - _EPS, f"{gap:+.1f} points ({fmt(va)} − {fmt(vb)})",
                 _overlap_note([(a[0], ra, b[0], rb)], metric))


def claim_at_least(text: str, name: str, run: RunRecord | None, metric: str, target: float) -> Claim:
    """run's ``metric`` >= target; the note says whether the CI contains the target."""
    miss = _missing(text, {name: run})
    if miss is not None:
        return miss
    assert run is not None
    v = run.value(metric)
    if v is None:
        return Claim(text, None, f"no {metric} for {name}", "—")
    ci = run.ci.get(metric)
    note = "unknown" if ci is None else (
        f"CI [{ci[0]:.2f}, {ci[1]:.2f}] {'contains' if ci[0] <= target <= ci[1] else 'excludes'} {target:g}")
    return Claim(text, v >= target - _EPS, fmt(v), note)


def claims(c: Classified) -> list[Claim]:
    """The paper's orderings and the issue's targets, checked on our numbers."""
    hier = main_hier(c.hier)
    fusion = pick(c.fusion)
    alpha0 = pick(c.fusion_by_alpha.get(0.0, []))
    fbe = pick(c.fbe)
    s12, s2 = pick(c.fusion_by_curriculum.get("stage1+2", [])), pick(c.fusion_by_curriculum.get("stage2-only", []))
    rnd, fro = pick(c.random_nodes), pick(c.frontier_nodes)
    h, f = ("hier", hier), ("fusion", fusion)
    return [
        claim_order("SR: hierarchical > fusion (α 0.5) > fusion α 0.0", [h, f, ("α 0.0", alpha0)], "sr"),
        claim_all_above("SR: every DIPP planner > FBE", [h, f], ("FBE", fbe), "sr"),
        claim_all_above("SPL: every DIPP planner > FBE", [h, f], ("FBE", fbe), "spl"),
        claim_order("SR: Stage 1+2 > Only Stage 2", [("stage1+2", s12), ("stage2-only", s2)], "sr"),
        claim_order("SPL: Stage 1+2 > Only Stage 2", [("stage1+2", s12), ("stage2-only", s2)], "spl"),
        claim_order("NR: DIPP > frontier nodes > random nodes",
                    [("DIPP", hier), ("frontier", fro), ("random", rnd)], "node_recall"),
        claim_gap(f"target: hier − FBE ≥ +{TARGET_HIER_VS_FBE_SR:g} SR points", h, ("FBE", fbe), "sr",
                  TARGET_HIER_VS_FBE_SR),
        claim_gap(f"target: hier − FBE ≥ +{TARGET_HIER_VS_FBE_SPL:g} SPL points", h, ("FBE", fbe), "spl",
                  TARGET_HIER_VS_FBE_SPL),
        claim_gap(f"target: hier − fusion ≥ +{TARGET_HIER_VS_FUSION_SR:g} SR points", h, f, "sr",
                  TARGET_HIER_VS_FUSION_SR),
        claim_at_least(f"target: DIPP Node Recall ≥ {TARGET_NODE_RECALL:g}", "hier", hier, "node_recall",
                       TARGET_NODE_RECALL),
    ]


def claims_section(c: Classified) -> list[str]:
    cl = claims(c)
    rows = [[x.text, x.ours, f"**{x.verdict}**" if x.met is False else x.verdict, x.ci_note] for x in cl]
    met = sum(x.met is True for x in cl)
    checked = sum(x.met is not None for x in cl)
    return ["## Claims", "", f"{met} of {checked} checked claims met ({len(cl) - checked} not checked: runs missing).",
            "", *markdown_table(["Claim", "Ours", "Result", "95 % CIs"], rows, "llll")]


# ---------------------------------------------------------------------------------------- report
def _settings_note(r: RunRecord) -> str:
    s = r.settings
    parts = [f"{k} {s[k]}" for k in ("sampler", "steps", "guidance") if s.get(k) is not None]
    if r.alpha is not None:
        parts.append(f"α {r.alpha:g}")
    if r.curriculum:
        parts.append(r.curriculum)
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
           report_dir: Path | None = None, quality: Sequence[Path] = ()) -> str:
    """The markdown for loaded runs (pure, except the sampling and quality files and the figure)."""
    c = classify(runs)
    sections = [header(runs, today, c), table1(c), table2(c), table3(c), table_node_recall(c),
                table_per_category(c), claims_section(c)]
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
    ``figure_dir`` (linked relative to ``report_dir`` when given); ``seed`` drives recomputed CIs;
    ``quality``: ``dipp model quality --out`` files, shown as a table with the model targets."""
    if not dirs:
        raise ValueError("no evaluation folders given")
    runs = [load_run(Path(d), seed=seed) for d in dirs]
    return render(runs, today or date.today().isoformat(), sampling, figure_dir,
                  report_dir if report_dir is not None else figure_dir, quality)
