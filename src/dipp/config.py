"""Typed configuration. Each paper hyperparameter lives here once, with the paper's value as the
default and a comment naming the section it comes from. Stages take the part they need.

Every config is a frozen dataclass that round-trips through plain dicts (``to_dict`` /
``from_dict``) so it can be stored beside data, checkpoints and results.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

T = TypeVar("T")


def to_dict(cfg: Any) -> dict[str, Any]:
    """A config as nested plain dicts (tuples become lists), for JSON/YAML."""
    return dataclasses.asdict(cfg)


def from_dict(cls: type[T], data: dict[str, Any]) -> T:
    """Build ``cls`` from a dict, recursing into nested config fields; unknown keys are an error."""
    known = {f.name: f for f in fields(cls)}  # type: ignore[arg-type]
    unknown = set(data) - set(known)
    if unknown:
        raise ValueError(f"{cls.__name__}: unknown field(s) {sorted(unknown)}")
    kwargs: dict[str, Any] = {}
    for name, value in data.items():
        default = getattr(cls(), name) if _has_defaults(cls) else None
        if dataclasses.is_dataclass(default) and isinstance(value, dict):
            kwargs[name] = from_dict(type(default), value)
        elif isinstance(default, tuple) and isinstance(value, list):
            kwargs[name] = tuple(tuple(v) if isinstance(v, list) else v for v in value)
        else:
            kwargs[name] = value
    return cls(**kwargs)


def _has_defaults(cls: type) -> bool:
    try:
        cls()
        return True
    except TypeError:
        return False


# --------------------------------------------------------------------------------------------- sim
@dataclass(frozen=True)
class SensorConfig:
    """The egocentric RGB-D + semantic camera (paper Sec. III; Habitat ObjectNav challenge 2021)."""

    width: int = 160  # fast default; 640 x 480 is Habitat's
    height: int = 120
    hfov_deg: float = 79.0  # Habitat ObjectNav camera
    camera_height: float = 0.88  # metres above the floor
    min_depth: float = 0.5  # depth clipped to [min_depth, max_depth] metres
    max_depth: float = 5.0
    seg_noise: bool = False  # ground-truth segmentation unless asked for a detector-like one
    seg_miss_prob: float = 0.1  # per instance and frame: the detector misses it
    seg_confusion_prob: float = 0.05  # per instance and frame: labelled as another category
    seg_erode_px: int = 1  # object masks shrink by this many pixels


@dataclass(frozen=True)
class TaskConfig:
    """The ObjectNav task (paper Sec. III and V-C)."""

    forward_step: float = 0.25  # metres per MOVE_FORWARD
    turn_angle_deg: float = 30.0  # degrees per TURN_LEFT / TURN_RIGHT
    max_steps: int = 500  # episode step limit T
    success_distance: float = 1.0  # metres, geodesic, to the nearest goal instance surface
    agent_radius: float = 0.18  # metres (Habitat's LoCoBot-sized cylinder)
    odometry_noise: bool = False  # ground-truth pose by default
    odom_trans_std: float = 0.025  # metres of pose drift per forward step (std)
    odom_rot_std_deg: float = 1.0  # degrees of heading drift per action (std)


@dataclass(frozen=True)
class GridConfig:
    """Top-down grids: the navigable grid, complete maps and the agent's map (DESIGN.md)."""

    resolution: float = 0.05  # metres per cell (SemExp/PONI maps, paper Sec. IV-D-a)
    map_size_cells: int = 480  # agent's global map side: 480 x 5 cm = 24 m (SemExp on Gibson)
    category_min_points: int = 1  # per cell, points of a category needed to mark it (noise gate)
    obstacle_min_height: float = 0.25  # points from this height up are obstacles (SemExp)
    obstacle_max_height_margin: float = 0.12  # ... up to camera height + this margin

    @property
    def map_size_m(self) -> float:
        return self.map_size_cells * self.resolution


@dataclass(frozen=True)
class SimConfig:
    sensor: SensorConfig = field(default_factory=SensorConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    grid: GridConfig = field(default_factory=GridConfig)

    @property
    def turn_angle(self) -> float:
        return math.radians(self.task.turn_angle_deg)
