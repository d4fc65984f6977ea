"""What one evaluation step costs, stage by stage, beside the bare simulator's step (val-v2, one core).

The episode set: the first ``--episodes`` val-v2 episodes (file order) of the largest house and of the
median one by floor area, run as ``dipp eval`` runs them (the episode file's agent map, the detector
model, the shipped checkpoint for the DIPP agents), each to its end or ``--max-steps``.

A step is ``env.step`` plus ``agent.act``, and every part of it is timed:

- render:      the sensor's ray cast and images (``Sensor.render``);
- detector:    the detector model on the semantic image (``Detector.apply``);
- env other:   the rest of ``env.step`` (the move, odometry, the info);
- the agent's stages (``MapAgent.stage``): mapping, window (the model's window), frontiers (FBE's
  search), graph, sampling (the model), planning, local (the FMM local planner);
- agent other: the rest of ``act`` (collision detection, the goal cells, the stop in view).

The table gives each stage's mean ms per step over all steps of all episodes, and the total. The bare
env is ``gymnasium.make("dipp/ObjectNav-v0")`` over the same episodes with random actions: render
(RGB too) and task, nothing else; ``--gym-steps`` of its steps are timed after each episode, so it
sees the same machine as the agents.

``--variants new,banded,kept,old``: ``new`` runs the defaults (the banded march, ``PlannerConfig.march_band_m``,
and the field read again where it is exact, ``reuse_exact_field``); ``banded`` the defaults without that
reuse; ``kept`` the defaults with the local planner's field kept for up to 8 steps (``keep_field_steps``;
off by default); ``old`` the code path of before the step's speed-ups (each a config field that restores
the old behaviour: the window marched whole every step, the env rendering RGB). The variants run
interleaved episode by episode (rotating which goes first), so a drift of the shared machine's speed
hits them alike, and each variant's actions are compared with the last one's: where they match step
for step, the speed-ups changed nothing the agent does.

    python benchmarks/bench_step.py [--agents fbe,dipp-hier] [--episodes 6] [--max-steps 500]
                                    [--variants new,banded,kept,old] [--gym-steps 40]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np

from dipp.bench import one_core
from dipp.eval.runner import _prepare
from dipp.eval.workers import Job, Worker, episode_agent, episode_env
from dipp.sim.episodes import load_episodes
from dipp.sim.gym_env import ENV_ID
from dipp.sim.scene import load_scene
from dipp.sim.valsets import shipped

EPISODES = shipped("v2") / "episodes.json.gz"
ENV_STAGES = ("render", "detector", "env other")
AGENT_STAGES = ("mapping", "window", "frontiers", "graph", "sampling", "planning", "local", "agent other")


KEPT_FIELD_STEPS = 8  # the kept field measured as "kept" (PlannerConfig.keep_field_steps; off by default)


def with_planner(job: Job, **fields) -> Job:
    """The job with these PlannerConfig fields changed."""
    agent = job.config.agent
    planner = replace(agent.planner, **fields)
    return replace(job, config=replace(job.config, agent=replace(agent, planner=planner)))


def with_kept_field(job: Job, steps: int) -> Job:
    """The job with the local planner's field kept for up to ``steps`` steps (0: marched afresh every step)."""
    return with_planner(job, keep_field_steps=steps)


# variant: (the job, whether the env renders RGB too, as every evaluation did before)
VARIANTS = {"new": (lambda job: job, False),
            "banded": (lambda job: with_planner(job, reuse_exact_field=False), False),
            "kept": (lambda job: with_kept_field(job, KEPT_FIELD_STEPS), False),
            "old": (lambda job: with_planner(job, keep_field_steps=0, march_band_m=None,
                                             reuse_exact_field=False), True)}


def episode_set(n: int) -> list:
    """The first n episodes of the largest and of the median val-v2 house (by floor area)."""
    eps = load_episodes(EPISODES, check_navigable=False)
    paths = sorted({e.scene_path for e in eps})
    areas = {p: load_scene(p).area() for p in paths}
    by_area = sorted(paths, key=lambda p: (areas[p], p))
    chosen = [by_area[-1], by_area[len(by_area) // 2]]
    return [e for p in chosen for e in [e for e in eps if e.scene_path == p][:n]]


class Timed:
    """Wraps a callable, adding its wall time to ``self.seconds``."""

    def __init__(self, fn):
        self.fn, self.seconds = fn, 0.0

    def __call__(self, *args, **kwargs):
        t = time.perf_counter()
        try:
            return self.fn(*args, **kwargs)
        finally:
            self.seconds += time.perf_counter() - t


def run_episode(job: Job, worker: Worker, ep, max_steps: int,
                rgb: bool = False) -> tuple[list[int], dict[str, float], int]:
    """One episode as dipp eval runs it; (actions, seconds per stage summed over its steps, steps)."""
    world = worker.world(ep.scene_path)
    agent = episode_agent(job, ep, worker)
    env = episode_env(job, world, rgb=rgb)
    obs, _ = env.reset(options={"episode": ep})
    agent.reset(ep)
    render = env.sensor.render = Timed(env.sensor.render)
    detector = None
    if env.detector is not None:
        detector = env.detector.apply = Timed(env.detector.apply)
    totals = dict.fromkeys(ENV_STAGES + AGENT_STAGES, 0.0)
    totals["step"] = 0.0
    actions: list[int] = []
    while len(actions) < max_steps:
        t0 = time.perf_counter()
        a = agent.act(obs)
        t1 = time.perf_counter()
        obs, _, terminated, truncated, _ = env.step(a)
        t2 = time.perf_counter()
        actions.append(a)
        staged = 0.0
        for k, v in agent.times.step.items():
            totals[k] = totals.get(k, 0.0) + v
            staged += v
        totals["agent other"] += (t1 - t0) - staged
        totals["env other"] += t2 - t1
        totals["step"] += t2 - t0
        if terminated or truncated:
            break
    totals["render"] = render.seconds
    totals["detector"] = detector.seconds if detector is not None else 0.0
    totals["env other"] -= totals["render"] + totals["detector"]
    return actions, totals, len(actions)


class BareEnv:
    """The registered gym env on the episode set, random moves and turns, timed a few steps at a time."""

    def __init__(self, episodes: list, seed: int = 0):
        self.env = gymnasium.make(ENV_ID, episodes=episodes)
        self.env.reset(seed=seed)
        self.rng = np.random.default_rng(seed)
        self.seconds, self.steps = 0.0, 0
        self.run(20)  # a warm-up, not counted
        self.seconds, self.steps = 0.0, 0

    def run(self, steps: int) -> None:
        for a in self.rng.integers(1, 4, size=steps):
            t = time.perf_counter()
            _, _, term, trunc, _ = self.env.step(int(a))
            self.seconds += time.perf_counter() - t
            self.steps += 1
            if term or trunc:
                self.env.reset()

    @property
    def ms(self) -> float:
        return 1000 * self.seconds / max(self.steps, 1)


def table(agent: str, results: dict[str, dict[str, float]], steps: dict[str, int], env_ms: float) -> list[str]:
    names = list(results)
    lines = [f"\n{agent}: mean ms per step over {', '.join(f'{steps[v]} steps ({v})' for v in names)}",
             f"  {'stage':<12}" + "".join(f"{v:>9}" for v in names)]
    for k in ENV_STAGES + AGENT_STAGES + ("step",):
        row = [1000 * results[v].get(k, 0.0) / max(steps[v], 1) for v in names]
        if k != "step" and max(row) < 0.005:
            continue
        lines.append(f"  {'total' if k == 'step' else k:<12}" + "".join(f"{x:9.2f}" for x in row))
    for v in names:
        named = sum(results[v].get(k, 0.0) for k in ENV_STAGES + AGENT_STAGES if not k.endswith("other"))
        lines.append(f"  {v}: {1000 * results[v]['step'] / steps[v] / env_ms:.2f} x the bare env's step; "
                     f"the named stages (all but the two 'other') take {100 * named / results[v]['step']:.1f} %")
    last = names[-1]
    for v in names[:-1]:
        lines.append(f"  {v} / {last}: {results[v]['step'] / steps[v] / (results[last]['step'] / steps[last]):.2f}")
    return lines


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--agents", default="fbe,dipp-hier")
    ap.add_argument("--episodes", type=int, default=6, help="episodes of each of the two houses")
    ap.add_argument("--max-steps", type=int, default=500, help="steps per episode at most")
    ap.add_argument("--variants", default="new,banded,kept,old", help=f"code paths to time, of {', '.join(VARIANTS)}")
    ap.add_argument("--gym-steps", type=int, default=40, help="steps of the bare env after each episode")
    args = ap.parse_args()
    one_core()
    eps = episode_set(args.episodes)
    variants = [v.strip() for v in args.variants.split(",") if v.strip()]
    bare = BareEnv(eps)
    print(f"{len(eps)} val-v2 episodes ({Path(eps[0].scene_path).stem}, the largest house, and "
          f"{Path(eps[-1].scene_path).stem}, the median one), at most {args.max_steps} steps each")
    for name in [a.strip() for a in args.agents.split(",") if a.strip()]:
        _, base, worker, _ = _prepare(name, EPISODES.resolve(), None, {}, args.max_steps, None, None, False, True, 0)
        jobs = {v: VARIANTS[v][0](base) for v in variants}
        workers = {v: Worker(jobs[v], model=worker._model) for v in variants}
        results = {v: {} for v in variants}
        steps = dict.fromkeys(variants, 0)
        same = dict.fromkeys(variants[:-1], 0)
        for i, ep in enumerate(eps):
            k = i % len(variants)
            order = variants[k:] + variants[:k]
            acts = {}
            for v in order:
                acts[v], t, n = run_episode(jobs[v], workers[v], ep, args.max_steps, VARIANTS[v][1])
                bare.run(args.gym_steps)
                steps[v] += n
                for k, s in t.items():
                    results[v][k] = results[v].get(k, 0.0) + s
            for v in same:
                same[v] += acts[v] == acts[variants[-1]]
        print("\n".join(table(name, {v: results[v] for v in variants}, steps, bare.ms)))
        print(f"  bare env step (registered gym env, random actions): {bare.ms:.2f} ms")
        for v, n in same.items():
            print(f"  {v}: the same actions as {variants[-1]} in {n} of {len(eps)} episodes")


if __name__ == "__main__":
    main()
