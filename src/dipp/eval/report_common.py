"""What every section of ``dipp report`` shares: the run records read from evaluation folders, the
cell formats, and the checked claim. The sections (report.py, report_pairs.py, report_agents.py,
report_model.py) import from here, never the other way round."""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dipp.config import PlannerConfig
from dipp.eval.runner import first_records, summarize

#: an episode is the same episode in two runs when its scene and id match
EpisodeKey = tuple[str, str]


# --------------------------------------------------------------------------------------- records
@dataclass(frozen=True)
class CategoryStats:
    """Per-goal-category means of one run."""

    sr: float
    spl: float
    dts: float
    node_recall: float | None
    n: int


@dataclass(frozen=True)
class RunRecord:
    """One evaluation folder, as the report needs it. ``complete`` is None when unknown (recomputed
    from episodes.jsonl); ``n_total`` is the planned episode count when the summary gives it."""

    path: Path
    agent: str
    settings: dict[str, Any]
    sr: float
    spl: float
    dts: float
    node_recall: float | None
    n: int
    n_errors: int = 0
    complete: bool | None = True
    n_total: int | None = None
    ci: dict[str, tuple[float, float]] = field(default_factory=dict)
    per_category: dict[str, CategoryStats] = field(default_factory=dict)
    source: str = "summary.json"
    #: per episode (scene, id): sr, spl, node_recall, from episodes.jsonl (empty without one)
    episodes: dict[EpisodeKey, dict[str, float | None]] = field(default_factory=dict)

    @property
    def name(self) -> str:
        return self.path.name or str(self.path)

    @property
    def model(self) -> dict[str, Any]:
        m = self.settings.get("model")
        return m if isinstance(m, dict) else {}

    @property
    def curriculum(self) -> str | None:
        c = self.model.get("curriculum")
        return str(c) if c is not None else None

    @property
    def alpha(self) -> float | None:
        """The fusion weight; a fusion run that leaves it null used the planner's default."""
        a = self.settings.get("alpha")
        if a is None:
            return PlannerConfig().alpha if self.agent == "dipp-fusion" else None
        return float(a)

    @property
    def paper_planner(self) -> bool:
        """Run with the paper's planner: no shortcut, no frontier fallback (False when unrecorded)."""
        return self.settings.get("shortcut") is False and self.settings.get("frontier_fallback") is False

    @property
    def main_model(self) -> bool:
        """Stage 1+2 model (or unknown curriculum): the model of Tables I and II when no hierarchical
        run names one (see ``classify``)."""
        return self.curriculum != "stage2-only"

    def value(self, metric: str) -> float | None:
        v = getattr(self, metric)
        return None if v is None or not math.isfinite(v) else float(v)


def number_field(obj: dict, key: str, where: str, optional: bool = False) -> float | None:
    v = obj.get(key)
    if v is None:
        if optional:
            return None
        raise ValueError(f"{where}: missing or null {key!r}")
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ValueError(f"{where}: {key!r} must be a number, got {v!r}")
    v = float(v)
    if optional and not math.isfinite(v):
        return None
    return v


def load_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON ({e.msg}, line {e.lineno})") from None


def _ci(raw: Any, where: str) -> dict[str, tuple[float, float]]:
    if raw is None:
        return {}
    if not isinstance(raw, dict):
        raise ValueError(f"{where}: 'ci' must be an object of [lo, hi] pairs")
    out: dict[str, tuple[float, float]] = {}
    for k, v in raw.items():
        if v is None:
            continue
        if not (isinstance(v, list | tuple) and len(v) == 2 and all(isinstance(x, int | float) for x in v)):
            raise ValueError(f"{where}: ci.{k} must be [lo, hi], got {v!r}")
        if all(math.isfinite(x) for x in v):
            out[str(k)] = (float(v[0]), float(v[1]))
    return out


def _load_summary(path: Path) -> RunRecord:
    return _run_from_summary(load_json(path), str(path), path.parent, "summary.json")


def _run_from_summary(s: Any, where: str, folder: Path, source: str) -> RunRecord:
    """A RunRecord from a summary (summary.json's, or dipp.eval.runner.summarize's over episodes.jsonl)."""
    if not isinstance(s, dict):
        raise ValueError(f"{where}: expected a JSON object")
    agent = s.get("agent") or (s.get("settings") or {}).get("agent")
    if not isinstance(agent, str):
        raise ValueError(f"{where}: missing 'agent'")
    settings = s.get("settings") or {}
    if not isinstance(settings, dict):
        raise ValueError(f"{where}: 'settings' must be an object")
    n = number_field(s, "n", where)
    per_cat: dict[str, CategoryStats] = {}
    raw_cat = s.get("per_category") or {}
    if not isinstance(raw_cat, dict):
        raise ValueError(f"{where}: 'per_category' must be an object")
    for cat, c in raw_cat.items():
        cw = f"{where}: per_category.{cat}"
        if not isinstance(c, dict):
            raise ValueError(f"{cw}: expected an object")
        per_cat[str(cat)] = CategoryStats(sr=number_field(c, "sr", cw), spl=number_field(c, "spl", cw),  # type: ignore[arg-type]
                                          dts=number_field(c, "dts", cw),  # type: ignore[arg-type]
                                          node_recall=number_field(c, "node_recall", cw, optional=True),
                                          n=int(number_field(c, "n", cw)))  # type: ignore[arg-type]
    n_total = next((s[k] for k in ("n_total", "n_planned", "n_episodes", "total") if isinstance(s.get(k), int)), None)
    complete = s.get("complete", True)
    return RunRecord(path=folder, agent=agent, settings=settings,
                     sr=number_field(s, "sr", where), spl=number_field(s, "spl", where),  # type: ignore[arg-type]
                     dts=number_field(s, "dts", where),  # type: ignore[arg-type]
                     node_recall=number_field(s, "node_recall", where, optional=True), n=int(n),  # type: ignore[arg-type]
                     n_errors=int(number_field(s, "n_errors", where, optional=True) or 0),
                     complete=bool(complete) if complete is not None else None, n_total=n_total,
                     ci=_ci(s.get("ci"), where), per_category=per_cat, source=source)


def _episode_records(path: Path) -> list[dict[str, Any]]:
    """The finished episodes of an episodes.jsonl, each once (its first record, as a resumed run keeps
    it), checked for the fields the summary and the paired comparisons read."""
    records = list(first_records(path).values())
    for i, ep in enumerate(records, start=1):
        where = f"{path}: record {i} ({ep.get('id')!r})"
        if "success" not in ep:
            raise ValueError(f"{where}: missing 'success'")
        for k in ("spl", "dts"):
            number_field(ep, k, where)
        number_field(ep, "node_recall", where, optional=True)
    return records


def episode_values(records: Iterable[dict[str, Any]]) -> dict[EpisodeKey, dict[str, float | None]]:
    """sr / spl / node_recall per episode (scene, id), read as dipp eval's summary reads them: an
    episode that raised is a failure."""
    out: dict[EpisodeKey, dict[str, float | None]] = {}
    for ep in records:
        nr = ep.get("node_recall")
        out.setdefault((str(ep.get("scene")), str(ep["id"])),
                       {"sr": float(bool(ep["success"])), "spl": float(ep["spl"]),
                        "node_recall": None if nr is None or not math.isfinite(nr) else float(nr)})
    return out


def _recompute(path: Path, records: list[dict[str, Any]], seed: int) -> RunRecord:
    """The summary of episodes.jsonl as ``dipp eval`` writes it (dipp.eval.runner.summarize: an
    episode that raised is a failure, the same bootstrap seeds)."""
    agent: str | None = None
    settings: dict[str, Any] = {}
    for ep in records:
        agent = agent or ep.get("agent")
        if not settings and isinstance(ep.get("settings"), dict):
            settings = ep["settings"]
    agent = agent or settings.get("agent")
    if not isinstance(agent, str):
        raise ValueError(f"{path}: no 'agent' in any episode")
    if not records:
        raise ValueError(f"{path}: no finished episodes")
    summary = summarize(records, seed=seed, agent=agent, settings=settings)
    summary["complete"] = None  # how many were planned is summary.json's to say
    return _run_from_summary(summary, str(path), path.parent, "episodes.jsonl")


def load_run(run_dir: Path, seed: int = 0) -> RunRecord:
    """Read an evaluation folder: summary.json, else recompute from episodes.jsonl (bootstrap
    ``seed``); the episodes, when the folder has them, for the same-episode comparisons."""
    run_dir = Path(run_dir)
    summary, episodes = run_dir / "summary.json", run_dir / "episodes.jsonl"
    if not summary.is_file() and not episodes.is_file():
        raise ValueError(f"{run_dir}: not an evaluation folder (no summary.json or episodes.jsonl)")
    records = _episode_records(episodes) if episodes.is_file() else []
    run = _load_summary(summary) if summary.is_file() else _recompute(episodes, records, seed)
    return dataclasses.replace(run, episodes=episode_values(records))


# ----------------------------------------------------------------------------------- formatting
def fmt(v: float | None, digits: int = 3) -> str:
    return "—" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"


def fmt_ci(run: RunRecord, metric: str) -> str:
    """'0.712 [0.65, 0.77]': the mean with its 95 % CI when known."""
    v = run.value(metric)
    if v is None:
        return "—"
    ci = run.ci.get(metric)
    return f"{v:.3f}" if ci is None else f"{v:.3f} [{ci[0]:.2f}, {ci[1]:.2f}]"


def fmt_n(run: RunRecord) -> str:
    """n, with the partial marker and the error count when they apply."""
    s = str(run.n)
    if run.complete is False:
        s += f" (partial, {run.n} of {run.n_total if run.n_total is not None else '?'})"
    if run.n_errors > 0:
        s += f", {run.n_errors} error{'s' if run.n_errors > 1 else ''}"
    return s


def markdown_table(header: Sequence[str], rows: Iterable[Sequence[str]], align: str | None = None) -> list[str]:
    align = align or "l" + "r" * (len(header) - 1)
    sep = ["---:" if a == "r" else "---" for a in align]
    return ["| " + " | ".join(header) + " |", "| " + " | ".join(sep) + " |",
            *("| " + " | ".join(r) + " |" for r in rows)]


# ---------------------------------------------------------------------------------------- claims
#: a claim's verdicts: met / NOT met when its interval lies wholly on one side of the target,
#: not shown when the interval holds the target, not checked when a run or its episodes are missing
MET, NOT_SHOWN, NOT_MET, NOT_CHECKED = "met", "not shown", "NOT met", "not checked"


@dataclass(frozen=True)
class Claim:
    """One checked statement, with our figures and the interval it was decided on."""

    text: str
    verdict: str
    ours: str
    note: str


def interval_verdict(lo: float, hi: float, target: float = 0.0) -> str:
    """Met when the whole interval lies above ``target``, NOT met when it lies below, not shown when
    it holds it: on a few episodes most differences are not shown either way."""
    if lo > target:
        return MET
    if hi < target:
        return NOT_MET
    return NOT_SHOWN


def pass_fail(ok: bool | None) -> str:
    """The verdict of a target checked on a figure that has no interval (None: not measured)."""
    return NOT_CHECKED if ok is None else MET if ok else NOT_MET
