"""Simulator speed: ObjectNavEnv steps/s with the sensor at 160x120 and 640x480 on one core (a mixed
stream of forward moves and turns, rendering every step). Target: >= 300 steps/s at
160x120. Houses/s are in bench_procgen.py, the sensor alone in bench_sensor.py.

    python benchmarks/bench_sim.py [--full]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from dipp.bench import one_core
from dipp.config import SensorConfig, SimConfig
from dipp.sim.env import MOVE_FORWARD, TURN_LEFT, ObjectNavEnv
from dipp.sim.episodes import generate_episodes
from dipp.sim.procgen import generate_house
from dipp.sim.world import world_from_scene


def env_steps_per_second(width: int, height: int, steps: int, seed: int = 3) -> float:
    scene = generate_house(seed)
    cfg = replace(SimConfig(), sensor=replace(SensorConfig(), width=width, height=height))
    world = world_from_scene(scene, cfg)
    ep = generate_episodes(world, f"{scene.name}.json", 1, 0)[0]
    env = ObjectNavEnv(world, cfg)
    env.reset(options={"episode": ep})
    actions = np.random.default_rng(0).choice([MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT], size=steps)
    t = time.perf_counter()
    for a in actions:
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset(options={"episode": ep})
    return steps / (time.perf_counter() - t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help="more steps per figure")
    args = ap.parse_args()
    one_core()
    for w, h, n in ((160, 120, 3000 if args.full else 600), (640, 480, 300 if args.full else 60)):
        print(f"env steps/s, sensor {w}x{h}: {env_steps_per_second(w, h, n):8.1f}", flush=True)


if __name__ == "__main__":
    main()
