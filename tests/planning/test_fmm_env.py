"""The FMM local planner driving dipp.sim.env.ObjectNavEnv (sliding collisions, the env's own success
check), on the complete map placed on the agent's 480 x 480 grid centred on the episode start."""

import math

import numpy as np

from dipp.categories import category_channel
from dipp.config import PlannerConfig
from dipp.geometry.grid import GridSpec, transfer
from dipp.planning import STOP, FMMLocalPlanner
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode
from dipp.sim.scene import scene_from_dict
from dipp.sim.world import world_from_scene
from tests.graph.helpers import box_room, load_example


def _run(world, start, yaw, category, max_steps=200):
    env = ObjectNavEnv(world, seed=0)
    ep = Episode("e", world.name, tuple(start), yaw, category, 0.0)
    obs, info = env.reset(options={"episode": ep})
    spec = GridSpec.centred(tuple(start), 0.05, 480)
    m = transfer(world.grids.semantic_map, world.grids.spec, spec, fill=0)
    goal = m[category_channel(category)] > 0
    planner = FMMLocalPlanner(PlannerConfig(), spec)
    for _ in range(max_steps):
        action, _ = planner.plan(m, obs["pose"], goal, stop_allowed=True)
        obs, _, terminated, truncated, info = env.step(action)
        if info["collided"]:
            planner.record_collision(obs["pose"])
        if terminated or truncated:
            break
    return action, info


def test_env_episodes_in_a_box_room_succeed():
    world = world_from_scene(scene_from_dict(box_room(
        6.0, 5.0, [{"category": "chair", "center": [5.0, 4.0], "size": [0.45, 0.45, 0.9]}])))
    rng = np.random.default_rng(2)
    for _ in range(3):
        start = (float(rng.uniform(0.5, 2.5)), float(rng.uniform(0.5, 2.0)))
        action, info = _run(world, start, float(rng.uniform(-math.pi, math.pi)), "chair")
        assert action == STOP and info["success"], info
        assert info["steps"] < 40


def test_env_stop_behind_a_wall_waits_for_the_bathroom():
    world = world_from_scene(scene_from_dict(load_example()))
    action, info = _run(world, (3.3, 0.6), 0.0, "toilet")  # 0.6 m from the toilet, through a wall
    assert action == STOP and info["success"], info
    assert info["path_length"] > 5.0
