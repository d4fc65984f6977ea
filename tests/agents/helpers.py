"""Helpers of the agent tests: episodes of the example flat and an episode runner."""

from __future__ import annotations

import math

from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode


def episode(world, start, yaw, category, eid="e0") -> Episode:
    """An episode of the example flat with its true geodesic distance."""
    rc = world.grids.spec.world_to_cell(start)
    d = float(world.distance_to_goal(category)[rc[0], rc[1]])
    assert math.isfinite(d), f"{category} unreachable from {start}"
    return Episode(eid, "flat-2bed.json", tuple(start), float(yaw), category, d)


def run(world, agent, ep: Episode, max_steps: int = 500, on_step=None) -> tuple[dict, list[int]]:
    """Run one episode (at most ``max_steps`` actions); returns the last info and the actions."""
    env = ObjectNavEnv(world, seed=0)
    obs, info = env.reset(options={"episode": ep})
    agent.reset(ep)
    actions = []
    for _ in range(max_steps):
        a = agent.act(obs)
        actions.append(a)
        if on_step is not None:
            on_step(obs, agent)
        obs, _, terminated, truncated, info = env.step(a)
        if terminated or truncated:
            break
    return info, actions


def spl_of(info: dict, ep: Episode) -> float:
    if not info["success"]:
        return 0.0
    return ep.geodesic_distance / max(info["path_length"], ep.geodesic_distance)
