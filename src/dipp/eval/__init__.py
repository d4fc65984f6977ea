"""Evaluation: metrics, the episode runner, result files and tables."""
