"""Colours shared by every picture: one per category and room type (RGB in 0..1)."""

from __future__ import annotations

from matplotlib import colormaps

from dipp.categories import CATEGORIES, ROOM_TYPES

_tab20 = colormaps["tab20"].colors
CATEGORY_COLORS: dict[str, tuple[float, float, float]] = {
    name: tuple(_tab20[(2 * i) % 20 if i < 10 else (2 * (i - 10) + 1) % 20]) for i, name in enumerate(CATEGORIES)
}
OBSTACLE_COLOR = (0.55, 0.5, 0.45)
WALL_COLOR = (0.15, 0.15, 0.15)
ROOM_COLORS: dict[str, tuple[float, float, float]] = {
    "living_room": (0.98, 0.94, 0.85), "kitchen": (0.93, 0.97, 0.88), "dining_room": (0.97, 0.9, 0.9),
    "bedroom": (0.9, 0.92, 0.98), "bathroom": (0.86, 0.96, 0.97), "hallway": (0.94, 0.94, 0.94),
    "office": (0.96, 0.92, 0.97),
}
assert set(ROOM_COLORS) == set(ROOM_TYPES)


def category_color(name: str) -> tuple[float, float, float]:
    return CATEGORY_COLORS.get(name, OBSTACLE_COLOR)
