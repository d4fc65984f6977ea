"""Whether a result folder may take a run, told from the options as given, before any work.

A folder holding another run is refused by the full settings check only once the inputs are
checked and a probe agent is made (seconds of work). The options a user typed can be held against
the folder's config.json at once, and named as typed (``--alpha 0.5``); the full check still runs
after, for what the options do not say (defaults, the checkpoint a run folder resolves to).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

# the agent options --paper-planner sets (all off), named by that flag
PAPER_PLANNER = ("shortcut", "frontier_fallback", "verify_estimates")
# options recorded otherwise than given: the node counts' file is recorded resolved
NOT_COMPARED = {"node_counts_from", *PAPER_PLANNER}


def _flag(key: str, value: Any) -> str:
    return f"--{key.replace('_', '-')} {value}"


def settings_differences(there: dict[str, Any], options: dict[str, Any], seed: int, max_steps: int) -> list[str]:
    """The given options whose values differ from a run's recorded settings, as command-line flags."""
    diffs = []
    for key, now in {**options, "seed": seed, "max_steps": max_steps}.items():
        if key in NOT_COMPARED:
            continue
        if key not in there:
            diffs.append(f"{_flag(key, now)} here, not recorded there")
        elif there[key] != now:
            diffs.append(f"{_flag(key, now)} here, {_flag(key, there[key])} there")
    if any(key in there for key in PAPER_PLANNER):
        paper_now = all(options.get(key) is False for key in PAPER_PLANNER)
        paper_there = all(there.get(key) is False for key in PAPER_PLANNER)
        if paper_now != paper_there:
            diffs.append("--paper-planner " + ("here, not there" if paper_now else "there, not here"))
    return diffs


def check_given_settings(config_path: Path, agent: str, options: dict[str, Any], seed: int, max_steps: int) -> None:
    """Refuse a folder whose recorded run used another agent or other values of the options given.
    A folder without a readable config is left to the full check, which says what is wrong with it."""
    try:
        old = json.loads(Path(config_path).read_text())
    except (OSError, ValueError):
        return
    if not isinstance(old, dict) or not isinstance(old.get("settings"), dict):
        return
    out = Path(config_path).parent
    if old.get("agent") != agent:
        raise ValueError(f"{out}: holds a run of --agent {old.get('agent')}, not --agent {agent}; use another --out")
    diffs = settings_differences(old["settings"], options, seed, max_steps)
    if diffs:
        raise ValueError(f"{out}: holds a run of {agent} with other settings ({'; '.join(diffs)}); rerun with its "
                         "settings to resume it, or use another --out")
