"""The report's same-episode comparisons: for two runs, the paired difference of a metric over the
episodes both ran (same scene and episode id), with a bootstrap interval over those episodes. Two
runs on the same houses share most of what makes an episode hard, so the paired interval is far
narrower than the two runs' own intervals side by side, and it is what the claims are decided on."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from dipp.eval.metrics import paired_bootstrap_ci
from dipp.eval.report_common import RunRecord, markdown_table


@dataclass(frozen=True)
class PairedDiff:
    """mean(a) - mean(b) over the ``n`` shared episodes that have the metric in both runs, with its
    95 % interval (None when ``n`` is 0)."""

    n: int
    diff: float | None
    lo: float | None
    hi: float | None


def paired_difference(a: RunRecord, b: RunRecord, metric: str, seed: int = 0) -> PairedDiff:
    """``a`` minus ``b`` on ``metric`` (sr, spl or node_recall) over their shared episodes."""
    # sorted keys: the resample does not depend on either file's order, so b - a is -(a - b)
    shared = sorted(a.episodes.keys() & b.episodes.keys())
    pairs = [(a.episodes[k][metric], b.episodes[k][metric]) for k in shared]
    pairs = [(x, y) for x, y in pairs if x is not None and y is not None]
    if not pairs:
        return PairedDiff(0, None, None, None)
    xa, xb = [x for x, _ in pairs], [y for _, y in pairs]
    lo, hi = paired_bootstrap_ci(xa, xb, seed=seed)
    return PairedDiff(len(pairs), sum(xa) / len(xa) - sum(xb) / len(xb), lo, hi)


def points(x: float) -> str:
    """A difference of fractions in points (hundredths), signed; a rounded zero reads +0.0."""
    s = f"{100.0 * x:+.1f}"
    return "+0.0" if s == "-0.0" else s


def fmt_diff(d: PairedDiff) -> str:
    """'+2.8 [-1.9, +7.5]', in points; '—' without shared episodes."""
    if d.diff is None or d.lo is None or d.hi is None:
        return "—"
    return f"{points(d.diff)} [{points(d.lo)}, {points(d.hi)}]"


def pairs_section(pairs: Sequence[tuple[RunRecord, RunRecord]], seed: int = 0) -> list[str]:
    """The table of paired differences in SR and SPL, one row per pair (first run minus second)."""
    title = "## Paired differences (the same episodes)"
    if not pairs:
        return [title, "", "No pairs of runs to compare (give FBE and another agent, or two runs a claim compares)."]
    rows = []
    for a, b in pairs:
        sr, spl = paired_difference(a, b, "sr", seed), paired_difference(a, b, "spl", seed)
        rows.append([f"`{a.name}`", f"`{b.name}`", str(sr.n), fmt_diff(sr), fmt_diff(spl)])
    note = ("Each run against FBE, and the pairs the claims compare: the first run minus the second over the "
            "episodes both ran (the same scene and episode id), in points (hundredths), with the 95 % "
            f"bootstrap interval over those episodes (one resample of the shared episodes for both runs, seed "
            f"{seed}). An interval above zero shows the first run ahead on these episodes.")
    return [title, "", note, "", *markdown_table(["Run", "against", "shared episodes", "SR difference",
                                                  "SPL difference"], rows, "llrrr")]
