"""Agent speed and a first sanity check of the agents.

Timing (always): one episode of ``dipp-hier`` on the longest of the first 6 val episodes, one core,
the agent's 480 x 480 map at 5 cm. For every replanning decision the agent times its stages:

- mapping:  the semantic mapper's update with this step's observation;
- sampling: the potential source (Topo-Diff, CFG; or the oracle's cached fields);
- graph:    traversability of the map, candidates from Û_topo (and the skeleton), DBSCAN, RNG + A*;
- planning: goal location, hierarchical planner, the node-ahead check, and the FMM local planner;

and an ordinary step (no replanning) is mapping + local planner. It runs twice: with the model
(``--checkpoint``, else a freshly initialised cpu-preset model, clearly an UNTRAINED one: its Û_topo
is noise, so its graph is not a trained model's), and with ``oracle-potential`` (ground-truth
potentials: the graph a good Û_topo gives). Target: the part of a decision that is not the
model at most 50 ms.

``--episodes N``: SR / SPL of dipp-hier, fbe and oracle-potential on the first N val episodes. The val
set is what ``dipp scenes generate --count H --seed 1000`` and ``dipp episodes generate --per-scene 2
--seed 1000`` make (written under ``--val-dir`` once, reused after), H large enough for N episodes.

    python benchmarks/bench_agent.py [--checkpoint RUN] [--episodes 30] [--out results.jsonl]
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dipp.bench import one_core
from dipp.eval.metrics import node_recall, spl
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import generate_episode_file, load_episodes
from dipp.sim.procgen import generate_scenes
from dipp.sim.world import load_world

VAL_SEED = 1000
PER_SCENE = 2
STAGES = ("mapping", "sampling", "graph", "planning", "local")


def val_episodes(root: Path, n: int):
    """The first n val episodes (scenes seed 1000, 2 per scene), generating the set if needed."""
    houses = max(1, math.ceil(n / PER_SCENE) + 2)  # a house now and then gives fewer episodes
    scenes = root / "scenes"
    generate_scenes(scenes, houses, seed=VAL_SEED, progress=False)
    path = root / f"val-{houses}.json.gz"
    if not path.exists():
        generate_episode_file(scenes, path, PER_SCENE, VAL_SEED)
    eps = load_episodes(path, check_navigable=False)
    if len(eps) < n:
        raise SystemExit(f"the val set of {houses} houses holds only {len(eps)} episodes")
    return eps[:n]


def make(name: str, world, checkpoint, steps: int | None):
    from dipp.agents.registry import make_agent

    opts = {"steps": steps} if name.startswith("dipp") else {}
    return make_agent(name, world=world, checkpoint=checkpoint if name != "fbe" else None, **opts)


def run_episode(world, agent, ep, max_steps: int | None = None):
    env = ObjectNavEnv(world, seed=0)
    obs, info = env.reset(options={"episode": ep})
    agent.reset(ep)
    env_time = 0.0
    while True:
        a = agent.act(obs)
        t = time.perf_counter()
        obs, _, terminated, truncated, info = env.step(a)
        env_time += time.perf_counter() - t
        if terminated or truncated or (max_steps and info["steps"] >= max_steps):
            break
    return info, env_time / info["steps"]


def _ms(values) -> str:
    v = sorted(1000 * x for x in values)
    if not v:
        return "       -"
    return f"{statistics.median(v):7.1f} (p90 {v[int(0.9 * (len(v) - 1))]:6.1f}, max {v[-1]:6.1f})"


def timing(label: str, world, agent, ep, max_steps: int) -> None:
    info, env_ms = run_episode(world, agent, ep, max_steps)
    log = agent.step_log
    decisions = [e for e in log if "sampling" in e]
    ordinary = [e for e in log if "sampling" not in e and "mapping" in e]
    print(f"\n{label}: {info['steps']} steps, {len(decisions)} replanning decisions, "
          f"{agent.graph.num_nodes} nodes at the end; median ms (p90, max)")
    for s in STAGES:
        print(f"  decision  {s:<9} {_ms([e.get(s, 0.0) for e in decisions])}")
    non_model = [sum(v for k, v in e.items() if k not in ("step", "sampling")) for e in decisions]
    print(f"  decision  not-model {_ms(non_model)}   <- target <= 50 ms: "
          f"{'met' if non_model and 1000 * statistics.median(non_model) <= 50 else 'NOT met'} (median)")
    print(f"  decision  total     {_ms([sum(v for k, v in e.items() if k != 'step') for e in decisions])}")
    print(f"  ordinary  step      {_ms([e.get('mapping', 0.0) + e.get('local', 0.0) for e in ordinary])}"
          f"   (mapping {_ms([e['mapping'] for e in ordinary]).split('(')[0].strip()}, "
          f"local {_ms([e.get('local', 0.0) for e in ordinary]).split('(')[0].strip()})")
    print(f"  env step (render + move), for scale: {1000 * env_ms:.1f} ms")


def sanity(eps, checkpoint, steps, agents, out: Path | None, untrained: bool) -> None:
    rows = {a: [] for a in agents}
    worlds: dict[str, object] = {}
    sink = open(out, "a") if out else None
    t0 = time.time()
    for i, ep in enumerate(eps):
        if ep.scene_path not in worlds:
            worlds.clear()  # one scene at a time: episodes come grouped by scene
            worlds[ep.scene_path] = load_world(ep.scene_path)
        world = worlds[ep.scene_path]
        for name in agents:
            agent = make(name, world, checkpoint, steps)
            t = time.time()
            info, _ = run_episode(world, agent, ep)
            d = agent.diagnostics()
            ok = bool(info["success"])
            rec = {"episode_id": ep.episode_id, "agent": name, "category": ep.object_category,
                   "success": ok, "spl": spl(ok, ep.geodesic_distance, info["path_length"]),
                   "dts": max(0.0, info["geodesic_distance"]), "steps": info["steps"],
                   "path_length": info["path_length"], "geodesic_distance": ep.geodesic_distance,
                   "replans": d.get("replans"), "num_nodes": d.get("num_nodes"), "seconds": time.time() - t,
                   "untrained_model": untrained if name.startswith("dipp") else None}
            if name == "oracle-potential" and d.get("nodes"):
                rec["node_recall"] = node_recall(agent.potentials.nodes_world, np.array(d["nodes"]))
            rows[name].append(rec)
            if sink:
                sink.write(json.dumps(rec) + "\n")
                sink.flush()
            print(f"[{i + 1}/{len(eps)}] {name:<16} {ep.episode_id:<22} {ep.object_category:<12} "
                  f"{'ok  ' if ok else 'fail'} spl {rec['spl']:.2f} steps {info['steps']:3d} "
                  f"dts {rec['dts']:5.2f} ({rec['seconds']:.0f} s, {time.time() - t0:.0f} s total)", flush=True)
    if sink:
        sink.close()
    print(f"\nSR / SPL on {len(eps)} val episodes (scenes seed {VAL_SEED}):")
    for name in agents:
        r = rows[name]
        note = "  <- UNTRAINED model (freshly initialised cpu preset)" if name.startswith("dipp") and untrained else ""
        print(f"  {name:<17} SR {np.mean([x['success'] for x in r]):.3f}  SPL {np.mean([x['spl'] for x in r]):.3f}  "
              f"DTS {np.mean([x['dts'] for x in r]):.2f}{note}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default=None, help="Topo-Diff checkpoint or run (default: an untrained cpu model)")
    ap.add_argument("--steps", type=int, default=10, help="sampler steps (DPM-Solver++) per decision")
    ap.add_argument("--timing-steps", type=int, default=150, help="steps of the timed episodes")
    ap.add_argument("--episodes", type=int, default=0, help="run SR/SPL on this many val episodes")
    ap.add_argument("--agents", default="dipp-hier,fbe,oracle-potential")
    ap.add_argument("--val-dir", default=str(Path(tempfile.gettempdir()) / f"dipp-val-s{VAL_SEED}"))
    ap.add_argument("--out", default=None, help="append one JSON line per (episode, agent) here")
    ap.add_argument("--no-timing", action="store_true")
    args = ap.parse_args()
    one_core()

    untrained = args.checkpoint is None
    checkpoint = args.checkpoint
    if untrained:
        import torch

        from dipp.config import ModelConfig
        from dipp.model import TopoDiff

        checkpoint = Path(args.val_dir) / "untrained-cpu"
        if not (checkpoint / "config.json").exists():
            torch.manual_seed(0)
            TopoDiff(ModelConfig.cpu()).save_pretrained(checkpoint)
        print(f"model: UNTRAINED (freshly initialised cpu preset, {checkpoint}); its SR is that of an "
              "untrained model")
    eps = val_episodes(Path(args.val_dir), max(6, args.episodes))
    if not args.no_timing:
        ep = max(eps[:6], key=lambda e: e.geodesic_distance)  # a long one: many decisions
        world = load_world(ep.scene_path)
        print(f"timing on {ep.episode_id} (find {ep.object_category}, {ep.geodesic_distance:.1f} m), "
              f"{args.steps} DPM-Solver++ steps with CFG, one core")
        timing("dipp-hier" + (" (untrained model)" if untrained else ""), world,
               make("dipp-hier", world, checkpoint, args.steps), ep, args.timing_steps)
        timing("oracle-potential", world, make("oracle-potential", world, checkpoint, None), ep, args.timing_steps)
    if args.episodes:
        agents = [a.strip() for a in args.agents.split(",") if a.strip()]
        sanity(eps[:args.episodes], checkpoint, args.steps, agents, Path(args.out) if args.out else None, untrained)


if __name__ == "__main__":
    main()
