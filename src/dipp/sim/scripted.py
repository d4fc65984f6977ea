"""Privileged scripted driving in the simulator (it knows the house): the env's discrete action
that descends a distance field (``greedy_action``, also the training set's trajectories), and an
exploration that visits the rooms nearest-first along geodesic shortest paths, looking around once
in each (``scripted_exploration``, the scene tour's). It shows the simulator, not an agent.
"""

from __future__ import annotations

import math

import numpy as np

from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import largest_component
from dipp.sim.env import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ObjectNavEnv
from dipp.sim.world import World


def greedy_action(world: World, dist: np.ndarray, pose: np.ndarray, turn: float, step: float) -> int:
    """The action that best descends a distance field: forward if the current heading's next
    position is the best of all reachable headings, else a turn towards the best heading."""
    spec = world.grids.spec

    def after_forward(yaw: float) -> float:
        p = pose[:2] + step * np.array([math.cos(yaw), math.sin(yaw)])
        rc = spec.world_to_cell(p)
        if not (spec.contains_cell(rc) and world.is_navigable(*p)):
            return math.inf
        return float(dist[rc[0], rc[1]])

    n = round(2 * math.pi / turn)
    values = [after_forward(pose[2] + k * turn) for k in range(n)]
    best = int(np.argmin(values))
    if best == 0 or values[best] >= values[0] - 1e-6 and math.isfinite(values[0]):
        return MOVE_FORWARD
    return TURN_LEFT if best <= n // 2 else TURN_RIGHT


def scripted_exploration(env: ObjectNavEnv, max_steps: int, look_around: bool = True):
    """Visit every room (nearest first), turn 360° in each; yields (obs, info) after each step."""
    world = env.world
    assert world.scene is not None
    cfg = env.cfg
    spec = world.grids.spec
    reach = largest_component(world.grids.navigable)
    targets = []
    for room in world.scene.rooms:
        c = room.shape.representative_point()
        rc = spec.world_to_cell((c.x, c.y))
        cells = np.argwhere(reach)
        targets.append(tuple(cells[np.argmin(((cells - rc) ** 2).sum(1))]))
    steps = 0
    while targets and steps < max_steps:
        here = spec.world_to_cell(env.pose[:2])
        src = np.zeros(spec.shape, bool)
        src[here[0], here[1]] = True
        d_here = geodesic_distance(reach, src, spec.resolution)
        targets.sort(key=lambda t: d_here[t])
        target = targets.pop(0)
        goal = np.zeros(spec.shape, bool)
        goal[target] = True
        dist = geodesic_distance(reach, goal, spec.resolution)
        stuck = 0
        while steps < max_steps:
            rc = spec.world_to_cell(env.pose[:2])
            if dist[rc[0], rc[1]] < 0.4 or stuck > 12:
                break
            a = greedy_action(world, dist, env.pose, cfg.turn_angle, cfg.task.forward_step)
            obs, _, _, _, info = env.step(a)
            stuck = stuck + 1 if info["collided"] or a != MOVE_FORWARD else 0
            steps += 1
            yield obs, info
        for _ in range(round(2 * math.pi / cfg.turn_angle) if look_around else 0):
            if steps >= max_steps:
                break
            obs, _, _, _, info = env.step(TURN_RIGHT)
            steps += 1
            yield obs, info
    if steps < env.cfg.task.max_steps:
        obs, _, _, _, info = env.step(STOP)
        yield obs, info
