"""Training pairs from map snapshots (paper Sec. IV-B, Fig. 3 step 3).

A pair is (m_t, g, x_0 = [U_topo, U_nav]):

- m_t: the agent's partial map (19, 480, 480) at 5 cm, in its GridSpec centred on the episode start,
  pooled to ``DataConfig.cell_size`` (``map_pool``: "max" or "mean") -> (19, S, S) in [0, 1];
- g: a goal category index (0..5). By default one pair per goal category present in the scene
  (with a reachable success zone), so one snapshot gives several pairs that share the map and
  U_topo; ``DataConfig.goals_per_snapshot = k`` takes a random k of them instead;
- x_0: U_topo and U_nav(g) computed on the scene's COMPLETE grids (``dipp.potentials``), so the
  model learns structure it has not seen, transferred into the agent map's frame
  (``dipp.geometry.grid.transfer``: 0 outside the house) and pooled the same way (``field_pool``);
- nodes: the ground-truth topological nodes (N, 2) as continuous cell coordinates (row, col) of
  the pair grid, cell centres at integers; nodes outside the agent's map are left out;
- rooms: the dense layout target, the room class (dipp.categories.ROOM_CLASSES) of every cell of the
  pair grid, seen or not (the most common class among its 5 cm cells; ROOM_UNKNOWN everywhere for a
  scene without rooms). With the U_nav of every goal the snapshot's pairs hold (and zero fields for
  the goals the scene lacks, ``SceneTargets.absent``), it is what a model imagining the unseen house
  learns from: every category's potential at once, as PONI predicts them.

Pure functions over arrays, except ``scene_targets`` which reads a World.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dipp.categories import GOAL_CATEGORIES, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES, ROOM_OUTSIDE, ROOM_TYPES, ROOM_UNKNOWN
from dipp.config import DataConfig, PotentialsConfig, TaskConfig
from dipp.data.trajectories import Snapshot
from dipp.geometry.grid import GridSpec, transfer
from dipp.potentials import ground_truth_potentials, topo_nodes, topo_potential, traversable_space
from dipp.sim.rooms import room_raster
from dipp.sim.world import World


@dataclass(frozen=True)
class SceneTargets:
    """Goal-independent and per-goal ground truth of one scene, on the scene's own grid."""

    spec: GridSpec  # the scene grid (world.grids.spec)
    u_topo: np.ndarray  # (H, W) float32 in [0, 1]
    u_nav: dict[int, np.ndarray]  # goal index -> (H, W) float32, for goals with a reachable success zone
    nodes: np.ndarray  # (N, 2) float64 ground-truth node cells (row, col) of the scene grid
    absent: tuple[int, ...]  # goal indices with no instance in the scene
    unreachable: tuple[int, ...]  # goal indices present but with no traversable cell in their success zone
    rooms: np.ndarray | None = None  # (H, W) int32 index into the scene's rooms, -1 outside; None: no rooms
    room_types: tuple[int, ...] = ()  # the class (ROOM_CLASSES) of each of the scene's rooms

    @property
    def goals(self) -> tuple[int, ...]:
        """Goal indices that give pairs, ascending."""
        return tuple(sorted(self.u_nav))


@dataclass(frozen=True)
class SnapshotPairs:
    """The pairs of one snapshot: one map and U_topo, one U_nav per goal."""

    map: np.ndarray  # (C, S, S) float32 in [0, 1]
    u_topo: np.ndarray  # (S, S) float32 in [0, 1]
    goals: np.ndarray  # (G,) int64 goal indices
    u_nav: np.ndarray  # (G, S, S) float32 in [0, 1]
    nodes: np.ndarray  # (N, 2) float32 pair-grid cells (row, col)
    rooms: np.ndarray  # (S, S) uint8 room classes (ROOM_CLASSES; ROOM_UNKNOWN where the scene has no rooms)
    room_ids: np.ndarray  # (S, S) uint8 1 + the room's index in the scene, 0 outside, ROOM_UNKNOWN as above
    pose: np.ndarray  # (3,) true world pose at the snapshot
    pose_estimate: np.ndarray  # (3,) the agent's own pose estimate
    map_origin: tuple[float, float]  # world (x, y) of the agent map's (and the pair grid's) corner
    step: int
    kind: str

    def __len__(self) -> int:
        return len(self.goals)


def scene_targets(world: World, cfg: PotentialsConfig | None = None, task: TaskConfig | None = None) -> SceneTargets:
    """Nodes, U_topo and every goal's U_nav of a scene's complete grids (geometric nodes: the same
    kind of target for simulator and mesh scenes)."""
    cfg = cfg or PotentialsConfig()
    task = task or world.config.task
    grids = world.grids
    res = grids.spec.resolution
    trav = traversable_space(grids, cfg)
    graph = topo_nodes(trav, res, cfg)
    u_topo = topo_potential(trav, graph.nodes, res, cfg.cutoff_topo)
    cats = list(world.instance_categories)
    u_nav: dict[int, np.ndarray] = {}
    absent, unreachable = [], []
    for g, name in enumerate(GOAL_CATEGORIES):
        if name not in cats:
            absent.append(g)
            continue
        fields = ground_truth_potentials(grids, name, cats, cfg, task=task, u_topo=u_topo)
        if fields is None:
            unreachable.append(g)
        else:
            u_nav[g] = fields[1]
    rooms, types = None, ()
    if world.scene is not None:
        if len(world.scene.rooms) >= ROOM_UNKNOWN:
            raise ValueError(f"{len(world.scene.rooms)} rooms: the pairs' room rasters hold at most {ROOM_UNKNOWN - 1}")
        rooms = room_raster(world.scene, grids.spec)
        types = tuple(1 + ROOM_TYPES.index(r.type) for r in world.scene.rooms)
    return SceneTargets(grids.spec, u_topo, u_nav, np.asarray(graph.nodes, dtype=np.float64).reshape(-1, 2),
                        tuple(absent), tuple(unreachable), rooms, types)


def pool(a: np.ndarray, factor: int, rule: str) -> np.ndarray:
    """Block-pool the last two axes of ``a`` by ``factor`` ("max" or "mean"); sides must divide."""
    if factor < 1:
        raise ValueError(f"pool factor must be >= 1, got {factor}")
    if rule not in ("max", "mean"):
        raise ValueError(f"pooling rule must be 'max' or 'mean', got {rule!r}")
    h, w = a.shape[-2:]
    if h % factor or w % factor:
        raise ValueError(f"a {h}x{w} grid does not split into {factor}x{factor} blocks")
    if factor == 1:
        return a.astype(np.float32)
    blocks = a.reshape(a.shape[:-2] + (h // factor, factor, w // factor, factor))
    if rule == "max":
        return blocks.max(axis=(-3, -1)).astype(np.float32)
    return blocks.mean(axis=(-3, -1), dtype=np.float32)


def pool_classes(a: np.ndarray, factor: int, num_classes: int = NUM_ROOM_CLASSES) -> np.ndarray:
    """Block-pool a class raster (rows, cols) of uint8 by ``factor``: each block's most common class (the
    lowest on a tie); values >= ``num_classes`` (ROOM_UNKNOWN) count only where nothing else is there."""
    if factor < 1:
        raise ValueError(f"pool factor must be >= 1, got {factor}")
    h, w = a.shape
    if h % factor or w % factor:
        raise ValueError(f"a {h}x{w} grid does not split into {factor}x{factor} blocks")
    if factor == 1:
        return a.astype(np.uint8)
    blocks = a.reshape(h // factor, factor, w // factor, factor)
    counts = np.stack([(blocks == k).sum(axis=(1, 3)) for k in range(num_classes)])
    out = counts.argmax(axis=0).astype(np.uint8)
    out[counts.sum(axis=0) == 0] = ROOM_UNKNOWN
    return out


def pair_spec(map_spec: GridSpec, cfg: DataConfig) -> GridSpec:
    """The pair grid: the agent map's placement at ``cfg.cell_size``."""
    f = cfg.pool_factor
    if map_spec.shape[0] % f or map_spec.shape[1] % f:
        raise ValueError(f"agent map of {map_spec.shape} cells does not split into {f}x{f} blocks")
    return GridSpec(map_spec.origin, cfg.cell_size, (map_spec.shape[0] // f, map_spec.shape[1] // f))


def nodes_to_pair_grid(nodes: np.ndarray, scene_spec: GridSpec, spec: GridSpec) -> np.ndarray:
    """Scene-grid node cells (N, 2) -> continuous (row, col) of a pair grid (cell centres at
    integers); nodes outside the pair grid are dropped."""
    nodes = np.asarray(nodes, dtype=np.float64).reshape(-1, 2)
    xy = scene_spec.cell_to_world(nodes)
    rc = np.stack([(xy[:, 1] - spec.origin[1]) / spec.resolution - 0.5,
                   (xy[:, 0] - spec.origin[0]) / spec.resolution - 0.5], axis=1)
    keep = np.all((rc >= -0.5) & (rc < np.asarray(spec.shape) - 0.5), axis=1)
    return rc[keep].astype(np.float32)


def select_goals(targets: SceneTargets, cfg: DataConfig, rng: np.random.Generator) -> list[int]:
    """The goals of one snapshot's pairs: every goal with a target, or a random ``goals_per_snapshot``
    of them (ascending either way)."""
    goals = list(targets.goals)
    k = cfg.goals_per_snapshot
    if k and k < len(goals):
        goals = sorted(int(g) for g in rng.choice(goals, size=k, replace=False))
    return goals


def snapshot_pairs(snapshot: Snapshot, targets: SceneTargets, goals: Sequence[int], cfg: DataConfig) -> SnapshotPairs:
    """Pool a snapshot's map and cut the complete-map targets to its frame."""
    smap = snapshot.map
    if smap.data.shape[0] != NUM_MAP_CHANNELS:
        raise ValueError(f"snapshot map must have {NUM_MAP_CHANNELS} channels, got {smap.data.shape}")
    missing = [g for g in goals if g not in targets.u_nav]
    if missing:
        names = [GOAL_CATEGORIES[g] if 0 <= g < len(GOAL_CATEGORIES) else g for g in missing]
        raise ValueError(f"no U_nav for goal(s) {names} in this scene (absent, unreachable or not a goal)")
    f = cfg.pool_factor
    spec = pair_spec(smap.spec, cfg)
    m = pool(smap.data, f, cfg.map_pool)
    u_topo = pool(transfer(targets.u_topo, targets.spec, smap.spec), f, cfg.field_pool)
    s = spec.shape
    u_nav = np.zeros((len(goals),) + s, dtype=np.float32)
    for k, g in enumerate(goals):
        u_nav[k] = pool(transfer(targets.u_nav[g], targets.spec, smap.spec), f, cfg.field_pool)
    nodes = nodes_to_pair_grid(targets.nodes, targets.spec, spec)
    if targets.rooms is None:
        rooms = room_ids = np.full(s, ROOM_UNKNOWN, dtype=np.uint8)
    else:  # beyond the scene grid lies no room: outside
        ids = (transfer(targets.rooms, targets.spec, smap.spec, fill=-1) + 1).astype(np.uint8)
        room_ids = pool_classes(ids, f, len(targets.room_types) + 1)
        classes = np.array((ROOM_OUTSIDE,) + targets.room_types, dtype=np.uint8)
        rooms = pool_classes(classes[ids], f)
    return SnapshotPairs(m, u_topo, np.asarray(goals, dtype=np.int64), u_nav, nodes, rooms, room_ids,
                         np.asarray(snapshot.pose, dtype=np.float64), np.asarray(snapshot.pose_estimate, np.float64),
                         (float(smap.spec.origin[0]), float(smap.spec.origin[1])), int(snapshot.step), snapshot.kind)
