"""Vectorised simulator speed: steps/s of ``gymnasium.vector.AsyncVectorEnv`` over N copies of
``dipp/ObjectNav-v0`` on the val-v1 episodes (one process per env, sensor at 160x120), for N = 1, 2
and 4, and of the plain env in this process for reference. Actions are a seeded random stream of
forward moves and turns (no STOP, so episodes run to the step limit and the vector resets them
itself); every step renders RGB-D + semantic. Each figure is the env steps (summed over the envs)
over the wall time of ``--steps`` vector steps after a short warm-up.

    python benchmarks/bench_gym.py [--steps 300] [--envs 1 2 4]
"""

from __future__ import annotations

import argparse
import os
import time

import gymnasium
import numpy as np

import dipp
from dipp.bench import one_core
from dipp.sim.gym_env import ENV_ID

EPISODES = os.path.join(os.path.dirname(dipp.__file__), "assets", "benchmarks", "val-v1", "episodes.json.gz")
WARMUP = 20


def _make():
    one_core()  # each worker on one thread, so N envs ask for N cores
    return gymnasium.make(ENV_ID, episodes=EPISODES, shuffle=True)


def plain_steps_per_second(steps: int, seed: int = 0) -> float:
    env = _make()
    env.reset(seed=seed)
    actions = np.random.default_rng(seed).integers(1, 4, size=steps + WARMUP)
    for k, a in enumerate(actions):
        if k == WARMUP:
            t0 = time.perf_counter()
        _, _, term, trunc, _ = env.step(int(a))
        if term or trunc:
            env.reset()
    return steps / (time.perf_counter() - t0)


def vector_steps_per_second(n: int, steps: int, seed: int = 0) -> float:
    envs = gymnasium.vector.AsyncVectorEnv([_make] * n)
    try:
        envs.reset(seed=[seed + k for k in range(n)])
        actions = np.random.default_rng(seed).integers(1, 4, size=(steps + WARMUP, n))
        for k, a in enumerate(actions):
            if k == WARMUP:
                t0 = time.perf_counter()
            envs.step(a)
        return n * steps / (time.perf_counter() - t0)
    finally:
        envs.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=300, help="vector steps timed per N (after a warm-up)")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 2, 4])
    args = ap.parse_args()
    one_core()
    print(f"machine: {os.cpu_count()} cores; sensor 160x120; val-v1 episodes; {args.steps} steps per figure")
    print(f"plain env (this process):      {plain_steps_per_second(args.steps):7.0f} steps/s")
    for n in args.envs:
        print(f"AsyncVectorEnv, {n} env(s):      {vector_steps_per_second(n, args.steps):7.0f} steps/s")


if __name__ == "__main__":
    main()
