"""Agents by name, for the evaluation and the command line.

    make_agent(name, cfg=None, world=None, checkpoint=None, **options) -> Agent

========================  =======================================================================
name                      what it is
========================  =======================================================================
``dipp-hier``             DIPP with the hierarchical planner (needs ``checkpoint``)
``dipp-fusion``           DIPP with the reactive fusion planner, alpha from PlannerConfig or
                          ``alpha=`` (needs ``checkpoint``)
``dipp-regress``          DIPP's hierarchical agent on the regression twin's fields (needs a
                          regression ``checkpoint``: the reference the diffusion model must beat)
``fbe``                   nearest-frontier exploration (the paper's FBE baseline)
``oracle-potential``      DIPP's hierarchical agent on ground-truth potentials of the complete
                          map (needs ``world``; privileged, an upper bound)
``random-nodes``          FBE navigation, nodes at random in explored space (Node Recall)
``frontier-nodes``        FBE navigation, nodes at frontiers (Node Recall)
========================  =======================================================================

Options per name (anything else is refused with the list of what is accepted):

- dipp-hier, dipp-fusion, dipp-regress: ``sampler``, ``steps``, ``guidance``, ``seed``, ``device``,
  ``weights``, ``samples`` (for ``ModelPotentials``; the twin ignores the sampler's), and the
  ``DippAgent`` options ``graph_cfg``, ``graph_dir``, ``alpha``, ``unexplored_only``,
  ``explored_fraction``, ``give_up_radius_m``, ``stall_steps``, ``shortcut``, ``frontier_fallback``
  (both False: the paper's planner);
- oracle-potential: ``mode`` ("hier" or "fusion"), ``model_cfg`` (the resolution the potentials are
  pooled to; default the checkpoint's config when ``checkpoint`` is given, else ModelConfig()),
  ``potentials_cfg``, and the DippAgent options;
- fbe: ``retarget_every``, ``min_frontier_m``, ``min_frontier_cells``, ``give_up_radius_m``,
  ``stall_steps``;
- random-nodes, frontier-nodes: ``num_nodes`` or ``node_counts`` (one is required), ``seed``, the fbe
  options, and for frontier-nodes ``frontier_merge_m``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from dipp.agents.base import Agent, AgentConfig
from dipp.agents.dipp import DippAgent, ModelPotentials, OraclePotentials
from dipp.agents.fbe import FrontierAgent
from dipp.agents.node_baselines import FrontierNodesAgent, RandomNodesAgent

AGENT_NAMES = ("dipp-hier", "dipp-fusion", "dipp-regress", "fbe", "oracle-potential", "random-nodes",
               "frontier-nodes")
MODEL_AGENTS = ("dipp-hier", "dipp-fusion", "dipp-regress")  # agents on a learned model's fields

_MODEL_OPTIONS = ("sampler", "steps", "guidance", "seed", "device", "weights", "samples")
_DIPP_OPTIONS = ("graph_cfg", "graph_dir", "alpha", "unexplored_only", "explored_fraction", "give_up_radius_m",
                 "stall_steps", "shortcut", "frontier_fallback")
_FBE_OPTIONS = ("retarget_every", "min_frontier_m", "min_frontier_cells", "give_up_radius_m", "stall_steps")
_NODE_OPTIONS = ("num_nodes", "node_counts", "seed") + _FBE_OPTIONS


class AgentError(ValueError):
    """An agent that cannot be made: unknown name, missing input, or an option it does not take."""


def _check_options(name: str, options: dict[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise AgentError(f"{name}: unknown option(s) {', '.join(unknown)}; it takes {', '.join(sorted(allowed))}")


def _pick(options: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    return {k: options[k] for k in names if k in options}


def make_agent(name: str, cfg: AgentConfig | None = None, world=None, checkpoint: str | Path | Any = None,
               **options) -> Agent:
    """An agent by name (see the module docstring). ``world`` is needed by ``oracle-potential`` only;
    ``checkpoint`` (a checkpoint or run directory, or a loaded TopoDiff) by the DIPP agents."""
    if name not in AGENT_NAMES:
        raise AgentError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
    if name in MODEL_AGENTS:
        _check_options(name, options, _MODEL_OPTIONS + _DIPP_OPTIONS)
        if checkpoint is None:
            raise AgentError(f"{name} needs a model: pass checkpoint= (a checkpoint or run directory)")
        if isinstance(checkpoint, (str, Path)) and not Path(checkpoint).exists():
            raise AgentError(f"{name}: checkpoint {checkpoint} does not exist")
        source = ModelPotentials(checkpoint, **_pick(options, _MODEL_OPTIONS))
        if name == "dipp-regress" and source.kind != "regression":
            raise AgentError(f"dipp-regress runs the regression twin; {source.checkpoint} holds a {source.kind} model "
                             "(use dipp-hier for it)")
        mode = "fusion" if name == "dipp-fusion" else "hier"
        return DippAgent(source, mode, cfg, name=name, **_pick(options, _DIPP_OPTIONS))
    if name == "oracle-potential":
        _check_options(name, options, ("mode", "model_cfg", "potentials_cfg") + _DIPP_OPTIONS)
        if world is None:
            raise AgentError("oracle-potential needs the World of the episodes' scene: pass world=")
        model_cfg = options.get("model_cfg")
        if model_cfg is None and checkpoint is not None:
            from dipp.model.inference import checkpoint_model_config

            model_cfg = checkpoint_model_config(checkpoint)
        source = OraclePotentials(world, model_cfg, options.get("potentials_cfg"))
        return DippAgent(source, options.get("mode", "hier"), cfg, name=name, **_pick(options, _DIPP_OPTIONS))
    if name == "fbe":
        _check_options(name, options, _FBE_OPTIONS)
        return FrontierAgent(cfg, **options)
    if name == "random-nodes":
        _check_options(name, options, _NODE_OPTIONS)
        return RandomNodesAgent(cfg, **options)
    _check_options(name, options, _NODE_OPTIONS + ("frontier_merge_m",))
    return FrontierNodesAgent(cfg, **options)
