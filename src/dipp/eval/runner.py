"""The evaluation harness behind ``dipp eval``: run one agent over an episode file and write the
results (paper Sec. V).

Output directory::

    config.json     agent, settings, every agent config (``configs``: the EvalConfig, compared
                    field by field on resume), the episode file and its sha256, dipp version
    episodes.jsonl  one line per finished episode, appended and flushed as each finishes: metrics,
                    steps, stop reason, replans, timing, and the map agents' stall diagnostics
                    (dipp.eval.workers.DIAGNOSTIC_KEYS: blocked forwards, the longest run of them,
                    target changes by cause, targets given up, oscillations, the longest run
                    without progress, goal estimates by source)
    videos/         with ``videos`` K: the K worst episodes replayed (dipp.eval.videos)
    summary.json    SR, SPL, DTS, Node Recall, 95% bootstrap intervals, per category (atomic; rewritten
                    every few episodes and at the end)

Why it is built this way:

- Resumable: a rerun into the same directory with the same settings and episode file skips the
  episodes already in ``episodes.jsonl``; a truncated last line (a killed run) is dropped and that
  episode rerun. Different settings or another episode file are refused, so one directory never
  mixes two experiments. Ctrl-C (which reaches the workers too: they leave it to this process)
  writes the summary of what is on disk and ends in one line saying so.
- Faults are results: an exception inside the agent for one episode is recorded as a failure
  (success false, SPL 0, DTS where the agent stood) with the error, and the run goes on, so an SR
  never silently leaves out the hard episodes. Bad input is not: episodes that cannot run as their
  file says (docs/input-checks.md) are refused before any episode runs, or left out and listed
  with ``skip_invalid``, so a scored failure is the agent's.
- One writer: the folder is locked for the run; a second ``dipp eval`` into it is refused.
- Reproducible: each episode is seeded by the run's seed and its episode id (the environment, the
  agent's own draws, the global generators), with a freshly made agent per episode, so
  ``workers=W`` gives the same per-episode results as ``workers=1``.
- A checkpoint made for another map (extent, channels, or an episode file whose starts were
  chosen for another map window) is refused before any episode runs.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dipp.agents.registry import (
    AGENTS,
    CHECKPOINT_AGENTS,
    MODEL_AGENTS,
    SEEDED_AGENTS,
    AgentError,
    agent_spec,
    make_agent,
)
from dipp.config import (
    AgentConfig,
    EvalConfig,
    GraphConfig,
    GridConfig,
    PotentialsConfig,
    SimConfig,
    TaskConfig,
    to_dict,
)
from dipp.eval.metrics import bootstrap_ci
from dipp.eval.resume import check_given_settings
from dipp.eval.workers import (
    Job,
    Worker,
    agent_config,
    agent_kwargs,
    episode_results,
    first_imports,
    grouped,
    jsonable,
)
from dipp.fileio import atomic_write_text, file_sha256
from dipp.seeding import derive_seed
from dipp.validation import InputError, Interrupted, folder_lock

FORMAT = "dipp-eval/1"
CONFIG_NAME = "config.json"
EPISODES_NAME = "episodes.jsonl"
SUMMARY_NAME = "summary.json"
SUMMARY_EVERY = 5  # episodes between rewrites of summary.json during a run
METRICS = ("sr", "spl", "dts", "node_recall")
MODEL_KEYS = ("stage", "step", "epoch", "curriculum", "init")  # what a report needs to tell models apart



# ---------------------------------------------------------------------------------- results I/O
def load_records(path: str | Path, repair: bool = False) -> list[dict[str, Any]]:
    """The records of an ``episodes.jsonl``. A truncated or unreadable LAST line (a run killed while
    writing) is ignored, and with ``repair`` cut from the file so appending can go on; a bad line
    elsewhere is an error naming the file and line."""
    path = Path(path)
    if not path.is_file():
        return []
    text = path.read_text()
    lines = text.split("\n")
    records: list[dict[str, Any]] = []
    dropped = False
    last = max((i for i, line in enumerate(lines) if line.strip()), default=-1)
    for i, line in enumerate(lines):
        if not line.strip():
            continue
        try:
            rec = json.loads(line)
            if not isinstance(rec, dict) or "id" not in rec:
                raise ValueError("not an episode record")
        except ValueError as e:
            if i == last:
                dropped = True
                break
            raise ValueError(f"{path}: line {i + 1} is not an episode record ({e})") from None
        records.append(rec)
    if repair and (dropped or (text and not text.endswith("\n"))):
        atomic_write_text(path, "".join(json.dumps(r, allow_nan=False) + "\n" for r in records))
    return records


def first_records(path: str | Path, repair: bool = False) -> dict[str, dict[str, Any]]:
    """``load_records``, one per episode id: its first record (a rerun of a finished episode, as an
    interrupted run may leave, does not count twice), in file order."""
    first: dict[str, dict[str, Any]] = {}
    for rec in load_records(path, repair=repair):
        first.setdefault(str(rec["id"]), rec)
    return first


def _dump(obj: Any) -> str:
    return json.dumps(jsonable(obj), allow_nan=False)


# ------------------------------------------------------------------------------------- summary
def _mean(values: list[float]) -> float | None:
    x = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(x)) if x else None


def _columns(records: list[dict[str, Any]]) -> dict[str, list]:
    return {"sr": [float(bool(r["success"])) for r in records], "spl": [float(r["spl"]) for r in records],
            "dts": [r["dts"] for r in records],
            "node_recall": [r["node_recall"] for r in records if r.get("node_recall") is not None]}


def summarize(records: list[dict[str, Any]], *, total: int | None = None, seed: int = 0,
              agent: str | None = None, settings: dict | None = None) -> dict[str, Any]:
    """The summary of finished episode records: means, 95% bootstrap intervals (seeded), per
    category. ``total``: episodes in the file (``complete`` says whether all are done)."""
    from dipp.categories import GOAL_CATEGORIES

    cols = _columns(records)
    ci: dict[str, list[float] | None] = {}
    for k in METRICS:
        values = [v for v in cols[k] if v is not None and math.isfinite(v)]
        ci[k] = list(bootstrap_ci(values, seed=derive_seed(seed, k))) if values else None  # None: undefined
    per_category = {}
    cats = sorted({r["category"] for r in records},
                  key=lambda c: (GOAL_CATEGORIES.index(c) if c in GOAL_CATEGORIES else len(GOAL_CATEGORIES), c))
    for cat in cats:
        sub = [r for r in records if r["category"] == cat]
        c = _columns(sub)
        per_category[cat] = {k: _mean(c[k]) for k in METRICS} | {"n": len(sub)}
    return jsonable({
        **{k: _mean(cols[k]) for k in METRICS},
        "n": len(records), "n_errors": sum(r.get("error") is not None for r in records),
        "n_node_recall": len(cols["node_recall"]), "ci": ci, "ci_level": 0.95, "per_category": per_category,
        "agent": agent, "settings": settings, "total": total,
        "complete": total is not None and len(records) >= total,
        "seconds": round(sum(float(r.get("seconds") or 0.0) for r in records), 3),
    })


# ------------------------------------------------------------------------------------- checks
def check_map_config(model_cfg: dict[str, Any], source: str, window: dict | None, episodes: str) -> None:
    """Refuse a model made for another map than the agent's (GridConfig) or than the one the
    episode file's starts were chosen for; the message names both values."""
    from dipp.categories import NUM_MAP_CHANNELS

    grid = GridConfig()
    extent = model_cfg.get("map_extent_m")
    if extent is None or not math.isclose(float(extent), grid.map_size_m, rel_tol=1e-3):
        raise InputError(source, "model.map_extent_m", f"the model was made for maps spanning map_extent_m={extent} "
                         f"m, the agent's map spans {grid.map_size_m:g} m (GridConfig: {grid.map_size_cells} cells x "
                         f"{grid.resolution} m)")
    channels = model_cfg.get("map_channels")
    if channels != NUM_MAP_CHANNELS:
        raise InputError(source, "model.map_channels", f"the model takes map_channels={channels}, the agent's map "
                         f"has {NUM_MAP_CHANNELS} channels (dipp.categories.NUM_MAP_CHANNELS)")
    if window is not None:  # a larger agent map hands the model a window of the model's extent
        window_m = window["size_cells"] * window["resolution"]
        if window_m < float(extent) * (1 - 1e-3):
            raise InputError(source, "model.map_extent_m", f"the model was made for maps spanning map_extent_m="
                             f"{extent} m, the episodes of {episodes} were chosen for a {window['size_cells']} x "
                             f"{window['resolution']} m map ({window_m:g} m)")


def check_episode_window(window: dict | None, episodes: str) -> None:
    """Refuse an episode file whose starts were chosen for an agent map the agents cannot take: another
    resolution than GridConfig's, or a size that cannot hold the model's window centred on the start
    (dipp.mapping.window). The agents then use the file's map size."""
    from dipp.mapping.window import check_map_size

    grid = GridConfig()
    if window is None:
        return
    if not math.isclose(window["resolution"], grid.resolution, rel_tol=1e-6):
        raise InputError(episodes, "map.resolution", f"episodes chosen for a {window['size_cells']} cells x "
                         f"{window['resolution']} m map window, the agent's map is {grid.map_size_cells} cells x "
                         f"{grid.resolution} m (GridConfig)")
    try:
        check_map_size(window["size_cells"], grid.map_size_cells)
    except ValueError as e:
        raise InputError(episodes, "map.size_cells", str(e)) from None


def invalid_episodes_error(source: str, problems: list) -> InputError:
    """One line for episodes that cannot run: the first one's field and reason, then every id."""
    first = problems[0]
    ids = ", ".join(q.episode_id for q in problems[:20]) + (f" and {len(problems) - 20} more" if len(problems) > 20
                                                             else "")
    return InputError(source, first.field, f"{first.problem} ({first.episode_id}); {len(problems)} episode(s) "
                      f"cannot run: {ids}; fix the file or pass --skip-invalid to leave them out")


def _flat(value: Any, prefix: str) -> dict[str, Any]:
    """A nested dict as {"a.b.c": leaf} (absent: {prefix: None})."""
    if not isinstance(value, dict):
        return {prefix: value}
    out: dict[str, Any] = {}
    for k, v in value.items():
        out.update(_flat(v, f"{prefix}.{k}"))
    return out


def _check_out_dir(out: Path, config: dict[str, Any]) -> None:
    """An empty or new folder, or one holding this same evaluation (then it resumes)."""
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    path = out / CONFIG_NAME
    if not path.is_file():
        if out.is_dir() and (out / EPISODES_NAME).exists():
            raise ValueError(f"{out}: holds {EPISODES_NAME} but no {CONFIG_NAME}; not an evaluation folder to resume")
        return
    try:
        old = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: corrupt evaluation config ({e})") from None
    if not isinstance(old, dict) or old.get("format") != FORMAT:
        raise ValueError(f"{path}: not a {FORMAT} evaluation config")
    if old.get("episodes_sha256") != config["episodes_sha256"]:
        raise ValueError(f"{out}: holds an evaluation of another episode file ({old.get('episodes')}, sha256 "
                         f"{str(old.get('episodes_sha256'))[:12]}) than {config['episodes']} "
                         f"(sha256 {config['episodes_sha256'][:12]}); use another --out")
    if not isinstance(old.get("configs"), dict):
        raise ValueError(f"{out}: holds an evaluation whose agent configs were not recorded (an older dipp): it cannot "
                         "be resumed with settings checked field by field; use another --out")
    a, b = _flat(old.get("configs"), "configs"), _flat(config["configs"], "configs")
    diff = [f"{k}: {a.get(k, '<absent>')!r} there vs {b.get(k, '<absent>')!r} now"
            for k in sorted(set(a) | set(b)) if a.get(k, "<absent>") != b.get(k, "<absent>")]
    if diff:
        raise ValueError(f"{out}: holds an evaluation run with other agent settings ({'; '.join(diff[:4])}"
                         f"{f'; {len(diff) - 4} more' if len(diff) > 4 else ''}); use another --out")
    a, b = old.get("settings") or {}, config["settings"]
    diff = [f"{k}: {a.get(k, '<absent>')!r} there vs {b.get(k, '<absent>')!r} now"
            for k in sorted(set(a) | set(b)) if a.get(k, "<absent>") != b.get(k, "<absent>")]
    if diff:
        raise ValueError(f"{out}: holds an evaluation with different settings ({'; '.join(diff[:4])}); "
                         "use another --out")


# ------------------------------------------------------------------------------------ evaluate
def _node_counts(source: str | Path) -> tuple[dict[str, int], str, str]:
    """Per-episode node counts from a DIPP eval folder (or its episodes.jsonl): counts, file, sha256."""
    from dipp.agents.node_baselines import node_counts_from_records

    path = Path(source)
    if path.is_dir():
        path = path / EPISODES_NAME
    if not path.is_file():
        raise ValueError(f"{source}: no {EPISODES_NAME} of an evaluation to take node counts from")
    records = [r for r in load_records(path) if r.get("num_nodes") is not None]
    return node_counts_from_records(records), str(path.resolve()), file_sha256(path)


def _agent_settings(agent: Any) -> dict[str, Any]:
    """The effective settings of a made agent, defaults included."""
    out: dict[str, Any] = {}
    pots = getattr(agent, "potentials", None)
    if pots is not None and hasattr(pots, "settings"):
        s = dict(pots.settings())
        out["potentials"] = s.pop("source", None)
        s.pop("world", None)
        s.pop("checkpoint", None)
        out.update(s)
    own = getattr(agent, "settings", None)
    out.update(own() if callable(own) else {})
    return out


def evaluate(agent: str, episodes: str | Path, out: str | Path, *, checkpoint: str | Path | None = None,
             options: dict[str, Any] | None = None, workers: int = 1, limit: int | None = None, seed: int = 0,
             progress: bool = True, max_steps: int | None = None, per_category: int | None = None,
             skip_invalid: bool = False, benchmark_noise: bool = True, ray=None,
             videos: int = 0) -> dict[str, Any]:
    """Run ``agent`` (a name of dipp.agents.AGENT_NAMES) on the episodes of ``episodes`` (the first
    ``limit``), writing config.json, episodes.jsonl and summary.json under ``out`` (see the module
    docstring); returns the summary. ``options`` go to make_agent, except ``node_counts_from`` (an
    eval folder of a DIPP run: its per-episode node counts for random-nodes / frontier-nodes).
    ``max_steps`` overrides the task's step limit (500). ``per_category`` keeps the first K episodes
    of each goal category (a balanced subset of a balanced file; ``limit`` then counts within it).
    Without ``checkpoint`` the DIPP and oracle agents use the shipped cpu checkpoint. The agents' map
    is the one the episode file records; the detector model and odometry noise it records (val-v2's
    benchmark settings) are applied unless ``benchmark_noise`` is False, and the settings say which.
    ``ray`` (a dipp.config.RayConfig) runs the episodes on Ray actors instead of ``workers``
    processes: the same records, written here.
    ``videos`` K > 0: then Fig. 5-style videos of the K worst episodes by SPL under ``out``/videos
    (dipp.eval.videos).
    Resumes a folder holding the same evaluation; refuses one holding another, or one another process
    is writing.

    Episodes that cannot run as their file says (scene missing or broken, start outside the house or
    not navigable, goal absent or unreachable) are refused before any episode runs, listed by id;
    with ``skip_invalid`` they are left out and listed in the summary (``invalid``), so a scored
    failure is always the agent's."""
    t_start = time.perf_counter()
    max_steps, options = _check_arguments(agent, workers, limit, max_steps, options, seed)
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    check_given_settings(out / CONFIG_NAME, agent, options, seed, max_steps)  # before seconds of preparation

    def prepare() -> tuple[dict[str, Any], Job, Worker, _Plan]:
        return _prepare(agent, Path(episodes).resolve(), checkpoint, options, max_steps, per_category, limit,
                        skip_invalid, benchmark_noise, seed)

    if ray is None:
        return _evaluate_prepared(out, *prepare(), workers, None, progress, t_start, videos)
    from dipp.distributed.ray_pool import started_beside

    with started_beside(ray, prepare, first_imports(agent)) as prepared:  # Ray comes up while the inputs are checked
        return _evaluate_prepared(out, *prepared, workers, ray, progress, t_start, videos)


def _prepare(agent: str, episodes_path: Path, checkpoint, options: dict[str, Any], max_steps: int,
             per_category: int | None, limit: int | None, skip_invalid: bool, benchmark_noise: bool,
             seed: int) -> tuple[dict[str, Any], Job, Worker, _Plan]:
    """What a run needs before its first episode, every input checked: the folder's config, the
    job, this process's worker and the episodes."""
    from dipp import __version__

    plan = _plan_episodes(episodes_path, per_category, limit, skip_invalid)
    settings: dict[str, Any] = {"agent": agent, "checkpoint": None}
    ckpt_dir = _checked_checkpoint(agent, checkpoint, options, plan.window, episodes_path, settings)
    agent_options = _options_for_agent(agent, options, plan.selected, seed, settings)
    perception, odometry = _benchmark_settings(episodes_path, benchmark_noise, settings)
    eval_config = _eval_config(plan.window, options, agent_options, settings)
    job = Job(agent, None if ckpt_dir is None else str(ckpt_dir), agent_options, int(seed), max_steps, eval_config,
              perception, bool(odometry))
    parent = Worker(job)
    settings = _effective_settings(job, parent, plan.selected[0], options, settings)
    config = {"format": FORMAT, "agent": agent, "settings": settings, "configs": jsonable(to_dict(eval_config)),
              "episodes": str(episodes_path), "episodes_sha256": file_sha256(episodes_path),
              "num_episodes": len(plan.all), "dipp_version": __version__}
    return config, job, parent, plan


def _evaluate_prepared(out: Path, config: dict[str, Any], job: Job, parent: Worker, plan: _Plan, workers: int, ray,
                       progress: bool, t_start: float, videos: int) -> dict[str, Any]:
    """The episodes the folder lacks, run and written (and the videos asked for); the summary."""
    with folder_lock(out, "dipp eval"):  # one writer per result folder, held for the run
        summary, done = _run_into(out, config, job, parent, plan, workers, ray, progress, t_start)
        if videos:
            from dipp.eval.videos import write_videos

            write_videos(job, parent, plan.planned, [done[e.episode_id] for e in plan.planned if e.episode_id in done],
                         out, videos, echo=(lambda m: print(m, file=sys.stderr)) if progress else (lambda m: None))
        return summary


def _check_arguments(agent: str, workers: int, limit: int | None, max_steps: int | None,
                     options: dict[str, Any] | None, seed: int) -> tuple[int, dict[str, Any]]:
    """The arguments that need no file: the step limit (the task's by default) and a copy of the options."""
    agent_spec(agent)  # a known name
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    if limit is not None and limit < 1:
        raise ValueError(f"limit must be >= 1, got {limit}")
    max_steps = TaskConfig().max_steps if max_steps is None else int(max_steps)
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    options = dict(options or {})
    if "seed" in options and options["seed"] != seed:
        raise ValueError(f"options['seed']={options['seed']} differs from seed={seed}: the run has one seed")
    options.pop("seed", None)
    return max_steps, options


@dataclasses.dataclass
class _Plan:
    """The episodes of a run: the file's (``all``), the planned subset the summary covers, the
    ``selected`` part of it this call runs, those left out as invalid, and the file's map window."""

    all: list
    window: dict | None
    planned: list
    selected: list
    invalid: list[dict[str, str]]

    @property
    def ids(self) -> list[str]:
        return [e.episode_id for e in self.all]


def _plan_episodes(episodes_path: Path, per_category: int | None, limit: int | None, skip_invalid: bool) -> _Plan:
    """Read the episode file and choose the episodes; bad ones are refused (or left out, listed)."""
    from dipp.sim.episodes import check_episodes, read_episode_file
    from dipp.sim.valsets import first_per_category

    all_eps, window = read_episode_file(episodes_path)
    seen: dict[str, int] = {}
    for i, eid in enumerate(e.episode_id for e in all_eps):
        if seen.setdefault(eid, i) != i:
            raise InputError(str(episodes_path), f"episodes[{i}].episode_id",
                             f"{eid!r} appears more than once (first as episodes[{seen[eid]}])")
    if per_category is not None and per_category < 1:
        raise ValueError(f"per_category must be >= 1, got {per_category}")
    planned = all_eps if per_category is None else first_per_category(all_eps, per_category)
    if not planned:
        raise InputError(str(episodes_path), "episodes", "no episodes")
    check_episode_window(window, str(episodes_path))
    index_of = {e.episode_id: i for i, e in enumerate(all_eps)}
    problems = check_episodes(planned, indices=[index_of[e.episode_id] for e in planned])
    if problems and not skip_invalid:
        raise invalid_episodes_error(str(episodes_path), problems)
    invalid = [{"id": q.episode_id, "field": q.field, "problem": q.problem} for q in problems]
    planned = [e for e in planned if e.episode_id not in {q.episode_id for q in problems}]
    selected = planned if limit is None else planned[:limit]
    if not selected:
        raise ValueError(f"{episodes_path}: no episodes left to run ({len(problems)} cannot run)")
    return _Plan(all_eps, window, planned, selected, invalid)


def _checked_checkpoint(agent: str, checkpoint, options: dict[str, Any], window: dict | None, episodes_path: Path,
                        settings: dict[str, Any]) -> Path | None:
    """The checkpoint folder (the shipped one by default), its weights and map checked before anything
    runs; recorded in ``settings``."""
    if checkpoint is None and agent in CHECKPOINT_AGENTS:
        from dipp.model.checkpoint import SHIPPED_CHECKPOINT, SHIPPED_REGRESSION

        shipped = SHIPPED_REGRESSION if AGENTS[agent].model == "regression" else SHIPPED_CHECKPOINT
        if (shipped / "config.json").is_file():
            checkpoint = shipped
    if checkpoint is None:
        return None
    if agent not in CHECKPOINT_AGENTS:
        raise AgentError(f"{agent} takes no checkpoint (only {', '.join(CHECKPOINT_AGENTS)} do)")
    from dipp.model.checkpoint import read_config, resolve_checkpoint
    from dipp.model.inference import check_weights

    if not Path(checkpoint).exists():
        raise AgentError(f"{agent}: checkpoint {checkpoint} does not exist")
    ckpt_dir = resolve_checkpoint(Path(checkpoint)).resolve()
    # the DIPP agents load the weights: checked (hash, names, shapes, trained config) before any work
    raw = (check_weights(ckpt_dir, options.get("weights", "auto")) if agent in MODEL_AGENTS
           else read_config(ckpt_dir))
    check_map_config(raw["model"], str(ckpt_dir / "config.json"), window, str(episodes_path))
    settings["checkpoint"] = str(ckpt_dir)
    if agent in MODEL_AGENTS:
        settings["model"] = {k: raw.get(k) for k in MODEL_KEYS}
    return ckpt_dir


def _options_for_agent(agent: str, options: dict[str, Any], selected: list, seed: int,
                   settings: dict[str, Any]) -> dict[str, Any]:
    """What make_agent gets: the options with node counts resolved (recorded in ``options`` and
    ``settings``) and the seed for agents that draw."""
    agent_options = dict(options)
    node_from = agent_options.pop("node_counts_from", None)
    if node_from is not None:
        if "node_counts" in agent_options or "num_nodes" in agent_options:
            raise AgentError(f"{agent}: give one of node_counts_from, node_counts or num_nodes")
        counts, counts_file, counts_sha = _node_counts(node_from)
        lacking = [e.episode_id for e in selected if e.episode_id not in counts]
        if lacking:
            raise ValueError(f"{counts_file}: no node count for {len(lacking)} of {len(selected)} episodes "
                             f"(e.g. {lacking[0]!r}); evaluate DIPP on the same episodes first")
        agent_options["node_counts"] = {e.episode_id: counts[e.episode_id] for e in selected}
        options["node_counts_from"] = counts_file
        settings["node_counts_sha256"] = counts_sha
    if agent in SEEDED_AGENTS:
        agent_options["seed"] = seed
    return agent_options


def _eval_config(window: dict | None, options: dict[str, Any], agent_options: dict[str, Any],
                 settings: dict[str, Any]) -> EvalConfig:
    """The run's EvalConfig: the defaults, with the episode file's agent map and the graph and
    potentials configs given as options (taken out of them: the config records them)."""
    graph = agent_options.pop("graph_cfg", None) or GraphConfig()
    potentials = agent_options.pop("potentials_cfg", None) or PotentialsConfig()
    options.pop("graph_cfg", None)
    options.pop("potentials_cfg", None)
    sim = SimConfig()
    if window is not None and window["size_cells"] != sim.grid.map_size_cells:
        sim = replace(sim, grid=replace(sim.grid, map_size_cells=int(window["size_cells"])))
        settings["map_size_cells"] = sim.grid.map_size_cells
    return EvalConfig(agent=AgentConfig(sim=sim), graph=graph, potentials=potentials)


def _benchmark_settings(episodes_path: Path, benchmark_noise: bool, settings: dict[str, Any]) -> tuple:
    """The detector model and odometry noise the episode file records (unless ``benchmark_noise``
    is off), recorded in ``settings`` only for files that have benchmark settings (val-v1 has none)."""
    from dipp.sim.episodes import episode_benchmark

    bench = episode_benchmark(episodes_path)
    if bench is None:
        return None, None
    perception = bench.get("perception") if benchmark_noise else None
    odometry = bool(bench.get("odometry_noise")) and benchmark_noise
    settings["perception"] = "detector" if perception else None
    settings["odometry_noise"] = odometry
    if perception:
        settings["perception_config"] = perception
    return perception, odometry


def _effective_settings(job: Job, parent: Worker, first_episode, options: dict[str, Any],
                        settings: dict[str, Any]) -> dict[str, Any]:
    """A probe agent: bad options fail here, before any episode, and it tells the effective settings."""
    probe_world = parent.world(first_episode.scene_path) if agent_spec(job.agent).needs_world else None
    probe = make_agent(job.agent, cfg=agent_config(job), world=probe_world, checkpoint=parent.checkpoint(),
                       **agent_kwargs(job))
    settings.update(options)
    settings.update(_agent_settings(probe))
    settings.update({"seed": job.seed, "max_steps": job.max_steps})
    return jsonable(settings)


def _run_into(out: Path, config: dict[str, Any], job: Job, parent: Worker, plan: _Plan, workers: int, ray,
              progress: bool, t_start: float, summarize_fn=None) -> tuple[dict[str, Any], dict[str, dict[str, Any]]]:
    """Run what the folder lacks of the selected episodes, appending each record as it comes; the
    summary (written every few episodes and at the end, also after an interruption) and the records.
    ``summarize_fn`` (default ``summarize``) makes the summary of the records (a lifelong run's has
    its own, dipp.eval.lifelong)."""
    summarize_fn = summarize_fn or summarize
    from tqdm import tqdm

    settings = config["settings"]
    _check_out_dir(out, config)
    out.mkdir(parents=True, exist_ok=True)
    if not (out / CONFIG_NAME).is_file():
        atomic_write_text(out / CONFIG_NAME, json.dumps(config, indent=2, allow_nan=False) + "\n")
    jsonl = out / EPISODES_NAME
    ids = plan.ids
    known = set(ids)
    done = {eid: rec for eid, rec in first_records(jsonl, repair=True).items() if eid in known}
    order = {eid: i for i, eid in enumerate(ids)}
    planned_ids = {e.episode_id for e in plan.planned}  # the summary covers the planned subset only
    pending = grouped([e for e in plan.selected if e.episode_id not in done])

    def write_summary() -> dict[str, Any]:
        recs = sorted((r for r in done.values() if r["id"] in planned_ids), key=lambda r: order[r["id"]])
        summary = summarize_fn(recs, total=len(plan.planned), seed=job.seed, agent=job.agent, settings=settings)
        summary["wall_seconds"] = round(time.perf_counter() - t_start, 3)
        summary["n_invalid"], summary["invalid"] = len(plan.invalid), plan.invalid
        atomic_write_text(out / SUMMARY_NAME, json.dumps(summary, indent=2, allow_nan=False) + "\n")
        return summary

    bar = tqdm(total=len(plan.selected), initial=len(plan.selected) - len(pending), unit="ep",
               desc=f"eval {job.agent}", disable=not progress, dynamic_ncols=True)
    results = episode_results(job, pending, workers, parent, ray)
    interrupted = False
    try:
        with open(jsonl, "a") as sink:
            for k, rec in enumerate(results, 1):
                rec["settings"] = settings
                sink.write(_dump(rec) + "\n")  # one write per line, flushed: a line is whole or cut last
                sink.flush()
                done[rec["id"]] = rec
                cols = _columns(list(done.values()))
                bar.set_postfix(ordered_dict={
                    "SR": f"{np.mean(cols['sr']):.3f}", "SPL": f"{np.mean(cols['spl']):.3f}",
                    "errors": sum(r.get("error") is not None for r in done.values())})
                bar.update(1)
                if k % SUMMARY_EVERY == 0:
                    write_summary()
    except KeyboardInterrupt:
        interrupted = True
    finally:
        results.close()  # stops the pool, also when the run is interrupted
        bar.close()
        summary = write_summary()  # what is on disk, also after an interruption
    if interrupted:
        raise Interrupted(f"interrupted: {summary['n']} of {summary['total']} episodes done and kept in "
                          f"{out / EPISODES_NAME}; run the same command again to resume")
    return summary, done
