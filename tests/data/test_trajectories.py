from dataclasses import replace

import numpy as np
import pytest

from dipp.categories import CH_EXPLORED
from dipp.config import DataConfig, SensorConfig, SimConfig
from dipp.data.trajectories import (
    FRONTIER,
    RANDOM_GOALS,
    choose_start,
    drivable_region,
    run_trajectory,
    snapshot_schedule,
)
from dipp.geometry.grid import GridSpec
from dipp.mapping import coverage
from dipp.sim.env import ObjectNavEnv
from dipp.sim.procgen import generate_house
from dipp.sim.world import world_from_scene
from tests.data.conftest import SMALL_HOUSES

CFG = replace(DataConfig(), sim=replace(SimConfig(), sensor=SensorConfig(width=160, height=120)))


@pytest.fixture(scope="module")
def world():
    return world_from_scene(generate_house(0, SMALL_HOUSES), CFG.sim)


@pytest.fixture(scope="module")
def env(world):
    return ObjectNavEnv(world, CFG.sim)


def test_schedule_is_sorted_distinct_and_in_range():
    cfg = replace(CFG, snapshots_per_trajectory=5, snapshot_steps=(3, 9))
    steps = snapshot_schedule(np.random.default_rng(1), cfg)
    assert steps == sorted(set(steps)) and len(steps) == 5 and 3 <= steps[0] and steps[-1] <= 9
    assert steps == snapshot_schedule(np.random.default_rng(1), cfg)


def test_start_lets_the_house_fit_the_agent_map(world):
    x, y, _ = choose_start(world, np.random.default_rng(0), CFG.sim.grid.map_size_cells)
    assert world.is_navigable(x, y)
    spec = GridSpec.centred((x, y), CFG.sim.grid.resolution, CFG.sim.grid.map_size_cells)
    region = drivable_region(world, spec, (x, y))
    # The small house fits, so the driver may use all of its navigable component.
    assert region.sum() >= 0.95 * world.grids.navigable.sum()


@pytest.mark.parametrize("kind", [FRONTIER, RANDOM_GOALS])
def test_snapshots_at_the_asked_steps_and_the_map_grows(world, env, kind):
    steps = [5, 30, 60]
    snaps = list(run_trajectory(world, env, kind, steps, np.random.default_rng(4), CFG))
    assert [s.step for s in snaps] == steps
    assert all(s.kind == kind for s in snaps)
    explored = [int(s.map.data[CH_EXPLORED].sum()) for s in snaps]
    assert explored[0] < explored[1] <= explored[2]
    for s in snaps:
        assert len(s.map.trail) == s.step + 1  # the start and one update per step
        assert world.is_navigable(*s.pose[:2])
        np.testing.assert_allclose(s.pose, s.pose_estimate)  # no odometry noise by default
    # Snapshots are copies, not views of one live map.
    assert snaps[0].map.data is not snaps[1].map.data


def test_same_seed_same_trajectory(world, env):
    a = list(run_trajectory(world, env, FRONTIER, [20, 40], np.random.default_rng(9), CFG))
    b = list(run_trajectory(world, env, FRONTIER, [20, 40], np.random.default_rng(9), CFG))
    c = list(run_trajectory(world, env, FRONTIER, [20, 40], np.random.default_rng(10), CFG))
    assert all(np.array_equal(p.map.data, q.map.data) and np.array_equal(p.pose, q.pose) for p, q in zip(a, b))
    assert not np.array_equal(a[-1].pose, c[-1].pose)


def test_frontier_exploration_covers_the_house(world, env):
    # Nearest-frontier exploration of a 5-room, ~70 m² house: most of it is seen within 150 steps.
    (snap,) = run_trajectory(world, env, FRONTIER, [150], np.random.default_rng(2), CFG)
    cov = coverage(snap.map.explored, snap.map.spec, world.grids.navigable, world.grids.spec)
    assert cov > 0.7


def test_bad_arguments(world, env):
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="kind"):
        next(run_trajectory(world, env, "spiral", [3], rng, CFG))
    with pytest.raises(ValueError, match="distinct"):
        next(run_trajectory(world, env, FRONTIER, [3, 3], rng, CFG))
    with pytest.raises(ValueError, match="distinct"):
        next(run_trajectory(world, env, FRONTIER, [CFG.sim.task.max_steps + 1], rng, CFG))
