"""The Node Recall baselines: FBE navigation, a node set of DIPP's size at random or at frontiers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dipp.agents.fbe import FrontierAgent
from dipp.agents.node_baselines import (
    FrontierNodesAgent,
    RandomNodesAgent,
    load_node_counts,
    node_counts_from_records,
)
from dipp.graph.candidates import Traversability
from tests.agents.helpers import episode, run


@pytest.fixture(scope="module")
def ep(flat):
    return episode(flat, (8.0, 3.7), math.pi, "couch", "nb0")


def test_random_nodes_lie_in_explored_free_space_and_repeat(flat, ep):
    agent = RandomNodesAgent(num_nodes=6, seed=1)
    _, actions = run(flat, agent, ep, max_steps=30)
    d = agent.diagnostics()
    nodes = np.array(d["nodes"])
    assert d["num_nodes"] == len(nodes) == 6 and d["target_nodes"] == 6
    smap = agent.mapper.map
    trav = Traversability.from_map(smap.data, smap.spec, agent.cfg.sim.task.agent_radius)
    rc = smap.spec.world_to_cell(nodes)
    assert trav.free[rc[:, 0], rc[:, 1]].all()
    assert agent.diagnostics()["nodes"] == d["nodes"]  # seeded by (seed, episode): the same draw
    # it navigates exactly like fbe
    _, fbe_actions = run(flat, FrontierAgent(), ep, max_steps=30)
    assert actions == fbe_actions
    other = RandomNodesAgent(num_nodes=6, seed=2)
    run(flat, other, ep, max_steps=30)
    assert other.diagnostics()["nodes"] != d["nodes"]


def test_frontier_nodes_come_from_frontiers_seen_on_the_way(flat, ep):
    agent = FrontierNodesAgent(node_counts={"nb0": 3}, retarget_every=5)
    run(flat, agent, ep, max_steps=40)
    recorded = agent.frontier_points
    assert len(recorded) >= 3
    d = agent.diagnostics()
    nodes = np.array(d["nodes"])
    assert d["num_nodes"] == 3 and d["node_count_from"] == "node_counts"
    # every node is one of the recorded frontier points, and those are explored cells
    assert all(np.min(np.hypot(*(recorded - p).T)) < 1e-9 for p in nodes)
    rc = agent.mapper.map.spec.world_to_cell(recorded)
    assert agent.mapper.map.explored[rc[:, 0], rc[:, 1]].all()
    # recorded points are kept apart
    gaps = np.hypot(*(recorded[:, None] - recorded[None]).transpose(2, 0, 1)) + np.eye(len(recorded)) * 9
    assert gaps.min() > agent.frontier_merge_m


def test_node_counts_must_be_given_and_cover_the_episode(flat, ep, tmp_path):
    with pytest.raises(ValueError, match="exactly one"):
        RandomNodesAgent()
    with pytest.raises(ValueError, match="exactly one"):
        RandomNodesAgent(num_nodes=3, node_counts={"a": 1})
    with pytest.raises(ValueError, match="no count for episode"):
        RandomNodesAgent(node_counts={"other": 4}).reset(ep)
    f = tmp_path / "dipp.jsonl"
    f.write_text('{"episode_id": "nb0", "num_nodes": 7}\n{"id": "nb1", "nodes": [[0, 0], [1, 1]]}\n')
    assert load_node_counts(f) == {"nb0": 7, "nb1": 2}
    with pytest.raises(ValueError, match="num_nodes"):
        node_counts_from_records([{"episode_id": "x"}])
    with pytest.raises(ValueError, match="no such file"):
        load_node_counts(tmp_path / "missing.jsonl")
