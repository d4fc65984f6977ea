"""Waypoint selection (hierarchical over the graph, or reactive fusion) and the FMM local planner
(paper Sec. IV-D-c)."""

from dipp.planning.fmm_local import MOVE_FORWARD, STOP, TURN_LEFT, TURN_RIGHT, FMMLocalPlanner, LocalPlan
from dipp.planning.hierarchical import (
    GoalEstimate,
    HierarchicalPlanner,
    Subgoal,
    goal_location,
    goal_mask,
    should_replan,
)
from dipp.planning.reactive import ReactivePlanner, Waypoint, fuse_potentials

__all__ = [
    "MOVE_FORWARD", "STOP", "TURN_LEFT", "TURN_RIGHT", "FMMLocalPlanner", "GoalEstimate", "HierarchicalPlanner",
    "LocalPlan", "ReactivePlanner", "Subgoal", "Waypoint", "fuse_potentials", "goal_location", "goal_mask",
    "should_replan",
]
