"""The agent's top-down semantic map (what ``SemanticMapper`` builds): channels, placement, the
trail of poses, and its file (``dipp-map/1``, a compressed .npz)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dipp.categories import CH_EXPLORED, CH_OBSTACLE, CH_PAST, MAP_CHANNELS, category_channel
from dipp.geometry.grid import GridSpec

MAP_FORMAT = "dipp-map/1"


class MapBoundsError(ValueError):
    """A pose that lies outside the agent's map (with ``on_exit="error"``)."""


@dataclass(eq=False)
class SemanticMap:
    """One agent's top-down semantic map: (C, H, W) uint8 of 0/1, its placement and the trail."""

    data: np.ndarray  # (NUM_MAP_CHANNELS, rows, cols) uint8; channel order MAP_CHANNELS
    spec: GridSpec
    trail: list[tuple[float, float, float]] = field(default_factory=list)  # poses given to update, in order
    dropped_points: int = 0  # points that fell outside the map, all updates together

    def channel(self, which: int | str) -> np.ndarray:
        """One channel (rows, cols) as a view, by index or MAP_CHANNELS name."""
        idx = MAP_CHANNELS.index(which) if isinstance(which, str) else int(which)
        return self.data[idx]

    @property
    def obstacle(self) -> np.ndarray:
        return self.data[CH_OBSTACLE].astype(bool)

    @property
    def explored(self) -> np.ndarray:
        return self.data[CH_EXPLORED].astype(bool)

    @property
    def past_locations(self) -> np.ndarray:
        return self.data[CH_PAST].astype(bool)

    def category(self, category: int | str) -> np.ndarray:
        """Boolean mask of a category's cells (by CATEGORIES index or name)."""
        return self.data[category_channel(category)].astype(bool)

    @property
    def pose(self) -> tuple[float, float, float] | None:
        return self.trail[-1] if self.trail else None

    def agent_cell(self) -> tuple[int, int]:
        if not self.trail:
            raise ValueError("the map has no pose yet")
        r, c = self.spec.world_to_cell(self.trail[-1][:2])
        return int(r), int(c)

    def as_float(self) -> np.ndarray:
        """The map as float32 in [0, 1], the model's input layout."""
        return self.data.astype(np.float32)

    def copy(self) -> SemanticMap:
        return SemanticMap(self.data.copy(), self.spec, list(self.trail), self.dropped_points)

    def save(self, path: str | Path) -> None:
        """Write the map as a compressed .npz (data, spec, trail, format tag)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez_compressed(tmp, format=np.array(MAP_FORMAT), data=self.data,
                            origin=np.array(self.spec.origin), resolution=np.array(self.spec.resolution),
                            trail=np.asarray(self.trail, dtype=np.float64).reshape(-1, 3),
                            channels=np.array(MAP_CHANNELS), dropped_points=np.array(self.dropped_points))
        tmp.replace(path)  # write then rename: a killed writer leaves no half file

    @staticmethod
    def load(path: str | Path) -> SemanticMap:
        with np.load(Path(path)) as z:
            if str(z["format"]) != MAP_FORMAT:
                raise ValueError(f"{path}: not a {MAP_FORMAT} file (format {z['format']!r})")
            if tuple(str(c) for c in z["channels"]) != MAP_CHANNELS:
                raise ValueError(f"{path}: channel layout differs from dipp.categories.MAP_CHANNELS")
            data = z["data"]
            spec = GridSpec(tuple(float(v) for v in z["origin"]), float(z["resolution"]),  # type: ignore[arg-type]
                            tuple(data.shape[1:]))  # type: ignore[arg-type]
            trail = [tuple(float(v) for v in p) for p in z["trail"]]
            return SemanticMap(data, spec, trail, int(z["dropped_points"]))  # type: ignore[arg-type]
