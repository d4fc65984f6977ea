"""Configs of the model, its training and its training set."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import ClassVar

# ------------------------------------------------------------------------------ model and training
# (imported here so the model's defaults follow the one category list)
from dipp.categories import NUM_GOALS, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES  # noqa: E402
from dipp.config.sim import GridConfig, SimConfig
from dipp.config.stack import MapperConfig, PotentialsConfig

LAYOUTS = ("none", "head", "generated")  # ModelConfig.layout


@dataclass(frozen=True)
class ModelConfig:
    """Topo-Diff's architecture (paper Sec. IV-C-1, V-C). The defaults are the GPU-sized ``paper``
    preset; ``cpu()`` is the recipe for 2-core machines (docs/model-recipe.md)."""

    input_size: int = 128  # model grid side in cells; maps and targets are resized to it (not in the paper)
    map_extent_m: float = GridConfig().map_size_m  # metres the grid spans (GridConfig's map); sets metres per cell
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
    # not in the paper: the model also imagines the window's layout, seen or not: room-class scores
    # (dipp.categories.ROOM_CLASSES) and every goal's U_nav (PONI's dense potentials), trained beside
    # the two fields (TrainConfig.lambda_rooms, lambda_nav_all). "head": extra UNet outputs trained
    # directly (cross-entropy, MSE) from the same inputs as the denoised fields; "generated": extra
    # channels of x_t, diffused and sampled with the fields; "none": neither (the paper).
    # docs/model-recipe.md measures the two
    layout: str = "none"
    # how a decision reads the layout outputs, as RegressorConfig's fields of the same names
    DECISION_FIELDS: ClassVar[tuple[str, ...]] = ("nav_source", "nav_rooms_weight", "goal_room_rates")
    nav_source: str = "goal"
    nav_rooms_weight: float = 0.5
    goal_room_rates: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(f"ModelConfig: layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        _check_decision_fields(self, "a layout")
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
    def layout_head(self) -> bool:
        """Whether the model imagines the layout (either way), as RegressorConfig.layout_head."""
        return self.layout != "none"

    @property
    def layout_channels(self) -> int:
        """The layout's channels: room-class scores, then every goal's U_nav (0 without a layout)."""
        return NUM_ROOM_CLASSES + self.num_goals if self.layout_head else 0

    @property
    def diffused_channels(self) -> int:
        """x_t's channels: the fields, and the layout when it is generated with them."""
        return self.field_channels + (self.layout_channels if self.layout == "generated" else 0)

    @property
    def unet_in_channels(self) -> int:
        """x_t's channels plus whatever is stacked onto it (map_concat, goal_planes)."""
        return (self.diffused_channels + (self.map_channels if self.map_concat else 0)
                + (self.num_goals if self.goal_planes else 0))

    @property
    def unet_out_channels(self) -> int:
        """The UNet's prediction: the fields' (and a generated layout's), or the fields' and the head's."""
        return self.field_channels + self.layout_channels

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
    def cpu_layout(cls, layout: str = "head") -> ModelConfig:
        """The cpu recipe that also imagines the layout (docs/model-recipe.md, "Imagining the layout with
        Topo-Diff")."""
        return dataclasses.replace(cls.cpu(), layout=layout)

    @classmethod
    def cpu(cls) -> ModelConfig:
        """The recipe that learns on a CPU budget (docs/model-recipe.md has the ablation behind each
        choice): cpu_paper's UNet at 48 x 48 (0.5 m cells) with the map and the goal planes stacked
        onto its input; the ResNet vector and cross-attention stay, so the paper's path is still there."""
        return dataclasses.replace(cls.cpu_paper(), input_size=48, map_concat=True, goal_planes=True)


def _check_decision_fields(cfg: ModelConfig | RegressorConfig, switch: str) -> None:
    """The checks of the fields that say how a decision reads a model's layout outputs (nav_source,
    nav_rooms_weight, goal_room_rates); ``switch`` names the config field that turns the outputs on."""
    name = type(cfg).__name__
    if cfg.nav_source not in ("goal", "all", "blend") or (cfg.nav_source != "goal" and not cfg.layout_head):
        raise ValueError(f"{name}: nav_source must be 'goal' or, with {switch}, 'all' or 'blend'; "
                         f"got {cfg.nav_source!r}")
    if not (isinstance(cfg.nav_rooms_weight, (int, float)) and 0.0 <= cfg.nav_rooms_weight <= 1.0):
        raise ValueError(f"{name}: nav_rooms_weight must be in [0, 1], got {cfg.nav_rooms_weight!r}")
    rates = cfg.goal_room_rates
    if rates and (len(rates) != cfg.num_goals or any(len(r) != NUM_ROOM_CLASSES for r in rates)
                  or not all(isinstance(v, (int, float)) and 0.0 <= v <= 1.0 for r in rates for v in r)):
        raise ValueError(f"{name}: goal_room_rates must be {cfg.num_goals} rows of {NUM_ROOM_CLASSES} "
                         "shares in [0, 1]")
    if cfg.nav_source == "blend" and not rates:
        raise ValueError(f"{name}: nav_source 'blend' reads goal_room_rates; none are given")


@dataclass(frozen=True)
class RegressorConfig:
    """The regression twin (not in the paper; PONI's approach on DIPP's targets): a plain convolutional
    UNet from the same inputs (map channels + six goal planes) to [U_topo, U_nav] in one forward pass,
    trained with MSE. It is the reference the diffusion model must beat and a baseline of its own."""

    input_size: int = 48  # model grid side in cells, as ModelConfig.input_size
    map_extent_m: float = GridConfig().map_size_m  # metres the grid spans, as ModelConfig.map_extent_m
    map_channels: int = NUM_MAP_CHANNELS
    field_channels: int = 2  # [U_topo, U_nav]
    num_goals: int = NUM_GOALS  # goal planes; the null goal is all-zero planes
    widths: tuple[int, ...] = (32, 64, 128, 128)  # one level per width, halving the grid between levels
    norm_num_groups: int = 8
    # not in the paper: heads that imagine the layout of the whole window, seen or not, from the same
    # features: room-class logits (dipp.categories.ROOM_CLASSES) and every goal's U_nav at once (PONI's
    # dense potentials), trained beside the two fields (TrainConfig.lambda_rooms, lambda_nav_all)
    layout_head: bool = False
    # not in the paper: how many of the decoder's last levels the layout heads get a copy of their own
    # (0: they read the field head's last features). Alone, it does not give the goal head back its
    # place on the map (docs/model-recipe.md, "Imagining the layout")
    layout_own_levels: int = 0
    # not in the paper: whether the room classes' loss trains the shared levels too. False: the room head
    # sits on the layout's own levels, which read the shared ones without passing a gradient back, and
    # the every-goal head reads the field head's features (that loss costs the goal head its place on
    # the map, docs/model-recipe.md)
    rooms_train_shared: bool = True
    # not in the paper: one more input plane, the goal category's own map channel (zero for the null goal),
    # so that where the goal is marked the goal head reads its marks directly rather than through the
    # product of a goal plane and a category channel (docs/model-recipe.md measures it)
    goal_marks_plane: bool = False
    # the fields below say how a decision reads the heads, not what the weights compute: an export may
    # set them after training (dipp model layout-fields --export)
    DECISION_FIELDS: ClassVar[tuple[str, ...]] = ("nav_source", "nav_rooms_weight", "goal_room_rates")
    # where a decision's U_nav comes from with layout heads: "goal" the goal-conditioned field head (as
    # without them), "all" the goal's entry of the every-goal head, "blend" the goal head where the goal
    # is marked on the map and elsewhere that entry mixed with the room probabilities times
    # goal_room_rates (scaled to 1 at the window's best cell), weighted nav_rooms_weight
    # (docs/model-recipe.md measures each)
    nav_source: str = "goal"
    nav_rooms_weight: float = 0.5
    # (goals, ROOM_CLASSES): how often a traversable cell of each room class lies near the goal's
    # success zone in the training pairs (dipp.eval.layout_quality.LayoutStats.rates); "blend" reads it
    goal_room_rates: tuple[tuple[float, ...], ...] = ()

    def __post_init__(self) -> None:
        if not self.widths or any(w < 1 or w % self.norm_num_groups for w in self.widths):
            raise ValueError(f"RegressorConfig: widths {self.widths} must be positive multiples of "
                             f"norm_num_groups={self.norm_num_groups}")
        _check_decision_fields(self, "layout_head")
        if not 0 <= self.layout_own_levels < len(self.widths) or (self.layout_own_levels and not self.layout_head):
            raise ValueError(f"RegressorConfig: layout_own_levels must be in 0..{len(self.widths) - 1} (the "
                             f"decoder's levels), and above 0 only with layout_head; got {self.layout_own_levels!r}")
        if not self.rooms_train_shared and not self.layout_own_levels:
            raise ValueError("RegressorConfig: rooms_train_shared=False needs layout_own_levels >= 1 (the levels "
                             "the room classes' loss trains)")
        if self.input_size < 1 or self.input_size % 2 ** (len(self.widths) - 1):
            raise ValueError(f"RegressorConfig: input_size {self.input_size} must be divisible by "
                             f"{2 ** (len(self.widths) - 1)} (one halving per level)")

    @property
    def metres_per_cell(self) -> float:
        return self.map_extent_m / self.input_size

    @classmethod
    def layout_cpu(cls) -> RegressorConfig:
        """The twin with layout heads and a fifth level (32-64-128-128-128): at 0.5 m cells the fifth
        halving sees 8 m blocks, the scale of a room and of which way the house goes on; measured on the
        plain twin, it also lifts the on-map goal hit (docs/experiments/2026-12-22.md, "Capacity")."""
        return cls(widths=(32, 64, 128, 128, 128), layout_head=True)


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
        7.5, and the mean of 4 samples on every goal and correlation figure (docs/experiments/2026-12-17.md)."""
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
    # not in the paper: this fraction of each batch is trained at the schedule's last timestep T-1, where
    # a one-step decision (DiffusionConfig.cpu()) starts from pure noise: under t uniform on 0..T-1 (the
    # paper, 0 here) a sample that near pure noise is rare, and min-SNR weighting of an x0 loss mutes it
    top_t_fraction: float = 0.0
    # not in the paper: pairs whose goal is not yet on the partial map are drawn this many times as
    # often as the others (with replacement, an epoch's worth per epoch); 1: every pair once an epoch.
    # Where the goal is unseen the fields must come from a learned prior, and such pairs are the fewer
    off_map_weight: float = 1.0
    # not in the paper: the squared error at a cell not yet explored (the map's explored channel is 0)
    # counts this many times an explored cell's, each sample's loss a weighted mean over its cells; 1:
    # every cell alike. Beyond the explored area the fields (the goal's place, the unseen rooms' nodes)
    # can only come from a learned prior, and under a plain mean the seen cells dominate the gradient
    unseen_cell_weight: float = 1.0
    # not in the paper: for a model with layout heads (RegressorConfig.layout_head), the weights of the
    # room-class cross-entropy and of the every-goal U_nav MSE beside Eq. 5's terms. A cross-entropy's
    # gradient per cell is a few times an MSE's on these fields, hence the smaller weight on it
    lambda_rooms: float = 0.1
    lambda_nav_all: float = 0.5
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

    def __post_init__(self) -> None:
        if not 0.0 <= self.top_t_fraction <= 1.0:
            raise ValueError(f"TrainConfig.top_t_fraction must be in [0, 1], got {self.top_t_fraction!r}")
        if not self.off_map_weight > 0:
            raise ValueError(f"TrainConfig.off_map_weight must be > 0, got {self.off_map_weight!r}")
        if not self.unseen_cell_weight > 0:
            raise ValueError(f"TrainConfig.unseen_cell_weight must be > 0, got {self.unseen_cell_weight!r}")
        for name in ("lambda_rooms", "lambda_nav_all"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"TrainConfig.{name} must be a finite number >= 0, got {v!r}")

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
    def cpu_recipe(cls) -> TrainConfig:
        """The ``cpu`` preset's training: ``cpu()`` with half of each batch at the last timestep, where
        the preset's one-step decision starts (docs/model-recipe.md has the measurement behind it)."""
        return dataclasses.replace(cls.cpu(), top_t_fraction=0.5)

    @classmethod
    def regression_cpu(cls) -> TrainConfig:
        """The regression twin on the cpu curriculum, at the 1e-3 step size a plain MSE net takes."""
        return dataclasses.replace(cls.cpu(), learning_rate=1e-3)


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
