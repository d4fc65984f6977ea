"""make_agent: every agent by name behind one interface, and clear errors."""

from __future__ import annotations

import dataclasses
import math

import pytest

from dipp.agents.registry import AGENT_NAMES, AGENTS, AgentError, make_agent
from dipp.config import DippConfig, FrontierConfig, ModelConfig, PlannerConfig
from tests.agents.helpers import episode, run


def test_every_agent_obeys_the_interface(flat, untrained_checkpoint, untrained_regression):
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    for name in AGENT_NAMES:
        ckpt = untrained_regression if name == "dipp-regress" else untrained_checkpoint
        agent = make_agent(name, world=flat, checkpoint=ckpt,
                           **({"steps": 1} if name in ("dipp-hier", "dipp-fusion") else {}),  # the twin has none
                           **({"num_nodes": 4} if name.endswith("-nodes") else {}))
        assert agent.name == name
        _, actions = run(flat, agent, ep, max_steps=6)
        assert len(actions) == 6 and all(a in (0, 1, 2, 3) for a in actions)
        d = agent.diagnostics()
        assert d["agent"] == name and d["steps"] == 6 and "timing" in d and "mapping" in d["timing"]
        if name == "fbe":
            assert d["nodes"] is None
        else:
            assert isinstance(d["nodes"], list) and d["num_nodes"] == len(d["nodes"])


def test_oracle_takes_its_resolution_from_the_checkpoint(flat, untrained_checkpoint):
    agent = make_agent("oracle-potential", world=flat, checkpoint=untrained_checkpoint)
    assert agent.potentials.model_cfg.input_size == ModelConfig.cpu().input_size  # the checkpoint's preset
    assert make_agent("oracle-potential", world=flat).potentials.model_cfg.input_size == 128
    assert make_agent("dipp-fusion", checkpoint=untrained_checkpoint, alpha=0.3).alpha == 0.3


def test_every_agent_has_a_config_class_whose_fields_are_options(flat, untrained_checkpoint):
    for name, spec in AGENTS.items():
        assert dataclasses.is_dataclass(spec.config), name
        assert {f.name for f in dataclasses.fields(spec.config)} <= set(spec.options)
    fbe = make_agent("fbe", stall_steps=12, min_frontier_m=2.0)
    assert fbe.frontier_cfg == FrontierConfig(stall_steps=12, min_frontier_m=2.0)
    assert fbe.settings() == {**dataclasses.asdict(FrontierConfig(stall_steps=12)), "min_frontier_m": 2.0}
    # the default min_frontier_m is resolved from the planner's reach in what the agent records
    assert make_agent("fbe").settings()["min_frontier_m"] == pytest.approx(PlannerConfig().subgoal_reach_m + 0.25)
    nodes = make_agent("frontier-nodes", num_nodes=3, retarget_every=5)
    assert nodes.frontier_cfg.retarget_every == 5 and nodes.settings()["num_nodes"] == 3
    dipp = make_agent("dipp-hier", checkpoint=untrained_checkpoint, give_up_radius_m=2.0, shortcut=False)
    assert dipp.dipp_cfg == DippConfig(give_up_radius_m=2.0)
    assert dipp.cfg.planner.hier_shortcut is False and dipp.settings()["shortcut"] is False
    assert set(dipp.settings()) == {"mode", "alpha", "shortcut", "frontier_fallback",
                                    *(f.name for f in dataclasses.fields(DippConfig))}
    oracle = make_agent("oracle-potential", world=flat, mode="fusion", alpha=0.7, explored_fraction=0.8)
    assert oracle.alpha == 0.7 and oracle.cfg.planner.alpha == 0.7 and oracle.dipp_cfg.explored_fraction == 0.8


def test_bad_agent_config_values_name_the_field():
    with pytest.raises(ValueError, match="FrontierConfig.retarget_every"):
        make_agent("fbe", retarget_every=0)
    with pytest.raises(ValueError, match="FrontierConfig.min_frontier_m"):
        FrontierConfig(min_frontier_m=-1.0)
    with pytest.raises(ValueError, match="DippConfig.explored_fraction"):
        DippConfig(explored_fraction=0.0)
    with pytest.raises(ValueError, match="stall_steps"):
        DippConfig(stall_steps=0)


def test_clear_errors(flat, tmp_path, untrained_checkpoint):
    with pytest.raises(AgentError, match="unknown agent 'dipp'"):
        make_agent("dipp")
    with pytest.raises(AgentError, match="needs a model"):
        make_agent("dipp-hier")
    with pytest.raises(AgentError, match="does not exist"):
        make_agent("dipp-fusion", checkpoint=tmp_path / "nothing-here")
    with pytest.raises(AgentError, match="regression twin"):
        make_agent("dipp-regress", checkpoint=untrained_checkpoint)
    with pytest.raises(AgentError, match="needs the World"):
        make_agent("oracle-potential")
    with pytest.raises(AgentError, match="unknown option.*sampler"):
        make_agent("fbe", sampler="ddim")
    with pytest.raises(ValueError, match="exactly one"):
        make_agent("random-nodes")


def test_a_regression_checkpoint_drives_any_dipp_agent_and_says_so(flat, untrained_regression):
    ep = episode(flat, (8.0, 3.7), math.pi, "couch")
    for name in ("dipp-regress", "dipp-hier", "dipp-fusion"):
        agent = make_agent(name, world=flat, checkpoint=untrained_regression)
        _, actions = run(flat, agent, ep, max_steps=4)
        assert len(actions) == 4
        s = agent.potentials.settings()
        assert s["kind"] == "regression" and "sampler" not in s
        with pytest.raises(ValueError, match=r"--sampler ddim, --samples 2: not for a regression model"):
            make_agent(name, world=flat, checkpoint=untrained_regression, sampler="ddim", samples=2)
    oracle = make_agent("oracle-potential", world=flat, checkpoint=untrained_regression)
    assert oracle.potentials.model_cfg.input_size == 48  # the twin's grid, read from its config


def test_a_checkpoint_carries_its_decision_setting(tmp_path):
    import torch

    from dipp.config import DiffusionConfig
    from dipp.model import TopoDiff

    torch.manual_seed(0)
    TopoDiff(ModelConfig.cpu_paper(), DiffusionConfig(prediction_type="sample", decision_sampler="ddim", fast_steps=2,
                                           guidance_scale=1.0)).save_pretrained(tmp_path / "m")
    s = make_agent("dipp-hier", checkpoint=tmp_path / "m").potentials.settings()
    assert (s["sampler"], s["steps"], s["guidance"], s["samples"]) == ("ddim", 2, 1.0, 1)
    given = make_agent("dipp-hier", checkpoint=tmp_path / "m", sampler="dpm++", guidance=None).potentials.settings()
    assert (given["sampler"], given["steps"], given["guidance"]) == ("dpm++", 2, None)
    paper = make_agent("dipp-hier", checkpoint=tmp_path / "m", sampler="ddpm").potentials.settings()
    assert paper["steps"] == DiffusionConfig().ddpm_steps  # 500, the paper's
