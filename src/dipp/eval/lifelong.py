"""Lifelong evaluation (``dipp eval --lifelong``): each sequence of a lifelong file
(dipp.sim.lifelong) is one run of the agent through its goals in turn, in one house, without a reset.

How a sequence runs (``run_sequence``): the environment starts at the sequence's start with the first
goal; when a subtask ends (STOP, or the step limit: 500 by default) the environment is re-targeted to
the next goal where the agent stands (its pose is not reset), whether the subtask succeeded or not
(GOAT-Bench's rule), and the agent is given the goal according to ``memory``:

- ``all`` (setting a): ``retarget`` with everything kept: the map, the collision marks, the DIPP
  graph, FBE's list of frontiers it could not observe;
- ``map`` (setting b): ``retarget`` keeping the map (and collision marks) only: the graph is rebuilt
  from nothing, FBE's given-up frontiers are forgotten;
- ``none`` (setting c): ``reset``: a fresh map centred where the agent stands, as an ordinary
  ObjectNav episode starting there.

What is measured per subtask: success, SPL with l* the geodesic distance from where the agent stood
when the subtask began (the file's distance, from the point where the previous goal is reached, is
kept beside it), DTS, steps, path length, whether the goal was on the agent's map already, the graph's
nodes and edges after it (DIPP) and the path walked (for the pictures). Per sequence: the subtasks
completed, the total path length against the shortest path through the goals in order (the sum of
the file's distances). The summary pools the subtasks (intervals resample whole sequences), gives the
subtasks after the first on their own (where memory can help) and SR / SPL by the subtask's index.

The result folder is an evaluation folder as ``dipp eval`` writes it (dipp.eval.runner): config.json,
episodes.jsonl (one line per finished sequence, its subtasks inside), summary.json; resumable per
sequence (a killed run reruns the sequence it was in, seeded by the run's seed and the sequence id,
so it comes out the same), ``workers`` or Ray across sequences, the settings (``lifelong``: the memory
setting among them) checked on resume.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

import numpy as np

from dipp.eval import runner
from dipp.eval.metrics import bootstrap_ci, cluster_bootstrap_ci

# the memory settings and one sequence's run live with the workers that run them (imports run one way)
from dipp.eval.workers import LIFELONG_AGENTS, MEMORY, MEMORY_TITLES, Job, Worker, jsonable, run_sequence  # noqa: F401
from dipp.fileio import file_sha256
from dipp.seeding import derive_seed
from dipp.validation import folder_lock


def _mean(values) -> float | None:
    x = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return float(np.mean(x)) if x else None


def _ci(values, seed: int) -> list[float] | None:
    x = [float(v) for v in values if v is not None and math.isfinite(float(v))]
    return list(bootstrap_ci(x, seed=seed)) if x else None


def _cluster_ci(groups, seed: int) -> list[float] | None:
    groups = [[float(v) for v in g if v is not None and math.isfinite(float(v))] for g in groups]
    return list(cluster_bootstrap_ci(groups, seed=seed)) if any(groups) else None


def _value(s: dict[str, Any], key: str) -> float | None:
    if key == "sr":
        return float(bool(s["success"]))
    v = s.get(key)
    return None if v is None else float(v)


def later_spl(record: dict[str, Any]) -> float | None:
    """A sequence's mean SPL over its subtasks after the first (where memory can help); None for a
    one-goal sequence."""
    return _mean([s["spl"] for s in record["subtasks"][1:]])


def summarize_lifelong(records: list[dict[str, Any]], *, total: int | None = None, seed: int = 0,
                       agent: str | None = None, settings: dict | None = None) -> dict[str, Any]:
    """The summary of finished sequence records (see the module docstring): SR / SPL / DTS over all
    subtasks and over those after the first (``later``), by the subtask's index, per goal category,
    and the sequences' own figures; 95 % bootstrap intervals (seeded), resampling whole sequences."""
    from dipp.categories import GOAL_CATEGORIES

    subs = [r["subtasks"] for r in records]
    flat = [s for seq in subs for s in seq]
    ci: dict[str, Any] = {}
    for key in ("sr", "spl", "dts"):
        ci[key] = _cluster_ci([[_value(s, key) for s in seq] for seq in subs], derive_seed(seed, key))
        ci[f"later_{key}"] = _cluster_ci([[_value(s, key) for s in seq[1:]] for seq in subs],
                                         derive_seed(seed, "later", key))
    ci["completed_fraction"] = _ci([r["completed_fraction"] for r in records], derive_seed(seed, "completed"))
    ci["node_recall"] = None
    by_index = []
    for k in range(max((len(seq) for seq in subs), default=0)):
        at = [seq[k] for seq in subs if len(seq) > k]
        by_index.append({"index": k, "n": len(at), **{m: _mean(_value(s, m) for s in at) for m in ("sr", "spl", "dts")},
                         "ci": {m: _ci([_value(s, m) for s in at], derive_seed(seed, "index", k, m))
                                for m in ("sr", "spl")}})
    cats = sorted({s["category"] for s in flat}, key=lambda c: GOAL_CATEGORIES.index(c) if c in GOAL_CATEGORIES else 99)
    per_category = {c: {**{m: _mean(_value(s, m) for s in flat if s["category"] == c) for m in ("sr", "spl", "dts")},
                        "n": sum(s["category"] == c for s in flat)} for c in cats}
    later = [s for seq in subs for s in seq[1:]]
    walked = sum(float(r["path_length"]) for r in records)
    shortest = sum(float(r["shortest_path_length"]) for r in records)
    memory = (settings or {}).get("lifelong")
    return jsonable({
        **{m: _mean(_value(s, m) for s in flat) for m in ("sr", "spl", "dts")}, "node_recall": None,
        "later": {**{m: _mean(_value(s, m) for s in later) for m in ("sr", "spl", "dts")}, "n": len(later)},
        "sequences": {"subtasks_completed": _mean(r["subtasks_completed"] for r in records),
                      "completed_fraction": _mean(r["completed_fraction"] for r in records),
                      "all_completed": _mean(float(bool(r["success"])) for r in records),
                      "path_length": round(walked, 6), "shortest_path_length": round(shortest, 6),
                      "length_ratio": walked / shortest if shortest > 0 else None},
        "by_index": by_index, "per_category": per_category,
        "n": len(records), "n_subtasks": len(flat), "n_errors": sum(r.get("error") is not None for r in records),
        "n_node_recall": 0, "ci": ci, "ci_level": 0.95, "lifelong": memory, "agent": agent, "settings": settings,
        "total": total, "complete": total is not None and len(records) >= total,
        "seconds": round(sum(float(r.get("seconds") or 0.0) for r in records), 3),
    })


# ---------------------------------------------------------------------------------------- evaluate
def _plan_sequences(path: Path, limit: int | None, skip_invalid: bool) -> runner._Plan:
    """Read the lifelong file and choose the sequences; bad ones are refused (or left out, listed)."""
    from dipp.sim.lifelong import check_sequences, read_lifelong_file

    seqs, window = read_lifelong_file(path)
    runner.check_episode_window(window, str(path))
    problems = check_sequences(seqs)
    if problems and not skip_invalid:
        raise runner.invalid_episodes_error(str(path), problems)
    invalid = [{"id": q.episode_id, "field": q.field, "problem": q.problem} for q in problems]
    bad = {q.episode_id for q in problems}
    planned = [s for s in seqs if s.episode_id not in bad]
    selected = planned if limit is None else planned[:limit]
    if not selected:
        raise ValueError(f"{path}: no sequences left to run ({len(problems)} cannot run)")
    return runner._Plan(seqs, window, planned, selected, invalid)


def _prepare(agent: str, memory: str, path: Path, checkpoint, options: dict[str, Any], max_steps: int,
             limit: int | None, skip_invalid: bool, benchmark_noise: bool, seed: int):
    """What a run needs before its first sequence, every input checked (as dipp.eval.runner's)."""
    from dipp import __version__
    from dipp.config import to_dict

    plan = _plan_sequences(path, limit, skip_invalid)
    settings: dict[str, Any] = {"agent": agent, "checkpoint": None, "lifelong": memory}
    ckpt_dir = runner._checked_checkpoint(agent, checkpoint, options, plan.window, path, settings)
    agent_options = runner._options_for_agent(agent, options, plan.selected, seed, settings)
    perception, odometry = runner._benchmark_settings(path, benchmark_noise, settings)
    eval_config = runner._eval_config(plan.window, options, agent_options, settings)
    job = Job(agent, None if ckpt_dir is None else str(ckpt_dir), agent_options, int(seed), max_steps, eval_config,
              perception, bool(odometry), memory=memory)
    parent = Worker(job)
    settings = runner._effective_settings(job, parent, plan.selected[0].subtask(0), options, settings)
    config = {"format": runner.FORMAT, "agent": agent, "lifelong": memory, "settings": settings,
              "configs": jsonable(to_dict(eval_config)), "episodes": str(path), "episodes_sha256": file_sha256(path),
              "num_episodes": len(plan.all), "dipp_version": __version__}
    return config, job, parent, plan


def evaluate_lifelong(agent: str, episodes: str | Path, out: str | Path, *, memory: str = "all",
                      checkpoint: str | Path | None = None, options: dict[str, Any] | None = None, workers: int = 1,
                      limit: int | None = None, seed: int = 0, progress: bool = True, max_steps: int | None = None,
                      skip_invalid: bool = False, benchmark_noise: bool = True, ray=None) -> dict[str, Any]:
    """Run ``agent`` through the sequences of the lifelong file ``episodes`` (the first ``limit``)
    with the memory setting ``memory`` (``MEMORY``), writing config.json, episodes.jsonl and
    summary.json under ``out``; returns the summary. The other arguments are dipp.eval.runner.
    evaluate's: ``max_steps`` is each subtask's step limit; ``ray`` runs the sequences on Ray actors."""
    t_start = time.perf_counter()
    if memory not in MEMORY:
        raise ValueError(f"memory must be one of {', '.join(MEMORY)}, got {memory!r}")
    if agent not in LIFELONG_AGENTS:
        raise ValueError(f"{agent} is not a lifelong agent; expected one of {', '.join(LIFELONG_AGENTS)}")
    max_steps, options = runner._check_arguments(agent, workers, limit, max_steps, options, seed)
    if options.get("graph_dir") is not None:
        raise ValueError("graph_dir: a lifelong run keeps (or drops) the graph as its memory setting says; a graph "
                         "saved across sequences would carry one sequence's into the next")
    path, out = Path(episodes).resolve(), Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")

    def prepare():
        return _prepare(agent, memory, path, checkpoint, options, max_steps, limit, skip_invalid, benchmark_noise,
                        seed)

    def run(config, job, parent, plan) -> dict[str, Any]:
        with folder_lock(out, "dipp eval"):
            summary, _ = runner._run_into(out, config, job, parent, plan, workers, ray, progress, t_start,
                                          summarize_fn=summarize_lifelong)
        return summary

    if ray is None:
        return run(*prepare())
    from dipp.distributed.ray_pool import started_beside
    from dipp.eval.workers import first_imports

    with started_beside(ray, prepare, first_imports(agent)) as prepared:
        return run(*prepared)
