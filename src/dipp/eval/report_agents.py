"""The report's section on how the agents move (docs/agents.md, Diagnostics): per run, the episodes
that ran out of steps, the longest run of blocked forward steps, and the targets given up; read
from each folder's episodes.jsonl (runs recorded without the diagnostics are left out)."""

from __future__ import annotations

from collections.abc import Sequence

from dipp.eval.report_common import RunRecord, markdown_table
from dipp.eval.runner import first_records

BLOCKED_RUN_LIMIT = 10  # more blocked forwards in a row than this is a stall (docs/agents.md)


def out_of_steps(record: dict) -> bool:
    """The episode ended at its step limit without the agent calling STOP."""
    limit = (record.get("settings") or {}).get("max_steps")
    return not record.get("called_stop") and limit is not None and record.get("steps", 0) >= limit


def stalls_section(runs: Sequence[RunRecord]) -> list[str]:
    """The table (empty list when no run has the diagnostics)."""
    rows = []
    for run in runs:
        recs = [r for r in first_records(run.path / "episodes.jsonl").values()
                if r.get("longest_blocked_run") is not None]
        if not recs:
            continue
        longest = max(int(r["longest_blocked_run"]) for r in recs)
        stalled = sum(int(r["longest_blocked_run"]) > BLOCKED_RUN_LIMIT for r in recs)
        given_up = sum(int(r.get("targets_given_up") or 0) for r in recs) / len(recs)
        rows.append([f"`{run.name}`", run.agent, str(len(recs)), str(sum(out_of_steps(r) for r in recs)),
                     str(longest), str(stalled), f"{given_up:.2f}", str(sum(int(r.get("oscillations") or 0)
                                                                         for r in recs))])
    if not rows:
        return []
    return ["## How the agents move (stalls and loops)", "",
            *markdown_table(["Run", "Agent", "n", "out of steps", "longest blocked run",
                             f"episodes > {BLOCKED_RUN_LIMIT} blocked in a row", "targets given up / ep",
                             "oscillations"], rows, "llrrrrrr")]
