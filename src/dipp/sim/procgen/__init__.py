"""Procedural houses (``dipp scenes generate``): rectilinear floor plans with a corridor spine,
furnished by room-type priors, every one a valid ``dipp-scene/1`` scene.

``generate_house(seed)`` is a pure function of the seed and the config: the same seed gives the same
house, byte for byte after ``save_scene``. The scene is named ``proc-<seed>`` (at least 6 digits).

Two distributions, one config (``ProcgenConfig``; ``dipp scenes generate --preset``): ``gibson``
(the defaults, matched to Gibson's ObjectNav scenes) and ``v1`` (val-v1's, which it regenerates
byte for byte). docs/houses.md describes the layouts, the door rules and the furniture; the
modules of this package are the steps: ``layout`` (which rooms, placed as rectangles), ``doors``,
``furnishing`` (and the navigability checks), ``floorplan`` (the plan and its Scene), ``priors``
(the room-type tables).
"""

from __future__ import annotations

import dataclasses
import operator
import os
from pathlib import Path

import numpy as np

from dipp.config import GridConfig, ProcgenConfig, TaskConfig
from dipp.geometry.grid import GridSpec, rasterize_polygon
from dipp.sim.procgen.doors import connect_rooms
from dipp.sim.procgen.floorplan import GENERATOR_VERSION, FloorPlan, plan_scene, recorded_config
from dipp.sim.procgen.furnishing import furnish_house, room_connected, room_free_space
from dipp.sim.procgen.layout import draw_layout, fits_limits, sample_program, transform
from dipp.sim.procgen.priors import LAYOUTS, PRIVATE, PUBLIC, ROOM_PRIORS, SMALL_CATEGORIES
from dipp.sim.scene import Scene, SceneError, save_scene, validate_scene

__all__ = ["DEFAULT_CONFIG", "GENERATOR_VERSION", "LAYOUTS", "PRIVATE", "PUBLIC", "ROOM_PRIORS", "SMALL_CATEGORIES",
           "generate_house", "generate_scenes", "house_seed", "recorded_config", "scene_name"]

DEFAULT_CONFIG = ProcgenConfig()


def scene_name(seed: int) -> str:
    """The name (and file stem) of the house of ``seed``: ``proc-`` and at least 6 digits."""
    return f"proc-{_check_seed(seed):06d}"


def house_seed(seed: int, index: int) -> int:
    """Seed of house ``index`` of the set made from ``seed``: a SeedSequence child, so it does not
    depend on how many houses the set has (a resumed or extended set keeps its houses)."""
    ss = np.random.SeedSequence(_check_seed(seed), spawn_key=(operator.index(index),))
    return int(ss.generate_state(1, dtype=np.uint64)[0])


def _check_seed(seed) -> int:
    if isinstance(seed, bool):
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    try:
        seed = operator.index(seed)
    except TypeError:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}") from None
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    return seed


def generate_house(seed: int, cfg: ProcgenConfig = DEFAULT_CONFIG) -> Scene:
    """A furnished house for ``seed`` (a non-negative integer), named ``scene_name(seed)``.

    The scene passes ``validate_scene``, stays within the config's limits (rooms, area, extent),
    and its navigable grid (``scene_grids`` for an agent of ``cfg.agent_radius``) is one
    8-connected component that reaches into every room. ``extras["generator"]`` records the seed,
    the layout kind and the config. Raises ValueError on a bad seed or config and RuntimeError
    when no plan meets the limits in ``cfg.max_layout_attempts`` tries (only with tight limits).
    """
    seed = _check_seed(seed)
    if not isinstance(cfg, ProcgenConfig):
        raise ValueError(f"cfg must be a ProcgenConfig, got {type(cfg).__name__}")
    rng = np.random.default_rng(seed)
    name = scene_name(seed)
    task = TaskConfig(agent_radius=cfg.agent_radius)
    for _ in range(cfg.max_layout_attempts):
        plan = draw_plan(rng, cfg)
        if plan is None:
            continue
        shell = plan_scene(name, plan, [], cfg, seed)
        try:  # the plan's borders are built to the format's rules; the check guards rare ties
            validate_scene(shell, name)
        except SceneError:
            continue
        spaces = [room_free_space(plan, i, cfg) for i in range(len(plan.rooms))]
        if not all(room_connected(sp, [], cfg.agent_radius) for sp in spaces):
            continue  # a door or a room the agent cannot pass even empty: draw another plan
        spec = GridSpec.covering(shell.bounds(), GridConfig().resolution)  # the grid scene_grids makes
        masks = [rasterize_polygon(spec, np.asarray(r.polygon)) for r in shell.rooms]
        scene = furnish_house(rng, plan, name, seed, cfg, task, masks, spaces)
        if scene is None:
            continue
        validate_scene(scene, name)  # a failure here is a bug in the generator, not bad luck
        return scene
    raise RuntimeError(
        f"seed {seed}: no house met the limits in {cfg.max_layout_attempts} floor plans (rooms "
        f"{cfg.min_rooms}..{cfg.max_rooms}, area {cfg.min_area}..{cfg.max_area} m², extent <= {cfg.max_extent} m)")


def generate_scenes(out_dir: str | os.PathLike, count: int, seed: int = 0, cfg: ProcgenConfig = DEFAULT_CONFIG,
                    progress: bool = True) -> list[Path]:
    """Write ``count`` houses into ``out_dir`` as ``proc-s<seed>-<i>.json`` and return their paths in
    order. House i is ``generate_house(house_seed(seed, i))`` renamed for the set (its own seed stays in
    ``extras["generator"]``); existing files are kept, so a killed run resumes."""
    from tqdm import tqdm

    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise ValueError(f"count must be a non-negative integer, got {count!r}")
    seed = _check_seed(seed)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ValueError(f"{out}: not a directory")
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in tqdm(range(count), desc="houses", unit="house", disable=not progress):
        name = f"proc-s{seed}-{i:05d}"
        path = out / f"{name}.json"
        if not path.exists():
            save_scene(dataclasses.replace(generate_house(house_seed(seed, i), cfg), name=name), path)
        paths.append(path)
    return paths


def draw_plan(rng: np.random.Generator, cfg: ProcgenConfig) -> FloorPlan | None:
    program = sample_program(rng, cfg)
    rooms, kind = draw_layout(rng, program, cfg)
    if rooms is None or not fits_limits(rooms, cfg):
        return None
    transform(rooms, int(rng.integers(4)), bool(rng.random() < 0.5))
    order = {t: k for k, t in enumerate(PUBLIC + ("hallway",) + PRIVATE)}
    rooms.sort(key=lambda r: order[r.spec.type])  # stable: the living room is rooms[0]
    counts: dict[str, int] = {}
    for r in rooms:
        counts[r.spec.type] = counts.get(r.spec.type, 0) + 1
        r.id = f"{r.spec.type}_{counts[r.spec.type]}"
    doors = connect_rooms(rng, rooms, cfg)
    if doors is None:
        return None
    return FloorPlan(rooms, doors, kind, cfg.wall_height)
