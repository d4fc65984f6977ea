"""Simulator speed: env steps/s with the sensor at 160x120 and 640x480 on one core, and houses
generated per second. Targets (issue 2): >= 300 steps/s at 160x120, >= 5 houses/s.

    python benchmarks/bench_sim.py [--full]
"""

import sys

from dipp.bench import run_all

if __name__ == "__main__":
    for line in run_all(quick="--full" not in sys.argv, stages=["sim", "procgen"]):
        print(line, flush=True)
