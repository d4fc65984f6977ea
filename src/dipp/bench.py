"""Speed figures of each stage, shared by ``dipp bench`` and the scripts under benchmarks/.

Each function measures one stage on one core and returns (label, value, unit) rows. They are
measurements, not tests: compare ratios within one run on a shared machine.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator

import numpy as np

Row = tuple[str, float, str]


def one_core() -> None:
    """Pin numeric libraries to one thread so figures are per core."""
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    try:
        from threadpoolctl import threadpool_limits

        threadpool_limits(1)
    except ImportError:
        pass


def _rate(fn: Callable[[], object], n: int) -> float:
    fn()  # warm-up
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return n / (time.perf_counter() - t)


def bench_env(quick: bool = True) -> list[Row]:
    """Env steps per second with the sensor at 160x120 and 640x480 (a mixed action stream)."""
    from dataclasses import replace

    from dipp.config import SensorConfig, SimConfig
    from dipp.sim.env import MOVE_FORWARD, TURN_LEFT, ObjectNavEnv
    from dipp.sim.episodes import generate_episodes
    from dipp.sim.procgen import generate_house
    from dipp.sim.world import world_from_scene

    rows = []
    scene = generate_house(3)
    for w, h, n in ((160, 120, 300 if quick else 2000), (640, 480, 40 if quick else 300)):
        cfg = replace(SimConfig(), sensor=SensorConfig(width=w, height=h))
        world = world_from_scene(scene, cfg)
        ep = generate_episodes(world, f"{scene.name}.json", 1, 0)[0]
        env = ObjectNavEnv(world, cfg)
        env.reset(options={"episode": ep})
        actions = np.random.default_rng(0).choice([MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT], size=n + 1)
        it = iter(actions)

        def step(env=env, it=it, ep=ep):
            _, _, term, trunc, _ = env.step(int(next(it)))
            if term or trunc:
                env.reset(options={"episode": ep})

        rows.append((f"env steps/s with sensor {w}x{h}", _rate(step, n), "steps/s"))
    return rows


def bench_houses(quick: bool = True) -> list[Row]:
    from dipp.sim.procgen import generate_house

    seeds = iter(range(10_000))
    return [("houses generated/s", _rate(lambda: generate_house(next(seeds)), 10 if quick else 50), "houses/s")]


STAGES: dict[str, Callable[[bool], list[Row]]] = {"sim": bench_env, "procgen": bench_houses}


def run_all(quick: bool = True, stages: list[str] | None = None) -> Iterator[str]:
    one_core()
    for name, fn in STAGES.items():
        if stages and name not in stages:
            continue
        for label, value, unit in fn(quick):
            yield f"{name:>8}  {label:<44} {value:10.1f} {unit}"
