"""Train a PPO agent (stable-baselines3) on the embedded simulator's ObjectNav task.

The environment is ``gymnasium.make("dipp/ObjectNav-v0", scenes=DIR)``: each episode a house drawn
from DIR (procedural houses of seed 0, the training seed, so none is a val-v1 house) and a start and
goal drawn in it. The reward is Habitat's ObjectNav reward (``dipp.sim.gym_env.HabitatReward``: the
decrease of the geodesic distance to the goal, +2.5 for a successful STOP, -0.01 a step). The policy
sees a small egocentric image, RGB + depth + the pixels of the goal category (from the semantic
sensor), at half the sensor's resolution, and the goal as a one-hot vector (SB3's MultiInputPolicy:
a Nature CNN on the image). Learning curves (episode reward and length, success rate, the losses) go
to TensorBoard under --logdir:

    pip install -e '.[rl]'
    python examples/ppo_objectnav.py --steps 4096 --logdir out/ppo
    tensorboard --logdir out/ppo

A few thousand steps show the curves moving, not a navigating agent: Habitat's end-to-end ObjectNav
agents train for hundreds of millions of steps.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium
import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.env_util import make_vec_env

import dipp  # noqa: F401  (registers dipp/ObjectNav-v0)
from dipp.categories import GOAL_CATEGORIES, category_index
from dipp.sim.gym_env import ENV_ID, HabitatReward
from dipp.sim.procgen import generate_scenes


class CompactObservation(gymnasium.ObservationWrapper):
    """{"image": (H/2, W/2, 5) uint8 = RGB, depth scaled to 0..255, goal-category mask; "objectgoal"}."""

    def __init__(self, env: gymnasium.Env):
        super().__init__(env)
        h, w = env.observation_space["rgb"].shape[:2]
        depth = env.observation_space["depth"]
        self._depth_range = float(depth.low.min()), float(depth.high.max())
        self._goal_semantic = np.array([category_index(c) for c in GOAL_CATEGORIES], np.int16)
        self.observation_space = gymnasium.spaces.Dict({
            "image": gymnasium.spaces.Box(0, 255, (h // 2, w // 2, 5), np.uint8),
            "objectgoal": env.observation_space["objectgoal"],
        })

    def observation(self, obs):
        lo, hi = self._depth_range
        depth = np.round((obs["depth"][::2, ::2] - lo) / (hi - lo) * 255).astype(np.uint8)
        goal = (obs["semantic"][::2, ::2] == self._goal_semantic[obs["objectgoal"]]).astype(np.uint8) * 255
        image = np.concatenate([obs["rgb"][::2, ::2], depth[..., None], goal[..., None]], axis=2)
        return {"image": image, "objectgoal": obs["objectgoal"]}


class SuccessInfo(gymnasium.Wrapper):
    """Copies the task's ``success`` to SB3's ``is_success``, which it logs as rollout/success_rate."""

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, {**info, "is_success": bool(info["success"])}


def make_env(scenes: Path, max_steps: int, houses: int) -> gymnasium.Env:
    # every house stays loaded: a fresh episode is then a draw of a start and a goal, not a house load
    env = gymnasium.make(ENV_ID, scenes=str(scenes), max_steps=max_steps, scene_cache=houses)
    return CompactObservation(SuccessInfo(HabitatReward(env)))


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=4096, help="environment steps to train for")
    ap.add_argument("--envs", type=int, default=2, help="environments stepped together")
    ap.add_argument("--houses", type=int, default=8, help="procedural houses (seed 0) to train in")
    ap.add_argument("--max-steps", type=int, default=200, help="episode step limit (the task's is 500)")
    ap.add_argument("--logdir", type=Path, default=Path("out/ppo"), help="TensorBoard logs, houses, the model")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (the machine may be shared)")
    args = ap.parse_args(argv)

    torch.set_num_threads(args.threads)
    scenes = args.logdir / "houses"
    generate_scenes(scenes, args.houses, seed=0, progress=False)  # kept if already there
    venv = make_vec_env(make_env, n_envs=args.envs, seed=args.seed,
                        env_kwargs={"scenes": scenes, "max_steps": args.max_steps, "houses": args.houses})
    n_steps = 128  # per env and update: several updates even in a short run
    model = PPO("MultiInputPolicy", venv, n_steps=n_steps, batch_size=64, n_epochs=4, learning_rate=2.5e-4,
                gamma=0.99, gae_lambda=0.95, clip_range=0.2, ent_coef=0.01, seed=args.seed, verbose=1,
                tensorboard_log=str(args.logdir), device="cpu")
    model.learn(total_timesteps=args.steps, tb_log_name="ppo")
    model.save(args.logdir / "ppo_objectnav")
    venv.close()
    print(f"trained {model.num_timesteps} steps; TensorBoard: tensorboard --logdir {args.logdir}")


if __name__ == "__main__":
    main()
