"""``dipp dataset build``: training pairs from a folder of scenes.

The work is split into deterministic units before anything runs:

1. Scenes (``*.json`` dipp scenes, ``*.ply`` / ``*.glb`` meshes) are split into train and val by a
   seeded permutation (``DataConfig.val_fraction`` of them, at least one when there are two or
   more), so the two splits never share a scene. Pairs are split in the same proportion.
2. Each split's pairs are planned as trajectories, dealt round-robin over its scenes (in a seeded
   order) until the planned pairs reach the split's share of ``samples``: a trajectory gives
   ``snapshots_per_trajectory`` snapshots x (the goals present in its scene, or
   ``goals_per_snapshot``); the last one is cut to the exact count. Scenes without any goal
   category get none (counted in the manifest).
3. A shard is ``trajectories_per_shard`` trajectories of one scene. Trajectory t of scene s draws
   everything from ``derive_seed(seed, "trajectory", s, t)``, so a shard's bytes depend only on
   (scenes, samples, seed, config): not on ``workers``, ``--shard`` or on what ran before.

Shards appear only complete (written, then renamed); a resumed build skips the ones on disk. With
``shard=(i, n)`` this process builds only the shards whose index is i modulo n (one slice per
machine); copy the slices into one folder and run the build once more there (it only checks and
writes the manifest) to join them. ``manifest.json`` is rewritten at the end from what is on disk.
"""

from __future__ import annotations

import hashlib
import json
import math
import multiprocessing
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

import dipp
from dipp.categories import GOAL_CATEGORIES, MAP_CHANNELS, ROOM_CLASSES
from dipp.config import DataConfig, to_dict
from dipp.data.pairs import scene_targets, select_goals, snapshot_pairs
from dipp.data.shards import (
    MANIFEST,
    MANIFEST_FORMAT,
    SHARD_FORMAT,
    DatasetError,
    ShardError,
    map_encoding_for,
    read_manifest,
    read_shard,
    shard_arrays,
    shard_bytes,
    write_shard_bytes,
)
from dipp.data.trajectories import run_trajectory, snapshot_schedule, trajectory_kind
from dipp.fileio import atomic_write_text
from dipp.seeding import derive_seed
from dipp.validation import folder_lock

SPLITS = ("train", "val")
SCENE_SUFFIXES = (".json", ".ply", ".glb", ".gltf")
# Bytes on disk per pair and per snapshot per cell of the S x S grid, for the free-space check: about
# 3x what benchmarks/bench_dataset.py measures on generated houses at the defaults (1.1 kB per pair
# at 96 x 96, 1.2 kB with mean-pooled maps), so that larger scans still fit. An estimate, not a limit.
_BYTES_PER_PAIR_CELL = 0.25
_BYTES_PER_SNAPSHOT_CELL = 0.5


# ----------------------------------------------------------------------------------------- plan
@dataclass(frozen=True)
class SceneInfo:
    name: str  # file name inside the scenes folder
    goals: tuple[int, ...]  # goal indices with at least one instance in the scene
    sha256: str  # of the scene file, so a changed scene is a different build


@dataclass(frozen=True)
class ShardPlan:
    split: str
    index: int  # within the split
    scene: str
    trajectories: tuple[int, ...]  # trajectory indices within the scene
    max_pairs: tuple[int, ...]  # planned pairs of each trajectory (the last one of a split may be cut)

    @property
    def file(self) -> str:
        return f"{self.split}/shard-{self.index:05d}.npz"

    @property
    def planned_pairs(self) -> int:
        return sum(self.max_pairs)


@dataclass(frozen=True)
class BuildPlan:
    samples: int
    seed: int
    cfg: DataConfig
    scenes: dict[str, SceneInfo]
    splits: dict[str, tuple[str, ...]]  # split -> scene names
    pairs: dict[str, int]  # split -> planned pairs
    shards: tuple[ShardPlan, ...]  # train shards, then val shards
    fingerprint: str


def list_scenes(scenes_dir: str | Path) -> list[Path]:
    """Scene files of a folder, sorted by name (mesh sidecars ``*.objects.json`` are not scenes)."""
    d = Path(scenes_dir)
    if not d.is_dir():
        raise DatasetError(f"{d}: scenes folder not found")
    paths = sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in SCENE_SUFFIXES
                   and not p.name.endswith(".objects.json"))
    if not paths:
        raise DatasetError(f"{d}: no scene files ({', '.join('*' + s for s in SCENE_SUFFIXES)})")
    return paths


def scene_info(path: Path, cfg: DataConfig) -> SceneInfo:
    """Which goal categories a scene holds (a dipp scene is read and validated; a mesh is loaded)."""
    from dipp.sim.scene import load_scene
    from dipp.sim.world import load_world

    data = path.read_bytes()
    if path.suffix.lower() == ".json":
        cats = {o.category for o in load_scene(path).objects}
    else:
        cats = set(load_world(path, cfg.sim).instance_categories)
    goals = tuple(g for g, name in enumerate(GOAL_CATEGORIES) if name in cats)
    return SceneInfo(path.name, goals, hashlib.sha256(data).hexdigest())


def split_scenes(names: list[str], val_fraction: float, seed: int) -> dict[str, tuple[str, ...]]:
    """Disjoint train / val scene lists (each sorted) from a seeded permutation."""
    n = len(names)
    n_val = 0 if val_fraction <= 0 or n < 2 else min(n - 1, max(1, round(val_fraction * n)))
    order = np.random.default_rng(derive_seed(seed, "split")).permutation(n)
    val = sorted(names[i] for i in order[:n_val])
    return {"train": tuple(sorted(set(names) - set(val))), "val": tuple(val)}


def pairs_per_trajectory(info: SceneInfo, cfg: DataConfig) -> int:
    k = len(info.goals)
    if cfg.goals_per_snapshot:
        k = min(k, cfg.goals_per_snapshot)
    return cfg.snapshots_per_trajectory * k


def _plan_split(split: str, names: tuple[str, ...], scenes: dict[str, SceneInfo], n_pairs: int, seed: int,
                cfg: DataConfig) -> list[ShardPlan]:
    eligible = [s for s in names if scenes[s].goals]
    if n_pairs <= 0:
        return []
    if not eligible:
        raise DatasetError(f"no {split} scene holds any goal category ({', '.join(GOAL_CATEGORIES)}): no pairs "
                           "can be made")
    order = [eligible[i] for i in np.random.default_rng(derive_seed(seed, "deal", split)).permutation(len(eligible))]
    per_scene: dict[str, list[tuple[int, int]]] = {s: [] for s in order}
    total, u = 0, 0
    while total < n_pairs:
        s = order[u % len(order)]
        cap = min(pairs_per_trajectory(scenes[s], cfg), n_pairs - total)
        per_scene[s].append((u // len(order), cap))
        total += cap
        u += 1
    shards: list[ShardPlan] = []
    k = cfg.trajectories_per_shard
    for s in sorted(per_scene):
        trajs = per_scene[s]
        for i in range(0, len(trajs), k):
            chunk = trajs[i:i + k]
            shards.append(ShardPlan(split, len(shards), s, tuple(t for t, _ in chunk), tuple(c for _, c in chunk)))
    return shards


def plan_build(scenes_dir: str | Path, samples: int, seed: int = 0, cfg: DataConfig | None = None) -> BuildPlan:
    """The deterministic plan of a build: scene split, trajectories and shards."""
    cfg = cfg or DataConfig()
    if isinstance(samples, bool) or not isinstance(samples, (int, np.integer)) or samples < 1:
        raise DatasetError(f"samples must be a positive integer, got {samples!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise DatasetError(f"seed must be a non-negative integer, got {seed!r}")
    samples, seed = int(samples), int(seed)
    infos = {p.name: scene_info(p, cfg) for p in list_scenes(scenes_dir)}
    splits = split_scenes(sorted(infos), cfg.val_fraction, seed)
    n_val = round(samples * cfg.val_fraction) if splits["val"] else 0
    pairs = {"train": samples - n_val, "val": n_val}
    shards = tuple(sh for split in SPLITS for sh in _plan_split(split, splits[split], infos, pairs[split], seed, cfg))
    key = {"samples": samples, "seed": seed, "config": to_dict(cfg),
           "scenes": [[s.name, s.sha256] for s in infos.values()], "format": SHARD_FORMAT}
    fingerprint = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return BuildPlan(samples, seed, cfg, infos, splits, pairs, shards, fingerprint)


def parse_shard_spec(text: str) -> tuple[int, int]:
    """``"I/N"`` -> (I, N) with 0 <= I < N: this machine's slice of the shards."""
    try:
        i, n = (int(v) for v in str(text).split("/"))
    except ValueError:
        raise DatasetError(f"--shard {text!r}: expected I/N with integers, e.g. 0/4") from None
    if not 0 <= i < n:
        raise DatasetError(f"--shard {text!r}: need 0 <= I < N")
    return i, n


def estimate_bytes(pairs: int, snapshots: int, size: int) -> int:
    """Rough bytes on disk of that many pairs and snapshots (the free-space check)."""
    return int(size * size * (pairs * _BYTES_PER_PAIR_CELL + snapshots * _BYTES_PER_SNAPSHOT_CELL)) + 4096


# ------------------------------------------------------------------------------------- one shard
_CONTEXT: dict = {}  # per process: the last scene's world, env and targets (a worker keeps one scene)


def _scene_context(path: Path, cfg: DataConfig):
    from dipp.sim.env import ObjectNavEnv
    from dipp.sim.world import load_world

    key = (str(path), json.dumps(to_dict(cfg), sort_keys=True))
    if _CONTEXT.get("key") != key:
        _CONTEXT.clear()
        world = load_world(path, cfg.sim)
        env = ObjectNavEnv(world, cfg.sim, seed=0)  # noise streams are re-seeded per trajectory
        targets = scene_targets(world, cfg.potentials, cfg.sim.task)
        _CONTEXT.update(key=key, world=world, env=env, targets=targets)
    return _CONTEXT["world"], _CONTEXT["env"], _CONTEXT["targets"]


def build_shard(plan: ShardPlan, scenes_dir: str | Path, out_dir: str | Path, seed: int, cfg: DataConfig,
                fingerprint: str) -> tuple[dict, dict]:
    """Make and write one shard. Returns (its manifest entry, timings in CPU seconds)."""
    data, meta, timing = make_shard(plan, scenes_dir, seed, cfg, fingerprint)
    return _write(out_dir, plan, data, meta, timing)


def _write(out_dir: str | Path, plan: ShardPlan, data: bytes, meta: dict, timing: dict) -> tuple[dict, dict]:
    """Write a made shard: (its manifest entry, the timings with the writing added)."""
    t0 = time.process_time()
    written = write_shard_bytes(Path(out_dir) / plan.file, data)
    spent = time.process_time() - t0
    timing = {**timing, "write": timing["write"] + spent, "total": timing["total"] + spent}
    return _entry(plan.file, meta, written), timing


def make_shard(plan: ShardPlan, scenes_dir: str | Path, seed: int, cfg: DataConfig, fingerprint: str
               ) -> tuple[bytes, dict, dict]:
    """Make one shard in memory: (its file's bytes, its meta, timings in CPU seconds; "write" is the
    encoding so far)."""
    t0 = time.process_time()
    path = Path(scenes_dir) / plan.scene
    try:
        world, env, targets = _scene_context(path, cfg)
    except Exception as e:  # a scene that loads at plan time but not here: name it
        raise DatasetError(f"{path}: cannot build shard {plan.file} ({type(e).__name__}: {e})") from e
    t_scene = time.process_time()
    size = cfg.pair_size
    records, traj_of = [], []
    skipped = {name: {"absent": 0, "unreachable": 0} for name in GOAL_CATEGORIES}
    t_pairs = 0.0
    for t, cap in zip(plan.trajectories, plan.max_pairs):
        rng_traj, rng_goals = (np.random.default_rng(s) for s in
                               np.random.SeedSequence(derive_seed(seed, "trajectory", plan.scene, t)).spawn(2))
        kind = trajectory_kind(rng_traj, cfg)
        steps = snapshot_schedule(rng_traj, cfg)
        if not targets.goals:  # every goal present is unreachable: nothing to learn, do not drive
            for g in targets.absent + targets.unreachable:
                kind_ = "absent" if g in targets.absent else "unreachable"
                skipped[GOAL_CATEGORIES[g]][kind_] += len(steps)
            continue
        made = 0
        try:
            for snap in run_trajectory(world, env, kind, steps, rng_traj, cfg,
                                       episode_id=f"{Path(plan.scene).stem}-t{t}"):
                tp = time.process_time()
                for g in targets.absent:
                    skipped[GOAL_CATEGORIES[g]]["absent"] += 1
                for g in targets.unreachable:
                    skipped[GOAL_CATEGORIES[g]]["unreachable"] += 1
                goals = select_goals(targets, cfg, rng_goals)[:cap - made]
                records.append(snapshot_pairs(snap, targets, goals, cfg))
                traj_of.append(t)
                made += len(goals)
                t_pairs += time.process_time() - tp
                if made >= cap:
                    break  # the split's last trajectory is cut to the exact pair count
        except Exception as e:  # name the unit, so it can be rerun alone
            raise RuntimeError(f"shard {plan.file}: scene {plan.scene}, trajectory {t} ({kind}) failed: "
                               f"{type(e).__name__}: {e}") from e
    t_drive = time.process_time()
    encoding = map_encoding_for(cfg.map_pool)
    arrays = shard_arrays(records, traj_of, encoding, size)
    by_goal = {name: int(np.count_nonzero(arrays["pair_goal"] == g)) for g, name in enumerate(GOAL_CATEGORIES)}
    meta = {"format": SHARD_FORMAT, "split": plan.split, "index": plan.index, "scene": plan.scene,
            "trajectories": list(plan.trajectories), "snapshots": len(records), "pairs": len(arrays["pair_goal"]),
            "size": size, "cell_size": cfg.cell_size, "map_encoding": encoding, "fingerprint": fingerprint,
            "pairs_by_goal": by_goal, "skipped": skipped, "absent_goals": sorted(targets.absent)}
    data = shard_bytes(arrays, meta)
    t_end = time.process_time()
    timing = {"scene": t_scene - t0, "drive": t_drive - t_scene - t_pairs, "pairs": t_pairs,
              "write": t_end - t_drive, "total": t_end - t0}
    return data, meta, timing


def _entry(file: str, meta: dict, written: dict) -> dict:
    return {"file": file, "scene": meta["scene"], "trajectories": len(meta["trajectories"]),
            "snapshots": meta["snapshots"], "pairs": meta["pairs"], "pairs_by_goal": meta["pairs_by_goal"],
            "skipped": meta["skipped"], **written}


def _existing_entry(out: Path, plan: ShardPlan, fingerprint: str, recorded: dict[str, dict] | None = None
                    ) -> dict | None:
    """The manifest entry of a shard already on disk, or None when it must be (re)built: a shard is
    reused only when it reads back whole (every member's CRC-32, shapes consistent) and, where the
    folder's previous manifest lists it (``recorded``: file -> entry), its size and sha256 are the
    ones listed there. A damaged shard is built again, never passed on with its damage hashed in."""
    path = out / plan.file
    if not path.exists():
        return None
    try:
        data = path.read_bytes()
        meta = read_shard(path).meta
    except ShardError as e:
        print(f"warning: {e}; building it again", file=sys.stderr)
        return None
    if meta.get("fingerprint") != fingerprint:
        raise DatasetError(f"{path}: a shard of another build (other scenes, samples, seed or config); use a "
                           "new output folder")
    sha = hashlib.sha256(data).hexdigest()
    listed = (recorded or {}).get(plan.file)
    if listed is not None and (listed.get("sha256") != sha or listed.get("bytes") != len(data)):
        print(f"warning: {path}: differs from the manifest's sha256 (changed on disk); building it again",
              file=sys.stderr)
        return None
    return _entry(plan.file, meta, {"bytes": len(data), "sha256": sha})


def _recorded_entries(out: Path, fingerprint: str) -> dict[str, dict]:
    """The shard entries the folder's manifest lists for this build (none when it has no valid one)."""
    if not (out / MANIFEST).exists():
        return {}
    try:
        old = read_manifest(out)
    except DatasetError as e:
        print(f"warning: {e}; its shards are checked by reading them", file=sys.stderr)
        return {}
    if old.get("fingerprint") != fingerprint:
        return {}
    return {e["file"]: e for split in old["splits"].values() for e in split.get("shards", [])}


# ------------------------------------------------------------------------------------------ build
@dataclass
class BuildResult:
    out_dir: Path
    manifest: dict
    built: int  # shards made by this call
    reused: int  # shards already on disk (resumed)
    pairs_built: int
    seconds: float  # wall time of this call
    cpu_seconds: float  # CPU time of the shards made, all workers together
    timing: dict[str, float] = field(default_factory=dict)  # CPU seconds per phase, summed over shards


def build_dataset(scenes_dir: str | Path, out_dir: str | Path, samples: int, workers: int = 1,
                  shard: tuple[int, int] | str = (0, 1), seed: int = 0, cfg: DataConfig | None = None,
                  progress: bool = True, after_shard: Callable[[int], None] | None = None,
                  split: str | None = None, ray=None) -> BuildResult:
    """Build (or resume) a dataset of ``samples`` pairs from the scenes in ``scenes_dir``.

    ``workers`` processes build shards in parallel (or, with ``ray``, a dipp.config.RayConfig, Ray
    actors: one task per shard, the shards written here); ``shard = (i, n)`` (or ``"i/n"``) builds only
    this machine's slice; ``split`` ("train" or "val") only that split's shards (the plan is the
    same, so a later call without it resumes the rest: a partial build can be scored or trained on).
    ``after_shard(k)`` is called in this process after the k-th shard made here (progress hooks;
    tests use it to stop a build half way). Returns a BuildResult whose
    ``manifest`` is what ``manifest.json`` now says.
    """
    t_start = time.perf_counter()
    cfg = cfg or DataConfig()
    if isinstance(shard, str):
        shard = parse_shard_spec(shard)
    part, parts = shard
    if not 0 <= part < parts:
        raise DatasetError(f"shard {part}/{parts}: need 0 <= I < N")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise DatasetError(f"workers must be a positive integer, got {workers!r}")
    if split is not None and split not in SPLITS:
        raise DatasetError(f"split {split!r}: expected one of {', '.join(SPLITS)}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")

    def build(plan: BuildPlan) -> BuildResult:
        with folder_lock(out, "dipp dataset build", DatasetError):  # one writer per dataset folder, held for the build
            return _build_locked(plan, scenes_dir, out, cfg, part, parts, workers, progress, after_shard, t_start,
                                 split, ray)

    if ray is None:
        return build(plan_build(scenes_dir, samples, seed, cfg))
    from dipp.distributed.ray_pool import started_beside

    # Ray comes up while the scenes are read; its actors import the shard maker meanwhile
    with started_beside(ray, lambda: plan_build(scenes_dir, samples, seed, cfg), (__name__,)) as plan:
        return build(plan)


def _build_locked(plan: BuildPlan, scenes_dir, out: Path, cfg: DataConfig, part: int, parts: int, workers: int,
                  progress: bool, after_shard, t_start: float, split: str | None = None, ray=None) -> BuildResult:
    _check_folder(out, plan)
    recorded = _recorded_entries(out, plan.fingerprint)
    mine = [sh for k, sh in enumerate(plan.shards) if k % parts == part and split in (None, sh.split)]
    done = {sh.file: e for sh in mine if (e := _existing_entry(out, sh, plan.fingerprint, recorded)) is not None}
    pending = [sh for sh in mine if sh.file not in done]
    need = estimate_bytes(sum(sh.planned_pairs for sh in pending),
                          sum(len(sh.trajectories) for sh in pending) * cfg.snapshots_per_trajectory, cfg.pair_size)
    _check_space(out, need if pending else 0)
    _write_manifest(out, plan, done)  # claims the folder for this build before the work starts
    for sh in pending:  # leftovers of a killed writer of these very shards (no other process writes them)
        for tmp in (out / sh.split).glob(f".{Path(sh.file).name}.*.tmp"):
            tmp.unlink(missing_ok=True)

    built, pairs_built, cpu = 0, 0, 0.0
    timing: dict[str, float] = {}
    bar = _progress_bar(sum(sh.planned_pairs for sh in pending), len(pending), progress)

    def finished(entry: dict, t: dict, sh: ShardPlan) -> None:
        nonlocal built, pairs_built, cpu
        done[entry["file"]] = entry
        built += 1
        pairs_built += entry["pairs"]
        cpu += t["total"]
        for k, v in t.items():
            timing[k] = timing.get(k, 0.0) + v
        bar.update(sh.planned_pairs)
        bar.set_postfix(shards=f"{built}/{len(pending)}", refresh=False)
        if after_shard is not None:
            after_shard(built)

    try:
        if ray is not None and pending:
            _run_ray(pending, scenes_dir, out, plan, cfg, ray, finished)
        elif workers == 1 or len(pending) <= 1:
            for sh in pending:
                entry, t = build_shard(sh, scenes_dir, out, plan.seed, cfg, plan.fingerprint)
                finished(entry, t, sh)
        else:
            _run_pool(pending, scenes_dir, out, plan, cfg, workers, finished)
    finally:
        bar.close()
        # Whatever happened, the manifest tells what is on disk (shards made by any machine).
        everything = {sh.file: e for sh in plan.shards
                      if (e := done.get(sh.file) or _existing_entry(out, sh, plan.fingerprint, recorded)) is not None}
        manifest = _write_manifest(out, plan, everything)
    return BuildResult(out, manifest, built, len(mine) - len(pending), pairs_built, time.perf_counter() - t_start,
                       cpu, timing)


def _run_pool(pending, scenes_dir, out, plan, cfg, workers, finished) -> None:
    # spawn: a clean interpreter per worker (no inherited Embree scenes or thread pools).
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
        # Keep only a few shards queued per worker so a stopped build has little in flight.
        queue = list(pending)
        running = {}
        try:
            while queue or running:
                while queue and len(running) < 2 * workers:
                    sh = queue.pop(0)
                    running[pool.submit(build_shard, sh, scenes_dir, out, plan.seed, cfg, plan.fingerprint)] = sh
                ready, _ = wait(running, return_when=FIRST_COMPLETED)
                for fut in ready:
                    sh = running.pop(fut)
                    entry, t = fut.result()
                    finished(entry, t, sh)
        except BaseException:
            for fut in running:
                fut.cancel()
            raise


class _RayShards:
    """A Ray actor's shards (dipp.distributed.ray_pool): made in memory from the shipped scene (or
    the driver's folder on a shared filesystem), written by the driver."""

    def __init__(self, scenes_dir: str, seed: int, cfg: DataConfig, fingerprint: str):
        self.args = (scenes_dir, seed, cfg, fingerprint)

    def __call__(self, sh: ShardPlan, scene_dir: Path | None) -> tuple[bytes, dict, dict]:
        scenes_dir, seed, cfg, fingerprint = self.args
        return make_shard(sh, scene_dir or scenes_dir, seed, cfg, fingerprint)


def _run_ray(pending, scenes_dir, out, plan, cfg, ray_cfg, finished) -> None:
    from dipp.distributed.ray_pool import TaskLost, beside, session

    with session(ray_cfg) as ray:
        results = ray.run(_RayShards, (str(scenes_dir), plan.seed, cfg, plan.fingerprint), pending,
                          files_of=lambda sh: ray.files(scenes_dir, beside(scenes_dir, sh.scene)),
                          label=lambda sh: f"shard {sh.file} (scene {sh.scene})")
        try:
            for sh, res in results:
                if isinstance(res, TaskLost):
                    raise DatasetError(f"{out}: {res}; the shards made so far are kept, run the build again to "
                                       "resume")
                entry, t = _write(out, sh, *res)
                finished(entry, t, sh)
        finally:
            results.close()


def _progress_bar(total: int, shards: int, enabled: bool):
    from tqdm import tqdm

    # tqdm's rate and ETA are in pairs (planned pairs: a shard counts when it is written).
    return tqdm(total=total, unit="pair", desc=f"pairs ({shards} shards)", disable=not enabled,
                smoothing=0.05, dynamic_ncols=True)


def _check_folder(out: Path, plan: BuildPlan) -> None:
    """Usable output folder, not holding another build: refused before any work starts."""
    if out.exists() and not out.is_dir():
        raise DatasetError(f"{out}: exists and is not a folder")
    try:
        for split in SPLITS:
            (out / split).mkdir(parents=True, exist_ok=True)
        for d in (out, out / "train", out / "val"):
            with tempfile.TemporaryFile(dir=d) as f:
                f.write(b"x")
    except OSError as e:
        raise DatasetError(f"{out}: output folder is not writable ({e})") from None
    if (out / MANIFEST).exists():
        try:
            old = read_manifest(out)
        except DatasetError:
            old = {}
        if old.get("fingerprint") not in (None, plan.fingerprint):
            raise DatasetError(f"{out}: holds a build with other scenes, samples, seed or config "
                               f"(fingerprint {old.get('fingerprint')}, this build {plan.fingerprint}); use a new "
                               "output folder or delete that one")


def _check_space(out: Path, need: int) -> None:
    free = shutil.disk_usage(out).free
    if free < need:
        raise DatasetError(f"{out}: {free / 1e6:.0f} MB free but the build needs about {need / 1e6:.0f} MB; free "
                           "some space or choose another output folder")


def _write_manifest(out: Path, plan: BuildPlan, entries: dict[str, dict]) -> dict:
    cfg = plan.cfg
    splits = {}
    for split in SPLITS:
        shards = [sh for sh in plan.shards if sh.split == split]
        have = [entries[sh.file] for sh in shards if sh.file in entries]
        skipped = {name: {"absent": 0, "unreachable": 0,
                          "scenes_without": sum(g not in plan.scenes[s].goals for s in plan.splits[split])}
                   for g, name in enumerate(GOAL_CATEGORIES)}
        by_goal = dict.fromkeys(GOAL_CATEGORIES, 0)
        for e in have:
            for name in GOAL_CATEGORIES:
                skipped[name]["absent"] += e["skipped"][name]["absent"]
                skipped[name]["unreachable"] += e["skipped"][name]["unreachable"]
                by_goal[name] += e["pairs_by_goal"][name]
        splits[split] = {
            "pairs": sum(e["pairs"] for e in have), "pairs_planned": plan.pairs[split],
            "snapshots": sum(e["snapshots"] for e in have), "trajectories": sum(e["trajectories"] for e in have),
            "shards_done": len(have), "shards_planned": len(shards), "pairs_by_goal": by_goal,
            "skipped": skipped, "scenes": list(plan.splits[split]),
            "scenes_without_goals": [s for s in plan.splits[split] if not plan.scenes[s].goals],
            "shards": have,
        }
    doc = {
        "format": MANIFEST_FORMAT, "fingerprint": plan.fingerprint,
        "complete": all(sh.file in entries for sh in plan.shards),
        "samples": plan.samples, "seed": plan.seed, "count": sum(s["pairs"] for s in splits.values()),
        "bytes": sum(e["bytes"] for e in entries.values()),
        "pair": {"size": cfg.pair_size, "cell_size": cfg.cell_size, "extent_m": cfg.pair_size * cfg.cell_size,
                 "channels": list(MAP_CHANNELS), "goals": list(GOAL_CATEGORIES),
                 "map_pool": cfg.map_pool, "field_pool": cfg.field_pool, "map_encoding": map_encoding_for(cfg.map_pool),
                 "target_encoding": "uint8 / 255", "target_channels": ["U_topo", "U_nav"],
                 "room_classes": list(ROOM_CLASSES)},
        "config": to_dict(cfg),
        "versions": {"dipp": getattr(dipp, "__version__", "unknown"), "numpy": np.__version__,
                     "python": ".".join(map(str, sys.version_info[:3]))},
        "splits": splits,
    }
    text = json.dumps(doc, indent=1) + "\n"
    atomic_write_text(out / MANIFEST, text)
    return json.loads(text)  # as a reader sees it (tuples become lists)


def build_summary(result: BuildResult) -> list[str]:
    """Lines for the command line: what was made, how fast, where."""
    m = result.manifest
    lines = []
    for split in SPLITS:
        s = m["splits"][split]
        skipped = {k: v["absent"] + v["unreachable"] for k, v in s["skipped"].items() if v["absent"] + v["unreachable"]}
        lines.append(f"{split}: {s['pairs']} pairs ({s['snapshots']} snapshots, {s['shards_done']}/"
                     f"{s['shards_planned']} shards) from {len(s['scenes'])} scenes"
                     + (f"; goals skipped (not in the scene or unreachable): {skipped}" if skipped else ""))
    rate = result.pairs_built / result.seconds if result.seconds > 0 and result.pairs_built else 0.0
    lines.append(f"made {result.built} shards ({result.pairs_built} pairs) in {result.seconds:.1f} s "
                 f"({rate:.1f} pairs/s), reused {result.reused}; {m['bytes'] / 1e6:.1f} MB in {result.out_dir}"
                 + ("" if m["complete"] else " (incomplete: other slices or a resume still to run)"))
    return lines


def pairs_per_second_per_core(result: BuildResult) -> float:
    """Pairs made per CPU second (all workers' CPU time): the speed figure of benchmarks/bench_dataset.py."""
    return result.pairs_built / result.cpu_seconds if result.cpu_seconds > 0 else math.nan
