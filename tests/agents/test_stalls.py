"""Stalls and loops (docs/agents.md): obstacles the mapper cannot see, targets given up, oscillation,
the goal on the map given up and retried, and the diagnostics that report them."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from dipp.agents.base import AgentConfig, MapAgent
from dipp.agents.dipp import DippAgent, OraclePotentials
from dipp.agents.fbe import FrontierAgent
from dipp.config import ModelConfig, PlannerConfig, SimConfig
from dipp.geometry.grid import GridSpec
from dipp.planning import MOVE_FORWARD
from dipp.planning.fmm_local import FMMLocalPlanner
from dipp.sim.env import ObjectNavEnv
from dipp.sim.episodes import Episode
from dipp.sim.scene import scene_from_dict
from dipp.sim.world import world_from_scene
from tests.conftest import box_room_dict

MAP_CELLS = 160  # an 8 m agent map: the 6 x 3 m rooms below fit, and a step costs a fraction of 24 m's
MAX_BLOCKED_RUN = 10

COUCH_FAR = {"category": "couch", "center": [5.3, 1.5], "size": [0.8, 1.6, 0.8]}
COUCH_BEHIND = {"category": "couch", "center": [0.5, 1.5], "size": [0.6, 1.6, 0.8]}
# below the obstacle band (GridConfig.obstacle_min_height, 0.25 m): it blocks the agent, the mapper never sees it
LOW_BENCH_ACROSS = {"category": "coffee_table", "center": [4.0, 1.5], "size": [0.2, 2.7, 0.2]}
LOW_BENCH = {"category": "coffee_table", "center": [3.0, 1.25], "size": [0.3, 2.2, 0.2]}
# above the band (its base higher than the camera plus the band's margin) but below the agent's 1.5 m
HIGH_SHELF = {"category": "shelf", "center": [3.0, 1.25], "size": [0.3, 2.2, 0.3], "elevation": 1.1}


def _small_cfg(**planner) -> AgentConfig:
    sim = SimConfig()
    return AgentConfig(sim=replace(sim, grid=replace(sim.grid, map_size_cells=MAP_CELLS)),
                       planner=PlannerConfig(**planner))


def _world(*objects):
    return world_from_scene(scene_from_dict(box_room_dict(6.0, 3.0, objects=list(objects))))


def _run(world, agent, start=(2.0, 1.5), yaw=0.0, category="couch", max_steps=300):
    """One episode; returns the last info, the agent, and the longest run of forward moves that did
    not move the agent (measured on the true pose, independently of the agent's own count)."""
    rc = world.grids.spec.world_to_cell(start)
    d = float(world.distance_to_goal(category)[rc[0], rc[1]])
    assert math.isfinite(d)
    ep = Episode("s0", "box.json", start, yaw, category, d)
    env = ObjectNavEnv(world, seed=0)
    obs, info = env.reset(options={"episode": ep})
    agent.reset(ep)
    run_, longest, blocked = 0, 0, 0
    for _ in range(max_steps):
        a = agent.act(obs)
        before = env.pose.copy()
        obs, _, terminated, truncated, info = env.step(a)
        if a == MOVE_FORWARD:
            if math.hypot(*(env.pose[:2] - before[:2])) < 0.05:
                blocked, run_ = blocked + 1, run_ + 1
                longest = max(longest, run_)
            else:
                run_ = 0
        if terminated or truncated:
            break
    return info, agent, longest, blocked


def test_a_goal_sealed_off_by_a_low_bench_is_given_up_and_another_found():
    # The couch ahead is seen at once but a bench the mapper cannot see seals it off (its gaps at the
    # walls are narrower than the agent); the other couch is behind the start. Forgetting the
    # collision marks whenever they sealed the only known way sent the agent into the bench again
    # and again until the episode ran out.
    world = _world(COUCH_FAR, COUCH_BEHIND, LOW_BENCH_ACROSS)
    info, agent, longest, blocked = _run(world, FrontierAgent(_small_cfg()))
    assert info["success"], info
    assert longest <= MAX_BLOCKED_RUN
    d = agent.diagnostics()
    assert d["blocked_forwards"] == blocked > 0 and d["longest_blocked_run"] == longest
    assert d["targets_given_up"] >= 1
    assert sum(v for k, v in d["replan_causes"].items() if k.startswith("goal_")) >= 1  # the sealed couch
    assert agent.local.confirmed_collisions.any()


@pytest.mark.parametrize("obstacle", [LOW_BENCH, HIGH_SHELF], ids=["low-bench", "high-shelf"])
def test_the_agent_routes_round_an_obstacle_it_cannot_see(obstacle):
    world = _world(COUCH_FAR, obstacle)
    info, agent, longest, blocked = _run(world, FrontierAgent(_small_cfg()), start=(1.0, 1.2), max_steps=200)
    assert info["success"], info
    assert blocked > 0 and longest <= MAX_BLOCKED_RUN
    # it went round the end of the bench: at most one give-up, and it stopped within 120 steps
    assert agent.diagnostics()["targets_given_up"] <= 1 and agent.steps <= 120


@pytest.mark.slow
def test_dipp_on_oracle_potentials_does_not_stall_at_a_sealing_bench():
    world = _world(COUCH_FAR, COUCH_BEHIND, LOW_BENCH_ACROSS)
    agent = DippAgent(OraclePotentials(world, ModelConfig.cpu()), "hier")  # DIPP's model window needs 24 m
    info, agent, longest, _ = _run(world, agent)
    assert info["success"], info
    assert longest <= MAX_BLOCKED_RUN
    d = agent.diagnostics()
    assert {"blocked_forwards", "replan_causes", "targets_given_up", "longest_no_progress",
            "estimate_sources"} <= set(d)
    assert d["replan_causes"].get("initial") == 1


def test_blocked_forwards_in_a_row_give_the_target_up():
    class Pushy(MapAgent):
        """Always the same target straight ahead."""
        name = "pushy"

        def on_reset(self):
            self.given_up_causes = []

        def choose_target(self, smap, pose, observation):
            return (4.5, 1.5)

        def give_up_target(self, cause):
            self.given_up_causes.append(cause)

    world = _world(COUCH_FAR)
    agent = Pushy(_small_cfg(blocked_run_limit=3))
    ep = Episode("p0", "box.json", (1.5, 1.5), 0.0, "bed", 1.0)  # no bed: the goal is never on the map
    env = ObjectNavEnv(world, seed=0)
    obs, _ = env.reset(options={"episode": replace(ep, object_category="couch")})
    obs = {**obs, "semantic": np.zeros_like(obs["semantic"])}
    agent.reset(ep)
    agent.local.record_collision = lambda pose: None  # a planner that never learns: it pushes on
    actions = [agent.act(obs) for _ in range(10)]  # the pose never changes: every forward is blocked
    assert actions == [MOVE_FORWARD] * 10
    d = agent.diagnostics()
    assert d["blocked_forwards"] == 9 and d["longest_blocked_run"] == 9
    assert agent.given_up_causes == ["blocked"] * 3  # after the 3rd, 6th and 9th


def test_oscillation_between_two_targets_is_detected():
    agent = FrontierAgent(_small_cfg())
    agent.reset(Episode("o0", "box.json", (1.0, 1.0), 0.0, "couch", 1.0))
    a, b, c = (1.0, 1.0), (3.0, 1.0), (3.0, 3.0)
    assert not any(agent.note_target(t) for t in (a, b, c, a, b))  # a tour, not a back and forth
    assert not agent.note_target((3.2, 1.1))  # the same target again (within same_target_m): no change
    assert not agent.note_target(a) and agent.note_target(b)  # ... a b a b: the second return is one
    assert agent.oscillations == 1
    assert not agent.note_target(a)  # the history starts afresh


def test_confirmed_collisions_survive_when_the_marks_are_forgotten():
    # a 2 m wide room split by a wall with a 0.5 m door: collision marks in the door seal it
    spec = GridSpec((0.0, 0.0), 0.05, (60, 60))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[:, 29:31] = True
    obstacle[25:35, 29:31] = False  # the door, rows 25..34 (y 1.25..1.75)
    planner = FMMLocalPlanner(PlannerConfig(collision_confirm_hits=2), spec)
    pose = (1.2, 1.5, 0.0)  # just west of the door, facing it
    goal = (2.5, 1.5)
    planner.record_collision(pose)
    _, plan = planner.plan(obstacle, pose, goal)
    assert plan.reason in ("forward", "turn") and planner.collisions_cleared == 1  # once: forgotten
    assert not planner.collision_map.any()
    planner.record_collision(pose)  # the same failure again: now it is kept
    _, plan = planner.plan(obstacle, pose, goal)
    assert planner.confirmed_collisions.any()
    assert (planner.collision_map & planner.confirmed_collisions).sum() == planner.confirmed_collisions.sum()
    assert plan.reason not in ("forward", "turn")  # the door is closed to it now: no way to the goal


def test_a_given_up_goal_is_retried_later():
    world = _world(COUCH_FAR, LOW_BENCH_ACROSS)  # the only couch is sealed off
    cfg = _small_cfg(goal_stall_steps=15, goal_retry_steps=30)
    agent = FrontierAgent(cfg)
    ep = Episode("g0", "box.json", (2.0, 1.5), 0.0, "couch", 1.0)
    env = ObjectNavEnv(world, seed=0)
    obs, _ = env.reset(options={"episode": ep})
    agent.reset(ep)
    on_goal = []
    for _ in range(120):
        obs, _, terminated, truncated, _ = env.step(agent.act(obs))
        on_goal.append(agent._on_goal)
        if terminated or truncated:
            break
    d = agent.diagnostics()
    gave_up = sum(v for k, v in d["replan_causes"].items() if k.startswith("goal_"))
    assert gave_up >= 2  # given up, retried, given up again
    assert d["longest_blocked_run"] <= MAX_BLOCKED_RUN
    # between the tries it explored: the goal was not its target on every step
    first_off = on_goal.index(False)
    assert any(on_goal[first_off:])


@pytest.mark.slow
def test_fbe_backs_off_before_retrying_a_goal_it_stuck_at():
    # val-v1's proc-s1000-00007-010: a tv on a low cabinet whose mapped cells leave no way to the
    # STOP zone; with nothing left to explore, FBE retried the given-up goal from where it stuck and
    # pressed on into the cabinet, 30 blocked forwards in a row. It backs off first.
    from dipp.eval.workers import Job, Worker, episode_agent, episode_env
    from dipp.sim.episodes import read_episode_file
    from dipp.sim.valsets import SHIPPED

    episodes, _ = read_episode_file(SHIPPED / "episodes.json.gz")
    ep = next(e for e in episodes if e.episode_id == "proc-s1000-00007-010")
    job = Job("fbe", None, {}, 0, 500)
    worker = Worker(job)
    agent, env = episode_agent(job, ep, worker), episode_env(job, worker.world(ep.scene_path))
    obs, _ = env.reset(options={"episode": ep})
    agent.reset(ep)
    for _ in range(500):
        obs, _, terminated, truncated, _ = env.step(agent.act(obs))
        if terminated or truncated:
            break
    d = agent.diagnostics()
    assert d["replan_causes"].get("goal_blocked", 0) >= 2  # the goal was given up and retried
    assert d["longest_blocked_run"] <= MAX_BLOCKED_RUN
