"""Configs of the embedded simulator: the sensor, the detector model, the task, the grids, the
procedural houses and the shipped benchmarks."""

from __future__ import annotations

import math
from dataclasses import dataclass, field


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
class PerceptionConfig:
    """A learned detector's errors on real scans, applied to the ground-truth segmentation
    (``dipp.sim.perception``; docs/perception.md says where the numbers come from). Off by default;
    the val-v2 benchmark turns it on. Not in the paper, which uses a trained detector on Gibson."""

    enabled: bool = False
    # Recall of a visible instance: recall_max x s² / (s² + size_half_px²) x (the distance term), s =
    # the square root of its visible pixels at a 640-pixel-wide image (small and far-off objects
    # are found less often)
    recall_max: float = 0.85
    size_half_px: float = 40.0
    distance_free_m: float = 0.5  # no loss of recall up to this range ...
    # ... then recall falls as exp(-(d - free) / scale); the scale sets how near a goal must be to be
    # reported, and was chosen so that FBE's SR on val-v2 lands at Gibson's (docs/perception.md)
    distance_scale_m: float = 0.75
    # Temporal flicker: each instance keeps its detection draw from frame to frame and redraws it
    # with this probability per frame (1: independent frames; the per-frame recall is unchanged)
    redraw_prob: float = 0.35
    # Look-alike confusion among goal categories (chair / couch / bed): per instance and episode
    confusion_prob: float = 0.02
    # False positives: a look-alike that is no goal (a tv cabinet or an oven as a tv, a sink as a
    # toilet, a vase as a plant, ...; see dipp.sim.perception.LOOKALIKES) is, per instance and
    # episode, taken for that goal with this probability
    false_positive_prob: float = 0.02
    fp_min_pixels: int = 30  # a look-alike needs this many pixels (at 160 x 120) to be mistaken at all
    # Masks: each detection's mask grows (bleeds into its surroundings) or shrinks at its edge by
    # mask_edge_px pixels, either with p 0.5
    mask_edge_px: int = 1

    def __post_init__(self) -> None:
        for name in ("recall_max", "redraw_prob", "confusion_prob", "false_positive_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"PerceptionConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("size_half_px", "distance_free_m", "distance_scale_m"):
            if not getattr(self, name) >= 0 or (name == "distance_scale_m" and not getattr(self, name) > 0):
                raise ValueError(f"PerceptionConfig.{name} must be >= 0 (scale > 0), got {getattr(self, name)!r}")
        if self.mask_edge_px < 0 or self.fp_min_pixels < 0:
            raise ValueError("PerceptionConfig.mask_edge_px and fp_min_pixels must be >= 0")

    @classmethod
    def detector(cls) -> PerceptionConfig:
        """The val-v2 benchmark's detector."""
        return cls(enabled=True)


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
    """Top-down grids: the navigable grid, complete maps and the agent's map (README, Conventions)."""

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


# ----------------------------------------------------------------------------------------- procgen
@dataclass(frozen=True)
class ProcgenConfig:
    """Procedural houses (``dipp scenes generate``); the priors themselves are documented
    in ``dipp.sim.procgen``."""

    min_rooms: int = 3  # hallways count as rooms
    max_rooms: int = 14
    min_area: float = 40.0  # m², sum of the room polygons
    max_area: float = 450.0  # Gibson's largest ObjectNav floor measures ~435 m²
    max_extent: float = 30.0  # m, longer side of the house's bounding box, walls included (the agent map holds 2x)
    wall_height: float = 2.5
    wall_thickness: float = 0.1
    min_door_width: float = 0.8  # m; an agent of radius 0.18 m passes with room to spare
    door_corner_margin: float = 0.3  # m of wall kept between a door's edge and the wall's end
    door_clearance: float = 0.6  # m in front of each door, on both sides, kept free of furniture
    wall_gap: float = 0.03  # m between furniture backs and the wall face
    furniture_density: float = 1.2  # multiplies the probability of every optional piece
    agent_radius: float = TaskConfig().agent_radius  # m, radius of the navigable-grid connectivity check
    max_layout_attempts: int = 200  # floor plans tried before giving up on a seed
    max_furnish_attempts: int = 16  # furnishing rounds per floor plan (the later half: required pieces only)
    # The size distribution (defaults: matched to Gibson's per-floor areas, see dipp.sim.stats.GIBSON;
    # ``v1()`` is the distribution of the val-v1 benchmark). Each house scales all its room areas by
    # one factor drawn uniformly from size_scale, or with p scale_tail_p from scale_tail (the long
    # tail of large houses).
    size_scale: tuple[float, float] = (0.9, 1.55)
    scale_tail_p: float = 0.25
    scale_tail: tuple[float, float] = (2.1, 3.4)
    bedroom_probs: tuple[float, ...] = (0.04, 0.16, 0.28, 0.26, 0.17, 0.09)  # P(0..5 bedrooms)
    side_depth: tuple[float, float] = (3.0, 5.2)  # m, depth of the private rooms from the corridor
    room_limit_scale: float = 2.0  # multiplies every room type's accepted maximum area
    wings_p: float = 0.5  # a second private wing beyond the public zone (H, T, U footprints), >= 4 private rooms
    loop_door_p: float = 0.3  # per touching room pair left without a door: a second way round (loops)
    clutter: float = 1.0  # mean extra pieces per room (cabinets, shelves, boxes) that narrow its free space
    # mean low pieces per room (footstools, floor cushions, toy boxes) under GridConfig.obstacle_min_height:
    # they block the agent and the mapper never sees them (the agents' stall handling, docs/agents.md)
    low_obstacles: float = 0.0
    chair_keeps_doors: bool = True  # a desk's chair also keeps out of door fronts (v1: only of other pieces)

    def __post_init__(self) -> None:
        if not 3 <= self.min_rooms <= self.max_rooms:
            raise ValueError(f"ProcgenConfig: need 3 <= min_rooms <= max_rooms (a house has at least a living "
                             f"room, a kitchen and a bathroom), got {self.min_rooms}..{self.max_rooms}")
        if not 0 < self.min_area < self.max_area:
            raise ValueError(f"ProcgenConfig: need 0 < min_area < max_area, got {self.min_area}..{self.max_area}")
        for name in ("max_extent", "wall_height", "wall_thickness", "min_door_width", "door_clearance",
                     "agent_radius", "max_layout_attempts", "max_furnish_attempts", "room_limit_scale"):
            if not getattr(self, name) > 0:
                raise ValueError(f"ProcgenConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("door_corner_margin", "wall_gap", "furniture_density", "clutter", "low_obstacles"):
            if getattr(self, name) < 0:
                raise ValueError(f"ProcgenConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        for name in ("scale_tail_p", "wings_p", "loop_door_p"):
            if not 0 <= getattr(self, name) <= 1:
                raise ValueError(f"ProcgenConfig.{name} must be in [0, 1], got {getattr(self, name)!r}")
        for name in ("size_scale", "scale_tail", "side_depth"):
            lo, hi = getattr(self, name)
            if not 0 < lo <= hi:
                raise ValueError(f"ProcgenConfig.{name} must be a range 0 < lo <= hi, got {getattr(self, name)!r}")
        if len(self.bedroom_probs) != 6 or min(self.bedroom_probs) < 0 or abs(sum(self.bedroom_probs) - 1) > 1e-6:
            raise ValueError(f"ProcgenConfig.bedroom_probs must be 6 probabilities (0..5 bedrooms) summing to 1, "
                             f"got {self.bedroom_probs!r}")

        if self.wall_height < 2.2:
            raise ValueError(f"ProcgenConfig.wall_height must be >= 2.2 m (doors, wardrobes), got {self.wall_height}")
        if 2 * self.agent_radius >= self.min_door_width - self.wall_thickness:
            raise ValueError(f"ProcgenConfig: doors of {self.min_door_width} m (less the wall ends) do not let "
                             f"an agent of radius {self.agent_radius} m through")

    @classmethod
    def v1(cls) -> ProcgenConfig:
        """The distribution of the val-v1 benchmark: smaller, narrower in spread (per-floor area median
        97 m², p90 114), rectangles with a corridor, no loops or clutter."""
        return cls(max_rooms=12, max_area=250.0, max_extent=24.0, size_scale=(0.85, 1.5), scale_tail_p=0.0,
                   scale_tail=(1.5, 1.5), bedroom_probs=(0.05, 0.20, 0.30, 0.25, 0.14, 0.06), side_depth=(3.0, 4.2),
                   room_limit_scale=1.0, wings_p=0.0, loop_door_p=0.0, clutter=0.0, furniture_density=1.0,
                   chair_keeps_doors=False)

    @classmethod
    def low_obstacles_preset(cls) -> ProcgenConfig:
        """Gibson-sized houses with more loops (two ways between more rooms) and low pieces the mapper
        cannot see: where an agent that stalls or wanders shows it."""
        return cls(loop_door_p=0.8, low_obstacles=1.5)

    @classmethod
    def preset(cls, name: str) -> ProcgenConfig:
        """By name: "gibson" (the defaults), "v1" or "low-obstacles"."""
        if name not in PROCGEN_PRESETS:
            raise ValueError(f"unknown house preset {name!r}; expected one of {', '.join(PROCGEN_PRESETS)}")
        return {"gibson": cls, "v1": cls.v1, "low-obstacles": cls.low_obstacles_preset}[name]()


PROCGEN_PRESETS = ("gibson", "v1", "low-obstacles")


# --------------------------------------------------------------------------------------- benchmark
@dataclass(frozen=True)
class BenchmarkConfig:
    """The embedded val benchmark (the paper's Gibson val set has 1000 episodes in 5 houses,
    Sec. V-A): held-out procedural houses and episodes balanced over the six goals."""

    name: str = "val-v1"  # bump when anything below or the generator changes
    houses: int = 24  # >= 20 held-out houses
    per_category: int = 36  # 6 x 36 = 216 episodes (>= 200)
    seed: int = 1000  # house and episode seed; training sets use other seeds (0 by default)
    min_distance: float = 1.0  # geodesic start-to-zone distance bounds, metres (Habitat's ObjectNav)
    max_distance: float = 30.0
    demo_episodes_per_category: int = 1  # the bundled demo set: the first episode(s) of each goal
    # added with val-v2 (a manifest leaves them out at these, val-v1's, values):
    houses_preset: str = "v1"  # ProcgenConfig.preset of the houses
    map_size_cells: int = 480  # the agent map the starts are chosen for (the whole house fits in it)
    perception: bool = False  # dipp eval applies the detector model (PerceptionConfig.detector())
    odometry_noise: bool = False  # dipp eval applies TaskConfig's odometry noise
    hidden_goal: bool = False  # no goal instance in view from the start, whichever way the agent turns

    def __post_init__(self) -> None:
        if self.houses < 1 or self.per_category < 1 or self.demo_episodes_per_category < 0:
            raise ValueError(f"BenchmarkConfig: houses, per_category must be >= 1 ({self.houses}, {self.per_category})")
        if self.houses_preset not in PROCGEN_PRESETS:
            raise ValueError(f"BenchmarkConfig.houses_preset must be one of {PROCGEN_PRESETS}, got "
                             f"{self.houses_preset!r}")
        if self.map_size_cells < 1:
            raise ValueError(f"BenchmarkConfig.map_size_cells must be >= 1, got {self.map_size_cells}")

    @classmethod
    def v1(cls) -> BenchmarkConfig:
        return cls()

    @classmethod
    def v2(cls) -> BenchmarkConfig:
        """val-v2: Gibson-sized houses (ProcgenConfig's defaults) of a seed of its own, 60 episodes per
        goal, the goal out of sight at the start, a 60 m agent map (twice the largest house) and the
        detector model."""
        return cls(name="val-v2", houses=48, per_category=60, seed=2000, houses_preset="gibson",
                   map_size_cells=1200, perception=True, hidden_goal=True)

    @classmethod
    def version(cls, v: str) -> BenchmarkConfig:
        """By version: "v1" or "v2"."""
        if v not in BENCHMARK_VERSIONS:
            raise ValueError(f"unknown benchmark version {v!r}; expected one of {', '.join(BENCHMARK_VERSIONS)}")
        return cls.v1() if v == "v1" else cls.v2()


BENCHMARK_VERSIONS = ("v1", "v2")


# --------------------------------------------------------------------------------- lifelong benchmark
@dataclass(frozen=True)
class LifelongConfig:
    """Lifelong sequences on a benchmark's houses: several goals in a row in one house, no reset
    between them (GOAT-Bench's setting: 5-10 goals per sequence)."""

    name: str = "val-v2-lifelong"  # bump when anything below or the generator changes
    source: str = "v2"  # the benchmark whose houses, agent map and detector settings the sequences take
    per_scene: int = 3  # 48 val-v2 houses x 3 = 144 sequences (>= 100 for intervals a few points wide)
    min_goals: int = 5  # goals per sequence, drawn evenly in [min_goals, max_goals] (GOAT-Bench's 5-10)
    max_goals: int = 10
    seed: int = 2800  # its own seed: val-v2's episodes use 2000, training 0
    min_distance: float = 1.0  # geodesic bounds of each goal from where the previous one is reached (metres)
    max_distance: float = 30.0

    def __post_init__(self) -> None:
        if self.source not in BENCHMARK_VERSIONS:
            raise ValueError(f"LifelongConfig.source must be one of {BENCHMARK_VERSIONS}, got {self.source!r}")
        if self.per_scene < 1:
            raise ValueError(f"LifelongConfig.per_scene must be >= 1, got {self.per_scene}")
        if not 1 <= self.min_goals <= self.max_goals:
            raise ValueError(f"LifelongConfig: goals must be 1 <= min_goals <= max_goals, got {self.min_goals}.."
                             f"{self.max_goals}")
        if not 0 < self.min_distance <= self.max_distance:
            raise ValueError(f"LifelongConfig: distances must be 0 < min <= max, got {self.min_distance}.."
                             f"{self.max_distance}")
