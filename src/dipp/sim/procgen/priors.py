"""The numbers the houses are drawn from: room types and areas, corridor widths, which room opens
onto which, open-plan odds, the sizes of the furniture and of the small objects (docs/houses.md
says where each piece goes)."""

from __future__ import annotations

from dataclasses import dataclass

U = 0.05  # metres per layout unit: every wall coordinate is a whole number of units

PUBLIC = ("living_room", "kitchen", "dining_room")
PRIVATE = ("bedroom", "bathroom", "office")
LAYOUTS = ("end", "side", "split", "compact", "wings")


@dataclass(frozen=True)
class RoomPrior:
    area: tuple[float, float]  # target area range, m²
    limits: tuple[float, float]  # accepted area after layout, m²
    min_side: float  # m


ROOM_PRIORS: dict[str, RoomPrior] = {
    "living_room": RoomPrior((14.0, 24.0), (12.0, 45.0), 3.2),
    "kitchen": RoomPrior((7.0, 12.0), (5.0, 24.0), 2.2),
    "dining_room": RoomPrior((9.0, 15.0), (7.0, 22.0), 2.7),
    "bedroom": RoomPrior((9.0, 14.0), (9.0, 20.0), 2.7),
    "bathroom": RoomPrior((3.5, 6.5), (2.8, 10.0), 1.6),
    "office": RoomPrior((7.0, 11.0), (5.5, 15.0), 2.2),
}
MASTER_AREA = (12.0, 18.0)
ENSUITE_AREA = (3.5, 5.0)
HALL_WIDTH = (1.1, 1.5)
WINGS_HALL_WIDTH = (1.45, 1.8)  # a wing's corridor end is its only way in: wide enough for a door

# Which neighbour a room opens onto, by preference (the first type with a wall long enough wins).
OPENS_ONTO = {
    "bedroom": ("hallway", "living_room", "dining_room"),
    "bathroom": ("hallway", "living_room", "bedroom", "dining_room"),
    "office": ("hallway", "living_room", "dining_room", "bedroom", "kitchen"),
}
HALL_TO = ("living_room", "dining_room", "kitchen")
OPEN_PLAN_P = {
    frozenset(("living_room", "dining_room")): 0.6,
    frozenset(("kitchen", "dining_room")): 0.5,
    frozenset(("living_room", "kitchen")): 0.35,
}
SMALL_SIZES = {  # width, depth, height ranges; None depth = square footprint
    "book": ((0.15, 0.25), (0.11, 0.18), (0.03, 0.06)),
    "clock": ((0.15, 0.3), (0.06, 0.12), (0.15, 0.3)),
    "vase": ((0.1, 0.2), None, (0.2, 0.4)),
    "cup": ((0.07, 0.09), None, (0.08, 0.11)),
    "bottle": ((0.06, 0.09), None, (0.2, 0.32)),
}
SMALL_CATEGORIES = tuple(SMALL_SIZES)

Rect = tuple[int, int, int, int]  # x0, y0, x1, y1 in layout units
Box = tuple[float, float, float, float]  # x0, y0, x1, y1 in metres


Range = tuple[float, float]


@dataclass(frozen=True)
class PieceSize:
    """A piece of furniture's [width, depth, height] in metres: a range is drawn uniformly, a number
    is fixed; no depth means a square footprint."""

    width: Range | float
    depth: Range | float | None
    height: Range | float


COUNTER_HEIGHT: Range = (0.86, 0.92)  # one worktop height for a kitchen's counter run

#: Sizes by piece (the category a piece becomes is chosen where it is placed, furnishing.py).
FURNITURE: dict[str, PieceSize] = {
    # bedroom
    "double_bed": PieceSize((1.4, 1.8), (1.95, 2.1), (0.45, 0.65)),
    "single_bed": PieceSize((0.9, 1.0), (1.95, 2.1), (0.45, 0.65)),
    "nightstand": PieceSize((0.4, 0.5), (0.35, 0.45), (0.45, 0.6)),
    "wardrobe": PieceSize((1.0, 2.0), (0.55, 0.65), (1.9, 2.2)),
    "dresser": PieceSize((0.8, 1.4), (0.42, 0.5), (0.75, 1.0)),
    "desk": PieceSize((1.0, 1.6), (0.55, 0.75), (0.72, 0.76)),
    "desk_chair": PieceSize((0.5, 0.62), (0.5, 0.62), (0.85, 1.1)),
    # bathroom
    "bathtub": PieceSize((1.5, 1.75), (0.7, 0.8), (0.5, 0.6)),
    "toilet": PieceSize((0.36, 0.42), (0.62, 0.72), (0.72, 0.8)),
    "vanity": PieceSize((0.5, 0.8), (0.42, 0.52), (0.82, 0.9)),  # the bathroom sink
    "washing_machine": PieceSize(0.6, 0.6, 0.85),
    "bathroom_cabinet": PieceSize((0.4, 0.6), (0.3, 0.4), (0.6, 0.9)),
    "bathroom_plant": PieceSize((0.3, 0.6), None, (0.4, 1.0)),
    # kitchen: the modules of the counter run share one worktop height, COUNTER_HEIGHT
    "refrigerator": PieceSize((0.6, 0.8), (0.65, 0.75), (1.7, 2.0)),
    "kitchen_sink": PieceSize((0.6, 0.9), 0.6, COUNTER_HEIGHT),
    "oven": PieceSize(0.6, 0.6, COUNTER_HEIGHT),
    "counter": PieceSize((0.4, 1.2), 0.6, COUNTER_HEIGHT),
    # dining
    "dining_table": PieceSize((1.2, 2.0), (0.8, 1.0), (0.73, 0.77)),
    "eating_table": PieceSize((0.8, 1.2), (0.7, 0.85), (0.73, 0.77)),  # the small table outside a dining room
    "dining_chair": PieceSize((0.42, 0.5), (0.42, 0.52), (0.85, 1.0)),
    "sideboard": PieceSize((1.0, 1.6), (0.4, 0.5), (0.75, 0.9)),
    # living room
    "couch": PieceSize((1.8, 2.4), (0.85, 1.0), (0.75, 0.9)),
    "coffee_table": PieceSize((0.9, 1.3), (0.5, 0.7), (0.38, 0.46)),  # at most as wide as the couch
    "armchair": PieceSize((0.7, 0.85), None, (0.8, 0.95)),
    "tv_cabinet": PieceSize((1.2, 1.8), (0.4, 0.5), (0.45, 0.6)),
    "tv": PieceSize((0.9, 1.45), (0.06, 0.12), (0.55, 0.85)),  # at most as wide as its cabinet
    "shelf": PieceSize((0.6, 1.2), (0.3, 0.4), (0.8, 2.0)),
    # office and hallway
    "office_cabinet": PieceSize((0.4, 0.8), (0.4, 0.5), (0.6, 1.0)),
    "hall_cabinet": PieceSize((0.6, 1.2), (0.3, 0.4), (0.8, 1.1)),
    "hall_plant": PieceSize((0.3, 0.4), None, (0.4, 1.2)),
    # anywhere
    "potted_plant": PieceSize((0.3, 0.6), None, (0.4, 1.6)),
    "wall_clutter": PieceSize((0.4, 1.2), (0.3, 0.55), (0.5, 1.4)),  # low cabinets and shelves
    "standing_clutter": PieceSize((0.35, 0.7), (0.35, 0.6), (0.4, 0.8)),  # chests, baskets, side tables
    "low_clutter": PieceSize((0.35, 0.9), (0.3, 0.6), (0.08, 0.2)),  # footstools, cushions: under the mapper's band
}
