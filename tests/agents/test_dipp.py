"""The DIPP agents: oracle potentials, the untrained model, the replanning cadence, diagnostics and
graph persistence."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dipp.agents.base import AgentConfig
from dipp.agents.dipp import (
    DippAgent,
    ModelPotentials,
    OraclePotentials,
    Potentials,
    cell_fraction,
    field_spec,
    goal_distance_map,
)
from dipp.config import ModelConfig, PlannerConfig
from dipp.eval.metrics import node_recall
from dipp.geometry.grid import GridSpec
from dipp.graph.candidates import Traversability
from dipp.planning import STOP
from dipp.sim.episodes import Episode
from tests.agents.helpers import episode, run, spl_of


def test_oracle_potential_succeeds_on_an_easy_episode(flat):
    # from the hall's east end to the couch at the far side of the living room, out of sight
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    agent = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier", name="oracle-potential")
    info, actions = run(flat, agent, ep, max_steps=150)
    assert info["success"] and actions[-1] == STOP, info
    assert spl_of(info, ep) > 0.4
    d = agent.diagnostics()
    assert d["replans"] >= 1 and d["num_nodes"] == len(d["nodes"]) >= 1
    assert d["timing"]["sampling"]["calls"] == d["replans"]
    # the graph it built recalls part of the scene's ground-truth skeleton nodes
    gt = agent.potentials.nodes_world
    assert node_recall(gt, np.array(d["nodes"])) > 0.2


def test_oracle_fields_are_the_complete_map_in_the_agent_frame(flat):
    n = ModelConfig.cpu().input_size
    oracle = OraclePotentials(flat, ModelConfig.cpu())
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    spec = GridSpec.centred(ep.start_position, 0.05, 480)
    oracle.reset(ep, spec)
    p = oracle.predict(None, 1)
    assert p.u_topo.shape == p.u_nav.shape == (n, n) and p.spec == field_spec(spec, n)
    assert p.spec.resolution == pytest.approx(24.0 / n)
    # U_nav is highest in the couch's success zone (1 m round its box, x 1..3, y 7.95..8.85), and 0
    # outside the flat
    x, y = p.spec.cell_to_world(np.unravel_index(np.argmax(p.u_nav), p.u_nav.shape))
    assert np.hypot(max(1.0 - x, 0.0, x - 3.0), max(7.95 - y, 0.0, y - 8.85)) <= 1.0 + p.spec.resolution
    outside = p.spec.world_to_cell((12.0, 3.7))
    assert p.u_nav[outside[0], outside[1]] == 0 and p.u_topo[outside[0], outside[1]] == 0
    with pytest.raises(ValueError, match="scene"):
        oracle.reset(Episode("x", "other-scene.json", (1, 1), 0.0, "couch", 1.0), spec)


def test_dipp_hier_with_an_untrained_model_obeys_the_interface(flat, untrained_checkpoint):
    source = ModelPotentials(untrained_checkpoint, steps=2, seed=3)
    cfg = AgentConfig(planner=PlannerConfig(replan_every_steps=5))
    agent = DippAgent(source, "hier", cfg)
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    info, actions = run(flat, agent, ep, max_steps=12)
    assert all(a in (0, 1, 2, 3) for a in actions)
    d = agent.diagnostics()
    for key in ("steps", "replans", "nodes", "num_nodes", "timing", "potentials"):
        assert key in d
    assert d["steps"] == len(actions)
    assert d["replans"] >= 3 and source.calls == d["replans"]  # steps 1, 6, 11 at least
    assert set(d["timing"]) >= {"mapping", "sampling", "graph", "planning", "local"}
    assert d["potentials"]["source"] == "model" and d["potentials"]["steps"] == 2
    # the same seed gives the same run
    again, actions2 = run(flat, DippAgent(ModelPotentials(untrained_checkpoint, steps=2, seed=3), "hier", cfg),
                          ep, max_steps=12)
    assert actions2 == actions


class FixedPotentials:
    """A potential source with fixed fields that pull east, counting its calls."""

    name = "fixed"

    def __init__(self, peak=(9.0, 1.5)):
        self.peak = np.asarray(peak, dtype=float)
        self.calls: list[int] = []

    def reset(self, episode, map_spec):
        self.spec = field_spec(map_spec, 64)
        xy = self.spec.cell_to_world(np.indices((64, 64)).transpose(1, 2, 0))
        d = np.hypot(*(xy - self.peak).transpose(2, 0, 1))
        self.u_nav = np.clip(1 - d / 12.0, 0, 1).astype(np.float32)
        self.u_topo = np.zeros((64, 64), np.float32)
        self.agent = None

    def predict(self, smap, goal):
        self.calls.append(len(smap.trail))
        return Potentials(self.u_topo, self.u_nav, self.spec, "fixed")

    def settings(self):
        return {"source": "fixed"}


def _corridor_world():
    from dipp.sim.scene import scene_from_dict
    from dipp.sim.world import world_from_scene

    # a 10 m corridor; the bed is in a room north of it, reached through a door at its east end
    return world_from_scene(scene_from_dict({
        "format": "dipp-scene/1", "name": "corridor",
        "rooms": [{"id": "c", "type": "hallway", "polygon": [[0, 0], [10, 0], [10, 2], [0, 2]]},
                  {"id": "b", "type": "bedroom", "polygon": [[0, 2], [10, 2], [10, 5], [0, 5]]}],
        "doors": [{"rooms": ["c", "b"], "center": [9.4, 2.0], "width": 0.9}],
        "objects": [{"category": "bed", "center": [1.2, 3.8], "size": [1.4, 2.0, 0.6]}]}))


@pytest.mark.parametrize("mode", ["hier", "fusion"])
def test_the_potentials_are_called_only_when_replanning(mode):
    world = _corridor_world()
    ep = Episode("c0", "corridor.json", (0.8, 1.0), 0.0, "bed", 10.0)
    source = FixedPotentials()
    cfg = AgentConfig(planner=PlannerConfig(replan_every_steps=6, replan_on_subgoal_reached=False))
    agent = DippAgent(source, mode, cfg)
    run(world, agent, ep, max_steps=20)
    replan_steps = [e["step"] for e in agent.step_log if "sampling" in e]
    assert source.calls == replan_steps == [1, 7, 13, 19]  # every 6 steps, nothing in between
    assert agent.replans == 4
    # between replanning steps only the mapper and the local planner ran
    quiet = [e for e in agent.step_log if e["step"] not in replan_steps]
    assert all(set(e) == {"step", "mapping", "local"} for e in quiet)


def test_graph_persists_across_episodes_of_a_scene(flat, tmp_path):
    ep1 = episode(flat, (8.0, 3.7), math.pi, "couch", "p1")
    ep2 = episode(flat, (1.0, 3.7), 0.0, "toilet", "p2")
    a1 = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier", graph_dir=tmp_path)
    run(flat, a1, ep1, max_steps=40)
    path = tmp_path / "flat-2bed.topograph.json"
    assert path.is_file() and a1.diagnostics()["graph_file"] == str(path)
    saved = a1.graph.positions
    a2 = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier", graph_dir=tmp_path)
    a2.reset(ep2)
    assert np.allclose(a2.graph.positions, saved)  # the new episode starts from the old graph
    fresh = DippAgent(OraclePotentials(flat, ModelConfig.cpu()), "hier")
    fresh.reset(ep2)
    assert fresh.graph.num_nodes == 0


def test_cell_fraction_and_field_spec():
    spec = GridSpec((0.0, 0.0), 0.05, (480, 480))
    fs = field_spec(spec, 64)
    assert fs.origin == spec.origin and fs.shape == (64, 64) and fs.resolution == pytest.approx(0.375)
    mask = np.zeros(spec.shape, dtype=bool)
    mask[:240] = True  # the southern half
    frac = cell_fraction(mask, spec, fs)
    assert np.allclose(frac[:32], 1.0) and np.allclose(frac[32:], 0.0)
    mask[:] = False
    mask[0, 0] = True
    assert cell_fraction(mask, spec, fs)[0, 0] == pytest.approx(1 / 64)  # 7.5 map cells a side, rounded to 8
    with pytest.raises(ValueError, match="square"):
        field_spec(GridSpec((0, 0), 0.05, (10, 20)), 5)


def test_goal_distance_map_keeps_walls_and_doors():
    spec = GridSpec((0.0, 0.0), 0.05, (100, 100))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[:, 48:50] = True  # a 10 cm wall at x = 2.4 m ...
    obstacle[40:58, 48:50] = False  # ... with a 0.9 m door in it
    trav = Traversability.from_masks(obstacle, spec, 0.18)
    cspec, d = goal_distance_map(trav, (4.0, 2.5), 4)
    at = cspec.world_to_cell((1.0, 2.5))
    assert np.isfinite(d[at[0], at[1]]) and d[at[0], at[1]] == pytest.approx(3.0, abs=0.3)  # through the door
    obstacle[40:58, 48:50] = True  # door shut
    cspec, d = goal_distance_map(Traversability.from_masks(obstacle, spec, 0.18), (4.0, 2.5), 4)
    assert not np.isfinite(d[at[0], at[1]])


def test_bad_settings_are_refused(untrained_checkpoint):
    with pytest.raises(ValueError, match="mode"):
        DippAgent(FixedPotentials(), "greedy")
    with pytest.raises(ValueError, match="alpha"):
        DippAgent(FixedPotentials(), "fusion", alpha=1.5)
    with pytest.raises(ValueError, match="sampler"):
        ModelPotentials(untrained_checkpoint, sampler="euler")
    source = ModelPotentials(untrained_checkpoint)
    ep = Episode("x", "s.json", (0.0, 0.0), 0.0, "chair", 1.0)
    with pytest.raises(ValueError, match="spanning"):
        source.reset(ep, GridSpec.centred((0.0, 0.0), 0.05, 240))  # a 12 m map, the model knows 24 m


def _corridor_agent(flat, shortcut: bool, explored_to_x: float = 10.0):
    """An oracle DIPP agent whose graph holds four nodes in a 10 m x 4 m room cut by a wall at
    x = 5 m that leaves a door at its north end (y > 3 m); the room is known up to ``explored_to_x``.
    The Subgoal is the graph path from the node at (2, 1.5) to the one nearest a goal estimate
    at (8.5, 1.5), round by the door."""
    from dipp.agents.registry import make_agent
    from dipp.planning.hierarchical import GoalEstimate, Subgoal

    agent = make_agent("oracle-potential", world=flat, shortcut=shortcut)
    spec = GridSpec((0.0, 0.0), 0.05, (80, 200))
    obstacle = np.zeros(spec.shape, dtype=bool)
    obstacle[:60, 100] = True
    explored = np.zeros(spec.shape, dtype=bool)
    explored[:, : int(explored_to_x / 0.05)] = True
    trav = Traversability.from_masks(obstacle, spec, 0.18, explored)
    agent.graph.update(np.array([[2.0, 1.5], [4.0, 1.5], [5.0, 3.5], [5.8, 1.5]]), trav)
    start, end = agent.graph.nearest_node(np.array([2.0, 1.5])), agent.graph.nearest_node(np.array([5.8, 1.5]))
    path = tuple(agent.graph.shortest_path(start, end))
    goal = GoalEstimate(np.array([8.5, 1.5]), "potential")
    sub = Subgoal(agent.graph.position(path[1]), "node", path[1], path, goal, "graph")
    return agent, sub, trav, path


@pytest.mark.parametrize("shortcut", [True, False])
def test_the_shortcut_skips_to_the_farthest_node_in_sight(flat, shortcut):
    agent, sub, trav, path = _corridor_agent(flat, shortcut, explored_to_x=6.0)  # the goal estimate unknown
    assert len(path) == 4, path  # the graph goes round by the door
    xy, kind = agent._hier_target(sub, trav, np.array([2.0, 1.5]), 0.5)
    assert kind == "node"
    # with the shortcut, the door node (in straight sight); the paper's rule: the next node
    assert np.allclose(xy, agent.graph.position(path[2] if shortcut else path[1]))


def test_the_shortcut_drives_to_a_goal_estimate_reachable_over_known_free_space(flat):
    agent, sub, trav, _ = _corridor_agent(flat, True)
    xy, kind = agent._hier_target(sub, trav, np.array([2.0, 1.5]), 0.5)
    assert kind == "goal" and np.allclose(xy, [8.5, 1.5])
    paper, sub_p, trav_p, _ = _corridor_agent(flat, False)
    assert paper._hier_target(sub_p, trav_p, np.array([2.0, 1.5]), 0.5)[1] == "node"  # node to node


class _FlatField:
    """A potential source that says nothing: Û_nav and Û_topo constant over the map."""

    name = "flat"

    def reset(self, episode, map_spec):
        self.spec = GridSpec(map_spec.origin, map_spec.resolution * map_spec.shape[0] / 48, (48, 48))

    def predict(self, smap, goal):
        from dipp.agents.dipp import Potentials

        u = np.full((48, 48), 0.5, dtype=np.float32)
        return Potentials(u, u.copy(), self.spec, "model")

    def settings(self):
        return {"potentials": "flat"}


@pytest.mark.parametrize("fallback", [True, False])
def test_a_flat_nav_field_gives_way_to_the_nearest_frontier(flat, fallback):
    from dipp.agents.dipp import DippAgent

    agent = DippAgent(_FlatField(), "hier", frontier_fallback=fallback)
    ep = episode(flat, (2.0, 3.7), -math.pi / 2, "toilet")
    run(flat, agent, ep, max_steps=60)
    sources = agent.diagnostics()["estimate_sources"]
    if fallback:
        assert sources.get("frontier", 0) > 0 and sources.get("potential", 0) == 0
    else:
        assert sources.get("frontier", 0) == 0 and sources.get("potential", 0) > 0


@pytest.mark.parametrize("verify", [True, False])
def test_a_goal_estimate_is_visited_and_looked_round_before_it_is_given_up(verify):
    from dipp.planning import TURN_LEFT

    world = _corridor_world()
    ep = Episode("c0", "corridor.json", (0.8, 1.0), 0.0, "bed", 10.0)
    # the field peaks in the corridor, which the agent sees whole from its start: explored at once
    agent = DippAgent(FixedPotentials(peak=(5.0, 1.0)), "hier", verify_estimates=verify)
    poses = []
    _, actions = run(world, agent, ep, max_steps=60, on_step=lambda obs, a: poses.append(obs["pose"][:2].copy()))
    runs, k = [], 0  # TURN_LEFT runs: (length, index of the first turn)
    for i, a in enumerate(actions + [None]):
        if a == TURN_LEFT:
            k += 1
        elif k:
            runs.append((k, i - k))
            k = 0
    full = round(360 / agent.cfg.sim.task.turn_angle_deg)
    looked = [start for n, start in runs if n >= full]
    if verify:
        assert agent.look_arounds >= 1 and looked
        # where it turned round: at the estimate (within the subgoal reach and a step)
        assert math.dist(poses[looked[0]], (5.0, 1.0)) <= agent.cfg.planner.subgoal_reach_m + 0.25
        assert agent.diagnostics()["look_arounds"] == agent.look_arounds
    else:
        assert agent.look_arounds == 0 and not looked


def _rates(**by_goal: dict[str, float]) -> np.ndarray:
    from dipp.categories import GOAL_CATEGORIES, ROOM_TYPES

    out = np.zeros((len(GOAL_CATEGORIES), len(ROOM_TYPES)))
    for goal, rooms in by_goal.items():
        for room, rate in rooms.items():
            out[GOAL_CATEGORIES.index(goal), ROOM_TYPES.index(room)] = rate
    return out


def test_oracle_rooms_fields_rise_toward_the_likeliest_rooms_and_know_no_goal_position(flat):
    from dipp.agents.dipp import OracleRoomsPotentials

    n = ModelConfig.cpu().input_size
    rates = _rates(bed={"bedroom": 0.9, "living_room": 0.3})
    oracle = OracleRoomsPotentials(flat, rates, ModelConfig.cpu())
    ep = episode(flat, (8.0, 3.7), math.pi, "bed")
    spec = GridSpec.centred(ep.start_position, 0.05, 480)
    oracle.reset(ep, spec)
    p = oracle.predict(None, 3)
    assert p.u_nav.shape == (n, n)

    def best_in(x0, x1, y0, y1):  # the field's highest value over a room's box
        xy = p.spec.cell_to_world(np.indices(p.u_nav.shape).transpose(1, 2, 0))
        inside = (xy[..., 0] > x0) & (xy[..., 0] < x1) & (xy[..., 1] > y0) & (xy[..., 1] < y1)
        return float(p.u_nav[inside].max())

    # both bedrooms alike, wherever the beds stand; away from them the field falls by 1/cutoff_nav a
    # metre, and never below a third (the living room's own rate); the bathroom, with no rate of its own,
    # below the bedrooms; nothing outside the flat
    bed1, bed2 = best_in(0, 3.6, 0, 3), best_in(5.6, 9, 0, 3)
    assert bed1 > 0.95 and bed2 > 0.95
    xy = p.spec.cell_to_world(np.indices(p.u_nav.shape).transpose(1, 2, 0))
    living = (xy[..., 0] > 1) & (xy[..., 0] < 4.5) & (xy[..., 1] > 5.4) & (xy[..., 1] < 8) & (p.u_nav > 0)
    assert 0.3 < np.median(p.u_nav[living]) < p.u_nav[living].max() < bed1
    assert best_in(3.6, 5.6, 0, 3) < 0.95 and best_in(10, 12, 0, 9) == 0
    assert oracle.settings()["source"] == "oracle-rooms"
    with pytest.raises(ValueError, match="rates must be"):
        OracleRoomsPotentials(flat, np.zeros((6, 3)))


def test_oracle_rooms_agent_finds_a_goal_in_its_likeliest_room(flat):
    from dipp.agents.registry import make_agent

    agent = make_agent("oracle-rooms", world=flat, checkpoint=None)  # the shipped training houses' rates
    assert "room_rates.json" in agent.potentials.settings()["rates"]
    ep = episode(flat, (8.0, 3.7), math.pi, "toilet")
    info, actions = run(flat, agent, ep, max_steps=200)
    assert info["success"] and actions[-1] == STOP, info
