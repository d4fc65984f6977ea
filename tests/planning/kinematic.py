"""A tiny kinematic agent for planner tests: Habitat's discrete actions on a ground-truth navigable
grid (0.25 m forward in 5 cm pieces, 30° turns), stopping short on collision (no sliding)."""

from __future__ import annotations

import math

import numpy as np

from dipp.geometry.grid import GridSpec
from dipp.planning import MOVE_FORWARD, STOP, TURN_LEFT, FMMLocalPlanner

FORWARD, TURN = 0.25, math.radians(30)


def step(pose: np.ndarray, action: int, navigable: np.ndarray, spec: GridSpec) -> tuple[np.ndarray, bool]:
    """The pose after one action and whether a forward move collided."""
    pose = np.array(pose, dtype=float)
    if action == MOVE_FORWARD:
        d = np.array([math.cos(pose[2]), math.sin(pose[2])]) * FORWARD / 5
        for _ in range(5):
            rc = spec.world_to_cell(pose[:2] + d)
            if not (spec.contains_cell(rc) and navigable[rc[0], rc[1]]):
                return pose, True
            pose[:2] += d
    elif action != STOP:
        pose[2] += TURN if action == TURN_LEFT else -TURN
    return pose, False


def drive(planner: FMMLocalPlanner, semantic_map: np.ndarray, navigable: np.ndarray, pose, goal,
          stop_allowed: bool = True, max_steps: int = 200, on_step=None):
    """Run the planner until STOP or ``max_steps``: (poses before each action, actions, collisions)."""
    pose = np.array(pose, dtype=float)
    poses, actions, collisions = [], [], 0
    for _ in range(max_steps):
        action, info = planner.plan(semantic_map, pose, goal, stop_allowed)
        poses.append(pose.copy())
        actions.append(action)
        if on_step is not None:
            on_step(pose, action, info)
        if action == STOP:
            break
        pose, collided = step(pose, action, navigable, planner.spec)
        if collided:
            collisions += 1
            planner.record_collision(pose)
    return poses, actions, collisions


def fewest_steps(start, yaw: float, inside_zone, inside_room, max_forward: int = 40) -> int:
    """Fewest actions (before STOP) that bring the agent from (start, yaw) to a pose where
    ``inside_zone(x, y)`` holds, over every plan of the form turn*, forward*, turn*, forward* (in an
    empty convex room a shortest plan needs no more than one change of heading; the test compares
    the planner against it). Both predicates take arrays of x and y."""
    best = math.inf
    m = np.arange(max_forward)
    for k1 in range(-6, 7):
        h1 = yaw + k1 * TURN
        u1 = np.array([math.cos(h1), math.sin(h1)])
        p1 = np.asarray(start, dtype=float) + (m[:, None] * FORWARD) * u1  # (m1, 2)
        ok1 = np.minimum.accumulate(inside_room(p1[:, 0], p1[:, 1]))  # every point before it inside too
        for k2 in range(-6, 7):
            if k2 and not ok1.any():
                continue
            h2 = h1 + k2 * TURN
            u2 = np.array([math.cos(h2), math.sin(h2)])
            p = p1[:, None, :] + (m[None, :, None] * FORWARD) * u2  # (m1, m2, 2)
            ok2 = np.minimum.accumulate(inside_room(p[..., 0], p[..., 1]), axis=1)
            ok = ok1[:, None] & ok2 & inside_zone(p[..., 0], p[..., 1])
            steps = abs(k1) + abs(k2) * (m[None, :] > 0) + m[:, None] + m[None, :]
            if ok.any():
                best = min(best, int(steps[ok].min()))
    return int(best)
