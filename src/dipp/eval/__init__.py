"""Evaluation: metrics, the episode runner, result files and tables."""

from dipp.eval.runner import evaluate, load_records, summarize
from dipp.eval.workers import scene_nodes

__all__ = ["evaluate", "load_records", "scene_nodes", "summarize"]
