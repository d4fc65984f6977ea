"""Training-pair build speed and size at the default settings. Target: >= 10 pairs/s per core.

Generates a few houses (dipp.sim.procgen, seeded), builds ``--samples`` pairs from them with
``DataConfig()`` (160 x 120 sensor, 8 snapshots per trajectory between steps 10 and 400, one pair
per goal present, 96 x 96 pairs of 0.25 m) and prints:

- pairs per CPU second, all processes together: the per-core figure (on a shared machine the wall
  rate also counts waiting for a core);
- pairs per wall second, and the CPU split between scene setup (world, mesh, sensor, nodes and
  potentials), driving (rendering, mapping, frontiers and geodesics), pair making (pooling,
  transfers) and writing;
- bytes on disk per pair and per 10k pairs, and the extrapolated time for 100k pairs.

    python benchmarks/bench_dataset.py [--houses N] [--samples N] [--workers W] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core per process, before numpy loads

from dipp.bench import one_core  # noqa: E402
from dipp.config import DataConfig  # noqa: E402
from dipp.data import build_dataset, pairs_per_second_per_core  # noqa: E402
from dipp.sim.procgen import generate_scenes  # noqa: E402


def run(houses: int, samples: int, workers: int, seed: int = 0) -> dict:
    cfg = DataConfig()
    with tempfile.TemporaryDirectory() as tmp:
        scenes = Path(tmp) / "scenes"
        generate_scenes(scenes, houses, seed=seed, progress=False)
        t = time.perf_counter()
        result = build_dataset(scenes, Path(tmp) / "pairs", samples, workers=workers, seed=seed, cfg=cfg,
                               progress=False)
        wall = time.perf_counter() - t
        m = result.manifest
        snapshots = sum(s["snapshots"] for s in m["splits"].values())
    per_core = pairs_per_second_per_core(result)
    bytes_per_pair = m["bytes"] / m["count"]
    return {
        "houses": houses, "workers": workers, "pairs": m["count"], "snapshots": snapshots,
        "pairs_per_snapshot": m["count"] / snapshots,
        "pairs_per_cpu_second": per_core, "pairs_per_wall_second": m["count"] / wall,
        "cpu_split": {k: v / result.timing["total"] for k, v in result.timing.items() if k != "total"},
        "bytes_per_pair": bytes_per_pair, "mb_per_10k_pairs": bytes_per_pair * 1e4 / 1e6,
        "hours_per_100k_pairs_one_core": 1e5 / per_core / 3600,
        "skipped": {split: {g: v["absent"] + v["unreachable"] for g, v in s["skipped"].items()}
                    for split, s in m["splits"].items()},
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--houses", type=int, default=4)
    p.add_argument("--samples", type=int, default=600)
    p.add_argument("--workers", type=int, default=1)
    p.add_argument("--json", type=Path, default=None, help="also write the figures here")
    a = p.parse_args()
    one_core()
    r = run(a.houses, a.samples, a.workers)
    print(f"{r['pairs']} pairs ({r['snapshots']} snapshots, {r['pairs_per_snapshot']:.1f} goals each) from "
          f"{r['houses']} generated houses, {r['workers']} worker(s), DataConfig() defaults")
    print(f"  pairs per CPU second (per core): {r['pairs_per_cpu_second']:6.1f}   (target >= 10)")
    print(f"  pairs per wall second:           {r['pairs_per_wall_second']:6.1f}")
    print("  CPU split: " + ", ".join(f"{k} {100 * v:.0f}%" for k, v in r["cpu_split"].items()))
    print(f"  on disk: {r['bytes_per_pair'] / 1e3:.2f} kB per pair, {r['mb_per_10k_pairs']:.1f} MB per 10k pairs")
    print(f"  100k pairs: {r['hours_per_100k_pairs_one_core']:.1f} h on one core, "
          f"{r['hours_per_100k_pairs_one_core'] / 16:.2f} h with 16 workers")
    if a.json:
        a.json.write_text(json.dumps(r, indent=1))


if __name__ == "__main__":
    main()
