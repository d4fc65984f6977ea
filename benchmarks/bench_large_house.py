"""What the larger agent map costs, on the largest house of val-v2 (its 60 m map, one core).

- mapper: the update with each observation of a scripted walk, on the 24 m map (480 cells) and on
  the 60 m one (1200 cells) from the same start (the walk stays where both hold it);
- an agent decision without the model: every stage of one ``act()`` call but the potential
  source's, for ``oracle-potential`` (DIPP's hierarchical agent on ground-truth fields: mapping,
  the model window, the graph, planning, the local planner) and ``fbe``, over an episode to the
  farthest goal of that house; the target is at most 50 ms. The episode is deterministic, so it is
  run ``--repeats`` times and each step's stage times are the least over the runs (the shared
  machine's speed drifts by tens of per cent from one run to the next; the least is what the code
  costs). The replanning steps (the graph and the planners run) are the dearest decisions;
- the model window: how often it moved.

    python benchmarks/bench_large_house.py [--steps 300] [--repeats 3]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
import time

import numpy as np
from bench_agent import _ms

from dipp.agents.base import AgentConfig
from dipp.agents.registry import make_agent
from dipp.bench import one_core
from dipp.config import GridConfig, SimConfig
from dipp.mapping.mapper import SemanticMapper
from dipp.sim.env import MOVE_FORWARD, TURN_LEFT, ObjectNavEnv
from dipp.sim.episodes import episode_map_window, load_episodes
from dipp.sim.valsets import shipped
from dipp.sim.world import load_world


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=300, help="steps of each timed episode")
    ap.add_argument("--repeats", type=int, default=3, help="runs of each timed episode (per step, the least counts)")
    args = ap.parse_args()
    one_core()
    path = shipped("v2") / "episodes.json.gz"
    size = episode_map_window(path)["size_cells"]
    eps = load_episodes(path, check_navigable=False)
    worlds = {}
    for ep in eps:
        if ep.scene_path not in worlds:
            worlds[ep.scene_path] = load_world(ep.scene_path).scene.area()
    largest = max(worlds, key=worlds.get)
    world = load_world(largest)
    ep = max((e for e in eps if e.scene_path == largest), key=lambda e: e.geodesic_distance)
    x0, y0, x1, y1 = world.scene.bounds()
    print(f"{world.name}: {worlds[largest]:.0f} m², {x1 - x0:.1f} x {y1 - y0:.1f} m; episode {ep.episode_id} "
          f"(find {ep.object_category}, {ep.geodesic_distance:.1f} m); agent map {size} cells")

    # the mapper on both map sizes, one scripted walk
    env = ObjectNavEnv(world, world.config)
    obs, _ = env.reset(options={"episode": ep})
    small, big = SemanticMapper(grid=GridConfig()), SemanticMapper(grid=GridConfig(map_size_cells=size))
    small.reset(ep.start_position)
    big.reset(ep.start_position)
    t_small, t_big = [], []
    rng = np.random.default_rng(0)
    for _ in range(100):
        for m, ts in ((small, t_small), (big, t_big)):
            t = time.perf_counter()
            m.update(obs["depth"], obs["semantic"], obs["pose"])
            ts.append(time.perf_counter() - t)
        obs, *_ = env.step(MOVE_FORWARD if rng.random() < 0.6 else TURN_LEFT)
    print(f"mapper update, ms median (p90, max): 480 cells {_ms(t_small)}; {size} cells {_ms(t_big)}")

    sim = SimConfig()
    cfg = AgentConfig(sim=dataclasses.replace(sim, grid=dataclasses.replace(sim.grid, map_size_cells=size)))
    # the same agent with the local planner marching every target at full resolution: the reference
    # for what coarse-to-fine marching saves (PlannerConfig.coarse_beyond_m)
    fine = dataclasses.replace(cfg, planner=dataclasses.replace(cfg.planner, coarse_beyond_m=None))
    for label, name, agent_cfg in (("oracle-potential", "oracle-potential", cfg),
                                   ("oracle-potential, fine marching only", "oracle-potential", fine),
                                   ("fbe", "fbe", cfg)):
        runs = []
        for _ in range(max(1, args.repeats)):
            agent = make_agent(name, cfg=agent_cfg, world=world if name == "oracle-potential" else None)
            env = ObjectNavEnv(world, world.config)
            obs, info = env.reset(options={"episode": ep})
            agent.reset(ep)
            actions = []
            for _ in range(args.steps):
                actions.append(agent.act(obs))
                obs, _, done, trunc, info = env.step(actions[-1])
                if done or trunc:
                    break
            runs.append((actions, agent.step_log))
        if any(a != runs[0][0] for a, _ in runs):
            raise SystemExit(f"{label}: the repeated runs took different actions (the episode is not deterministic)")
        # per step and stage, the least time over the runs
        log = [{k: min(r[1][i][k] for r in runs) for k in e} for i, e in enumerate(runs[0][1])]
        steps = [sum(v for k, v in e.items() if k not in ("step", "sampling")) for e in log]
        decisions = [sum(v for k, v in e.items() if k not in ("step", "sampling")) for e in log
                     if "sampling" in e or "graph" in e]
        d = agent.diagnostics()
        print(f"\n{label}: {info['steps']} steps, success {info['success']}, "
              f"window moves {d.get('window_moves', '-')}, least of {len(runs)} runs per step")
        print(f"  every step (not the model)      {_ms(steps)}")
        if decisions:
            print(f"  replanning steps (not the model) {_ms(decisions)}   <- target <= 50 ms: "
                  f"{'met' if 1000 * statistics.median(decisions) <= 50 else 'NOT met'} (median)")
        stages = sorted({k for e in log for k in e} - {"step"})
        for k in stages:
            v = [e[k] for e in log if k in e]
            print(f"  {k:<9} mean {1000 * statistics.fmean(v):7.1f} ms per step, over the {len(v)} steps it ran in")


if __name__ == "__main__":
    main()
