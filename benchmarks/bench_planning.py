"""Graph and planning speed on one core, on the agent's 480 x 480 map at 5 cm.

Times, on a procedurally generated house (the complete semantic map, ground-truth potentials from
dipp.potentials sampled on the model's 64 x 64 grid in place of the model's output):

- traversability: free / blocked grids from the map's obstacle and explored channels;
- candidate extraction: Û_topo peaks x centrality prior (and with skeleton nodes, below tau_exp);
- refinement: DBSCAN + traversable RNG + A* edge checks, cold (a fresh graph: every pair tested)
  and warm (the next replanning step: persistent nodes, cached edges), with 30-60 nodes;
- the hierarchical planner (goal from Û_nav, nearest nodes, A* on the graph);
- refinement while exploring: the map grows around the agent's path, every 4th step replans;
- one FMM local-planner step (median over a drive of the kinematic agent to the goal);
- the reactive planner, for the ablation.

Target: the part of a decision that is not the model, mapping included, at most 50 ms on
a 480 x 480 map. The mapper is timed in bench_mapping.py; this prints the rest.

    python benchmarks/bench_planning.py [--seed 4] [--repeat 20]
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from dataclasses import dataclass

import numpy as np

from dipp.bench import one_core
from dipp.categories import CH_OBSTACLE, category_channel, category_index
from dipp.config import GraphConfig, PlannerConfig, PotentialsConfig, TaskConfig
from dipp.geometry.grid import GridSpec, transfer
from dipp.graph import TopoGraph, Traversability, extract_candidates
from dipp.planning import MOVE_FORWARD, STOP, TURN_LEFT, FMMLocalPlanner, HierarchicalPlanner, ReactivePlanner
from dipp.planning.hierarchical import goal_location
from dipp.potentials import ground_truth_potentials, room_label_map, topo_nodes, traversable_space
from dipp.sim.grid import scene_grids
from dipp.sim.procgen import generate_house

FIELD_CELLS = 64


@dataclass(frozen=True)
class Timing:
    """Median and best wall time (ms) of repeated runs; on a shared machine the best is the closer
    to what one free core does."""

    median: float
    best: float

    def __sub__(self, other: Timing) -> Timing:
        return Timing(self.median - other.median, self.best - other.best)

    def __add__(self, other: Timing) -> Timing:
        return Timing(self.median + other.median, self.best + other.best)


def _timing(times_ms: list[float]) -> Timing:
    return Timing(statistics.median(times_ms), min(times_ms))


def _timed(fn, repeat: int) -> tuple[Timing, object]:
    """Timing of ``fn()`` over ``repeat`` runs, and its last result."""
    out, times = None, []
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append((time.perf_counter() - t) * 1000)
    return _timing(times), out


def _on_field_grid(u: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, GridSpec]:
    """A map-grid field sampled at the centres of the model's 64 x 64 cells over the same extent."""
    fspec = GridSpec(spec.origin, spec.shape[0] * spec.resolution / FIELD_CELLS, (FIELD_CELLS, FIELD_CELLS))
    centres = fspec.cell_to_world(np.indices(fspec.shape).transpose(1, 2, 0))
    rc = np.clip(spec.world_to_cell(centres), 0, np.array(spec.shape) - 1)
    return u[rc[..., 0], rc[..., 1]].astype(np.float32), fspec


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=4, help="procgen house (4: 174 m2, 11 rooms, 20 m long)")
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args()
    one_core()

    scene = generate_house(args.seed)
    grids = scene_grids(scene)
    xmin, ymin, xmax, ymax = scene.bounds()
    spec = GridSpec.centred(((xmin + xmax) / 2, (ymin + ymax) / 2), 0.05, 480)
    semantic = transfer(grids.semantic_map, grids.spec, spec, fill=0)
    cats = [o.category for o in scene.objects]
    goal_name = next(c for c in ("toilet", "bed", "tv", "couch", "chair", "potted_plant") if c in cats)
    pcfg = PotentialsConfig()
    gt = topo_nodes(traversable_space(grids, pcfg), grids.spec.resolution, pcfg,
                    rooms=room_label_map(scene, grids.spec))
    u_topo_full, u_nav_full = ground_truth_potentials(grids, goal_name, cats, pcfg, graph=gt)
    u_topo, fspec = _on_field_grid(transfer(u_topo_full, grids.spec, spec, fill=0.0), spec)
    u_nav, _ = _on_field_grid(transfer(u_nav_full, grids.spec, spec, fill=0.0), spec)
    task, gcfg, plcfg = TaskConfig(), GraphConfig(), PlannerConfig()
    r = args.repeat
    print(f"house seed {args.seed}: {len(scene.rooms)} rooms, {len(gt)} ground-truth nodes; map 480 x 480 "
          f"at 5 cm; fields {FIELD_CELLS} x {FIELD_CELLS}; goal {goal_name}; one core, median of {r}")

    t_trav, trav = _timed(lambda: Traversability.from_map(semantic, spec, task.agent_radius), r)
    t_cand, cands = _timed(lambda: extract_candidates(u_topo, fspec, Traversability.from_map(
        semantic, spec, task.agent_radius), gcfg, coverage=1.0), r)
    t_cand = t_cand - t_trav  # each run takes a fresh snapshot (block sums are cached per snapshot)
    t_skel, skel = _timed(lambda: extract_candidates(u_topo, fspec, Traversability.from_map(
        semantic, spec, task.agent_radius), gcfg, coverage=0.0), r)
    t_skel = t_skel - t_trav

    # A graph of 30-60 nodes: learned and skeleton candidates, plus the jitter a sampled Û_topo has.
    rng = np.random.default_rng(args.seed)
    pool = np.vstack([skel.xy, skel.xy[: len(skel) // 2] + rng.normal(0, 0.4, (len(skel) // 2, 2))])

    def cold():
        g = TopoGraph(gcfg)
        return g, g.update(pool, Traversability.from_map(semantic, spec, task.agent_radius))

    t_cold, (graph, up_cold) = _timed(cold, max(3, r // 4))
    t_cold = t_cold - t_trav
    jitter = [cands.xy + rng.normal(0, 0.05, cands.xy.shape) for _ in range(r)]
    it = iter(jitter)

    def warm():
        return graph.update(next(it), Traversability.from_map(semantic, spec, task.agent_radius))

    t_warm, up_warm = _timed(warm, r)
    t_warm = t_warm - t_trav

    start = spec.cell_to_world(np.argwhere(trav.free)[len(np.argwhere(trav.free)) // 7])
    hier = HierarchicalPlanner(plcfg)
    goal_ch = category_channel(goal_name)
    unseen = semantic.copy()
    unseen[goal_ch] = 0

    def decide():
        goal = goal_location(unseen, spec, category_index(goal_name), start, u_nav, fspec)
        return hier.plan(graph, start, goal, trav)

    t_hier, sg = _timed(decide, r)
    reactive = ReactivePlanner(plcfg)
    t_react, _ = _timed(lambda: reactive.plan(u_nav, u_topo, fspec, start, trav), r)

    # FMM: drive the kinematic agent (0.25 m, 30°) to the goal object on the map, timing each step.
    local = FMMLocalPlanner(plcfg, spec, task)
    pose = np.array([*start, 0.0])
    goal_mask = semantic[goal_ch] > 0
    steps, poses = [], []
    for _ in range(300):
        poses.append(pose[:2].copy())
        t = time.perf_counter()
        action, info = local.plan(semantic, pose, goal_mask, stop_allowed=True)
        steps.append((time.perf_counter() - t) * 1000)
        if action == STOP:
            break
        if action == MOVE_FORWARD:
            nxt = pose[:2] + 0.25 * np.array([math.cos(pose[2]), math.sin(pose[2])])
            rc = spec.world_to_cell(nxt)
            if trav.free[rc[0], rc[1]]:
                pose[:2] = nxt
            else:
                local.record_collision(pose)
        else:
            pose[2] += math.radians(30) * (1 if action == TURN_LEFT else -1)
    t_fmm = _timing(steps)

    # Exploration: the map grows around the drive's poses (a 3 m disc each); every 4th step replans
    # with candidates from the partial map. Rejected pairs are retested as free space appears.
    explored = np.zeros(spec.shape, dtype=bool)
    obstacle_full = semantic[CH_OBSTACLE] > 0
    yy, xx = np.mgrid[:spec.shape[0], :spec.shape[1]]
    g_explore, explore_times, tested = TopoGraph(gcfg), [], []
    for p in poses[::4]:
        rc = spec.world_to_cell(p)
        explored |= (yy - rc[0]) ** 2 + (xx - rc[1]) ** 2 <= (3.0 / spec.resolution) ** 2
        partial = Traversability.from_masks(obstacle_full & explored, spec, task.agent_radius, explored)
        found = extract_candidates(u_topo, fspec, partial, gcfg, existing_xy=g_explore.positions)
        t = time.perf_counter()
        up = g_explore.update(found, partial)
        explore_times.append((time.perf_counter() - t) * 1000)
        tested.append(up.edges_checked)
    t_explore = _timing(explore_times)

    rows = [
        ("traversability (free / blocked from the map)", t_trav, ""),
        ("candidate extraction (Û_topo peaks x centrality)", t_cand, f"{len(cands)} candidates"),
        ("  ... with skeleton candidates (coverage < tau_exp)", t_skel, f"{len(skel)} candidates"),
        ("refinement, cold (DBSCAN + RNG + A*, fresh graph)", t_cold,
         f"{up_cold.num_nodes} nodes, {up_cold.num_edges} edges, {up_cold.rng_pairs} pairs, "
         f"{up_cold.searches} searches"),
        ("refinement, warm (persistent nodes, cached edges)", t_warm,
         f"{up_warm.num_nodes} nodes, {up_warm.edges_from_cache} cached, {up_warm.edges_checked} tested"),
        ("refinement while exploring (the map grows each time)", t_explore,
         f"{len(explore_times)} updates, {g_explore.num_nodes} nodes at the end, {max(tested)} pairs tested at most"),
        ("hierarchical planner (goal from Û_nav + graph A*)", t_hier, f"subgoal {sg.kind} {np.round(sg.xy, 2)}"),
        ("FMM local planner, one step", t_fmm, f"median of {len(steps)} steps, max {max(steps):.1f} ms"),
        ("reactive planner (ablation)", t_react, ""),
    ]
    print(f"  {'':<54s} {'median':>10s} {'best':>10s}")
    for name, tm, note in rows:
        print(f"  {name:<54s} {tm.median:7.1f} ms {tm.best:7.1f} ms   {note}")
    total = t_trav + t_cand + t_warm + t_hier + t_fmm
    print(f"  {'replanning step: traversability + candidates + warm':<54s} {total.median:7.1f} ms "
          f"{total.best:7.1f} ms   (target: <= 50 ms with the mapper)")
    print("    refinement + hierarchical planner + one FMM step")
    print(f"  {'step between replans (FMM only)':<54s} {t_fmm.median:7.1f} ms {t_fmm.best:7.1f} ms")


if __name__ == "__main__":
    main()
