"""The ObjectNav actions (Habitat's ids), defined once for the simulator, the planners and the agents."""

from __future__ import annotations

from enum import IntEnum


class Action(IntEnum):
    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3


STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = Action
ACTION_NAMES = tuple(a.name for a in Action)
