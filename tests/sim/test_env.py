import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import ndimage

from dipp.config import SimConfig, TaskConfig
from dipp.sim.env import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, ObjectNavEnv
from dipp.sim.episodes import Episode
from dipp.sim.scene import load_scene, scene_from_dict
from dipp.sim.world import world_from_scene
from tests.conftest import EXAMPLE_SCENE, box_room_dict

FAST = replace(SimConfig(), task=replace(TaskConfig(), max_steps=60))


@pytest.fixture(scope="module")
def world():
    return world_from_scene(load_scene(EXAMPLE_SCENE), FAST)


def episode(xy, yaw=0.0, cat="toilet"):
    return Episode("t-0", "flat-2bed.json", xy, yaw, cat, 0.0)


def test_observation_layout(world):
    env = ObjectNavEnv(world)
    obs, info = env.reset(options={"episode": episode((2.0, 3.7))})
    assert obs["rgb"].shape == (120, 160, 3) and obs["rgb"].dtype == np.uint8
    assert obs["depth"].shape == (120, 160) and obs["depth"].dtype == np.float32
    assert obs["semantic"].dtype == np.int16 and obs["instance"].dtype == np.int32
    assert np.allclose(obs["pose"], [2.0, 3.7, 0.0]) and obs["objectgoal"] == 4  # toilet
    assert info["steps"] == 0 and info["path_length"] == 0 and math.isfinite(info["geodesic_distance"])
    assert env.observation_space.contains(obs)


def test_moves_turns_and_stop(world):
    env = ObjectNavEnv(world)
    env.reset(options={"episode": episode((1.0, 3.7))})
    _, _, term, trunc, info = env.step(MOVE_FORWARD)
    assert np.allclose(info["world_pose"], [1.25, 3.7, 0.0]) and not (term or trunc)
    _, _, _, _, info = env.step(TURN_LEFT)
    assert math.isclose(info["world_pose"][2], math.radians(30))
    _, _, _, _, info = env.step(TURN_RIGHT)
    _, _, _, _, info = env.step(TURN_RIGHT)
    assert math.isclose(info["world_pose"][2], -math.radians(30))
    assert math.isclose(info["path_length"], 0.25)
    _, reward, term, trunc, info = env.step(STOP)
    assert term and not trunc and info["called_stop"] and not info["success"] and reward == 0
    with pytest.raises(RuntimeError):
        env.step(MOVE_FORWARD)


def test_episode_truncates_at_step_limit(world):
    env = ObjectNavEnv(world)
    env.reset(options={"episode": episode((1.0, 3.7))})
    for i in range(FAST.task.max_steps):
        _, _, term, trunc, info = env.step(TURN_LEFT)
        assert trunc == (i == FAST.task.max_steps - 1) and not term
    assert info["steps"] == FAST.task.max_steps


def test_stop_in_the_zone_succeeds(world):
    env = ObjectNavEnv(world)
    # the toilet stands at (4.0, 0.5); (4.6, 0.9) is ~0.5 m from its footprint, inside the bathroom
    env.reset(options={"episode": episode((4.55, 1.0))})
    assert env.in_success_zone() and env.distance_to_success() == 0
    _, reward, _, _, info = env.step(STOP)
    assert info["success"] and reward == 1.0 and info["geodesic_distance"] == 0


def test_sliding_along_a_wall():
    # 0.2 m from the east wall's face, heading 30° north of east, into the wall: it slides north
    world = world_from_scene(scene_from_dict(box_room_dict(4.0, 3.0, objects=[
        {"category": "chair", "center": [1.0, 1.0], "size": [0.4, 0.4, 0.9]}])), FAST)
    env = ObjectNavEnv(world)
    env.reset(options={"episode": Episode("s", "box", (3.7, 1.0), math.radians(30), "chair", 0.0)})
    ys, collided = [], []
    for _ in range(6):
        _, _, _, _, info = env.step(MOVE_FORWARD)
        ys.append(info["world_pose"][1])
        collided.append(info["collided"])
    assert any(collided)
    assert ys[-1] > 1.0 + 4 * 0.25 * math.sin(math.radians(30))  # kept moving north along the wall
    assert world.is_navigable(*info["world_pose"][:2])


def test_same_seed_same_run_and_odometry_noise(world):
    noisy = replace(FAST, task=replace(FAST.task, odometry_noise=True))
    runs = []
    for seed in (7, 7, 8):
        env = ObjectNavEnv(world, noisy, seed=seed)
        env.reset(options={"episode": episode((1.0, 3.7))})
        for a in [MOVE_FORWARD] * 8 + [TURN_LEFT] * 3:
            obs, _, _, _, info = env.step(a)
        runs.append((obs["pose"].copy(), info["world_pose"].copy()))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert not np.array_equal(runs[0][0], runs[2][0])
    assert np.array_equal(runs[0][1], runs[2][1])  # the true pose does not depend on the noise
    assert 1e-4 < np.hypot(*(runs[0][0][:2] - runs[0][1][:2])) < 0.5


def test_bad_reset(world):
    env = ObjectNavEnv(world)
    with pytest.raises(ValueError, match="not navigable"):
        env.reset(options={"episode": episode((4.4, 3.0))})  # inside a wall
    with pytest.raises(ValueError, match="options"):
        env.reset()


@settings(max_examples=15, deadline=None)
@given(actions=st.lists(st.sampled_from([MOVE_FORWARD, MOVE_FORWARD, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT]),
                        min_size=5, max_size=60), yaw=st.floats(-math.pi, math.pi))
def test_random_walks_never_enter_obstacles(world, actions, yaw):
    g = world.grids
    clearance = ndimage.distance_transform_edt(g.free) * g.spec.resolution
    env = ObjectNavEnv(world)
    env.reset(options={"episode": episode((2.0, 3.7), yaw)})
    for a in actions:
        _, _, _, trunc, info = env.step(a)
        r, c = g.spec.world_to_cell(info["world_pose"][:2])
        assert g.navigable[r, c]
        assert clearance[r, c] >= FAST.task.agent_radius - g.spec.resolution
        if trunc:
            break


def test_without_rgb_every_other_observation_is_the_same(world):
    # an evaluation renders no RGB (the agents read depth and semantics); nothing else changes, and
    # render() still shows the frame
    ep = episode((2.0, 3.7), 0.3)
    envs = [ObjectNavEnv(world, seed=4), ObjectNavEnv(world, seed=4, rgb=False)]
    obs = [env.reset(options={"episode": ep})[0] for env in envs]
    assert "rgb" not in obs[1] and "rgb" not in envs[1].observation_space.spaces
    for action in [MOVE_FORWARD, TURN_LEFT, MOVE_FORWARD, TURN_RIGHT, MOVE_FORWARD]:
        assert all(np.array_equal(obs[0][k], obs[1][k]) for k in obs[1])
        assert np.array_equal(envs[1].render(), obs[0]["rgb"])
        obs = [env.step(action)[0] for env in envs]
    assert envs[1].observation_space.contains(obs[1])
