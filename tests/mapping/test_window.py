"""The model's 24 m window onto a larger agent map (dipp.mapping.window)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from dipp.agents.base import AgentConfig
from dipp.agents.registry import make_agent
from dipp.config import GridConfig, SimConfig
from dipp.geometry.grid import GridSpec
from dipp.mapping.mapper import SemanticMapper
from dipp.mapping.window import MapWindow, check_map_size
from dipp.sim.env import MOVE_FORWARD, TURN_LEFT, ObjectNavEnv
from dipp.sim.episodes import generate_episodes, load_episodes
from dipp.sim.procgen import generate_house, house_seed
from dipp.sim.valsets import SHIPPED
from dipp.sim.world import load_world, world_from_scene

BIG = 1200  # the val-v2 agent map: 60 m


def _sim(size: int) -> SimConfig:
    sim = SimConfig()
    return dataclasses.replace(sim, grid=dataclasses.replace(sim.grid, map_size_cells=size))


def test_the_window_is_the_whole_map_at_the_model_size_and_sizes_are_checked():
    spec = GridSpec.centred((3.0, 4.0), 0.05, 480)
    w = MapWindow(spec)
    assert w.whole and w.offset == (0, 0) and w.spec == spec
    data = np.ones((19, 480, 480), np.uint8)
    assert not w.update(data, (3.0 - 11.9, 4.0)) and w.crop(data).shape == data.shape
    check_map_size(1200)
    for bad in (400, 500, 1210):
        with pytest.raises(ValueError, match="cannot hold"):
            check_map_size(bad)
    big = MapWindow(GridSpec.centred((3.0, 4.0), 0.05, BIG))
    assert big.offset == (360, 360)
    assert np.allclose(big.spec.origin, spec.origin) and big.spec.shape == (480, 480)


def test_on_a_house_that_fits_the_window_is_exactly_todays_map():
    ep = load_episodes(SHIPPED / "episodes.json.gz", check_navigable=False)[0]
    world = load_world(ep.scene_path)
    env = ObjectNavEnv(world, world.config)
    small, big = SemanticMapper(grid=GridConfig()), SemanticMapper(grid=_sim(BIG).grid)
    obs, _ = env.reset(options={"episode": ep})
    small.reset(ep.start_position)
    big.reset(ep.start_position)
    window = MapWindow(big.map.spec)
    rng = np.random.default_rng(0)
    for _ in range(60):
        for m in (small, big):
            m.update(obs["depth"], obs["semantic"], obs["pose"])
        assert not window.update(big.map.data, obs["pose"][:2])  # nothing is mapped beyond the house
        obs, *_ = env.step(MOVE_FORWARD if rng.random() < 0.6 else TURN_LEFT)
    assert np.array_equal(window.crop(big.map.data), small.map.data)
    assert window.spec == small.map.spec


@pytest.fixture(scope="module")
def wide_house():
    """A generated house 27.8 m long: wider than the 24 m window."""
    scene = generate_house(house_seed(7, 1))
    x0, y0, x1, y1 = scene.bounds()
    assert max(x1 - x0, y1 - y0) > 24.0
    return world_from_scene(scene, _sim(BIG))


def test_an_agent_crosses_a_house_wider_than_the_window(wide_house):
    world = wide_house
    eps = generate_episodes(world, world.name + ".json", 40, seed=3, map_size_cells=BIG)
    ep = max(eps, key=lambda e: e.geodesic_distance)  # the farthest goal: across the house
    assert ep.geodesic_distance > 12.0
    ep = dataclasses.replace(ep, scene_path=None)
    cfg = AgentConfig(sim=_sim(BIG))
    agent = make_agent("oracle-potential", cfg=cfg, world=world)
    env = ObjectNavEnv(world, world.config)
    obs, info = env.reset(options={"episode": ep})
    agent.reset(ep)
    for _ in range(350):
        obs, _, done, trunc, info = env.step(agent.act(obs))
        w = agent.window
        rc = w.spec.world_to_cell(obs["pose"][:2])
        assert w.spec.contains_cell(rc), "the window always holds the agent"
        if done or trunc:
            break
    d = agent.diagnostics()
    assert info["success"], d["stop_reason"]
    assert d["window_moves"] >= 1
    x0 = min(p[0] for p in agent.trajectory)
    x1 = max(p[0] for p in agent.trajectory)
    y0 = min(p[1] for p in agent.trajectory)
    y1 = max(p[1] for p in agent.trajectory)
    assert max(x1 - x0, y1 - y0) > 10.0


def test_training_pairs_in_a_wide_house_are_the_window(wide_house):
    from dipp.config import DataConfig
    from dipp.data.trajectories import map_size_for, run_trajectory

    world = wide_house
    cfg = DataConfig()
    # from the house's west end, no 24 m map centred on the start holds the house
    west = world.grids.spec.cell_to_world(np.argwhere(world.grids.navigable)[np.argmin(
        np.argwhere(world.grids.navigable)[:, 1])])
    assert map_size_for(world, tuple(west), 480) > 480
    env = ObjectNavEnv(world, world.config)
    snaps = list(run_trajectory(world, env, "frontier", [40, 120], np.random.default_rng(5), cfg))
    assert [s.map.data.shape for s in snaps] == [(19, 480, 480)] * 2
    for s in snaps:  # the agent is inside its pair's window
        assert s.map.spec.contains_cell(s.map.spec.world_to_cell(s.pose_estimate[:2]))
