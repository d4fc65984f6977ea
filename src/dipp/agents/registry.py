"""Agents by name: one ``AgentSpec`` each in ``AGENTS``, which the command line, the evaluation,
the report and ``dipp reproduce`` all read (names, titles, what each needs, which draw at random).

    make_agent(name, cfg=None, world=None, checkpoint=None, **options) -> Agent

Importing this module imports no agent: each factory imports its classes when called, so the
command line can list the names at no cost.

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
``oracle-rooms``          the same agent on a U_nav from the true room types and the training
                          houses' goal-in-room rates, no goal position (needs ``world``;
                          privileged: the ceiling of a room-level prior)
``random-nodes``          FBE navigation, nodes at random in explored space (Node Recall)
``frontier-nodes``        FBE navigation, nodes at frontiers (Node Recall)
========================  =======================================================================

Options per name (anything else is refused with the list of what is accepted). The fields of an
agent's config class (``AgentSpec.config``, in dipp.config) are options: make_agent builds one
instance from them, the agent records it (``settings()``) and an evaluation compares it on resume.

- dipp-hier, dipp-fusion, dipp-regress: DippConfig's fields (``unexplored_only``,
  ``explored_fraction``, ``give_up_radius_m``, ``stall_steps``, ``verify_estimates``); ``sampler``, ``steps``,
  ``guidance``, ``seed``, ``device``, ``weights``, ``samples`` (for ``ModelPotentials``; the twin
  ignores the sampler's); ``graph_cfg``, ``graph_dir``, and ``alpha``, ``shortcut``,
  ``frontier_fallback`` in place of PlannerConfig's (both False: the paper's planner);
- oracle-potential: ``mode`` ("hier" or "fusion"), ``model_cfg`` (the resolution the potentials are
  pooled to; default the checkpoint's config when ``checkpoint`` is given, else ModelConfig()),
  ``potentials_cfg``, and the DIPP agents' options but the model's;
- oracle-rooms: oracle-potential's options and ``rates`` (a rates file, dipp.sim.rooms.load_room_rates;
  default the shipped training houses');
- fbe: FrontierConfig's fields (``retarget_every``, ``min_frontier_m``, ``min_frontier_cells``,
  ``give_up_radius_m``, ``stall_steps``);
- random-nodes, frontier-nodes: ``num_nodes`` or ``node_counts`` (one is required), ``seed``,
  FrontierConfig's fields, and for frontier-nodes ``frontier_merge_m``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dipp.config import DippConfig, FrontierConfig

if TYPE_CHECKING:
    from dipp.agents.base import Agent, AgentConfig

_MODEL_OPTIONS = ("sampler", "steps", "guidance", "seed", "device", "weights", "samples")
# the DIPP agents' options beside their DippConfig's fields (alpha, shortcut, frontier_fallback: PlannerConfig's)
_DIPP_OPTIONS = ("graph_cfg", "graph_dir", "alpha", "shortcut", "frontier_fallback")
_NODE_OPTIONS = ("num_nodes", "node_counts", "seed")


def _fields(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


class AgentError(ValueError):
    """An agent that cannot be made: unknown name, missing input, or an option it does not take."""


@dataclass(frozen=True)
class AgentSpec:
    """One agent: its name, its title in the tables, its config class (the frozen dataclass of its
    own rules: every field is an option too), the other options it takes, how it is made, and what
    it needs. ``model``: the kind of learned model it runs on ("diffusion" or "regression", the
    shipped one of that kind by default), None for agents without one."""

    name: str
    title: str
    config: type | None  # DippConfig, FrontierConfig, ...; its fields are options, made into one instance
    extra_options: tuple[str, ...]
    factory: Callable[..., Agent]  # (spec, cfg, world, checkpoint, options) -> Agent
    model: str | None = None
    reads_checkpoint: bool = False  # takes a checkpoint (a model's agents, and the oracle: its config)
    needs_world: bool = False  # privileged: the complete scene
    seeded: bool = False  # draws at random: made with seed=

    @property
    def options(self) -> tuple[str, ...]:
        """Every option make_agent accepts for this agent."""
        return self.extra_options + (_fields(self.config) if self.config is not None else ())

    def agent_config(self, options: dict[str, Any]) -> Any:
        """The config class made from the options that are its fields (the rest are left to the factory)."""
        assert self.config is not None
        return self.config(**_pick(options, _fields(self.config)))


def _model_agent(spec: AgentSpec, cfg, world, checkpoint, options: dict[str, Any]) -> Agent:
    from dipp.agents.dipp import DippAgent, ModelPotentials

    if checkpoint is None:
        raise AgentError(f"{spec.name} needs a model: pass checkpoint= (a checkpoint or run directory)")
    if isinstance(checkpoint, (str, Path)) and not Path(checkpoint).exists():
        raise AgentError(f"{spec.name}: checkpoint {checkpoint} does not exist")
    source = ModelPotentials(checkpoint, **_pick(options, _MODEL_OPTIONS))
    if spec.model == "regression" and source.kind != "regression":
        raise AgentError(f"{spec.name} runs the regression twin; {source.checkpoint} holds a {source.kind} model "
                         "(use dipp-hier for it)")
    mode = "fusion" if spec.name == "dipp-fusion" else "hier"
    return DippAgent(source, mode, cfg, spec.agent_config(options), name=spec.name, **_pick(options, _DIPP_OPTIONS))


def _oracle_agent(spec: AgentSpec, cfg, world, checkpoint, options: dict[str, Any]) -> Agent:
    from dipp.agents.dipp import DippAgent, OraclePotentials

    if world is None:
        raise AgentError(f"{spec.name} needs the World of the episodes' scene: pass world=")
    model_cfg = options.get("model_cfg")
    if model_cfg is None and checkpoint is not None:
        from dipp.model.inference import checkpoint_model_config

        model_cfg = checkpoint_model_config(checkpoint)
    if spec.name == "oracle-rooms":
        from dipp.agents.dipp import OracleRoomsPotentials
        from dipp.sim.rooms import load_room_rates

        rates, where = load_room_rates(options.get("rates"))
        source = OracleRoomsPotentials(world, rates, model_cfg, options.get("potentials_cfg"), where)
    else:
        source = OraclePotentials(world, model_cfg, options.get("potentials_cfg"))
    return DippAgent(source, options.get("mode", "hier"), cfg, spec.agent_config(options), name=spec.name,
                     **_pick(options, _DIPP_OPTIONS))


def _fbe_agent(spec: AgentSpec, cfg, world, checkpoint, options: dict[str, Any]) -> Agent:
    from dipp.agents.fbe import FrontierAgent

    return FrontierAgent(cfg, spec.agent_config(options))


def _node_agent(spec: AgentSpec, cfg, world, checkpoint, options: dict[str, Any]) -> Agent:
    from dipp.agents.node_baselines import FrontierNodesAgent, RandomNodesAgent

    cls = RandomNodesAgent if spec.name == "random-nodes" else FrontierNodesAgent
    return cls(cfg, frontier_cfg=spec.agent_config(options),
               **_pick(options, _NODE_OPTIONS + ("frontier_merge_m",)))


_DIPP = _MODEL_OPTIONS + _DIPP_OPTIONS
AGENTS: dict[str, AgentSpec] = {s.name: s for s in (
    AgentSpec("dipp-hier", "DIPP (hierarchical)", DippConfig, _DIPP, _model_agent, "diffusion", True, seeded=True),
    AgentSpec("dipp-fusion", "DIPP (fusion)", DippConfig, _DIPP, _model_agent, "diffusion", True, seeded=True),
    AgentSpec("dipp-regress", "Regression twin (hierarchical)", DippConfig, _DIPP, _model_agent, "regression", True,
              seeded=True),
    AgentSpec("fbe", "FBE", FrontierConfig, (), _fbe_agent),
    AgentSpec("oracle-potential", "Oracle potential", DippConfig,
              ("mode", "model_cfg", "potentials_cfg") + _DIPP_OPTIONS, _oracle_agent, reads_checkpoint=True,
              needs_world=True),
    AgentSpec("oracle-rooms", "Oracle rooms", DippConfig,
              ("mode", "model_cfg", "potentials_cfg", "rates") + _DIPP_OPTIONS, _oracle_agent, reads_checkpoint=True,
              needs_world=True),
    AgentSpec("random-nodes", "Random nodes", FrontierConfig, _NODE_OPTIONS, _node_agent, seeded=True),
    AgentSpec("frontier-nodes", "Frontier nodes", FrontierConfig, _NODE_OPTIONS + ("frontier_merge_m",), _node_agent,
              seeded=True),
)}
AGENT_NAMES = tuple(AGENTS)
MODEL_AGENTS = tuple(n for n, s in AGENTS.items() if s.model is not None)  # agents on a learned model's fields
CHECKPOINT_AGENTS = tuple(n for n, s in AGENTS.items() if s.reads_checkpoint)
SEEDED_AGENTS = tuple(n for n, s in AGENTS.items() if s.seeded)


def agent_spec(name: str) -> AgentSpec:
    """The spec of agent ``name``; AgentError naming the known ones otherwise."""
    if name not in AGENTS:
        raise AgentError(f"unknown agent {name!r}; expected one of {', '.join(AGENT_NAMES)}")
    return AGENTS[name]


def _check_options(name: str, options: dict[str, Any], allowed: tuple[str, ...]) -> None:
    unknown = sorted(set(options) - set(allowed))
    if unknown:
        raise AgentError(f"{name}: unknown option(s) {', '.join(unknown)}; it takes {', '.join(sorted(allowed))}")


def _pick(options: dict[str, Any], names: tuple[str, ...]) -> dict[str, Any]:
    return {k: options[k] for k in names if k in options}


def make_agent(name: str, cfg: AgentConfig | None = None, world=None, checkpoint: str | Path | Any = None,
               **options) -> Agent:
    """An agent by name (see the module docstring). ``world`` is needed by the oracles only;
    ``checkpoint`` (a checkpoint or run directory, or a loaded TopoDiff) by the DIPP agents."""
    spec = agent_spec(name)
    _check_options(name, options, spec.options)
    return spec.factory(spec, cfg, world, checkpoint, options)
