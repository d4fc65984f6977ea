"""ObjectNav agents behind one interface: ``reset(episode)``, ``act(observation) -> action``.
``make_agent(name, ...)`` builds any of ``AGENT_NAMES``."""

from dipp.agents.registry import AGENT_NAMES, AgentError, make_agent

__all__ = ["AGENT_NAMES", "AgentError", "make_agent"]
