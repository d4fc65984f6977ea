"""The evaluation harness behind ``dipp eval``: run one agent over an episode file and write the
results (paper Sec. V).

Output directory::

    config.json     agent, settings, the episode file and its sha256, dipp version (written at start)
    episodes.jsonl  one line per finished episode, appended and flushed as each finishes: metrics,
                    steps, stop reason, replans, timing, and the map agents' stall diagnostics
                    (DIAGNOSTIC_KEYS: blocked forwards, the longest run of them, target changes
                    by cause, targets given up, oscillations, the longest run without progress,
                    goal estimates by source)
    summary.json    SR, SPL, DTS, Node Recall, 95% bootstrap intervals, per category (atomic; rewritten
                    every few episodes and at the end)

Why it is built this way:

- Resumable: a rerun into the same directory with the same settings and episode file skips the
  episodes already in ``episodes.jsonl``; a truncated last line (a killed run) is dropped and that
  episode rerun. Different settings or another episode file are refused, so one directory never
  mixes two experiments.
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
import importlib
import json
import math
import multiprocessing
import os
import random
import sys
import time
import traceback
import weakref
from collections.abc import Generator, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dipp.agents.registry import MODEL_AGENTS
from dipp.config import PerceptionConfig, from_dict
from dipp.eval.metrics import bootstrap_ci, dts, node_recall, spl
from dipp.fileio import atomic_write_text, file_sha256
from dipp.seeding import derive_seed
from dipp.validation import InputError, folder_lock

FORMAT = "dipp-eval/1"
CONFIG_NAME = "config.json"
EPISODES_NAME = "episodes.jsonl"
SUMMARY_NAME = "summary.json"
SUMMARY_EVERY = 5  # episodes between rewrites of summary.json during a run
METRICS = ("sr", "spl", "dts", "node_recall")
# what an agent's diagnostics add to each episode's record (dipp.agents.base; None where it has none)
DIAGNOSTIC_KEYS = ("blocked_forwards", "longest_blocked_run", "replan_causes", "targets_given_up", "oscillations",
                   "longest_no_progress", "estimate_sources")
MODEL_KEYS = ("stage", "step", "epoch", "curriculum", "init")  # what a report needs to tell models apart

_DIPP_AGENTS = MODEL_AGENTS
_SEEDED_AGENTS = (*MODEL_AGENTS, "random-nodes", "frontier-nodes")  # agents that take seed=
_CHECKPOINT_AGENTS = (*MODEL_AGENTS, "oracle-potential")
# attributes of a made agent that are its effective settings (defaults included)
_AGENT_ATTRS = ("mode", "alpha", "unexplored_only", "explored_fraction", "give_up_radius_m", "stall_steps",
                "shortcut", "frontier_fallback",
                "retarget_every", "min_frontier_m", "min_frontier_cells", "frontier_merge_m", "num_nodes")


# ------------------------------------------------------------------------------- ground truth
_NODE_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def scene_nodes(world, potentials_cfg=None) -> np.ndarray:
    """Ground-truth topological nodes of a scene (N, 2), world metres, for Node Recall: the same
    computation as the oracle's (traversable space -> skeleton nodes). Cached per world object, so
    a worker computes it once per scene."""
    from dipp.config import PotentialsConfig
    from dipp.potentials import topo_nodes, traversable_space

    cfg = potentials_cfg or PotentialsConfig()
    per_world = _NODE_CACHE.setdefault(world, {})
    if cfg not in per_world:
        grids = world.grids
        graph = topo_nodes(traversable_space(grids, cfg), grids.spec.resolution, cfg)
        per_world[cfg] = np.asarray(graph.world(grids.spec), dtype=float).reshape(-1, 2)
    return per_world[cfg].copy()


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


def _jsonable(v: Any) -> Any:
    """Plain JSON values (dataclasses, paths, tuples, numpy scalars; non-finite floats -> None)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return _jsonable(dataclasses.asdict(v))
    if isinstance(v, dict):
        return {str(k): _jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


def _dump(obj: Any) -> str:
    return json.dumps(_jsonable(obj), allow_nan=False)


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
    return _jsonable({
        **{k: _mean(cols[k]) for k in METRICS},
        "n": len(records), "n_errors": sum(r.get("error") is not None for r in records),
        "n_node_recall": len(cols["node_recall"]), "ci": ci, "ci_level": 0.95, "per_category": per_category,
        "agent": agent, "settings": settings, "total": total,
        "complete": total is not None and len(records) >= total,
        "seconds": round(sum(float(r.get("seconds") or 0.0) for r in records), 3),
    })


# ----------------------------------------------------------------------------------- the job
@dataclasses.dataclass(frozen=True)
class _Job:
    """What a worker needs to run any episode of the evaluation (picklable)."""

    agent: str
    checkpoint: str | None  # resolved checkpoint directory
    options: dict[str, Any]  # passed to make_agent (node_counts resolved)
    seed: int
    max_steps: int
    map_size_cells: int | None = None  # the episode file's agent map (None: GridConfig's)
    perception: dict | None = None  # PerceptionConfig fields of the detector model, None: ground truth
    odometry_noise: bool = False


class _Worker:
    """Per-process state: the current scene's World (one at a time: episodes come grouped by scene)
    and the loaded model (once)."""

    def __init__(self, job: _Job, model: Any = None):
        self.job = job
        self._world: tuple[str, Any] | None = None
        self._model = model

    def world(self, scene_path: str):
        from dipp.sim.world import load_world

        if self._world is None or self._world[0] != scene_path:
            self._world = None  # drop the old one first: one world in memory at a time
            self._world = (scene_path, load_world(scene_path))
        return self._world[1]

    def checkpoint(self):
        """What make_agent gets as checkpoint: the loaded model for DIPP (loaded once), the path for
        the oracle (it reads only the config), nothing for the rest."""
        job = self.job
        if job.checkpoint is None or job.agent not in _CHECKPOINT_AGENTS:
            return None
        if job.agent == "oracle-potential":
            return job.checkpoint
        if self._model is None:
            from dipp.model.inference import load_model

            self._model = load_model(job.checkpoint, weights=job.options.get("weights", "auto"),
                                     map_location=job.options.get("device", "cpu"))
        return self._model

    def run(self, ep) -> dict[str, Any]:
        return run_episode(self.job, ep, self)


_WORKER: _Worker | None = None


def _init_worker(job: _Job) -> None:
    """One numeric thread per worker (the parent also starts it with OMP_NUM_THREADS=1)."""
    global _WORKER
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    if job.agent in _CHECKPOINT_AGENTS:
        import torch

        torch.set_num_threads(1)
    _WORKER = _Worker(job)


def _run_in_worker(ep) -> dict[str, Any]:
    assert _WORKER is not None, "worker not initialised"
    return _WORKER.run(ep)


def seed_episode(seed: int, episode_id: str) -> None:
    """Global generators too, per episode: whatever draws from them repeats in any worker."""
    s = derive_seed(seed, episode_id)
    random.seed(s)
    np.random.seed(s)
    if "torch" in sys.modules:
        sys.modules["torch"].manual_seed(s)


def describe_error(e: BaseException) -> str:
    """'Type: message (at file:line in function)' with the innermost traceback frame."""
    frames = traceback.extract_tb(e.__traceback__)
    where = f" (at {Path(frames[-1].filename).name}:{frames[-1].lineno} in {frames[-1].name})" if frames else ""
    return f"{type(e).__name__}: {e}{where}"


def agent_config(job: _Job):
    """The agents' config for a job: defaults, with the episode file's agent map size."""
    if job.map_size_cells is None:
        return None
    from dipp.agents.base import AgentConfig
    from dipp.config import SimConfig

    sim = SimConfig()
    return AgentConfig(sim=replace(sim, grid=replace(sim.grid, map_size_cells=job.map_size_cells)))


def episode_agent(job: _Job, ep, worker: _Worker):
    """A fresh agent for episode ``ep``, the global generators seeded for it first (the same agent
    in any worker, and in a recorded replay)."""
    from dipp.agents.registry import make_agent

    world = worker.world(ep.scene_path)
    seed_episode(job.seed, ep.episode_id)
    return make_agent(job.agent, cfg=agent_config(job), world=world, checkpoint=worker.checkpoint(), **job.options)


def episode_env(job: _Job, world):
    """The environment of the job's episodes in ``world``: its step limit, detector model and pose noise."""
    from dipp.sim.env import ObjectNavEnv

    cfg = replace(world.config, task=replace(world.config.task, max_steps=job.max_steps,
                                             odometry_noise=job.odometry_noise or world.config.task.odometry_noise))
    perception = None if job.perception is None else from_dict(PerceptionConfig, job.perception)
    return ObjectNavEnv(world, cfg, seed=job.seed, perception=perception)


def run_episode(job: _Job, ep, worker: _Worker) -> dict[str, Any]:
    """One episode, always a record: an exception in the agent (or the episode's scene) makes it a
    failure with ``error`` filled, measured where the agent stood."""
    t0 = time.perf_counter()
    env = agent = world = None
    diag: dict[str, Any] = {}
    error = None
    succeeded = False
    try:
        world = worker.world(ep.scene_path)
        agent = episode_agent(job, ep, worker)
        env = episode_env(job, world)
        obs, info = env.reset(options={"episode": ep})
        agent.reset(ep)
        while True:
            obs, _, terminated, truncated, info = env.step(agent.act(obs))
            if terminated or truncated:
                break
        succeeded = bool(info["success"])
        diag = agent.diagnostics()
    except Exception as e:  # noqa: BLE001 - a fault is a result: recorded, never dropped
        error = describe_error(e)
        succeeded = False
        if agent is not None and getattr(agent, "episode", None) is not None:
            try:
                diag = agent.diagnostics()
            except Exception:  # noqa: BLE001 - the partial diagnostics are a bonus
                diag = {}
    started = env is not None and env.episode is not None
    final = env.distance_to_success() if started else float(ep.geodesic_distance)
    recall = None
    if error is None and diag.get("nodes") is not None and world is not None:
        gt = scene_nodes(world, job.options.get("potentials_cfg"))
        r = node_recall(gt, np.asarray(diag["nodes"], dtype=float).reshape(-1, 2))
        recall = r if math.isfinite(r) else None
    return _jsonable({
        "id": ep.episode_id, "scene": Path(ep.scene_id).stem, "category": ep.object_category,
        "success": succeeded, "spl": spl(succeeded, ep.geodesic_distance, env.path_length if started else 0.0),
        "dts": dts(final), "node_recall": recall, "num_nodes": int(diag.get("num_nodes") or 0),
        "steps": env.steps if started else 0, "path_length": round(env.path_length, 6) if started else 0.0,
        "geodesic_distance": ep.geodesic_distance, "final_distance": final,
        "called_stop": bool(env.called_stop) if started else False, "stop_reason": diag.get("stop_reason"),
        "replans": diag.get("replans"), "seconds": round(time.perf_counter() - t0, 3), "error": error,
        "timing": diag.get("timing"), "agent": job.agent, "settings": None,  # filled by the parent
        **{k: diag.get(k) for k in DIAGNOSTIC_KEYS},
    })


# ------------------------------------------------------------------------------------- checks
def check_map_config(model_cfg: dict[str, Any], source: str, window: dict | None, episodes: str) -> None:
    """Refuse a model made for another map than the agent's (GridConfig) or than the one the
    episode file's starts were chosen for; the message names both values."""
    from dipp.categories import NUM_MAP_CHANNELS
    from dipp.config import GridConfig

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
    from dipp.config import GridConfig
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
    for k in _AGENT_ATTRS:
        if hasattr(agent, k):
            out[k] = getattr(agent, k)
    return out


@contextmanager
def _one_thread_env() -> Iterator[None]:
    """OMP/MKL/OpenBLAS at one thread for processes started inside (the parent's own libraries are
    already loaded and keep theirs)."""
    names = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
    old = {k: os.environ.get(k) for k in names}
    os.environ.update({k: "1" for k in names})
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextmanager
def _one_thread_here(job: _Job) -> Iterator[None]:
    """This process at one numeric thread for the run (restored after): the same arithmetic as a
    worker's, so workers=1 and workers=W give the same results."""
    from threadpoolctl import threadpool_limits

    torch = importlib.import_module("torch") if job.agent in _CHECKPOINT_AGENTS else None
    old = torch.get_num_threads() if torch is not None else None
    try:
        with threadpool_limits(1):
            if torch is not None:
                torch.set_num_threads(1)
            yield
    finally:
        if torch is not None and old is not None:
            torch.set_num_threads(old)


def _grouped(episodes: list) -> list:
    """Episodes in the order of their scenes' first appearance, each scene's together."""
    first: dict[str, int] = {}
    for i, ep in enumerate(episodes):
        first.setdefault(ep.scene_path, i)
    return sorted(episodes, key=lambda e: first[e.scene_path])


class _RayEpisodes:
    """A Ray actor's episodes (dipp.distributed.ray_pool): the model loaded once, from the shipped
    checkpoint (or the driver's path on a shared filesystem), each scene from its shipped copy."""

    def __init__(self, job: _Job, checkpoint_files: Any = None):
        if checkpoint_files is not None:
            job = replace(job, checkpoint=str(checkpoint_files.local()))
        _init_worker(job)
        assert _WORKER is not None
        self.worker = _WORKER

    def __call__(self, ep, scene_dir: Path | None) -> dict[str, Any]:
        if scene_dir is not None:
            ep = replace(ep, scene_path=str(scene_dir / Path(ep.scene_path).name))
        return self.worker.run(ep)


class _Lost:
    """Stands in for the worker of an episode whose Ray task was lost: run_episode then records it
    as it records an episode that raised, with the loss as its error."""

    def __init__(self, lost: Exception):
        self.lost = lost

    def world(self, scene_path: str):
        raise self.lost

    def checkpoint(self):
        return None


def _ray_results(job: _Job, pending: list, cfg) -> Generator[dict[str, Any], None, None]:
    """Records as episodes finish on Ray actors, one task per episode; a lost one is a failure."""
    from dipp.distributed.ray_pool import TaskLost, beside, session

    with session(cfg) as ray:
        ckpt = None
        if job.checkpoint is not None and job.agent in _CHECKPOINT_AGENTS:
            from dipp.model.checkpoint import TRAIN_STATE

            folder = Path(job.checkpoint)  # all but the training state (optimiser, RNG): not read here
            ckpt = ray.files(folder, sorted(p.name for p in folder.iterdir() if p.is_file() and p.name != TRAIN_STATE))

        def files_of(ep):
            return ray.files(Path(ep.scene_path).parent, beside(Path(ep.scene_path).parent, Path(ep.scene_path).name))

        results = ray.run(_RayEpisodes, (job, ckpt), pending, files_of=files_of,
                          label=lambda ep: f"episode {ep.episode_id}")
        try:
            for ep, rec in results:
                if isinstance(rec, TaskLost):
                    lost = rec
                    rec = run_episode(job, ep, _Lost(lost))
                    rec["error"] = f"{type(lost).__name__}: {lost}"  # the loss, not where it was raised
                yield rec
        finally:
            results.close()


def _results(job: _Job, pending: list, workers: int, parent: _Worker,
             ray=None) -> Generator[dict[str, Any], None, None]:
    """Records as episodes finish: in this process, from a spawn pool or from Ray actors (``ray``:
    a RayConfig) in the order they arrive."""
    if ray is not None and pending:
        yield from _ray_results(job, pending, ray)
        return
    if workers == 1 or len(pending) <= 1:
        with _one_thread_here(job):
            for ep in pending:
                yield parent.run(ep)
        return
    ctx = multiprocessing.get_context("spawn")
    with _one_thread_env():
        pool = ctx.Pool(min(workers, len(pending)), initializer=_init_worker, initargs=(job,))
    try:
        # chunksize 1 in scene order: a worker meets each scene in one run of episodes
        yield from pool.imap_unordered(_run_in_worker, pending, chunksize=1)
        pool.close()
    finally:
        pool.terminate()
        pool.join()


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
    from dipp import __version__
    from dipp.agents.registry import AGENT_NAMES, AgentError, make_agent
    from dipp.config import GridConfig, TaskConfig
    from dipp.sim.episodes import check_episodes, episode_benchmark, read_episode_file

    t_start = time.perf_counter()
    if agent not in AGENT_NAMES:
        raise AgentError(f"unknown agent {agent!r}; expected one of {', '.join(AGENT_NAMES)}")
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
    episodes_path = Path(episodes).resolve()
    out = Path(out)

    # the episode file
    all_eps, window = read_episode_file(episodes_path)
    ids = [e.episode_id for e in all_eps]
    seen: dict[str, int] = {}
    for i, eid in enumerate(ids):
        if seen.setdefault(eid, i) != i:
            raise InputError(str(episodes_path), f"episodes[{i}].episode_id",
                             f"{eid!r} appears more than once (first as episodes[{seen[eid]}])")
    if per_category is not None and per_category < 1:
        raise ValueError(f"per_category must be >= 1, got {per_category}")
    from dipp.sim.benchmark import first_per_category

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

    # the checkpoint: resolved, and its map checked before anything runs
    settings: dict[str, Any] = {"agent": agent, "checkpoint": None}
    ckpt_dir = None
    if checkpoint is None and agent in _CHECKPOINT_AGENTS:
        from dipp.model.checkpoint import SHIPPED_CHECKPOINT, SHIPPED_REGRESSION

        shipped = SHIPPED_REGRESSION if agent == "dipp-regress" else SHIPPED_CHECKPOINT
        if (shipped / "config.json").is_file():
            checkpoint = shipped
    if checkpoint is not None:
        if agent not in _CHECKPOINT_AGENTS:
            raise AgentError(f"{agent} takes no checkpoint (only {', '.join(_CHECKPOINT_AGENTS)} do)")
        from dipp.model.checkpoint import check_weights, read_config, resolve_checkpoint

        if not Path(checkpoint).exists():
            raise AgentError(f"{agent}: checkpoint {checkpoint} does not exist")
        ckpt_dir = resolve_checkpoint(Path(checkpoint)).resolve()
        # the DIPP agents load the weights: checked (hash, names, shapes, trained config) before any work
        raw = (check_weights(ckpt_dir, options.get("weights", "auto")) if agent in _DIPP_AGENTS
               else read_config(ckpt_dir))
        check_map_config(raw["model"], str(ckpt_dir / "config.json"), window, str(episodes_path))
        settings["checkpoint"] = str(ckpt_dir)
        if agent in _DIPP_AGENTS:
            settings["model"] = {k: raw.get(k) for k in MODEL_KEYS}

    # the agent's options: node counts resolved, the seed for agents that draw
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
    if agent in _SEEDED_AGENTS:
        agent_options["seed"] = seed
    bench = episode_benchmark(episodes_path)
    perception = odometry = None
    if bench is not None:  # recorded in the settings only for files that have benchmark settings (val-v1 has none)
        perception = bench.get("perception") if benchmark_noise else None
        odometry = bool(bench.get("odometry_noise")) and benchmark_noise
        settings["perception"] = "detector" if perception else None
        settings["odometry_noise"] = odometry
        if perception:
            settings["perception_config"] = perception
    size = None if window is None or window["size_cells"] == GridConfig().map_size_cells else window["size_cells"]
    if size is not None:
        settings["map_size_cells"] = size
    job = _Job(agent, None if ckpt_dir is None else str(ckpt_dir), agent_options, int(seed), max_steps, size,
               perception, bool(odometry))

    # a probe agent: bad options fail here, before any episode, and it tells the effective settings
    parent = _Worker(job)
    probe_world = parent.world(selected[0].scene_path) if agent == "oracle-potential" else None
    probe = make_agent(agent, cfg=agent_config(job), world=probe_world, checkpoint=parent.checkpoint(),
                       **agent_options)
    settings.update(options)
    settings.update(_agent_settings(probe))
    settings.update({"seed": int(seed), "max_steps": max_steps})
    settings = _jsonable(settings)
    del probe

    config = {"format": FORMAT, "agent": agent, "settings": settings, "episodes": str(episodes_path),
              "episodes_sha256": file_sha256(episodes_path), "num_episodes": len(all_eps),
              "dipp_version": __version__}
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: exists and is not a folder")
    with folder_lock(out, "dipp eval"):  # one writer per result folder, held for the run
        _check_out_dir(out, config)
        out.mkdir(parents=True, exist_ok=True)
        if not (out / CONFIG_NAME).is_file():
            atomic_write_text(out / CONFIG_NAME, json.dumps(config, indent=2, allow_nan=False) + "\n")

        # what is done already
        jsonl = out / EPISODES_NAME
        known = set(ids)
        done: dict[str, dict[str, Any]] = {}
        for rec in load_records(jsonl, repair=True):
            if rec["id"] in known:
                done.setdefault(rec["id"], rec)
        order = {eid: i for i, eid in enumerate(ids)}
        planned_ids = {e.episode_id for e in planned}  # the summary covers the planned subset only
        pending = _grouped([e for e in selected if e.episode_id not in done])

        def write_summary() -> dict[str, Any]:
            recs = sorted((r for r in done.values() if r["id"] in planned_ids), key=lambda r: order[r["id"]])
            summary = summarize(recs, total=len(planned), seed=seed, agent=agent, settings=settings)
            summary["wall_seconds"] = round(time.perf_counter() - t_start, 3)
            summary["n_invalid"], summary["invalid"] = len(invalid), invalid
            atomic_write_text(out / SUMMARY_NAME, json.dumps(summary, indent=2, allow_nan=False) + "\n")
            return summary

        from tqdm import tqdm

        bar = tqdm(total=len(selected), initial=len(selected) - len(pending), unit="ep", desc=f"eval {agent}",
                   disable=not progress, dynamic_ncols=True)
        results = _results(job, pending, workers, parent, ray)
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
        finally:
            results.close()  # stops the pool, also when the run is interrupted
            bar.close()
            summary = write_summary()  # what is on disk, also after an interruption
        if videos:
            from dipp.eval.videos import write_videos

            write_videos(job, parent, planned, [done[e.episode_id] for e in planned if e.episode_id in done], out,
                         videos, echo=(lambda m: print(m, file=sys.stderr)) if progress else (lambda m: None))
        return summary
