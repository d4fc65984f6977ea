"""The torch Dataset of training pairs.

``PairDataset(root)`` reads a folder written by ``dipp.data.build`` (or several: a list). ``root``
is the build folder (then ``split`` picks "train" or "val") or one of its split folders
(``OUT/train``, ``OUT/val``). Items are dicts:

- ``map``: float32 (19, S, S) in [0, 1] (channels dipp.categories.MAP_CHANNELS);
- ``goal``: int64 scalar, a goal index 0..5;
- ``target``: float32 (2, S, S) = [U_topo, U_nav] in [0, 1];
- ``nodes``: float32 (N, 2) ground-truth nodes as continuous pair-grid (row, col), cell centres at
  integers; N varies from pair to pair, so batch with ``collate_pairs`` (a list plus a padded copy);
- the snapshot's dense layout targets: ``rooms`` int64 (S, S), the room class of every cell
  (dipp.categories.ROOM_CLASSES; ROOM_UNKNOWN where the scene has none), ``room_ids`` int64 (S, S)
  which room (1 + its index in the scene, 0 outside), ``nav_all`` float32 (6, S, S)
  every goal's U_nav and ``nav_known`` bool (6,) which of them are known (``Shard.snapshot_fields``).

With ``augment`` one of the 8 symmetries of the square (rotations by 90°, each with or without a
flip) is applied to map, target and nodes alike. Which one is a pure function of (seed, epoch,
index, how many times this process has read that index), so a seeded run sees the same sequence;
``set_epoch`` (accelerate calls it when present) gives each epoch its own draws also in DataLoader
workers, whose per-index counts restart with every epoch.

Shards are read whole on first use (checked against the manifest's size and sha256, CRC-checked,
array shapes checked: a corrupt shard raises ShardError naming it) and the last few are kept.
"""

from __future__ import annotations

import bisect
import json
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from dipp.categories import GOAL_CATEGORIES, MAP_CHANNELS, goal_on_map
from dipp.data.shards import MANIFEST, DatasetError, Shard, ShardError, read_manifest, read_shard
from dipp.fileio import atomic_write_text, file_sha256
from dipp.validation import InputError, read_json

SPLITS = ("train", "val")
NUM_TRANSFORMS = 8


# ------------------------------------------------------------------------------------ symmetries
def d4_grid(a: np.ndarray, k: int) -> np.ndarray:
    """Symmetry k (0..7) of the last two axes: rotate k % 4 quarter turns (np.rot90), then flip the
    columns when k >= 4."""
    _check_k(k)
    out = np.rot90(a, k % 4, axes=(-2, -1))
    if k >= 4:
        out = out[..., ::-1]
    return np.ascontiguousarray(out)


def d4_points(rc: np.ndarray, k: int, size: int) -> np.ndarray:
    """The same symmetry for continuous (row, col) points (N, 2) of a size x size grid whose cell
    centres are at integers: a point on cell (r, c) lands on the cell that d4_grid moves (r, c) to."""
    _check_k(k)
    rc = np.asarray(rc, dtype=np.float32).reshape(-1, 2)
    n = np.float32(size - 1)
    r, c = rc[:, 0], rc[:, 1]
    for _ in range(k % 4):  # np.rot90 moves a[r, c] to out[n - c, r]
        r, c = n - c, r
    if k >= 4:
        c = n - c
    return np.stack([r, c], axis=1).astype(np.float32)


def _check_k(k: int) -> None:
    if not 0 <= int(k) < NUM_TRANSFORMS:
        raise ValueError(f"symmetry index must be in 0..{NUM_TRANSFORMS - 1}, got {k}")


# ---------------------------------------------------------------------------------------- dataset
class PairDataset(Dataset):
    """Training pairs of one or more dataset folders (see the module docstring)."""

    def __init__(self, root: str | Path | Sequence[str | Path], split: str = "train", augment: bool = True,
                 seed: int = 0, cache_shards: int = 8):
        if split not in SPLITS:
            raise DatasetError(f"split must be one of {SPLITS}, got {split!r}")
        if cache_shards < 1:
            raise ValueError(f"cache_shards must be >= 1, got {cache_shards}")
        roots = [root] if isinstance(root, (str, Path)) else list(root)
        if not roots:
            raise DatasetError("PairDataset needs at least one dataset folder")
        self.augment, self.seed, self.epoch, self.cache_shards = bool(augment), int(seed), 0, int(cache_shards)
        self.manifests: list[dict] = []
        self._files: list[tuple[Path, dict]] = []  # (path, manifest entry) per shard
        self._offsets = [0]
        self.size: int | None = None
        self.splits: list[str] = []  # the split read from each root
        self.folders: list[Path] = []  # the build folder of each root
        for r in roots:
            folder, sp = _resolve(Path(r), split)
            manifest = read_manifest(folder)
            self._check_layout(folder, manifest)
            self.manifests.append(manifest)
            self.splits.append(sp)
            self.folders.append(folder)
            for entry in manifest["splits"].get(sp, {}).get("shards", []):
                path = folder / entry["file"]
                _check_file(path, entry)
                if entry["pairs"]:
                    self._files.append((path, entry))
                    self._offsets.append(self._offsets[-1] + int(entry["pairs"]))
        self._cache: OrderedDict[int, Shard] = OrderedDict()
        self._visits: dict[int, int] = {}

    def _check_layout(self, folder: Path, manifest: dict) -> None:
        pair = manifest.get("pair", {})
        if pair.get("channels") != list(MAP_CHANNELS) or pair.get("goals") != list(GOAL_CATEGORIES):
            raise DatasetError(str(folder / MANIFEST), "pair.channels", "map channels or goal list differ from "
                               "dipp.categories")
        size = int(pair.get("size", 0))
        if self.size is not None and size != self.size:
            raise DatasetError(f"{folder}: pairs of {size} cells, the other folders have {self.size}")
        self.size = size

    # ------------------------------------------------------------------------------- protocol
    def __len__(self) -> int:
        return self._offsets[-1]

    def __getitem__(self, i: int) -> dict[str, torch.Tensor]:
        i = self._index(i)
        return self.item(i, self._draw_transform(i))

    def set_epoch(self, epoch: int) -> None:
        """Epoch-specific augmentation draws (called by accelerate's data loaders when present)."""
        self.epoch = int(epoch)

    def item(self, i: int, transform: int = 0) -> dict[str, torch.Tensor]:
        """Pair i under symmetry ``transform`` (0 = as stored)."""
        i = self._index(i)
        shard, k = self._locate(i)
        p = shard.pair(k)
        size = p["map"].shape[-1]
        return {
            "map": torch.from_numpy(d4_grid(p["map"], transform)),
            "goal": torch.tensor(p["goal"], dtype=torch.int64),
            "target": torch.from_numpy(d4_grid(p["target"], transform)),
            "nodes": torch.from_numpy(d4_points(p["nodes"], transform, size)),
            "rooms": torch.from_numpy(d4_grid(p["rooms"], transform).astype(np.int64)),
            "room_ids": torch.from_numpy(d4_grid(p["room_ids"], transform).astype(np.int64)),
            "nav_all": torch.from_numpy(d4_grid(p["nav_all"], transform)),
            "nav_known": torch.from_numpy(p["nav_known"]),
        }

    def info(self, i: int) -> dict:
        """Where pair i came from (not augmented): scene, split, shard, trajectory, kind, step,
        true and estimated pose, the pair grid's world origin and cell size, goal."""
        i = self._index(i)
        shard, k = self._locate(i)
        return {"index": i, **shard.pair_info(k)}

    def goals(self) -> np.ndarray:
        """The goal of every pair, without reading pair data (loads each shard's small arrays)."""
        return np.concatenate([self._shard(j).arrays["pair_goal"].astype(np.int64)
                               for j in range(len(self._files))]) if self._files else np.zeros(0, np.int64)

    def goals_on_map(self) -> np.ndarray:
        """Whether each pair's goal is already marked on its partial map (bool, one per pair; as
        stored, symmetries do not change it). Decodes every snapshot's goal channels once."""
        out = []
        for j in range(len(self._files)):
            shard = self._shard(j)
            a = shard.arrays
            maps = {}
            for snap, goal in zip(a["pair_snapshot"], a["pair_goal"], strict=True):
                snap = int(snap)
                if snap not in maps:
                    maps[snap] = shard.map(snap)
                out.append(goal_on_map(maps[snap], int(goal)))
        return np.asarray(out, dtype=bool)

    def check_shards(self) -> int:
        """Every shard's size and sha256 against its manifest now, not when it is first read (a
        training run would find a damaged shard only after it started, or never). Shards found right
        before, of the same size and mtime, are not hashed again (see SHARD_CHECKS). Returns how many
        were hashed."""
        hashed = 0
        for folder in dict.fromkeys(self.folders):
            hashed += check_shard_hashes(folder, [(p, e) for p, e in self._files if p.is_relative_to(folder)])
        return hashed

    # ------------------------------------------------------------------------------- internals
    def _index(self, i) -> int:
        i = int(i)
        n = len(self)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"pair {i} out of range 0..{n - 1}")
        return i

    def _draw_transform(self, i: int) -> int:
        if not self.augment:
            return 0
        visit = self._visits.get(i, 0)
        self._visits[i] = visit + 1
        return int(np.random.default_rng([self.seed, self.epoch, i, visit]).integers(NUM_TRANSFORMS))

    def _locate(self, i: int) -> tuple[Shard, int]:
        j = bisect.bisect_right(self._offsets, i) - 1
        return self._shard(j), i - self._offsets[j]

    def _shard(self, j: int) -> Shard:
        shard = self._cache.get(j)
        if shard is None:
            path, entry = self._files[j]
            shard = read_shard(path, sha256=entry.get("sha256"), size=entry.get("bytes"))
            if shard.num_pairs != int(entry["pairs"]):
                raise ShardError(str(path), "<file>", f"corrupt shard: {shard.num_pairs} pairs, the manifest says "
                                 f"{entry['pairs']}")
            if int(shard.meta["size"]) != self.size:
                raise ShardError(str(path), "<file>", f"pairs of {shard.meta['size']} cells, the manifest says "
                                 f"{self.size}")
            self._cache[j] = shard
            while len(self._cache) > self.cache_shards:
                self._cache.popitem(last=False)
        else:
            self._cache.move_to_end(j)
        return shard

    def __getstate__(self):  # DataLoader workers: send the index, not the loaded shards
        state = self.__dict__.copy()
        state["_cache"] = OrderedDict()
        return state


def _resolve(root: Path, split: str) -> tuple[Path, str]:
    """(build folder, split) of a build folder or one of its split folders."""
    if (root / MANIFEST).exists():
        return root, split
    if root.name in SPLITS and (root.parent / MANIFEST).exists():
        return root.parent, root.name
    if not root.exists():
        raise DatasetError(f"{root}: no such dataset folder")
    raise DatasetError(f"{root}: no {MANIFEST} here or in its parent (not a dataset folder, or its build has not "
                       "finished: run the build again to resume it)")


def _check_file(path: Path, entry: dict) -> None:
    """Cheap checks at open time: the file is there and as long as the manifest says."""
    try:
        n = path.stat().st_size
    except FileNotFoundError:
        raise ShardError(str(path), "<file>", "shard file is missing (listed in the manifest)") from None
    if "bytes" in entry and n != int(entry["bytes"]):
        raise ShardError(str(path), "<file>", f"corrupt shard: {n} bytes, the manifest says {entry['bytes']} "
                         "(truncated or replaced)")


# A build folder's record of the shards whose sha256 was found to be the manifest's, by size and mtime:
# a large build is hashed once, not at every start of a training run. A shard rewritten since has
# another mtime and is hashed again; a folder that cannot be written is hashed in full every time.
SHARD_CHECKS = ".shard-checks.json"
SHARD_CHECKS_FORMAT = "dipp-shard-checks/1"


def check_shard_hashes(folder: Path, files: Sequence[tuple[Path, dict]]) -> int:
    """Check the shards ``files`` ((path, manifest entry) of the build folder ``folder``) against
    their entries' size and sha256, hashing those not recorded right in SHARD_CHECKS under their
    current size and mtime; ShardError naming the first that differs. Returns how many were hashed."""
    record = folder / SHARD_CHECKS
    try:
        doc = read_json(record, max_bytes=64 * 2**20, max_containers=4 * 10**6)
        known = doc["files"] if isinstance(doc, dict) and doc.get("format") == SHARD_CHECKS_FORMAT else {}
    except (InputError, KeyError):  # absent or unreadable: nothing is known
        known = {}
    known = known if isinstance(known, dict) else {}
    checked, hashed = {}, 0
    for path, entry in files:
        _check_file(path, entry)
        st = path.stat()
        key = path.relative_to(folder).as_posix()
        mark = {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns, "sha256": entry["sha256"]}
        if known.get(key) != mark:
            hashed += 1
            if file_sha256(path) != entry["sha256"]:
                raise ShardError(str(path), "<file>", "corrupt shard: its sha256 differs from the manifest's "
                                 "(damaged or replaced)")
        checked[key] = mark
    if hashed:
        try:
            atomic_write_text(record, json.dumps({"format": SHARD_CHECKS_FORMAT, "files": {**known, **checked}},
                                                 sort_keys=True) + "\n")
        except OSError:  # a read-only dataset: checked in full each time
            pass
    return hashed


def collate_pairs(items: Sequence[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor | list[torch.Tensor]]:
    """Batch items: ``map`` (B, C, S, S), ``goal`` (B,), ``target`` (B, 2, S, S), ``nodes`` a list of
    (N_i, 2), ``nodes_padded`` (B, max N, 2) zero-padded and ``nodes_count`` (B,)."""
    if not items:
        raise ValueError("collate_pairs needs at least one item")
    nodes = [torch.as_tensor(it["nodes"], dtype=torch.float32).reshape(-1, 2) for it in items]
    count = torch.tensor([len(n) for n in nodes], dtype=torch.int64)
    padded = torch.zeros((len(items), int(count.max()) if len(count) else 0, 2), dtype=torch.float32)
    for b, n in enumerate(nodes):
        padded[b, :len(n)] = n
    return {
        "map": torch.stack([torch.as_tensor(it["map"], dtype=torch.float32) for it in items]),
        "goal": torch.stack([torch.as_tensor(it["goal"], dtype=torch.int64).reshape(()) for it in items]),
        "target": torch.stack([torch.as_tensor(it["target"], dtype=torch.float32) for it in items]),
        "nodes": nodes, "nodes_padded": padded, "nodes_count": count,
    }
