"""Configs of the agent stack: the mapper, the ground-truth potentials, the graph, the planners, the
agents and an evaluation's whole setting."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dipp.config.sim import SimConfig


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
    # Coarse-to-fine marching (ours, a speed-up for far targets on large houses; the module docstring of
    # dipp.planning.fmm_local says how): a target farther than coarse_beyond_m in straight line is
    # marched on blocks of coarse_factor x coarse_factor cells, and at full resolution only within
    # fine_radius_m of the agent. None: always at full resolution.
    coarse_beyond_m: float | None = 3.0
    coarse_factor: int = 4
    fine_radius_m: float = 2.0
    # A kept field (ours, a speed-up; dipp.planning.fmm_local says when it is kept): the distance
    # field to an unchanged target is used for up to keep_field_steps steps while no newly mapped
    # obstacle lies within keep_field_reach_m of the path it plans. 0: marched afresh every step (the
    # planner before it, the reference its paths are compared with). Off: paired against it on all 360
    # val-v2 episodes at 8 steps, FBE's, the oracle's and the DIPP agents' SR hold zero but the twin's
    # agent loses SR, its interval below zero (docs/results/eval-v2-kept-field/README.md)
    keep_field_steps: int = 0
    keep_field_reach_m: float = 0.5
    # A banded march (ours, a speed-up that changes no action): a step towards the target of the step
    # before marches only as far as the agent's distance then plus what a step reads beyond it plus
    # this slack; the march accepts cells in order of distance, so every value it reaches is the whole
    # march's, and the field is marched whole when the agent lies beyond (dipp.planning.fmm_local).
    # A first march is banded by a guess from the straight line, doubled when short. None: the whole
    # window every step.
    march_band_m: float | None = 1.0
    # A field reused while it is exact (ours, a speed-up that changes no action): a step towards the
    # target of the marched field reads it again when every cell whose traversability changed since
    # (newly mapped obstacles, the window's edge, the cells cleared round the agent) lies, with its
    # neighbours, farther from the target than the step reads, and the sources are the same; the
    # march accepts cells in order of distance, so no value the step reads can have changed
    # (dipp.planning.fmm_local). False: marched every step.
    reuse_exact_field: bool = True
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
        if self.march_band_m is not None and not self.march_band_m >= 0:
            raise ValueError(f"PlannerConfig.march_band_m must be >= 0 or None, got {self.march_band_m!r}")
        if self.keep_field_steps < 0 or self.keep_field_reach_m < 0:
            raise ValueError(f"PlannerConfig.keep_field_steps and keep_field_reach_m must be >= 0, got "
                             f"{self.keep_field_steps!r} and {self.keep_field_reach_m!r}")
        if self.coarse_factor < 2:
            raise ValueError(f"PlannerConfig.coarse_factor must be >= 2, got {self.coarse_factor!r}")
        if not self.fine_radius_m > self.lookahead_m:
            raise ValueError(f"PlannerConfig.fine_radius_m must be > lookahead_m ({self.lookahead_m}), got "
                             f"{self.fine_radius_m!r}")
        if self.coarse_beyond_m is not None and not self.coarse_beyond_m >= math.sqrt(2) * self.fine_radius_m:
            raise ValueError(f"PlannerConfig.coarse_beyond_m must be None or >= sqrt(2) x fine_radius_m "
                             f"({math.sqrt(2) * self.fine_radius_m:.2f}), got {self.coarse_beyond_m!r}")


# ------------------------------------------------------------------------------------- agents
@dataclass(frozen=True)
class FrontierConfig:
    """The FBE agent's own rules (ours; dipp.agents.fbe's docstring says why each is there): which
    frontier it heads for and when it gives a target up. The random-nodes and frontier-nodes
    baselines navigate by the same rules."""

    retarget_every: int = 10  # steps between re-choosing the nearest frontier
    # frontier cells nearer than this (geodesic) do not count; None: the local planner's reach
    # (PlannerConfig.subgoal_reach_m) plus 0.25 m, so that a chosen target is never "reached" at once
    min_frontier_m: float | None = None
    min_frontier_cells: int = 4  # smaller frontier groups are mapping specks (the floor behind them is never seen)
    give_up_radius_m: float = 0.75  # frontier cells this close to a given-up target are skipped
    stall_steps: int = 30  # no progress towards the target for this long: give it up

    def __post_init__(self) -> None:
        for name in ("retarget_every", "min_frontier_cells", "stall_steps"):
            if getattr(self, name) < 1:
                raise ValueError(f"FrontierConfig.{name} must be >= 1, got {getattr(self, name)!r}")
        if self.give_up_radius_m < 0:
            raise ValueError(f"FrontierConfig.give_up_radius_m must be >= 0, got {self.give_up_radius_m!r}")
        if self.min_frontier_m is not None and self.min_frontier_m < 0:
            raise ValueError(f"FrontierConfig.min_frontier_m must be >= 0 or None, got {self.min_frontier_m!r}")


@dataclass(frozen=True)
class DippConfig:
    """The DIPP agent's own rules beside the planners' (PlannerConfig has alpha, the shortcuts and
    the frontier fallback): where the graph's targets may lie and when one is given up (ours;
    docs/agents.md)."""

    unexplored_only: bool = True  # targets only in cells of the model grid mostly unexplored ...
    explored_fraction: float = 0.5  # ... that is, with less than this fraction of their map cells explored
    give_up_radius_m: float = 1.0  # candidates this close to a given-up target are skipped
    stall_steps: int = 30  # no progress towards the target for this long: give it up
    # A goal estimate from the potential stays a candidate when its cells become explored, until the
    # agent has been there; reached without the goal on the map, it is looked round once, then given up
    verify_estimates: bool = True

    def __post_init__(self) -> None:
        if not 0.0 < self.explored_fraction <= 1.0:
            raise ValueError(f"DippConfig.explored_fraction must be in (0, 1], got {self.explored_fraction!r}")
        if self.give_up_radius_m < 0 or self.stall_steps < 1:
            raise ValueError(f"DippConfig: give_up_radius_m must be >= 0 and stall_steps >= 1, got "
                             f"{self.give_up_radius_m!r} and {self.stall_steps!r}")


@dataclass(frozen=True)
class AgentConfig:
    """What every map agent runs with: the simulator it sees (sensor, task, grid), the mapper and
    the planners."""

    sim: SimConfig = field(default_factory=SimConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    planner: PlannerConfig = field(default_factory=PlannerConfig)
    collision_move_m: float = 0.05  # a forward move that advanced less than this collided (SemExp)
    # STOP when at least this many goal pixels in view are within the stop distance (0 disables)
    visible_stop_pixels: int = 20


@dataclass(frozen=True)
class EvalConfig:
    """Every setting an evaluation's agents run with, built once by ``dipp eval`` (the agent map
    from the episode file), passed to every worker and written whole into the result folder's
    config.json; a rerun into the folder with any field different is refused, naming the field."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    graph: GraphConfig = field(default_factory=GraphConfig)  # the DIPP agents' graph
    potentials: PotentialsConfig = field(default_factory=PotentialsConfig)  # the oracle's and Node Recall's
