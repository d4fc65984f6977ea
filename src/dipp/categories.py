"""The one list of object categories; every map channel, sensor id and goal index refers to it.

The 6 ObjectNav goal classes come first in the paper's order (Sec. V-A), then the other
PONI/SemExp map categories. Obstacle-only kinds are furniture that blocks the way and is seen by
the depth sensor but has no semantic channel (its semantic id is NO_CATEGORY).
"""

from __future__ import annotations

import numpy as np

GOAL_CATEGORIES: tuple[str, ...] = ("chair", "couch", "potted_plant", "bed", "toilet", "tv")
OTHER_CATEGORIES: tuple[str, ...] = (
    "dining_table", "oven", "sink", "refrigerator", "book", "clock", "vase", "cup", "bottle",
)
CATEGORIES: tuple[str, ...] = GOAL_CATEGORIES + OTHER_CATEGORIES
NUM_CATEGORIES = len(CATEGORIES)
NUM_GOALS = len(GOAL_CATEGORIES)

OBSTACLE_KINDS: tuple[str, ...] = (
    "desk", "shelf", "cabinet", "bathtub", "wardrobe", "counter", "nightstand", "coffee_table",
    "dresser", "stove", "washing_machine", "armchair_base",
)

ROOM_TYPES: tuple[str, ...] = (
    "living_room", "kitchen", "dining_room", "bedroom", "bathroom", "hallway", "office",
)
#: The classes of a room-type raster (the layout a model imagines): "outside" every room (beyond the
#: house or on a wall line), then ROOM_TYPES. A raster cell holds the class index (uint8), or
#: ROOM_UNKNOWN where the scene has no rooms to read (an imported mesh).
ROOM_CLASSES: tuple[str, ...] = ("outside",) + ROOM_TYPES
NUM_ROOM_CLASSES = len(ROOM_CLASSES)
ROOM_OUTSIDE = 0
ROOM_UNKNOWN = 255

#: semantic/instance id of pixels and cells that belong to no category (floor, walls, obstacle kinds)
NO_CATEGORY = -1

_INDEX = {name: i for i, name in enumerate(CATEGORIES)}


def category_index(name: str) -> int:
    """Index of a semantic category in CATEGORIES; raises KeyError naming the valid ones."""
    try:
        return _INDEX[name]
    except KeyError:
        raise KeyError(f"unknown category {name!r}; expected one of {', '.join(CATEGORIES)}") from None


def goal_index(name: str) -> int:
    """Index of a goal category (0..5); raises KeyError for a non-goal name."""
    if name not in GOAL_CATEGORIES:
        raise KeyError(f"{name!r} is not a goal category; expected one of {', '.join(GOAL_CATEGORIES)}")
    return _INDEX[name]


def is_known_kind(name: str) -> bool:
    return name in _INDEX or name in OBSTACLE_KINDS

#: Channel layout of every top-down semantic map (the mapper's m_t and the simulator's complete map):
#: four structural channels, then one per category in CATEGORIES order.
STRUCTURAL_CHANNELS: tuple[str, ...] = ("obstacle", "explored", "current_location", "past_locations")
MAP_CHANNELS: tuple[str, ...] = STRUCTURAL_CHANNELS + CATEGORIES
NUM_MAP_CHANNELS = len(MAP_CHANNELS)
CH_OBSTACLE, CH_EXPLORED, CH_CURRENT, CH_PAST = 0, 1, 2, 3
CH_FIRST_CATEGORY = len(STRUCTURAL_CHANNELS)


def goal_on_map(map_, goal: int) -> bool:
    """Whether goal ``goal``'s category is marked anywhere on a (C, H, W) map: the split of every
    model-quality figure, and what TrainConfig.off_map_weight draws by."""
    return bool(np.asarray(map_)[category_channel(int(goal))].max() > 0)


def category_channel(category: int | str) -> int:
    """Map channel of a category (by name or CATEGORIES index)."""
    idx = category_index(category) if isinstance(category, str) else int(category)
    if not 0 <= idx < NUM_CATEGORIES:
        raise KeyError(f"category index {idx} out of range 0..{NUM_CATEGORIES - 1}")
    return CH_FIRST_CATEGORY + idx
