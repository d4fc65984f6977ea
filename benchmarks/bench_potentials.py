"""Ground-truth potentials speed: topo_nodes, topo_potential and nav_potential on the example scene's
5 cm grid (its own 203 x 203 cover and the agent's 480 x 480 global map), on one core.
Target: nodes + both fields well under 0.2 s on a 480 x 480 grid.

    python benchmarks/bench_potentials.py [--full]
"""

from __future__ import annotations

import statistics
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import dipp
from dipp.bench import one_core
from dipp.config import PotentialsConfig
from dipp.geometry.grid import GridSpec
from dipp.potentials import goal_success_zone, nav_potential, topo_nodes, topo_potential, traversable_space
from dipp.sim.grid import scene_grids
from dipp.sim.scene import load_scene

Row = tuple[str, float, str]
SCENE = Path(dipp.__file__).parent / "assets" / "scenes" / "flat-2bed.json"


def _median_ms(fn: Callable[[], object], n: int) -> tuple[float, float]:
    """Median wall and CPU milliseconds per call. On a shared machine the CPU time (one thread) is
    the steadier figure: the wall time also counts waiting for the core."""
    fn()  # warm-up (imports, caches)
    wall, cpu = [], []
    for _ in range(n):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1000 * statistics.median(wall), 1000 * statistics.median(cpu)


def bench_potentials(quick: bool = True) -> list[Row]:
    """Median milliseconds per call of each step (wall, then CPU), per grid placement."""
    n = 5 if quick else 30
    cfg = PotentialsConfig()
    scene = load_scene(SCENE)
    cats = [o.category for o in scene.objects]
    rows: list[Row] = []
    for label, spec in (("203x203 cover", None), ("480x480 map", GridSpec.centred((4.5, 4.5), 0.05, 480))):
        grids = scene_grids(scene, spec=spec)
        trav = traversable_space(grids, cfg)
        res = grids.spec.resolution
        graph = topo_nodes(trav, res, cfg)
        zone = goal_success_zone(grids, "toilet", cats)
        steps = {
            "topo_nodes": partial(topo_nodes, trav, res, cfg),
            "topo_potential": partial(topo_potential, trav, graph.nodes, res, cfg.cutoff_topo),
            "goal_success_zone": partial(goal_success_zone, grids, "toilet", cats),
            "nav_potential": partial(nav_potential, trav, zone, res, cfg.cutoff_nav),
        }
        total_wall = total_cpu = 0.0
        for name, fn in steps.items():
            wall, cpu = _median_ms(fn, n)
            total_wall, total_cpu = total_wall + wall, total_cpu + cpu
            rows.append((f"{name} ({label}, {len(graph)} nodes), wall", wall, "ms"))
            rows.append((f"{name} ({label}, {len(graph)} nodes), cpu", cpu, "ms"))
        rows.append((f"all four ({label}), wall", total_wall, "ms"))
        rows.append((f"all four ({label}), cpu", total_cpu, "ms"))
    return rows


if __name__ == "__main__":
    one_core()
    for name, value, unit in bench_potentials(quick="--full" not in sys.argv):
        print(f"{name:62s} {value:8.1f} {unit}", flush=True)
