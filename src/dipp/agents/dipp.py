"""The DIPP agents (paper Sec. IV-D): map, generate potentials, grow the persistent graph, pick a
waypoint, drive to it with the FMM local planner.

Each replanning step (``PlannerConfig.replan_every_steps`` steps after the last one, as soon as the
subgoal is reached, or when the local planner cannot make progress towards it) runs, in order:

1. traversability of the current map (free / blocked space for the graph and the planners);
2. the potential source: (Û_topo, Û_nav) on the fields' grid (the agent map's extent at the model's
   resolution). ``ModelPotentials`` samples Topo-Diff; ``OraclePotentials`` (privileged: it holds the
   World) returns the ground-truth U_topo and U_nav of the COMPLETE map, in the agent map's frame and
   pooled to the model's resolution with the model's own resize rule, which makes it an upper bound;
3. the graph update: candidates from Û_topo (and the skeleton while coverage < tau_exp), DBSCAN
   merge, RNG edges validated by A* (``dipp.graph``); with ``graph_dir`` the graph is loaded per
   scene at reset and saved after every update, so it persists across episodes;
4. the waypoint: mode "hier" (the paper's main system): the goal location from Û_nav, then the
   next node on the graph path towards it (``HierarchicalPlanner``); mode "fusion" (Table II's
   reactive ablation): the argmax of (1 - alpha) Û_nav + alpha Û_topo (``ReactivePlanner``).
   With ``shortcut`` (PlannerConfig.hier_shortcut) the hierarchical agent drives to the goal
   estimate once it is reachable over known free space, and otherwise to the farthest node of the
   path ahead that it sees over known free space; without it, the paper's next node. With
   ``frontier_fallback``, a Û_nav whose peak stands too little above its surroundings
   (``peak_contrast``) gives way to the nearest frontier, in both modes (docs/agents.md).
   Between replanning steps only the mapper and the local planner run, so the potential source
   is called only when replanning.

Where the waypoint may lie (our choices; the paper names none):
- with ``unexplored_only`` (default), the goal estimate and the fused argmax are taken over field
  cells that are mostly unexplored: while the goal category is not on the map, an explored cell is
  known not to hold the goal (once it is on the map every agent goes to it directly), so an
  explored maximum of Û_nav would send the agent to a place it has already looked at, again and
  again;
- a target the agent reached without the goal appearing, or could not make progress towards, is
  given up: field cells within ``give_up_radius_m`` of it are no longer chosen. A graph node
  subgoal that fails is skipped in favour of the goal estimate until the next replanning step.
  When nothing is left, every cell is allowed again;
- with ``verify_estimates`` (default), the latest goal estimate taken from the potential (not the
  frontier fallback) stays allowed when its cells become explored, until the agent reaches it or
  gives it up: seeing the floor round a place is not seeing the goal there (the detector finds small
  goals only from close by, docs/perception.md). Reached with the goal still not on the map, it is
  looked round once (a full turn in place) and then given up.

``diagnostics()`` returns steps, the number of replanning steps, the graph's node positions (world
metres, for Node Recall) and edges, and the time per stage: mapping, sampling, graph, planning,
local (the local planner) and persist (graph file).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy import ndimage

from dipp.agents.base import AgentConfig, MapAgent
from dipp.agents.fbe import FRONTIER_REACH_MARGIN_M, nearest_frontier
from dipp.categories import CH_EXPLORED, CH_OBSTACLE, GOAL_CATEGORIES, ROOM_TYPES
from dipp.config import DippConfig, FrontierConfig, GraphConfig, ModelConfig, PotentialsConfig
from dipp.geometry.geodesic import geodesic_distance
from dipp.geometry.grid import GridSpec, transfer
from dipp.graph.astar import coarse_spec, pairs_clear
from dipp.graph.candidates import Traversability, extract_candidates
from dipp.graph.topograph import TopoGraph
from dipp.mapping.mapper import SemanticMap
from dipp.mapping.window import STEP_CELLS, MapWindow
from dipp.planning.fmm_local import LocalPlan
from dipp.planning.hierarchical import GoalEstimate, HierarchicalPlanner, nav_estimate, peak_contrast, should_replan
from dipp.planning.reactive import ReactivePlanner
from dipp.seeding import derive_seed
from dipp.sim.episodes import Episode

MODES = ("hier", "fusion")
PLAN_MARGIN_M = 3.0  # on a map larger than the model's window, the planners' box reaches this beyond the mapped part


# ------------------------------------------------------------------------------------ potentials
@dataclass(frozen=True)
class Potentials:
    """(Û_topo, Û_nav), each (S, S) float32 in [0, 1], on ``spec``: the agent map's origin and
    extent at S x S cells."""

    u_topo: np.ndarray
    u_nav: np.ndarray
    spec: GridSpec
    source: str  # "model" or "oracle"


def field_spec(map_spec: GridSpec, size: int) -> GridSpec:
    """The fields' grid for an agent map: same origin and extent, ``size`` x ``size`` cells."""
    rows, cols = map_spec.shape
    if rows != cols:
        raise ValueError(f"field_spec: the agent map must be square, got {map_spec.shape}")
    if size < 1:
        raise ValueError(f"field_spec: size must be >= 1, got {size}")
    return GridSpec(map_spec.origin, rows * map_spec.resolution / size, (size, size))


def cell_fraction(mask: np.ndarray, map_spec: GridSpec, spec: GridSpec) -> np.ndarray:
    """Fraction of the map cells of a bool ``mask`` (on ``map_spec``) that are set, per cell of the
    coarser grid ``spec`` (same origin and extent; each coarse cell takes the map cells whose index
    range it covers, rounded)."""
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != tuple(map_spec.shape):
        raise ValueError(f"cell_fraction: mask {mask.shape} does not match its grid {map_spec.shape}")
    integral = np.pad(mask.cumsum(0, dtype=np.int64).cumsum(1), ((1, 0), (1, 0)))
    re = np.rint(np.arange(spec.shape[0] + 1) * mask.shape[0] / spec.shape[0]).astype(int)
    ce = np.rint(np.arange(spec.shape[1] + 1) * mask.shape[1] / spec.shape[1]).astype(int)
    total = (integral[re[1:]][:, ce[1:]] - integral[re[:-1]][:, ce[1:]]
             - integral[re[1:]][:, ce[:-1]] + integral[re[:-1]][:, ce[:-1]])
    area = np.diff(re)[:, None] * np.diff(ce)[None, :]
    return total / np.maximum(area, 1)


def goal_distance_map(trav: Traversability, goal_xy, factor: int) -> tuple[GridSpec, np.ndarray]:
    """Geodesic distance (m) to ``goal_xy`` on a grid ``factor`` times coarser than the map, over the
    blocks that are not entirely blocked (optimistic: unknown space is passable, and a door that
    leaves some free cells stays open; a dilated wall always fills a whole block across). Returns the
    coarse GridSpec and the distances (inf where unreachable)."""
    spec = coarse_spec(trav.spec, factor)
    passable = trav.block_fraction("blocked", factor) < 1.0 - 1e-6
    src = np.zeros(spec.shape, dtype=bool)
    rc = spec.world_to_cell(np.asarray(goal_xy, dtype=float))
    if not spec.contains_cell(rc):
        return spec, np.full(spec.shape, np.inf)
    src[rc[0], rc[1]] = True
    return spec, geodesic_distance(passable, src, spec.resolution)


class PotentialSource(Protocol):
    """Where a DIPP agent's potentials come from. ``reset`` once per episode with the agent map's
    placement; ``predict`` at each replanning step."""

    name: str

    def reset(self, episode: Episode, map_spec: GridSpec) -> None: ...

    def predict(self, smap: SemanticMap, goal: int) -> Potentials: ...

    def settings(self) -> dict[str, Any]:
        """What the evaluation records about this source."""
        ...


class ModelPotentials:
    """A learned potential model: Topo-Diff sampling (CFG, ``dipp.model.sample``) or the regression twin's
    one forward pass, whichever the checkpoint holds (``dipp.model.load_model``). ``checkpoint``: a
    checkpoint or run directory, or a loaded model. Decision k of an episode uses the seed
    derive_seed(seed, episode_id, k), so a rerun repeats every sample. ``sampler``, ``steps``,
    ``guidance`` (None: the conditional branch alone) and ``samples`` (fields averaged per decision)
    default to the checkpoint's decision setting (dipp.model.inference.decision_setting)."""

    name = "model"

    def __init__(self, checkpoint: Any, sampler: str | None = None, steps: int | None = None,
                 guidance: float | None | str = "checkpoint", seed: int = 0, device: str = "cpu",
                 weights: str = "auto", samples: int | None = None):
        from dipp.model.inference import decision_setting, load_model
        from dipp.model.regressor import PotentialRegressor
        from dipp.model.sampling import SAMPLERS
        from dipp.model.topodiff import TopoDiff

        if sampler is not None and sampler not in SAMPLERS:
            raise ValueError(f"ModelPotentials: unknown sampler {sampler!r}; expected one of {', '.join(SAMPLERS)}")
        if steps is not None and steps < 1:
            raise ValueError(f"ModelPotentials: steps must be >= 1, got {steps}")
        if samples is not None and samples < 1:
            raise ValueError(f"ModelPotentials: samples must be >= 1, got {samples}")
        if isinstance(checkpoint, TopoDiff | PotentialRegressor):
            self.model = checkpoint.to(device).eval()
            self.checkpoint = checkpoint.checkpoint_info.get("path")
        else:
            self.model = load_model(checkpoint, weights=weights, map_location=device)
            self.checkpoint = self.model.checkpoint_info.get("path", str(checkpoint))
        # a diffusion checkpoint says how a decision samples it unless told otherwise
        self.decision = decision_setting(self.model, sampler, steps, guidance, samples)
        self.seed = int(seed)
        self._episode_seed = self.seed
        self.calls = 0
        self._spec: GridSpec | None = None

    @property
    def config(self) -> ModelConfig:
        return self.model.config

    @property
    def kind(self) -> str:
        from dipp.model.inference import model_kind

        return model_kind(self.model)

    def _check_extent(self, spec: GridSpec) -> None:
        extent = spec.shape[0] * spec.resolution
        if not math.isclose(extent, self.config.map_extent_m, rel_tol=1e-3):
            raise ValueError(f"ModelPotentials: the model was made for maps spanning {self.config.map_extent_m} m, "
                             f"this agent's map window spans {extent:g} m")

    def reset(self, episode: Episode, map_spec: GridSpec) -> None:
        """``map_spec``: the placement of the window the model will be handed (dipp.mapping.window)."""
        self._check_extent(map_spec)
        self._spec = field_spec(map_spec, self.config.input_size)
        self._episode_seed = derive_seed(self.seed, episode.episode_id)
        self.calls = 0

    def predict(self, smap: SemanticMap, goal: int) -> Potentials:
        """``smap``: the model's window of the agent map; the fields lie on its grid."""
        from dipp.model.inference import predict_fields

        if self._spec is None:
            raise RuntimeError("ModelPotentials: call reset(episode, map_spec) first")
        self._check_extent(smap.spec)
        seed = derive_seed(self._episode_seed, self.calls)
        self.calls += 1
        u_topo, u_nav = predict_fields(self.model, smap.as_float(), int(goal), seed=seed, **self.decision)
        return Potentials(np.asarray(u_topo, np.float32), np.asarray(u_nav, np.float32),
                          field_spec(smap.spec, self.config.input_size), "model")

    def settings(self) -> dict[str, Any]:
        out = {"source": "model", "kind": self.kind, "checkpoint": self.checkpoint,
               "input_size": self.config.input_size, "weights": self.model.checkpoint_info.get("weights"),
               "seed": self.seed}
        out.update(self.decision)  # the sampler's setting; the regression twin has none
        return out


class OraclePotentials:
    """Privileged potentials, an upper bound on the model: the ground-truth U_topo (Eq. 3) and U_nav
    (Eq. 4) of the COMPLETE scene (``dipp.potentials``, the training targets), transferred into the
    agent map's frame (0 outside the scene) and pooled to ``model_cfg.input_size`` cells with the
    model's own field resize (area averaging). It is handed the World at construction, which no
    real agent has; an episode of another scene is refused."""

    name = "oracle"

    def __init__(self, world, model_cfg: ModelConfig | None = None, potentials_cfg: PotentialsConfig | None = None):
        self.world = world
        self.model_cfg = model_cfg or ModelConfig()
        self.potentials_cfg = potentials_cfg or PotentialsConfig()
        self._u_topo: np.ndarray | None = None  # scene grid, computed once per world
        self._nodes_world: np.ndarray | None = None
        self._u_nav: dict[str, np.ndarray] = {}
        self._fields: Potentials | None = None

    def _ensure_topo(self) -> np.ndarray:
        """U_topo of the scene grid and the ground-truth nodes, computed once per world."""
        if self._u_topo is None:
            from dipp.potentials import topo_nodes, topo_potential, traversable_space

            grids, cfg = self.world.grids, self.potentials_cfg
            trav = traversable_space(grids, cfg)
            graph = topo_nodes(trav, grids.spec.resolution, cfg)
            self._u_topo = topo_potential(trav, graph.nodes, grids.spec.resolution, cfg.cutoff_topo)
            self._nodes_world = graph.world(grids.spec)
        return self._u_topo

    def _scene_fields(self, category: str) -> tuple[np.ndarray, np.ndarray]:
        from dipp.potentials import ground_truth_potentials

        u_topo = self._ensure_topo()
        if category not in self._u_nav:
            fields = ground_truth_potentials(self.world.grids, category, list(self.world.instance_categories),
                                             self.potentials_cfg, task=self.world.config.task, u_topo=u_topo)
            if fields is None:
                raise ValueError(f"OraclePotentials: {self.world.name} has no reachable {category}")
            self._u_nav[category] = fields[1]
        return u_topo, self._u_nav[category]

    @property
    def nodes_world(self) -> np.ndarray:
        """The scene's ground-truth topological nodes (N, 2), world metres (for Node Recall)."""
        self._ensure_topo()
        assert self._nodes_world is not None
        return self._nodes_world.copy()

    def reset(self, episode: Episode, map_spec: GridSpec) -> None:
        """``map_spec``: the placement of the agent's model window (dipp.mapping.window)."""
        scene = Path(episode.scene_id).stem
        if scene != self.world.name and Path(episode.scene_path or "").stem != self.world.name:
            raise ValueError(f"OraclePotentials holds the world {self.world.name!r}, episode {episode.episode_id} "
                             f"is in scene {episode.scene_id!r}")
        self._category = episode.object_category
        self._fields = self._pooled(map_spec)

    def _pooled(self, map_spec: GridSpec) -> Potentials:
        import torch

        from dipp.model.topodiff import resize_field

        u_topo, u_nav = self._scene_fields(self._category)
        both = np.stack([transfer(u_topo, self.world.grids.spec, map_spec, fill=0.0),
                         transfer(u_nav, self.world.grids.spec, map_spec, fill=0.0)]).astype(np.float32)
        size = self.model_cfg.input_size
        pooled = resize_field(torch.from_numpy(both)[None], size)[0].clamp(0, 1).numpy()
        return Potentials(pooled[0].copy(), pooled[1].copy(), field_spec(map_spec, size), "oracle")

    def predict(self, smap: SemanticMap, goal: int) -> Potentials:
        """The fields on the grid of ``smap`` (the agent's model window), pooled once per placement."""
        if self._fields is None:
            raise RuntimeError("OraclePotentials: call reset(episode, map_spec) first")
        if smap is not None and not np.allclose(self._fields.spec.origin, smap.spec.origin, atol=1e-6):
            self._fields = self._pooled(smap.spec)
        return self._fields

    def settings(self) -> dict[str, Any]:
        return {"source": "oracle", "world": self.world.name, "input_size": self.model_cfg.input_size}


class OracleRoomsPotentials(OraclePotentials):
    """Privileged room-level knowledge, no goal position: the ceiling of a room prior. U_topo is the
    complete scene's (as OraclePotentials'); U_nav is built from the TRUE room types and how often rooms
    of each type hold the goal in the training houses (``rates``: dipp.eval.room_prior.room_type_rates,
    shipped as assets/room_rates.json). It is Eq. 4's potential toward every room of a type, scaled by
    that type's rate over the best one's, the maximum over the types: 1 in the rooms of the likeliest
    type, falling by 1/cutoff_nav per metre (geodesic) from them, lower towards likelier-less rooms. What
    an agent would do if it knew which room is which from the start, not where the goal stands."""

    name = "oracle-rooms"

    def __init__(self, world, rates: np.ndarray, model_cfg: ModelConfig | None = None,
                 potentials_cfg: PotentialsConfig | None = None, rates_source: str = ""):
        super().__init__(world, model_cfg, potentials_cfg)
        if world.scene is None:
            raise ValueError(f"oracle-rooms: the world {world.name} has no rooms to read (an imported mesh)")
        self.rates = np.asarray(rates, dtype=np.float64)
        if self.rates.shape != (len(GOAL_CATEGORIES), len(ROOM_TYPES)) or not np.isfinite(self.rates).all():
            raise ValueError(f"oracle-rooms: rates must be finite ({len(GOAL_CATEGORIES)}, {len(ROOM_TYPES)}), "
                             f"got {self.rates.shape}")
        self.rates_source = rates_source

    def _scene_fields(self, category: str) -> tuple[np.ndarray, np.ndarray]:
        from dipp.potentials import nav_potential, traversable_space
        from dipp.sim.rooms import room_raster

        u_topo = self._ensure_topo()
        if category not in self._u_nav:
            grids, cfg = self.world.grids, self.potentials_cfg
            trav = traversable_space(grids, cfg)
            rooms = room_raster(self.world.scene, grids.spec)
            types = [ROOM_TYPES.index(r.type) for r in self.world.scene.rooms]
            rate = self.rates[GOAL_CATEGORIES.index(category)]
            best = max((rate[t] for t in types), default=0.0)
            u = np.zeros(grids.spec.shape, dtype=np.float32)
            for t in sorted(set(types)):
                if best <= 0 or rate[t] <= 0:
                    continue
                inside = np.isin(rooms, [i for i, ti in enumerate(types) if ti == t]) & trav
                if inside.any():
                    u = np.maximum(u, (rate[t] / best) * nav_potential(trav, inside, grids.spec.resolution,
                                                                        cfg.cutoff_nav))
            self._u_nav[category] = u.astype(np.float32)
        return u_topo, self._u_nav[category]

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "source": "oracle-rooms", "rates": self.rates_source}


# ------------------------------------------------------------------------------------------ agent
class DippAgent(MapAgent):
    """DIPP: mapper, potential source, persistent graph, hierarchical (``mode="hier"``) or reactive
    fusion (``mode="fusion"``) waypoints, FMM local planner. See the module docstring."""

    def __init__(self, potentials: PotentialSource, mode: str = "hier", cfg: AgentConfig | None = None,
                 dipp_cfg: DippConfig | None = None, graph_cfg: GraphConfig | None = None,
                 graph_dir: str | Path | None = None, alpha: float | None = None, shortcut: bool | None = None,
                 frontier_fallback: bool | None = None, name: str | None = None, **overrides):
        """``alpha``, ``shortcut`` and ``frontier_fallback`` replace PlannerConfig's alpha,
        hier_shortcut and frontier_fallback (both False is the paper's planner, Table I as published);
        ``overrides`` are DippConfig fields, each replacing ``dipp_cfg``'s."""
        if mode not in MODES:
            raise ValueError(f"DippAgent: mode must be one of {MODES}, got {mode!r}")
        super().__init__(cfg)
        planner = {"alpha": alpha, "hier_shortcut": shortcut, "frontier_fallback": frontier_fallback}
        self.cfg = replace(self.cfg, planner=replace(self.cfg.planner, **{
            k: (float(v) if k == "alpha" else bool(v)) for k, v in planner.items() if v is not None}))
        self.dipp_cfg = replace(dipp_cfg or DippConfig(), **overrides)
        self.potentials = potentials
        self.mode = mode
        self.name = name or f"dipp-{mode}"
        self.graph_cfg = graph_cfg or GraphConfig()
        self.graph_dir = None if graph_dir is None else Path(graph_dir)
        self.hier = HierarchicalPlanner(self.cfg.planner)
        self.reactive = ReactivePlanner(self.cfg.planner)
        self.graph = TopoGraph(self.graph_cfg)

    # the planner choices in effect, read where they live (PlannerConfig)
    alpha = property(lambda self: self.cfg.planner.alpha)
    shortcut = property(lambda self: self.cfg.planner.hier_shortcut)
    frontier_fallback = property(lambda self: self.cfg.planner.frontier_fallback)

    def settings(self) -> dict[str, Any]:
        """The mode, the planner choices and the DippConfig in effect."""
        return {"mode": self.mode, "alpha": self.alpha, "shortcut": self.shortcut,
                "frontier_fallback": self.frontier_fallback, **asdict(self.dipp_cfg)}

    # ------------------------------------------------------------------------------------- episode
    def on_reset(self) -> None:
        assert self.episode is not None
        self.window = MapWindow(self.spec)  # the 24 m the model reads (the whole map at 480 cells)
        self.potentials.reset(self.episode, self.window.spec)
        self.graph = self._load_graph()
        self._reset_goal_state()

    def on_retarget(self, keep_memory: bool) -> None:
        """A new goal: the potentials reset for it, the graph kept with ``keep_memory`` (else rebuilt)."""
        self.potentials.reset(self.episode, self.window.spec)
        self.graph = self.graph if keep_memory else TopoGraph(self.graph_cfg, scene=Path(self.episode.scene_id).stem)
        self._reset_goal_state()

    def _reset_goal_state(self) -> None:  # the search for one goal: targets, estimates, places given up
        self.replans = 0
        self.since_replan = 0
        self.target: tuple[float, float] | None = None
        self.target_kind: str | None = None  # "node", "goal" (the goal estimate) or "waypoint" (fusion)
        self.subgoal = None  # the HierarchicalPlanner's Subgoal or the ReactivePlanner's Waypoint
        self.goal_estimate: np.ndarray | None = None
        self.last_potentials: Potentials | None = None
        self.last_update = None
        self.given_up: list[tuple[float, float]] = []
        self.pending: tuple[float, float] | None = None  # the goal estimate from the potential not yet visited
        self._reached = False
        self._replan_now = False
        self._replan_cause = "initial"
        self.estimate_sources: dict[str, int] = {}  # goal estimates by source: "potential", "frontier"

    def graph_path(self) -> Path | None:
        """The scene's graph file under ``graph_dir`` (None without one)."""
        if self.graph_dir is None or self.episode is None:
            return None
        return self.graph_dir / f"{Path(self.episode.scene_id).stem}.topograph.json"

    def _load_graph(self) -> TopoGraph:
        path = self.graph_path()
        assert self.episode is not None
        if path is not None and path.is_file():
            return TopoGraph.load(path, self.graph_cfg)
        return TopoGraph(self.graph_cfg, scene=Path(self.episode.scene_id).stem)

    # ------------------------------------------------------------------------------------ deciding
    def after_mapping(self, smap: SemanticMap, pose: np.ndarray) -> None:
        if not self.window.whole:  # the model's window follows the agent (on a map beyond 24 m)
            with self.stage("window"):
                self.window.update(smap.data, pose[:2])

    def choose_target(self, smap: SemanticMap, pose: np.ndarray, observation: dict[str, Any]):
        self.since_replan += 1
        if self._replan_now or should_replan(self.since_replan, self._reached, self.cfg.planner,
                                             has_subgoal=self.target is not None):
            if not self._replan_now:
                self.count_replan("initial" if self.target is None else "reached" if self._reached else "cadence")
            self.replan(smap, pose)
        assert self.target is not None
        return self.target

    def replan(self, smap: SemanticMap, pose: np.ndarray) -> None:
        """One replanning step: traversability, potentials, graph update, waypoint."""
        self.replans += 1
        self.since_replan = 0
        self._reached = self._replan_now = False
        radius = self.cfg.sim.task.agent_radius
        with self.stage("graph"):
            r0, r1, c0, c1 = box = self._planning_box(smap.data)
            box_spec = self.spec if box == (0, self.spec.shape[0], 0, self.spec.shape[1]) else GridSpec(
                (round(self.spec.origin[0] + c0 * self.spec.resolution, 9),
                 round(self.spec.origin[1] + r0 * self.spec.resolution, 9)), self.spec.resolution, (r1 - r0, c1 - c0))
            trav = Traversability.from_map(smap.data[:, r0:r1, c0:c1], box_spec, radius)
            wmap = smap if self.window.whole else SemanticMap(self.window.crop(smap.data), self.window.spec,
                                                              smap.trail)
        with self.stage("sampling"):
            pots = self.potentials.predict(wmap, self.goal_category)
        self.last_potentials = pots
        with self.stage("graph"):
            u_topo, u_spec = pots.u_topo, pots.spec
            if not self.window.whole:  # the window's field onto the work grid (0 outside the window)
                u_topo, u_spec = self._on_map(u_topo, u_spec, trav.spec, (r0, c0))
            cands = extract_candidates(u_topo, u_spec, trav, self.graph_cfg, existing_xy=self.graph.positions)
            self.last_update = self.graph.update(cands, trav)
        with self.stage("planning"):
            allowed = self._allowed(smap, pots.spec)
            peak = nav_estimate(np.where(allowed, pots.u_nav, -np.inf), pots.spec, pose[:2])
            frontier = self._frontier_estimate(smap, pose, pots, allowed, peak)
            if self.mode == "hier":
                # the goal is never on the map here (MapAgent goes to it then), or it was given up
                goal = frontier or peak
                sub = self.hier.plan(self.graph, pose[:2], goal, trav)
                self.goal_estimate = goal.xy
                xy, kind = self._hier_target(sub, trav, pose[:2], pots.spec.resolution)
                self._set_target(xy, kind)
            else:
                # masked cells score -1, below any allowed cell of the [0, 1] fields
                u_nav = np.where(allowed, pots.u_nav, -1.0)
                u_topo = np.where(allowed, pots.u_topo, -1.0)
                sub = self.reactive.plan(u_nav, u_topo, pots.spec, pose[:2], trav, self.alpha)
                self.goal_estimate = sub.xy if frontier is None else frontier.xy
                self._set_target(self.goal_estimate, "waypoint")
            if self.dipp_cfg.verify_estimates:
                self.pending = None if frontier is not None else (float(self.goal_estimate[0]),
                                                                  float(self.goal_estimate[1]))
            self.subgoal = sub
            if self.note_target(self.target):  # A B A B: give this one up and choose again next step
                self.give_up_target("oscillation")
        path = self.graph_path()
        if path is not None:
            with self.stage("persist"):
                path.parent.mkdir(parents=True, exist_ok=True)
                self.graph.save(path)

    def _frontier_estimate(self, smap: SemanticMap, pose: np.ndarray, pots: Potentials,
                           allowed: np.ndarray, peak: GoalEstimate) -> GoalEstimate | None:
        """The nearest frontier (FBE's rule, given-up places excluded) when ``frontier_fallback`` is on
        and Û_nav's ``peak`` over the allowed cells (its nav_estimate) is too flat to go by
        (docs/agents.md); else None."""
        c = self.cfg.planner
        source = "potential"
        out = None
        if self.frontier_fallback:
            contrast = peak_contrast(pots.u_nav, pots.spec, peak.xy, allowed, c.nav_contrast_radius_m, c.nav_floor)
            if contrast < c.nav_confidence_m / self.potentials_cutoff_nav:
                xy = nearest_frontier(smap, pose, self.cfg.sim.task.agent_radius,
                                      min_distance=c.subgoal_reach_m + FRONTIER_REACH_MARGIN_M,
                                      min_cells=FrontierConfig().min_frontier_cells, exclude=self.given_up,
                                      exclude_radius=self.dipp_cfg.give_up_radius_m,
                                      clear_radius_m=c.agent_clear_radius_m)
                if xy is not None:
                    out, source = GoalEstimate(np.asarray(xy, dtype=float), "frontier"), "frontier"
        self.estimate_sources[source] = self.estimate_sources.get(source, 0) + 1
        return out

    @property
    def potentials_cutoff_nav(self) -> float:
        """d_cutoff^nav of the fields (Eq. 4): metres per unit of Û_nav's slope."""
        cfg = getattr(self.potentials, "potentials_cfg", None)
        return (cfg or PotentialsConfig()).cutoff_nav

    def _hier_target(self, sub, trav: Traversability, agent_xy: np.ndarray, field_res: float) -> tuple:
        """The hierarchical agent's target for a Subgoal: (xy, "node" or "goal"). The paper's rule
        (``shortcut`` off): the subgoal node, or a later one nearer the goal (``_node_ahead``).
        With ``shortcut``: the goal estimate once it is reachable over known free space, else the
        farthest node of the path from there on that the agent sees over known free space."""
        goal_xy = sub.goal.xy
        if self.shortcut and self._reachable_known(trav, agent_xy, goal_xy, field_res):
            return goal_xy, "goal"
        node = self._node_ahead(sub, trav, agent_xy) if sub.kind == "node" else None
        if node is None:
            return goal_xy, "goal"
        if self.shortcut:
            rest = list(sub.path[sub.path.index(node):])
            xy = np.array([self.graph.position(n) for n in rest], dtype=float)
            seen = pairs_clear(trav.free, trav.spec, np.repeat(np.asarray(agent_xy, float)[None], len(rest), 0), xy)
            if seen.any():
                node = rest[int(np.flatnonzero(seen)[-1])]
        return self.graph.position(node), "node"

    def _reachable_known(self, trav: Traversability, agent_xy, goal_xy, field_res: float) -> bool:
        """Whether the goal estimate lies within one field cell (or the subgoal reach) of known free
        space that the agent reaches over known free space (coarse blocks, as the graph's A*)."""
        f = self.graph_cfg.astar_downsample
        spec = coarse_spec(trav.spec, f)
        passable = trav.block_fraction("free", f) > 0
        xy = spec.cell_to_world(np.indices(spec.shape).transpose(1, 2, 0))
        near_goal = np.hypot(xy[..., 0] - goal_xy[0], xy[..., 1] - goal_xy[1]) <= max(self.cfg.planner.subgoal_reach_m,
                                                                                       field_res)
        passable |= near_goal & (trav.block_fraction("blocked", f) < 1.0 - 1e-6)
        a = spec.world_to_cell(np.asarray(agent_xy, dtype=float))
        if not (spec.contains_cell(a) and near_goal.any()):
            return False
        passable[a[0], a[1]] = True
        labels, _ = ndimage.label(passable, structure=np.ones((3, 3), dtype=bool))
        return bool(labels[a[0], a[1]] and np.any(labels[near_goal] == labels[a[0], a[1]]))

    def _node_ahead(self, sub, trav: Traversability, agent_xy: np.ndarray) -> int | None:
        """The subgoal node, or a later one on the path, that is nearer the goal than the agent by
        geodesic distance over the map (``goal_distance_map``); None when the agent is already
        past every remaining node (the graph's node nearest the goal in straight line can lie behind
        a wall, and the way round to the goal then leads away from it)."""
        spec, dist = goal_distance_map(trav, sub.goal.xy, self.graph_cfg.astar_downsample)

        def d(xy) -> float:
            rc = spec.world_to_cell(xy)
            return float(dist[rc[0], rc[1]]) if spec.contains_cell(rc) else math.inf

        d_agent = d(agent_xy)
        if not math.isfinite(d_agent):
            return sub.node_id  # the map cannot tell: follow the graph
        for nid in sub.path[sub.path.index(sub.node_id):]:
            if d(self.graph.position(nid)) < d_agent - self.cfg.planner.subgoal_reach_m / 2:
                return int(nid)
        return None

    def _planning_box(self, data: np.ndarray) -> tuple[int, int, int, int]:
        """(r0, r1, c0, c1): the part of the map the graph and the planners work on. The whole map up
        to the model's 24 m; on a larger one, the box holding the model window, the start-centred
        24 m square and whatever is mapped, grown by PLAN_MARGIN_M, in whole window steps (so the
        graph's coarse grids and the window line up). The rest of the map is unknown space."""
        n = self.spec.shape[0]
        if self.window.whole:
            return 0, n, 0, n
        seen = (data[CH_OBSTACLE] > 0) | (data[CH_EXPLORED] > 0)
        rows, cols = np.flatnonzero(seen.any(axis=1)), np.flatnonzero(seen.any(axis=0))
        (wr, wc), size, home = self.window.offset, self.window.size, self.window.home
        lo = [min([wr, home] + ([int(rows[0])] if len(rows) else [])),
              min([wc, home] + ([int(cols[0])] if len(cols) else []))]
        hi = [max([wr + size, home + size] + ([int(rows[-1]) + 1] if len(rows) else [])),
              max([wc + size, home + size] + ([int(cols[-1]) + 1] if len(cols) else []))]
        g = int(math.ceil(PLAN_MARGIN_M / self.spec.resolution))
        lo = [max(0, (v - g) // STEP_CELLS * STEP_CELLS) for v in lo]
        hi = [min(n, -(-(v + g) // STEP_CELLS) * STEP_CELLS) for v in hi]
        return lo[0], hi[0], lo[1], hi[1]

    def _on_map(self, u: np.ndarray, spec: GridSpec, box: GridSpec, box_offset) -> tuple[np.ndarray, GridSpec]:
        """A field on the model window's grid, resampled to the graph's work grid of the planning box
        (which holds the window, a whole number of work cells in), 0 outside the window."""
        from dipp.graph.candidates import resample_field

        f = self.graph_cfg.work_downsample
        work = coarse_spec(box, f)
        out = np.zeros(work.shape, dtype=np.float32)
        r, c = ((o - b) // f for o, b in zip(self.window.offset, box_offset))
        part = resample_field(u, spec, coarse_spec(self.window.spec, f))
        out[r:r + part.shape[0], c:c + part.shape[1]] = part[:work.shape[0] - r, :work.shape[1] - c]
        return out, work

    def _allowed(self, smap: SemanticMap, spec: GridSpec) -> np.ndarray:
        """Field cells a goal estimate or waypoint may lie on (see the module docstring)."""
        allowed = np.ones(spec.shape, dtype=bool)
        xy = spec.cell_to_world(np.indices(spec.shape).transpose(1, 2, 0))
        if self.dipp_cfg.unexplored_only:
            explored = cell_fraction(self.window.crop(smap.data[CH_EXPLORED]) != 0, self.window.spec, spec)
            allowed &= explored < self.dipp_cfg.explored_fraction
            if self.pending is not None:  # not visited yet: explored round it is not looked at
                allowed |= np.hypot(xy[..., 0] - self.pending[0], xy[..., 1] - self.pending[1]) <= spec.resolution
        if self.given_up and self.dipp_cfg.give_up_radius_m > 0:
            for p in self.given_up:
                allowed &= np.hypot(xy[..., 0] - p[0], xy[..., 1] - p[1]) > self.dipp_cfg.give_up_radius_m
        if not allowed.any():
            self.given_up.clear()  # everything has been tried: start over rather than stand still
            allowed[:] = True
        return allowed

    def _set_target(self, xy, kind: str) -> None:
        new = (float(xy[0]), float(xy[1]))
        self.restart_progress_if_new(self.target, new)
        self.target, self.target_kind = new, kind

    def after_plan(self, plan: LocalPlan) -> None:
        if self.target is None:
            return
        since_progress = self.note_progress(plan.distance_to_goal)
        failed = plan.reason in ("unreachable", "at_goal") or since_progress >= self.dipp_cfg.stall_steps
        if plan.reached and not failed:
            self._reached = True
            if self.target_kind != "node":  # the estimated goal place, and no goal there
                if self._is_pending(self.target) and plan.reason != "fallback_nearest":
                    self.look_around()  # at the estimate itself, not at the known cell nearest it
                self.given_up.append(self.target)
                self.pending = None
            return
        if failed:
            self.give_up_target(plan.reason if plan.reason in ("unreachable", "at_goal") else "no_progress")

    def _is_pending(self, xy) -> bool:
        """Whether ``xy`` is the goal estimate from the potential that is waiting to be visited."""
        return self.pending is not None and math.dist(self.pending, xy) <= self.cfg.planner.same_target_m

    def give_up_target(self, cause: str) -> None:
        """A node it cannot get to: head for the goal estimate until the next replanning step; the
        goal estimate or a fusion waypoint: never again within ``give_up_radius_m``, and replan."""
        if self.target is None:
            return
        self.note_given_up(cause)
        if self.target_kind == "node" and self.goal_estimate is not None:
            self._set_target(self.goal_estimate, "goal")
        else:
            if self._is_pending(self.target):
                self.pending = None
            self.given_up.append(self.target)
            self._replan_now = True

    # ---------------------------------------------------------------------------------- reporting
    def diagnostics(self) -> dict[str, Any]:
        d = super().diagnostics()
        pos = self.graph.positions
        d.update({
            "mode": self.mode,
            "replans": self.replans,
            "nodes": [[round(float(x), 4), round(float(y), 4)] for x, y in pos],
            "num_nodes": int(len(pos)),
            "node_ids": [int(i) for i in self.graph.ids],
            "edges": sorted([int(min(u, v)), int(max(u, v))] for u, v in self.graph.graph.edges),
            "num_edges": int(self.graph.num_edges),
            "given_up": len(self.given_up),
            "estimate_sources": dict(sorted(self.estimate_sources.items())),
            "shortcut": self.shortcut if self.mode == "hier" else None,
            "frontier_fallback": self.frontier_fallback,
            "window_moves": self.window.moves,
            "alpha": self.alpha if self.mode == "fusion" else None,
            "potentials": self.potentials.settings(),
            "graph_file": None if self.graph_path() is None else str(self.graph_path()),
        })
        return d
