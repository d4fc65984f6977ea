"""Where the episodes of an evaluation run: one episode (``run_episode``, always a record), in
this process, on a spawn pool of single-thread workers or on Ray actors (``episode_results``). A
``Job`` is what any worker needs to run any episode of the evaluation; a ``Worker`` keeps the
current scene and the loaded model. dipp.eval.runner chooses the episodes and writes the folder.
"""

from __future__ import annotations

import dataclasses
import importlib
import math
import multiprocessing
import os
import random
import signal
import sys
import threading
import time
import traceback
import weakref
from collections.abc import Generator, Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from dipp.agents.registry import CHECKPOINT_AGENTS, agent_spec
from dipp.config import EvalConfig, PerceptionConfig, from_dict
from dipp.eval.metrics import dts, node_recall, sequence_metrics, spl
from dipp.seeding import derive_seed

# what an agent's diagnostics add to each episode's record (dipp.agents.base; None where it has none)
DIAGNOSTIC_KEYS = ("blocked_forwards", "longest_blocked_run", "replan_causes", "targets_given_up", "oscillations",
                   "longest_no_progress", "estimate_sources", "look_arounds")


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


def jsonable(v: Any) -> Any:
    """Plain JSON values (dataclasses, paths, tuples, numpy scalars; non-finite floats -> None)."""
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return jsonable(dataclasses.asdict(v))
    if isinstance(v, dict):
        return {str(k): jsonable(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [jsonable(x) for x in v]
    if isinstance(v, Path):
        return str(v)
    if isinstance(v, np.generic):
        return jsonable(v.item())
    if isinstance(v, float) and not math.isfinite(v):
        return None
    return v


# ----------------------------------------------------------------------------------- the job
@dataclasses.dataclass(frozen=True)
class Job:
    """What a worker needs to run any episode of the evaluation (picklable)."""

    agent: str
    checkpoint: str | None  # resolved checkpoint directory
    options: dict[str, Any]  # passed to make_agent (node_counts resolved)
    seed: int
    max_steps: int
    config: EvalConfig = EvalConfig()  # every setting the agents run with (the episode file's agent map)
    perception: dict | None = None  # PerceptionConfig fields of the detector model, None: ground truth
    odometry_noise: bool = False
    # lifelong sequences instead of episodes: what the agent keeps from one goal to the next
    # (dipp.eval.lifelong.MEMORY); None: ordinary episodes, one goal each
    memory: str | None = None


class Worker:
    """Per-process state: the current scene's World (one at a time: episodes come grouped by scene)
    and the loaded model (once)."""

    def __init__(self, job: Job, model: Any = None):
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
        if job.checkpoint is None or job.agent not in CHECKPOINT_AGENTS:
            return None
        if agent_spec(job.agent).needs_world:  # an oracle: it reads only the config
            return job.checkpoint
        if self._model is None:
            from dipp.model.inference import load_model

            self._model = load_model(job.checkpoint, weights=job.options.get("weights", "auto"),
                                     map_location=job.options.get("device", "cpu"))
        return self._model

    def run(self, ep) -> dict[str, Any]:
        return run_episode(self.job, ep, self)


_WORKER: Worker | None = None


def _init_worker(job: Job) -> None:
    """One numeric thread per worker (the parent also starts it with OMP_NUM_THREADS=1)."""
    global _WORKER
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    if job.agent in CHECKPOINT_AGENTS:
        import torch

        torch.set_num_threads(1)
    _WORKER = Worker(job)


def _init_pool_worker(job: Job) -> None:
    """A pool worker leaves Ctrl-C to the parent: it reaches the whole process group, and the
    parent stops the pool and says what was kept (a worker would print a traceback)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    _init_worker(job)


def first_imports(agent: str) -> tuple[str, ...]:
    """The modules a worker imports for its first episode of ``agent`` (the model's: seconds): a Ray
    actor made while the run is still being checked imports them meanwhile."""
    names = ("dipp.sim.world", "dipp.agents.dipp", "dipp.agents.fbe", "dipp.agents.node_baselines")
    return names + (("dipp.model.inference",) if agent in CHECKPOINT_AGENTS else ())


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


def agent_config(job: Job):
    """The agents' config for a job (its EvalConfig's)."""
    return job.config.agent


def agent_kwargs(job: Job) -> dict[str, Any]:
    """What make_agent gets besides the config: the job's options, and its graph and potentials
    configs for the agents that take them."""
    from dipp.agents.registry import AGENTS

    takes = AGENTS[job.agent].options
    extra = {"graph_cfg": job.config.graph, "potentials_cfg": job.config.potentials}
    return {**{k: v for k, v in extra.items() if k in takes}, **job.options}


def episode_agent(job: Job, ep, worker: Worker):
    """A fresh agent for episode ``ep``, the global generators seeded for it first (the same agent
    in any worker, and in a recorded replay)."""
    from dipp.agents.registry import make_agent

    world = worker.world(ep.scene_path)
    seed_episode(job.seed, ep.episode_id)
    return make_agent(job.agent, cfg=agent_config(job), world=world, checkpoint=worker.checkpoint(),
                      **agent_kwargs(job))


def episode_env(job: Job, world, rgb: bool = False):
    """The environment of the job's episodes in ``world``: its step limit, detector model and pose noise.
    RGB only with ``rgb`` (for a video): the agents do not read it."""
    from dipp.sim.env import ObjectNavEnv

    cfg = replace(world.config, task=replace(world.config.task, max_steps=job.max_steps,
                                             odometry_noise=job.odometry_noise or world.config.task.odometry_noise))
    perception = None if job.perception is None else from_dict(PerceptionConfig, job.perception)
    return ObjectNavEnv(world, cfg, seed=job.seed, perception=perception, rgb=rgb)


def run_episode(job: Job, ep, worker: Worker) -> dict[str, Any]:
    """One episode, always a record: an exception in the agent (or the episode's scene) makes it a
    failure with ``error`` filled, measured where the agent stood."""
    if job.memory is not None:  # a lifelong sequence (dipp.eval.lifelong), in any worker alike
        return run_sequence(job, ep, worker)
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
        gt = scene_nodes(world, job.config.potentials)
        r = node_recall(gt, np.asarray(diag["nodes"], dtype=float).reshape(-1, 2))
        recall = r if math.isfinite(r) else None
    return jsonable({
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
def one_thread_here(job: Job) -> Iterator[None]:
    """This process at one numeric thread for the run (restored after): the same arithmetic as a
    worker's, so workers=1 and workers=W give the same results."""
    from threadpoolctl import threadpool_limits

    torch = importlib.import_module("torch") if job.agent in CHECKPOINT_AGENTS else None
    old = torch.get_num_threads() if torch is not None else None
    try:
        with threadpool_limits(1):
            if torch is not None:
                torch.set_num_threads(1)
            yield
    finally:
        if torch is not None and old is not None:
            torch.set_num_threads(old)


@contextmanager
def _sigint_ignored() -> Iterator[None]:
    """SIGINT ignored while worker processes start: they inherit it and Python then installs no
    KeyboardInterrupt handler in them, so a Ctrl-C during their imports leaves them quiet too."""
    if threading.current_thread() is not threading.main_thread():  # only the main thread sets handlers
        yield
        return
    old = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, old)


def grouped(episodes: list) -> list:
    """Episodes in the order of their scenes' first appearance, each scene's together."""
    first: dict[str, int] = {}
    for i, ep in enumerate(episodes):
        first.setdefault(ep.scene_path, i)
    return sorted(episodes, key=lambda e: first[e.scene_path])


class _RayEpisodes:
    """A Ray actor's episodes (dipp.distributed.ray_pool): the model loaded once, from the shipped
    checkpoint (or the driver's path on a shared filesystem), each scene from its shipped copy."""

    def __init__(self, job: Job, checkpoint_files: Any = None):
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


def _ray_results(job: Job, pending: list, cfg) -> Generator[dict[str, Any], None, None]:
    """Records as episodes finish on Ray actors, one task per episode; a lost one is a failure."""
    from dipp.distributed.ray_pool import TaskLost, beside, session

    with session(cfg) as ray:
        ckpt = None
        if job.checkpoint is not None and job.agent in CHECKPOINT_AGENTS:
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


def episode_results(job: Job, pending: list, workers: int, parent: Worker,
             ray=None) -> Generator[dict[str, Any], None, None]:
    """Records as episodes finish: in this process, from a spawn pool or from Ray actors (``ray``:
    a RayConfig) in the order they arrive."""
    if ray is not None and pending:
        yield from _ray_results(job, pending, ray)
        return
    if workers == 1 or len(pending) <= 1:
        with one_thread_here(job):
            for ep in pending:
                yield parent.run(ep)
        return
    # chunksize 1 in scene order: a worker meets each scene in one run of episodes
    yield from pool_results(_run_in_worker, pending, min(workers, len(pending)), _init_pool_worker, (job,))


def pool_results(fn, items: list, processes: int, initializer=None, initargs: tuple = ()) -> Iterator[Any]:
    """``fn(item)`` for each item on a spawn pool of one-thread workers, in the order they finish.
    Done, the workers are let exit by themselves: a terminated one (the pool's way when stopped early)
    leaves behind the semaphores it made, tqdm's lock among them, and Python warns of them at exit."""
    ctx = multiprocessing.get_context("spawn")
    with _one_thread_env(), _sigint_ignored():
        pool = ctx.Pool(processes, initializer=initializer, initargs=initargs)
    try:
        yield from pool.imap_unordered(fn, items, chunksize=1)
        pool.close()
        pool.join()
    finally:
        pool.terminate()
        pool.join()


# ------------------------------------------------------------------- a lifelong sequence (dipp.eval.lifelong)
MEMORY = ("all", "map", "none")  # settings (a), (b), (c)
MEMORY_TITLES = {"all": "(a) all kept", "map": "(b) map kept, graph rebuilt", "none": "(c) reset per goal"}
# the map agents (the node baselines place nodes for Node Recall, per episode)
LIFELONG_AGENTS = ("dipp-hier", "dipp-fusion", "dipp-regress", "fbe", "oracle-potential", "oracle-rooms")
PATH_DECIMALS = 2  # the recorded paths, to the centimetre (a picture's needs)


# ------------------------------------------------------------------------------------ one sequence
def _goal_on_map(agent) -> bool:
    """Whether the agent's map shows the goal category now (before the subtask's first step)."""
    return bool(agent.mapper.map.category(agent.goal_category).any())


def _point(env) -> list[float]:
    return [round(float(env.pose[0]), PATH_DECIMALS), round(float(env.pose[1]), PATH_DECIMALS)]


def _subtask_record(k: int, seq, env, agent, start_distance: float, on_map: bool, path: list, t0: float,
                    error: str | None) -> dict[str, Any]:
    """A subtask's record from the environment and the agent as they stand at its end."""
    goal = seq.goals[k]
    diag: dict[str, Any] = {}
    try:
        diag = agent.diagnostics() if agent is not None else {}
    except Exception:  # noqa: BLE001 - the partial diagnostics of a failed agent are a bonus
        diag = {}
    ok = error is None and bool(env.called_stop and env.in_success_zone())
    final = env.distance_to_success()
    return {"index": k, "id": f"{seq.episode_id}/{k}", "category": goal.object_category, "success": ok,
            "spl": spl(ok, start_distance, env.path_length), "dts": dts(final), "steps": env.steps,
            "path_length": round(env.path_length, 6), "geodesic_distance": round(start_distance, 6),
            "file_geodesic_distance": goal.geodesic_distance, "final_distance": final,
            "called_stop": bool(env.called_stop), "stop_reason": diag.get("stop_reason"), "goal_on_map": on_map,
            "replans": diag.get("replans"), "replan_causes": diag.get("replan_causes"),
            "num_nodes": int(diag.get("num_nodes") or 0),
            "nodes": diag.get("nodes"), "node_ids": diag.get("node_ids"), "edges": diag.get("edges"), "path": path,
            "seconds": round(time.perf_counter() - t0, 3), "error": error}


def _not_run(k: int, seq, world, xy, error: str) -> dict[str, Any]:
    """A subtask the sequence did not reach (an earlier one raised): a failure, its DTS from where the
    agent stood (or the file's distance where it never stood anywhere)."""
    goal = seq.goals[k]
    d = goal.geodesic_distance
    if world is not None and xy is not None:
        rc = world.grids.spec.world_to_cell(np.asarray(xy, dtype=float))
        d = float(world.distance_to_goal(goal.object_category)[rc[0], rc[1]])
    return {"index": k, "id": f"{seq.episode_id}/{k}", "category": goal.object_category, "success": False,
            "spl": 0.0, "dts": dts(d), "steps": 0, "path_length": 0.0, "geodesic_distance": d,
            "file_geodesic_distance": goal.geodesic_distance, "final_distance": d, "called_stop": False,
            "stop_reason": None, "goal_on_map": None, "replans": None, "replan_causes": None, "num_nodes": 0,
            "nodes": None, "node_ids": None, "edges": None, "path": [], "seconds": 0.0, "error": error}


def run_sequence(job: Job, seq, worker: Worker) -> dict[str, Any]:
    """One lifelong sequence, always a record (see the module docstring). An exception in the agent
    fails the subtask it happened in (with ``error``) and the ones after it, which are not run."""
    t_seq = time.perf_counter()
    subtasks: list[dict[str, Any]] = []
    env = agent = world = None
    error = None
    k, start_distance, on_map, path, t0 = 0, math.nan, False, [], t_seq
    try:
        world = worker.world(seq.scene_path)
        first = seq.subtask(0)
        agent = episode_agent(job, first, worker)  # the global generators seeded by the sequence's first id
        env = episode_env(job, world)
        obs, info = env.reset(options={"episode": first})
        agent.reset(first)
        for k, goal in enumerate(seq.goals):
            t0 = time.perf_counter()
            if k:
                obs, info = env.retarget(goal.object_category, f"{seq.episode_id}/{k}")
                est = obs["pose"]  # where the agent believes it stands (the true pose without odometry noise)
                sub = seq.subtask(k, (float(est[0]), float(est[1])), float(est[2]), info["geodesic_distance"])
                if job.memory == "none":
                    agent.reset(sub)
                else:
                    agent.retarget(sub, keep_memory=job.memory == "all")
            start_distance, on_map, path = env.distance_to_success(), _goal_on_map(agent), [_point(env)]
            while True:
                obs, _, terminated, truncated, info = env.step(agent.act(obs))
                if path[-1] != (p := _point(env)):
                    path.append(p)
                if terminated or truncated:
                    break
            subtasks.append(_subtask_record(k, seq, env, agent, start_distance, on_map, path, t0, None))
    except Exception as e:  # noqa: BLE001 - a fault is a result: recorded, never dropped
        error = describe_error(e)
        started = env is not None and env.episode is not None and math.isfinite(start_distance)
        if started and len(subtasks) == k:
            subtasks.append(_subtask_record(k, seq, env, agent, start_distance, on_map, path, t0, error))
        xy = env.pose[:2] if env is not None and env.episode is not None else None
        subtasks += [_not_run(j, seq, world, xy, error) for j in range(len(subtasks), len(seq.goals))]
    seq_figures = sequence_metrics(subtasks, seq.shortest_path_length)
    return jsonable({
        "id": seq.episode_id, "scene": Path(seq.scene_id).stem, "category": seq.goals[0].object_category,
        "memory": job.memory, "success": seq_figures["subtasks_completed"] == len(subtasks),
        "spl": float(np.mean([s["spl"] for s in subtasks])), "dts": float(np.mean([s["dts"] for s in subtasks])),
        "node_recall": None, **seq_figures, "steps": int(sum(s["steps"] for s in subtasks)),
        "num_nodes": subtasks[-1]["num_nodes"], "seconds": round(time.perf_counter() - t_seq, 3), "error": error,
        "agent": job.agent, "settings": None, "subtasks": subtasks,  # settings: filled by the parent
    })


# ----------------------------------------------------------------------------------------- summary
