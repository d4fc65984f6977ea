import math
import warnings
from dataclasses import replace
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import dipp  # noqa: F401  (registers dipp/ObjectNav-v0)
from dipp.sim.env import STOP, TURN_LEFT
from dipp.sim.episodes import Episode, read_episode_file
from dipp.sim.gym_env import ENV_ID, HabitatReward, ObjectNavGymEnv, _extent
from tests.conftest import EXAMPLE_SCENE

VAL = Path(dipp.__file__).parent / "assets" / "benchmarks" / "val-v1"
VAL_EPISODES = VAL / "episodes.json.gz"


@pytest.mark.parametrize("source", [{"episodes": str(VAL_EPISODES)}, {"scenes": str(VAL / "scenes")}])
def test_check_env_passes_without_warnings(source):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gymnasium.make(ENV_ID, **source)
        check_env(env.unwrapped)
        env.close()
    assert [str(w.message) for w in caught] == []


def test_reset_iterates_the_file_in_order_and_cycles():
    file_eps = read_episode_file(VAL_EPISODES)[0][:3]
    env = ObjectNavGymEnv(episodes=file_eps)
    ids = [env.reset(seed=0 if k == 0 else None)[1]["episode_id"] for k in range(4)]
    assert ids == [e.episode_id for e in file_eps] + [file_eps[0].episode_id]
    assert env.reset(seed=5)[1]["episode_id"] == file_eps[0].episode_id  # a seed starts over


def test_shuffled_order_follows_the_seed_and_keeps_scenes_together():
    eps = read_episode_file(VAL_EPISODES)[0]
    eps = [e for e in eps if e.scene_id in {"proc-s1000-00000.json", "proc-s1000-00001.json"}]
    env = ObjectNavGymEnv(episodes=eps, shuffle=True)

    def sequence(seed):
        first = env.reset(seed=seed)[1]["episode_id"]
        return [first] + [env.reset()[1]["episode_id"] for _ in range(len(eps) - 1)]

    a, b, c = sequence(1), sequence(1), sequence(2)
    assert a == b and a != c and sorted(a) == sorted(e.episode_id for e in eps)
    assert a != [e.episode_id for e in eps]
    scenes = [i.rsplit("-", 1)[0] for i in a]
    assert sum(s != t for s, t in zip(scenes, scenes[1:])) == 1  # one scene's episodes, then the other's


def test_options_episode_still_selects_one():
    env = ObjectNavGymEnv(episodes=VAL_EPISODES)
    ep = read_episode_file(VAL_EPISODES)[0][40]
    obs, info = env.reset(seed=0, options={"episode": ep})
    assert info["episode_id"] == ep.episode_id and env.episode == ep
    assert np.allclose(obs["pose"][:2], ep.start_position)

    # an env made for one house refuses an episode of a house outside its pose space
    all_eps = read_episode_file(VAL_EPISODES)[0]
    one_house = ObjectNavGymEnv(episodes=[e for e in all_eps if e.scene_id == ep.scene_id])
    space = one_house.observation_space["pose"]
    bigger = [e for e in all_eps if np.any(_extent([e.scene_path], one_house.config)[1] > space.high[:2])]
    assert bigger
    with pytest.raises(ValueError, match="pose space"):
        one_house.reset(options={"episode": bigger[0]})
    assert one_house.reset(options={"episode": ep})[1]["episode_id"] == ep.episode_id


def test_scenes_folder_samples_valid_episodes_by_the_seed():
    env = gymnasium.make(ENV_ID, scenes=str(VAL / "scenes")).unwrapped
    infos = [env.reset(seed=s)[1] for s in (3, 3, 4)]
    assert infos[0]["episode_id"] == infos[1]["episode_id"]
    assert np.array_equal(infos[0]["world_pose"], infos[1]["world_pose"])
    assert not np.array_equal(infos[0]["world_pose"], infos[2]["world_pose"])
    for info in infos:
        assert 1.0 <= info["geodesic_distance"] <= 30.0 and not info["success"]
    world = env._env.world
    assert world.is_navigable(*infos[2]["world_pose"][:2])
    assert infos[2]["object_category"] in world.categories_present()


def test_pose_space_is_the_houses_extent_and_holds_every_pose():
    env = ObjectNavGymEnv(episodes=VAL_EPISODES, max_steps=30)
    space = env.observation_space["pose"]
    assert np.isfinite(space.low).all() and np.isfinite(space.high).all()
    assert space.low[2] == -math.pi and space.high[2] == math.pi
    assert (space.high[:2] - space.low[:2]).max() < 40  # the houses' box, not the whole coordinate range
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        assert env.observation_space.contains(obs)
        obs, _, term, trunc, _ = env.step(int(rng.integers(1, 4)))
        if term or trunc:
            break


def test_render_modes():
    env = ObjectNavGymEnv(episodes=VAL_EPISODES, render_mode="rgb_array")
    obs, _ = env.reset(seed=0)
    assert np.array_equal(env.render(), obs["rgb"])
    top = ObjectNavGymEnv(episodes=VAL_EPISODES, render_mode="top_down")
    top.reset(seed=0)
    img = top.render()
    spec = top._env.world.grids.spec
    assert img.dtype == np.uint8 and img.shape == (2 * spec.shape[0], 2 * spec.shape[1], 3)
    before = img.copy()
    top.step(TURN_LEFT)  # the arrowhead turns: the picture changes only where the agent is drawn
    changed = np.argwhere((top.render() != before).any(axis=2))
    assert 0 < len(changed) < 400
    with pytest.raises(ValueError):
        ObjectNavGymEnv(episodes=VAL_EPISODES, render_mode="human")


def test_step_takes_only_integer_actions_of_the_space():
    env = ObjectNavGymEnv(episodes=VAL_EPISODES)
    env.reset(seed=0)
    for bad in (1.5, 2.0, "1", True, False, np.float32(1), np.bool_(True), 4, -1, None, np.array([1])):
        with pytest.raises(AssertionError, match=r"invalid"):  # what gymnasium's own environments raise
            env.step(bad)
    assert env._env.steps == 0  # none was taken
    for good in (TURN_LEFT, 2, np.int64(2), np.uint8(3), np.array(2)):
        env.step(good)
    assert env._env.steps == 5


def test_habitat_reward_is_progress_plus_slack_plus_success():
    here = Episode("t-0", "flat-2bed.json", (4.55, 1.0), 0.0, "toilet", 0.5, str(EXAMPLE_SCENE))
    away = replace(here, episode_id="t-1", start_position=(2.0, 3.7))
    env = HabitatReward(ObjectNavGymEnv(episodes=[here, away]), success_reward=2.5, slack_reward=-0.01)
    env.reset(seed=0)
    _, reward, term, _, info = env.step(STOP)
    assert term and info["success"] and reward == pytest.approx(2.5 - 0.01)
    _, info0 = env.reset()
    _, reward, _, _, info1 = env.step(1)  # MOVE_FORWARD
    assert reward == pytest.approx(info0["geodesic_distance"] - info1["geodesic_distance"] - 0.01)
    assert info0["geodesic_distance"] != info1["geodesic_distance"]


def test_async_vector_env_steps_and_resets_through_whole_episodes():
    max_steps = 4
    fns = [lambda: gymnasium.make(ENV_ID, episodes=str(VAL_EPISODES), max_steps=max_steps) for _ in range(2)]
    envs = gymnasium.vector.AsyncVectorEnv(fns)
    try:
        obs, info = envs.reset(seed=[0, 1])
        assert obs["rgb"].shape == (2, 120, 160, 3) and list(info["episode_id"]) == ["proc-s1000-00000-000"] * 2
        seen, ends = [set(info["episode_id"])], 0
        for _ in range(3 * (max_steps + 1)):  # 3 whole episodes each; the step after an end resets
            obs, reward, term, trunc, info = envs.step(np.full(2, TURN_LEFT))
            assert envs.observation_space.contains(obs)
            ends += int(trunc.sum())
            assert not term.any()
            seen.append(set(info["episode_id"]))
        assert ends == 6
        ids = set().union(*seen)
        assert {"proc-s1000-00000-000", "proc-s1000-00000-001", "proc-s1000-00000-002"} <= ids
    finally:
        envs.close()


def test_import_of_dipp_registers_the_id():
    import subprocess
    import sys

    code = ("import gymnasium; assert 'dipp/ObjectNav-v0' not in gymnasium.registry; import dipp; "
            "spec = gymnasium.registry['dipp/ObjectNav-v0']; assert spec.entry_point == "
            "'dipp.sim.gym_env:ObjectNavGymEnv'; import sys; assert 'dipp.sim.gym_env' not in sys.modules")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
