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
    distance_scale_m: float = 1.25  # ... then recall falls as exp(-(d - free) / scale)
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


# ------------------------------------------------------------------------------ model and training
# (imported here so the model's defaults follow the one category list)
from dipp.categories import NUM_GOALS, NUM_MAP_CHANNELS  # noqa: E402


@dataclass(frozen=True)
class ModelConfig:
    """Topo-Diff's architecture (paper Sec. IV-C-1, V-C). The defaults are the GPU-sized ``paper``
    preset; ``cpu()`` is the recipe for 2-core machines (docs/model-recipe.md)."""

    input_size: int = 128  # model grid side in cells; maps and targets are resized to it (not in the paper)
    map_extent_m: float = 24.0  # metres the grid spans: 480 cells x 5 cm (GridConfig); sets metres per cell
    map_channels: int = NUM_MAP_CHANNELS  # ResNet-18 input = the semantic map m_t's channels (Sec. IV-C-1)
    field_channels: int = 2  # x_t = [U_topo,t, U_nav,t] (Sec. IV-C-1)
    num_goals: int = NUM_GOALS  # 6 Gibson ObjectNav goals (Sec. V-A); index num_goals is the null token
    # UNet2DConditionModel with cross-attention (Sec. V-C, ref. [29]); the paper gives no sizes
    block_out_channels: tuple[int, ...] = (128, 256, 512, 512)
    cross_attention_levels: tuple[bool, ...] = (False, False, True, True)  # attention on coarse levels only
    layers_per_block: int = 2
    norm_num_groups: int = 32
    attention_heads: int = 8
    cross_attention_dim: int = 512
    context_tokens: int = 4  # the MLP's output is split into this many cross-attention tokens
    # condition: ResNet-18 map encoder + goal embedding -> MLP (Sec. IV-C-1)
    encoder_widths: tuple[int, ...] = (64, 128, 256, 512)  # ResNet-18's four stages
    encoder_norm: str = "group"  # GroupNorm: no train/eval gap at small per-GPU batches; "batch" = original
    encoder_pool: int = 4  # final feature map pooled to pool x pool before the fc: keeps where rooms are
    map_feature_dim: int = 512  # the map feature vector
    goal_embed_dim: int = 128  # learned goal embedding (6 goals + null token)
    context_hidden_dim: int = 1024  # hidden width of the context MLP
    # not in the paper, whose map reaches the UNet only through the cross-attention context (Sec.
    # IV-C-1): also stack the map, resized to the grid, onto x_t as input channels, so where the walls
    # are need not squeeze through a feature vector (an option for short CPU runs; off in the presets)
    map_concat: bool = False
    # not in the paper either: six goal one-hot planes (all zero for the null token) stacked onto x_t,
    # so that where the goal's marks are on the map meets which goal is asked for at every cell
    # (image-to-image conditioning, as Palette / SR3 condition on their source image)
    goal_planes: bool = False

    def __post_init__(self) -> None:
        for name in ("input_size", "norm_num_groups", "attention_heads"):  # divisors below and in the UNet
            if not getattr(self, name) >= 1:
                raise ValueError(f"ModelConfig: {name} must be a positive integer, got {getattr(self, name)!r}")
        if len(self.cross_attention_levels) != len(self.block_out_channels):
            raise ValueError("ModelConfig: cross_attention_levels needs one entry per block_out_channels level")
        if len(self.encoder_widths) != 4:
            raise ValueError("ModelConfig: encoder_widths needs the 4 stage widths of a ResNet-18")
        if any(c % self.norm_num_groups for c in self.block_out_channels):
            raise ValueError(f"ModelConfig: block_out_channels {self.block_out_channels} must be multiples "
                             f"of norm_num_groups={self.norm_num_groups}")
        if self.input_size % 2 ** (len(self.block_out_channels) - 1):
            raise ValueError(f"ModelConfig: input_size {self.input_size} must be divisible by "
                             f"{2 ** (len(self.block_out_channels) - 1)} (one halving per UNet level)")
        if self.encoder_norm not in ("batch", "group"):
            raise ValueError(f"ModelConfig: encoder_norm must be 'batch' or 'group', not {self.encoder_norm!r}")

    @property
    def metres_per_cell(self) -> float:
        return self.map_extent_m / self.input_size

    @property
    def unet_in_channels(self) -> int:
        """x_t's channels plus whatever is stacked onto it (map_concat, goal_planes)."""
        return (self.field_channels + (self.map_channels if self.map_concat else 0)
                + (self.num_goals if self.goal_planes else 0))

    @classmethod
    def paper(cls) -> ModelConfig:
        """GPU-sized: 128 x 128, channels (128, 256, 512, 512), 2 layers, cross-attention at 32 and 16."""
        return cls()

    @classmethod
    def cpu_paper(cls) -> ModelConfig:
        """The paper's layout (the map reaches the UNet through the ResNet vector and cross-attention
        only) at a 2-core CPU's size: 32 x 32 (0.75 m cells: the potentials are smooth and the planners
        work on the 5 cm map), channels (32, 64, 64), 1 layer, cross-attention only at the lowest level.
        One training step (batch 16, one thread) takes ~0.38 s against ~0.78 s at 48 x 48."""
        return cls(input_size=32, block_out_channels=(32, 64, 64), cross_attention_levels=(False, False, True),
                   layers_per_block=1, norm_num_groups=16, attention_heads=4, cross_attention_dim=64,
                   context_tokens=4, encoder_widths=(16, 32, 64, 128), encoder_pool=2, map_feature_dim=128,
                   goal_embed_dim=32, context_hidden_dim=256)

    @classmethod
    def cpu(cls) -> ModelConfig:
        """The recipe that learns on a CPU budget (docs/model-recipe.md has the ablation behind each
        choice): cpu_paper's UNet at 48 x 48 (0.5 m cells) with the map and the goal planes stacked
        onto its input; the ResNet vector and cross-attention stay, so the paper's path is still there."""
        return dataclasses.replace(cls.cpu_paper(), input_size=48, map_concat=True, goal_planes=True)


@dataclass(frozen=True)
class RegressorConfig:
    """The regression twin (not in the paper; PONI's approach on DIPP's targets): a plain convolutional
    UNet from the same inputs (map channels + six goal planes) to [U_topo, U_nav] in one forward pass,
    trained with MSE. It is the reference the diffusion model must beat and a baseline of its own."""

    input_size: int = 48  # model grid side in cells, as ModelConfig.input_size
    map_extent_m: float = 24.0  # metres the grid spans, as ModelConfig.map_extent_m
    map_channels: int = NUM_MAP_CHANNELS
    field_channels: int = 2  # [U_topo, U_nav]
    num_goals: int = NUM_GOALS  # goal planes; the null goal is all-zero planes
    widths: tuple[int, ...] = (32, 64, 128, 128)  # one level per width, halving the grid between levels
    norm_num_groups: int = 8

    def __post_init__(self) -> None:
        if not self.widths or any(w < 1 or w % self.norm_num_groups for w in self.widths):
            raise ValueError(f"RegressorConfig: widths {self.widths} must be positive multiples of "
                             f"norm_num_groups={self.norm_num_groups}")
        if self.input_size < 1 or self.input_size % 2 ** (len(self.widths) - 1):
            raise ValueError(f"RegressorConfig: input_size {self.input_size} must be divisible by "
                             f"{2 ** (len(self.widths) - 1)} (one halving per level)")

    @property
    def metres_per_cell(self) -> float:
        return self.map_extent_m / self.input_size


@dataclass(frozen=True)
class DiffusionConfig:
    """Noise schedule and sampling (paper Sec. IV-A, V-C). Training always uses the 1000-step schedule."""

    num_train_timesteps: int = 1000  # T = 1000 diffusion steps (Sec. V-C)
    beta_start: float = 1e-4  # linear beta schedule, beta_0 = 1e-4 (Sec. V-C)
    beta_end: float = 0.02  # ... beta_T = 0.02 (Sec. V-C)
    beta_schedule: str = "linear"  # (Sec. V-C)
    # the network predicts the added noise (Sec. IV-A, Eq. 2); or "sample" (x0) or "v_prediction" (not in the paper)
    prediction_type: str = "epsilon"
    guidance_scale: float = 7.5  # classifier-free guidance scale w (Sec. V-C)
    ddpm_steps: int = 500  # accelerated 500-step DDPM sampling used in all experiments (Sec. V-C, Fig. 4)
    fast_steps: int = 20  # default steps of DDIM / DPM-Solver++ (a <= 20-step fast solver, Fig. 4; not in the paper)
    timestep_spacing: str = "trailing"  # few-step samplers then start at t = T-1 (not in the paper)
    clip_sample: bool = True  # clip predicted x0 to [-1, 1], the fields' range (DDPM / DDIM)
    samples_per_decision: int = 1  # samples averaged into one decision's fields (one batched call; not in the paper)
    # the sampler a decision uses unless told otherwise (agents, dipp model quality): DPM-Solver++ at
    # fast_steps (the paper's 500-step DDPM is available as "ddpm"; Sec. V-C, Fig. 4)
    decision_sampler: str = "dpm++"

    def __post_init__(self) -> None:
        if self.prediction_type not in PREDICTION_TYPES:
            raise ValueError(f"DiffusionConfig.prediction_type must be one of {PREDICTION_TYPES}, got "
                             f"{self.prediction_type!r}")
        if self.samples_per_decision < 1:
            raise ValueError(f"DiffusionConfig.samples_per_decision must be >= 1, got {self.samples_per_decision}")
        if self.decision_sampler not in ("ddpm", "ddim", "dpm++"):
            raise ValueError(f"DiffusionConfig.decision_sampler must be ddpm, ddim or dpm++, got "
                             f"{self.decision_sampler!r}")

    @classmethod
    def cpu(cls) -> DiffusionConfig:
        """The CPU recipe's diffusion (docs/model-recipe.md): the network predicts x0 instead of the noise,
        and a decision is one DDIM step from pure noise without guidance (w = 1): the x0-predictor's
        estimate of E[x0 | map, goal]. On the recipe's first ablation that beat 5 and 20 steps, w = 3 and
        7.5, and the mean of 4 samples on every goal and correlation figure (RESULTS.md)."""
        return cls(prediction_type="sample", decision_sampler="ddim", fast_steps=1, guidance_scale=1.0)


PREDICTION_TYPES = ("epsilon", "sample", "v_prediction")  # diffusers' names


@dataclass(frozen=True)
class StageConfig:
    """One stage of the two-stage curriculum (paper Sec. IV-C-2)."""

    epochs: int
    lambda_topo: float  # weight of L_topo (Eq. 5)
    lambda_nav: float  # weight of L_nav (Eq. 5)
    goal_drop_prob: float  # probability the goal is replaced by the null token
    mask_nav: bool  # zero the nav channel of x_0


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation and the curriculum (paper Sec. IV-C-2, V-C); per-process batch and logging cadence
    are not in the paper."""

    # Stage 1: 200 epochs of topology pre-training; nav channel of x_0 zeroed, lambda_nav = 0, the goal
    # always the null token; the objective reduces to L_topo (Sec. IV-C-2a, V-C)
    stage1: StageConfig = field(default_factory=lambda: StageConfig(
        epochs=200, lambda_topo=1.0, lambda_nav=0.0, goal_drop_prob=1.0, mask_nav=True))
    # Stage 2: 150 epochs of joint fine-tuning from the Stage-1 weights, lambda_topo = lambda_nav = 0.5,
    # goal replaced by the null token with p = 0.1 for CFG (Sec. IV-C-2b, V-C)
    stage2: StageConfig = field(default_factory=lambda: StageConfig(
        epochs=150, lambda_topo=0.5, lambda_nav=0.5, goal_drop_prob=0.1, mask_nav=False))
    learning_rate: float = 1e-4  # AdamW at 1e-4 (Sec. V-C)
    weight_decay: float = 0.01  # AdamW's usual value; the paper does not give one
    adam_betas: tuple[float, float] = (0.9, 0.999)  # PyTorch defaults; not in the paper
    ema_decay: float = 0.9999  # the paper evaluates an EMA of the weights (Sec. V-C) without its decay
    ema_warmup: bool = True  # decay ramps as (1+n)/(10+n) so early EMA weights are not the random init
    batch_size: int = 16  # per process; not in the paper
    grad_clip_norm: float = 1.0  # not in the paper; guards the first steps of a fresh stage
    # min-SNR-gamma loss weighting (Hang et al. 2023; not in the paper): each sample's loss is weighted by
    # min(SNR(t), gamma) relative to plain x0-MSE, so the nearly noise-free steps do not dominate. None: off
    snr_gamma: float | None = None
    mixed_precision: str | None = None  # None: accelerate's launch config ("no" in a plain run); "bf16"/"fp16"
    num_workers: int = 0  # DataLoader workers per process
    seed: int = 0
    log_every_steps: int = 10  # TensorBoard scalars
    checkpoint_every_steps: int = 1000  # periodic resumable checkpoints (plus one at the end of each stage)
    keep_checkpoints: int = 3  # periodic checkpoints kept per run (stage finals are always kept)
    sample_every_steps: int = 2000  # TensorBoard images of sampled fields (EMA weights) and the val loss
    num_log_samples: int = 4  # pairs shown in those images
    log_sampler: str = "dpm++"  # sampler for those images
    log_sampler_steps: int = 10

    @classmethod
    def paper(cls) -> TrainConfig:
        return cls(num_workers=4)

    @classmethod
    def cpu(cls) -> TrainConfig:
        """Same curriculum (epochs scaled by ``--epochs-scale``); a 3x larger step size and an EMA
        that tracks within the few thousand steps a CPU run affords."""
        return cls(learning_rate=3e-4, ema_decay=0.999, checkpoint_every_steps=200, sample_every_steps=500,
                   num_log_samples=2)

    @classmethod
    def regression_cpu(cls) -> TrainConfig:
        """The regression twin on the cpu curriculum, at the 1e-3 step size a plain MSE net takes."""
        return dataclasses.replace(cls.cpu(), learning_rate=1e-3)


# ----------------------------------------------------------------------------------------- mapping
@dataclass(frozen=True)
class MapperConfig:
    """The semantic mapper's choices beyond GridConfig (SemExp-style projection, dipp.mapping.mapper)."""

    carve_free_space: bool = True  # mark explored the floor under every ray that stays in the obstacle band
    location_radius_cells: int = 1  # current / past location marks are (2r+1)² squares, as SemExp's 3 x 3
    trail_max_gap: float = 1.0  # metres; consecutive poses closer than this are joined in past_locations
    on_exit: str = "error"  # a pose outside the map: "error" (MapBoundsError) or "recentre" the map on it
    obstacle_bridge: float = 0.25  # metres; neighbouring obstacle pixels this close are joined (< agent width)
    # metres of solid behind every obstacle point: the cell this far further along its ray is marked too
    # (the scene format's walls are 0.1 m thick; 0 marks the hit's cell only)
    obstacle_depth: float = 0.05
    # Pockets (see dipp.mapping.mapper): free regions enclosed by obstacles (openings narrower than
    # pocket_seal_width count as closed), away from the trail, are the inside of furniture and are
    # filled as obstacle when no larger than pocket_max_area and nearly without seen floor.
    fill_pockets: bool = True
    pocket_max_area: float = 3.0  # m²; never fill more at once (a room is larger, and has doors)
    pocket_seal_width: float = 0.25  # m; narrower openings count as closed (as obstacle_bridge: < 0.36 m agent)
    pocket_max_floor_fraction: float = 0.05  # a region with more of its cells seen as floor is floor
    pocket_window_margin: float = 2.0  # m; pockets are looked for this far around an update's obstacle points

    def __post_init__(self) -> None:
        if self.on_exit not in ("error", "recentre"):
            raise ValueError(f"MapperConfig.on_exit must be 'error' or 'recentre', got {self.on_exit!r}")
        if self.location_radius_cells < 0:
            raise ValueError("MapperConfig.location_radius_cells must be >= 0")
        if self.trail_max_gap < 0 or self.obstacle_bridge < 0:
            raise ValueError("MapperConfig.trail_max_gap and obstacle_bridge must be >= 0")
        for name in ("obstacle_depth", "pocket_max_area", "pocket_seal_width", "pocket_window_margin"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"MapperConfig.{name} must be >= 0, got {getattr(self, name)}")
        if not 0 <= self.pocket_max_floor_fraction <= 1:
            raise ValueError(f"MapperConfig.pocket_max_floor_fraction must be in [0, 1], got "
                             f"{self.pocket_max_floor_fraction}")


# ---------------------------------------------------------------------------------------- potentials
@dataclass(frozen=True)
class PotentialsConfig:
    """Ground-truth skeleton nodes V_topo and the potentials U_topo (Eq. 3) and U_nav (Eq. 4), paper
    Sec. IV-B. Lengths in metres, areas in square metres."""

    # d_cutoff^topo (Eq. 3). About half a typical room (3-5 m across): each node gets its own peak and
    # the fields of neighbouring rooms' centres (usually 3-5 m apart) meet near the door instead of
    # merging into one plateau, so the node locations stay readable from the field.
    cutoff_topo: float = 3.0
    # d_cutoff^nav (Eq. 4). PONI's value for its object potential (10 m): about the diameter of a
    # Gibson house, so nearly every reachable cell still sees a slope toward the goal; a shorter
    # cutoff leaves far cells flat at 0 and the planner without a direction.
    cutoff_nav: float = 10.0
    # Which SceneGrids mask is the traversable space: "navigable" (agent radius taken off; the space
    # the agent's centre can occupy, so doors narrower than the agent disappear) or "free".
    traversable: str = "navigable"
    # Smoothing before skeletonising: opening with a disk of this diameter drops slivers the
    # skeleton would branch into (gaps behind furniture), and enclosed obstacles up to hole_area
    # (chair legs, pot plants, inflated by the agent radius) are filled so the skeleton does not loop
    # round them. Islands below min_region_area get no nodes.
    smooth_scale: float = 0.3
    hole_area: float = 0.25
    min_region_area: float = 1.0
    # Skeleton spurs (a branch from an end to a junction) are pruned when their length, less the
    # clearance they gain toward the junction, is under spur_length (a spur into a shallow niche is
    # mostly the room's own open space), and so are corner spurs of any length: those whose
    # clearance grows toward the junction by more than corner_slope metres per metre over their
    # last corner_tail metres (sin(45°) = 0.71 for a right-angled corner, ~0 along a corridor with
    # parallel walls). Repeated until none is left; what remains ends in dead-end corridors.
    spur_length: float = 1.0
    corner_slope: float = 0.5
    corner_tail: float = 0.5
    # A room centre is a maximum of the clearance along the skeleton that rises at least this much
    # above the lowest point (a door) on the way to any wider place; a flat top longer than twice
    # its clearance is a corridor of even width, not a centre.
    centre_prominence: float = 0.2
    # Candidates closer than merge_radius along the skeleton, or inside a better candidate's
    # clearance disk (the same open space), are merged into it (leader clustering in priority
    # order: room centre, junction, end), so nodes stand at least this far apart.
    merge_radius: float = 1.0
    # No skeleton point lies farther than this (along the skeleton) from a node: a long loop round a
    # table or a long bare corridor gets a waypoint node at its farthest point. 0 disables. Equal to
    # cutoff_topo by default so that U_topo is nowhere flat at 0 along the skeleton's middle.
    max_node_gap: float = 3.0

    def __post_init__(self) -> None:
        if self.traversable not in ("navigable", "free"):
            raise ValueError(f"PotentialsConfig.traversable must be 'navigable' or 'free', got {self.traversable!r}")
        for name in ("cutoff_topo", "cutoff_nav", "smooth_scale", "spur_length", "corner_tail", "merge_radius"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PotentialsConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("hole_area", "min_region_area", "centre_prominence", "max_node_gap"):
            if getattr(self, name) < 0:
                raise ValueError(f"PotentialsConfig.{name} must be >= 0, got {getattr(self, name)!r}")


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
    agent_radius: float = 0.18  # m, radius of the navigable-grid connectivity check (TaskConfig)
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


# ----------------------------------------------------------------------------- graph and planning
@dataclass(frozen=True)
class GraphConfig:
    """The online topological graph (paper Sec. IV-D-b). The paper names the steps (centrality prior,
    skeleton nodes below tau_exp, DBSCAN merge, RNG edges checked by A*) but gives no values: these
    are ours, for 5 cm maps and a 0.18 m agent."""

    work_downsample: int = 4  # candidates are found on a grid this many times coarser than the map (20 cm)
    node_min_clearance_m: float = 0.3  # a node stands at least this far from known obstacles
    centrality_saturation_m: float = 1.0  # centrality weight = min(clearance / this, 1): penalises walls
    peak_radius_m: float = 1.0  # non-maximum suppression radius of the weighted Û_topo peaks
    peak_min_score: float = 0.2  # weighted Û_topo a peak needs to become a candidate
    max_candidates: int = 32  # learned candidates per replanning step, best first
    tau_exp: float = 0.05  # coverage (explored fraction of the map) below which skeleton nodes are added
    skeleton_spacing_m: float = 1.5  # skeleton nodes are at least this far from each other and other nodes
    skeleton_smoothing_m: float = 0.2  # radius of the opening that smooths free space before skeletonising
    dbscan_eps_m: float = 0.6  # DBSCAN merge radius; < the 0.7 m two nodes across a wall are apart at least
    dbscan_min_samples: int = 2  # two nodes within eps form a cluster; lone nodes stay (DBSCAN outliers)
    max_node_weight: float = 10.0  # a node's support saturates here, so it can still drift towards new peaks
    node_move_tolerance_m: float = 0.1  # a merged centroid closer than this to the old node leaves it in place
    node_snap_m: float = 0.3  # a node or candidate too close to an obstacle moves to free space this near, or goes
    edge_max_detour: float = 1.5  # k: an edge needs a path at most k times its straight line
    edge_slack_m: float = 0.4  # allowance for the coarse A* grid's quantisation (2 cells of 20 cm)
    edge_max_length_m: float = 6.0  # node pairs farther apart than this are never joined directly
    astar_downsample: int = 4  # edge A* runs on a grid this many times coarser than the map
    astar_min_free_fraction: float = 0.5  # a coarse A* cell is free when this fraction of its cells is
    snap_radius_cells: int = 2  # a node off the coarse free grid snaps to a free coarse cell this close

    def __post_init__(self) -> None:
        for name in ("work_downsample", "astar_downsample", "max_candidates", "dbscan_min_samples"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"GraphConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("peak_radius_m", "dbscan_eps_m", "skeleton_spacing_m", "centrality_saturation_m",
                     "max_node_weight", "edge_max_length_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"GraphConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if self.edge_max_detour < 1.0:
            raise ValueError(f"GraphConfig.edge_max_detour (k) must be >= 1, got {self.edge_max_detour}")
        if not 0.0 < self.astar_min_free_fraction <= 1.0:
            raise ValueError(f"GraphConfig.astar_min_free_fraction must be in (0, 1], got "
                             f"{self.astar_min_free_fraction}")
        if self.snap_radius_cells < 0:
            raise ValueError(f"GraphConfig.snap_radius_cells must be >= 0, got {self.snap_radius_cells}")


@dataclass(frozen=True)
class PlannerConfig:
    """Waypoint selection and the FMM local planner (paper Sec. IV-D-c). Only alpha's sweep comes from
    the paper (Table II); the rest follow SemExp's local planner or are ours."""

    replan_every_steps: int = 25  # the model and the graph run every N steps (SemExp's global-goal period) ...
    replan_on_subgoal_reached: bool = True  # ... or as soon as the subgoal is reached
    subgoal_reach_m: float = 0.75  # a node or waypoint this close counts as reached (and is skipped)
    alpha: float = 0.5  # reactive planner: U_final = (1 - alpha) U_nav + alpha U_topo; 0, 0.3, 0.5, 0.7 in Table II
    reactive_exclude_radius_m: float = 1.0  # the reactive waypoint is never this close to the agent
    turn_threshold_deg: float = 15.0  # turn when the short-term goal is more than this off the heading (SemExp)
    lookahead_m: float = 1.0  # the short-term goal is the best point on a heading's ray this long ...
    turn_penalty_m: float = 0.06  # ... where each turn to that heading costs this much progress
    stop_margin_m: float = 0.1  # STOP within success_distance minus this (cell size, pose within a cell, FMM error)
    fmm_window_margin_m: float | None = 3.0  # FMM runs on the agent-goal box plus this margin; None: whole map
    obstacle_inflation_m: float = 0.0  # added to the agent radius when obstacles are dilated
    agent_clear_radius_m: float = 0.1  # the cells this close to the agent are always traversable (SemExp)
    collision_depth_m: float = 0.1  # a failed forward move closes to the agent's centre a strip this deep ...
    collision_width_m: float = 0.3  # ... and this wide, just ahead of where it got stuck (collision map)
    # a cell the agent failed to enter this often stays closed when the collision map is cleared (a
    # second failure there came after the first marks were forgotten, or from another approach)
    collision_confirm_hits: int = 2
    # Stalls and loops, shared by every map agent (dipp.agents.base; ours, docs/agents.md):
    blocked_run_limit: int = 3  # this many forward moves in a row that do not move the agent: give the target up
    goal_stall_steps: int = 40  # the goal on the map not approached (by 0.05 m) for this many steps: give it up ...
    goal_retry_steps: int = 100  # ... and head for it again after this many steps (the map has changed by then)
    goal_blocked_limit: int = 12  # blocked forwards on one approach to the goal that give it up too
    same_target_m: float = 0.5  # targets closer than this are one target (progress, oscillation)
    oscillation_returns: int = 2  # a target chosen again this often with one other in between (A B A B): give it up
    # Exploration that degrades to frontiers (ours, docs/agents.md). U_nav (Eq. 4) falls by 1/cutoff_nav
    # per metre from the goal, so round a true peak the mean over the cells within
    # nav_contrast_radius_m lies about (2/3 of the radius) / cutoff_nav below it (0.2 for 3 m and 10 m).
    # A peak standing less than nav_confidence_m / cutoff_nav (half that) above its surroundings is too
    # flat to tell one room from the next: the goal estimate is then the nearest frontier, as FBE's.
    frontier_fallback: bool = True  # False: always the argmax of U_nav (the paper's rule)
    nav_contrast_radius_m: float = 3.0  # the peak's surroundings (about a room's half-width)
    nav_confidence_m: float = 1.0  # the peak must stand this many metres of U_nav's slope above them
    nav_floor: float = 0.05  # cells below this are outside the house (U_nav is 0 off the traversable space)
    # The hierarchical planner (Sec. IV-D-c) follows the graph path only as far as it helps: the goal
    # estimate once it is reachable over known free space, else the farthest node of the path in a
    # straight line over known free space (ours; False: the next node on the path, the paper's rule).
    hier_shortcut: bool = True

    def __post_init__(self) -> None:
        if self.replan_every_steps < 1:
            raise ValueError(f"PlannerConfig.replan_every_steps must be >= 1, got {self.replan_every_steps}")
        for name in ("blocked_run_limit", "goal_stall_steps", "goal_retry_steps", "goal_blocked_limit",
                     "oscillation_returns"):
            if getattr(self, name) < 1:
                raise ValueError(f"PlannerConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        for name in ("nav_contrast_radius_m", "nav_confidence_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PlannerConfig.{name} must be > 0, got {getattr(self, name)!r}")
        if not 0.0 <= self.nav_floor < 1.0:
            raise ValueError(f"PlannerConfig.nav_floor must be in [0, 1), got {self.nav_floor!r}")
        if self.same_target_m < 0:
            raise ValueError(f"PlannerConfig.same_target_m must be >= 0, got {self.same_target_m!r}")
        if self.collision_confirm_hits < 1:
            raise ValueError(f"PlannerConfig.collision_confirm_hits must be >= 1, got {self.collision_confirm_hits}")
        if not 0.0 <= self.alpha <= 1.0:
            raise ValueError(f"PlannerConfig.alpha must be in [0, 1], got {self.alpha}")
        for name in ("subgoal_reach_m", "lookahead_m", "turn_threshold_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"PlannerConfig.{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("reactive_exclude_radius_m", "stop_margin_m", "obstacle_inflation_m", "agent_clear_radius_m",
                     "collision_depth_m", "collision_width_m", "turn_penalty_m"):
            if getattr(self, name) < 0:
                raise ValueError(f"PlannerConfig.{name} must be >= 0, got {getattr(self, name)!r}")
        if self.fmm_window_margin_m is not None and self.fmm_window_margin_m < 0:
            raise ValueError(f"PlannerConfig.fmm_window_margin_m must be >= 0 or None, got {self.fmm_window_margin_m}")


# -------------------------------------------------------------------------------------------- data
@dataclass(frozen=True)
class DataConfig:
    """Training pairs (dipp.data): exploration trajectories in the simulator,
    map snapshots at random times, targets on the complete map, resampling and shards. Not in the
    paper, which trains on Gibson pairs it does not describe further; these are ours."""

    # Metres per cell of the stored pairs (the model's resolution): 0.25 m gives 96 x 96 over the
    # agent's 480 x 5 cm map. Must be a whole multiple of grid.resolution dividing the map.
    cell_size: float = 0.25
    # 5 cm -> cell_size pooling. Map: "max" marks a coarse cell when any of its cells is marked (keeps
    # one-cell objects, thin walls and the agent's mark; the model's resize_map max-pools too) or
    # "mean" (the fraction of marked cells). Fields U_topo, U_nav: "mean" (area average, as the
    # model's resize_field) or "max".
    map_pool: str = "max"
    field_pool: str = "mean"
    # Snapshots: the agent's map m_t at this many distinct times per trajectory, drawn uniformly in
    # [lo, hi] steps (an episode is 500 steps); the trajectory stops at its last snapshot. Several
    # snapshots (and goals) per trajectory amortise rendering and mapping.
    snapshots_per_trajectory: int = 8
    snapshot_steps: tuple[int, int] = (10, 400)
    frontier_fraction: float = 0.5  # trajectories by frontier exploration; the rest walk between random places
    goals_per_snapshot: int = 0  # 0: one pair per goal category present in the scene; k > 0: a random k of them
    val_fraction: float = 0.1  # share of scenes (and of pairs) held out for validation; scenes are disjoint
    trajectories_per_shard: int = 4  # a shard is this many trajectories of one scene (the resume unit)
    # The privileged driver (dipp.data.trajectories): ground-truth navigable grid and geodesics.
    replan_every: int = 10  # steps between nearest-frontier (or stuck) checks
    frontier_min_cells: int = 5  # frontier clusters of the agent's map smaller than this are ignored
    arrive_radius: float = 0.35  # metres (geodesic) at which a target counts as reached
    visited_radius: float = 1.0  # frontier cells this close to a reached (or given-up) place are dropped
    stuck_steps: int = 24  # a target not approached by 0.1 m within this many steps is given up
    min_goal_distance: float = 2.0  # random-place walks pick places at least this far (straight line)
    sim: SimConfig = field(default_factory=SimConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    potentials: PotentialsConfig = field(default_factory=PotentialsConfig)

    def __post_init__(self) -> None:
        res, n = self.sim.grid.resolution, self.sim.grid.map_size_cells
        ratio = self.cell_size / res if res > 0 else math.nan
        if not (self.cell_size > 0 and abs(ratio - round(ratio)) < 1e-6 and round(ratio) >= 1):
            raise ValueError(f"DataConfig.cell_size {self.cell_size} must be a whole multiple of the map "
                             f"resolution {res}")
        if n % round(ratio):
            raise ValueError(f"DataConfig.cell_size {self.cell_size}: the {n}-cell map does not split into "
                             f"{round(ratio)} x {round(ratio)} blocks")
        if self.map_pool not in ("max", "mean") or self.field_pool not in ("max", "mean"):
            raise ValueError(f"DataConfig.map_pool and field_pool must be 'max' or 'mean', got "
                             f"{self.map_pool!r}, {self.field_pool!r}")
        lo, hi = self.snapshot_steps
        if not 1 <= lo <= hi <= self.sim.task.max_steps:
            raise ValueError(f"DataConfig.snapshot_steps {self.snapshot_steps} must satisfy 1 <= lo <= hi <= "
                             f"max_steps ({self.sim.task.max_steps})")
        if not 1 <= self.snapshots_per_trajectory <= hi - lo + 1:
            raise ValueError(f"DataConfig.snapshots_per_trajectory must be in 1..{hi - lo + 1} (distinct steps "
                             f"in {self.snapshot_steps}), got {self.snapshots_per_trajectory}")
        if not 0.0 <= self.frontier_fraction <= 1.0:
            raise ValueError(f"DataConfig.frontier_fraction must be in [0, 1], got {self.frontier_fraction}")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"DataConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
        for name in ("trajectories_per_shard", "replan_every", "frontier_min_cells", "stuck_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"DataConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.goals_per_snapshot < 0:
            raise ValueError(f"DataConfig.goals_per_snapshot must be >= 0, got {self.goals_per_snapshot}")
        for name in ("arrive_radius", "visited_radius", "min_goal_distance"):
            if not getattr(self, name) > 0:
                raise ValueError(f"DataConfig.{name} must be > 0, got {getattr(self, name)!r}")

    @property
    def pool_factor(self) -> int:
        """Map cells per pair cell along each axis (5 at the defaults)."""
        return round(self.cell_size / self.sim.grid.resolution)

    @property
    def pair_size(self) -> int:
        """Side S of the stored maps and targets in cells (96 at the defaults)."""
        return self.sim.grid.map_size_cells // self.pool_factor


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


# ------------------------------------------------------------------------------------ distributed
@dataclass(frozen=True)
class RayConfig:
    """``dipp eval --ray`` and ``dipp dataset build --ray``: where the work runs on a Ray cluster.
    Not a paper setting: it changes how the work is spread, never what it computes (README, Running
    on a cluster)."""

    address: str | None = None  # None: a local Ray on this machine; "auto" or "ray://host:port": a cluster
    actors: int | None = None  # worker actors, one CPU each; None: one per CPU the cluster offers
    max_retries: int = 2  # reruns of a task lost with its worker or node, before it counts as failed
    shared_fs: bool = False  # the workers read the checkpoint and scenes at the driver's paths (not shipped)
    num_cpus: int | None = None  # CPUs of a local Ray (None: the machine's); ignored with an address

    def __post_init__(self) -> None:
        for name in ("actors", "num_cpus"):
            v = getattr(self, name)
            if v is not None and (isinstance(v, bool) or not isinstance(v, int) or v < 1):
                raise ValueError(f"RayConfig.{name} must be a positive integer or None, got {v!r}")
        if isinstance(self.max_retries, bool) or not isinstance(self.max_retries, int) or self.max_retries < 0:
            raise ValueError(f"RayConfig.max_retries must be an integer >= 0, got {self.max_retries!r}")
        if self.address is not None and not str(self.address).strip():
            raise ValueError("RayConfig.address must be None, 'auto' or a cluster address, not empty")
