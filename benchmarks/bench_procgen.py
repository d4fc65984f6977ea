"""Procedural houses: houses generated per second on one core, counting everything
``generate_house`` does (plan, furniture, the navigable-grid connectivity check and the final
``validate_scene``), then the statistics of the generated set, as ``dipp scenes stats`` prints them.
Target: >= 5 houses/s.

    python benchmarks/bench_procgen.py [--count 200] [--seed 0] [--out DIR]

House i has seed ``house_seed(seed, i)``, the houses ``dipp scenes generate --seed`` makes.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dipp.bench import one_core
from dipp.sim.procgen import generate_house, house_seed, scene_name
from dipp.sim.scene import save_scene
from dipp.sim.stats import format_stats, scene_stats


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--count", type=int, default=200, help="houses to generate (default 200)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the set (default 0)")
    ap.add_argument("--out", type=Path, default=None, help="also write the houses here (not timed)")
    args = ap.parse_args()
    if args.count < 1:
        ap.error("--count must be >= 1")
    one_core()
    generate_house(house_seed(args.seed, 0))  # warm-up: imports and first-call costs
    houses, times = [], []
    cpu = time.process_time()
    for i in range(args.count):
        t = time.perf_counter()
        houses.append(generate_house(house_seed(args.seed, i)))
        times.append(time.perf_counter() - t)
    cpu = time.process_time() - cpu
    ts = np.asarray(times)
    slowest = int(ts.argmax())
    print(f"houses generated: {args.count} in {ts.sum():.1f} s on one core = {args.count / ts.sum():.1f} houses/s "
          f"(target >= 5)")
    # on a shared machine the wall clock counts other people's work too; CPU time does not
    print(f"CPU time: {cpu:.1f} s = {args.count / cpu:.1f} houses per CPU-second")
    print(f"per house: median {1000 * np.median(ts):.0f} ms, 95th percentile {1000 * np.percentile(ts, 95):.0f} ms, "
          f"max {1000 * ts.max():.0f} ms ({scene_name(house_seed(args.seed, slowest))})")
    if args.out is not None:
        for h in houses:
            save_scene(h, args.out / f"{h.name}.json")
        print(f"wrote {len(houses)} scenes to {args.out}")
    print()
    print(format_stats(scene_stats(houses)))


if __name__ == "__main__":
    main()
