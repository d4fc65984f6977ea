"""Pair shards and the dataset manifest on disk (the format is below).

Layout of a dataset folder::

    OUT/manifest.json          dipp-pairs/1: counts, config, versions, skipped goals, scenes, shards
    OUT/train/shard-00000.npz  one shard = the pairs of a few trajectories of one scene
    OUT/val/shard-00000.npz    (validation scenes are disjoint from the training scenes)

A shard is an ``.npz`` (a zip of ``.npy`` members, readable with ``numpy.load``), written whole to a
temporary name and renamed, with fixed member timestamps so that equal pairs give equal bytes.
Members (n = snapshots, p = pairs, S = pair grid side, C = 19 map channels):

=================  ===================  ===========================================================
``meta``           (k,) uint8           UTF-8 JSON: format, split, scene, trajectories, counts, encodings
``maps``           (n, C, S, S/8) u8    ``map_encoding`` "bits": np.packbits of the 0/1 map along
                   or (n, C, S, S) u8   the last axis (max pooling); "uint8": round(255 * value)
``u_topo``         (n, S, S) u8         round(255 * U_topo); shared by the pairs of a snapshot
``u_nav``          (p, S, S) u8         round(255 * U_nav(g))
``pair_snapshot``  (p,) int32           the snapshot of each pair
``pair_goal``      (p,) int8            goal index 0..5 (dipp.categories.GOAL_CATEGORIES)
``nodes``          (m, 2) float32       ground-truth nodes, pair-grid (row, col); snapshot i owns
``node_offsets``   (n + 1,) int64       rows node_offsets[i]:node_offsets[i + 1]
``rooms``          (n, S, S) u8         room class of every cell (dipp.categories.ROOM_CLASSES;
                                        255 = ROOM_UNKNOWN: a scene without rooms)
``room_ids``       (n, S, S) u8         which room: 1 + its index in the scene, 0 outside, 255 unknown
``pose``           (n, 3) float64       true world pose (x, y, yaw) at the snapshot
``pose_estimate``  (n, 3) float64       the agent's own estimate (odometry), = pose without noise
``map_origin``     (n, 2) float64       world (x, y) of the pair grid's corner (cell (0, 0))
``step``           (n,) int32           steps taken when the snapshot was made
``trajectory``     (n,) int32           trajectory index within the scene
``kind``           (n,) uint8           0 frontier exploration, 1 random places
=================  ===================  ===========================================================

The meta's ``absent_goals`` lists the goals the scene has no instance of: their U_nav is zero over
the whole window (nothing to walk to), so with the snapshot's pairs every goal's field is known
except those of goals present but unreachable (``Shard.snapshot_fields``).

Targets are quantised to 1/255 (error <= 0.002), maps to bits (max pooling) or 1/255 (mean).
Version 2 added ``rooms`` and ``absent_goals``: a version-1 build is refused with the command that
rebuilds it.
A shard that cannot be read, whose bytes differ from the manifest's sha256, or whose arrays
disagree with each other raises ShardError naming the file.
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import zipfile
import zlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from dipp.categories import NUM_GOALS, NUM_MAP_CHANNELS, NUM_ROOM_CLASSES, ROOM_UNKNOWN
from dipp.data.pairs import SnapshotPairs
from dipp.data.trajectories import KINDS
from dipp.fileio import atomic_write_bytes
from dipp.validation import Fields, InputError, parse_json_bytes, read_json, show

MANIFEST_FORMAT = "dipp-pairs/2"
SHARD_FORMAT = "dipp-pair-shard/2"
OLD_FORMATS = ("dipp-pairs/1", "dipp-pair-shard/1")  # before the room-type layout targets
REBUILD = ("built by an older dipp, without the room-type layout targets: rebuild it into a new folder with "
           "'dipp dataset build --scenes SCENES --out NEW_DIR --samples N' (the same settings give the same pairs)")
MANIFEST = "manifest.json"
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)  # fixed member timestamps: equal content, equal bytes


class DatasetError(InputError):
    """A dataset folder, build setting or manifest that cannot be used; the message names it."""


class ShardError(DatasetError):
    """A shard that is missing, truncated, corrupt or inconsistent; the message names the file."""


# ------------------------------------------------------------------------------------ encoding
def quantise(x: np.ndarray) -> np.ndarray:
    """[0, 1] floats -> uint8 levels round(255 x) (values outside are clipped)."""
    return np.rint(np.clip(np.asarray(x, dtype=np.float32), 0.0, 1.0) * 255.0).astype(np.uint8)


def dequantise(q: np.ndarray) -> np.ndarray:
    return q.astype(np.float32) * np.float32(1.0 / 255.0)


def encode_maps(maps: np.ndarray, encoding: str) -> np.ndarray:
    """(n, C, S, S) maps in [0, 1] -> the stored uint8 array."""
    if encoding == "bits":
        return np.packbits(maps > 0.5, axis=-1)
    if encoding == "uint8":
        return quantise(maps)
    raise ValueError(f"unknown map encoding {encoding!r}; expected 'bits' or 'uint8'")


def decode_maps(stored: np.ndarray, encoding: str, size: int) -> np.ndarray:
    """The stored uint8 maps -> float32 in [0, 1], (..., C, S, S)."""
    if encoding == "bits":
        return np.unpackbits(stored, axis=-1, count=size).astype(np.float32)
    return dequantise(stored)


def map_encoding_for(map_pool: str) -> str:
    """Max-pooled maps are 0/1: bits. Mean-pooled maps hold fractions: uint8 levels."""
    return "bits" if map_pool == "max" else "uint8"


# ------------------------------------------------------------------------------------- writing
def shard_arrays(records: Sequence[SnapshotPairs], trajectories: Sequence[int], map_encoding: str,
                 size: int) -> dict[str, np.ndarray]:
    """The arrays of a shard from its snapshots' pairs (``trajectories[i]`` is record i's trajectory)."""
    n = len(records)
    if len(trajectories) != n:
        raise ValueError("one trajectory index per record")
    c = NUM_MAP_CHANNELS
    maps = np.zeros((n, c, size, size), dtype=np.float32)
    u_topo = np.zeros((n, size, size), dtype=np.uint8)
    rooms = np.zeros((n, size, size), dtype=np.uint8)
    room_ids = np.zeros((n, size, size), dtype=np.uint8)
    u_nav, pair_snapshot, pair_goal, nodes = [], [], [], []
    offsets = np.zeros(n + 1, dtype=np.int64)
    for i, r in enumerate(records):
        if r.map.shape != (c, size, size):
            raise ValueError(f"record {i}: map {r.map.shape}, expected {(c, size, size)}")
        maps[i] = r.map
        u_topo[i] = quantise(r.u_topo)
        rooms[i] = r.rooms
        room_ids[i] = r.room_ids
        u_nav.append(quantise(r.u_nav))
        pair_snapshot.append(np.full(len(r.goals), i, dtype=np.int32))
        pair_goal.append(r.goals.astype(np.int8))
        nodes.append(np.asarray(r.nodes, dtype=np.float32).reshape(-1, 2))
        offsets[i + 1] = offsets[i] + len(nodes[-1])
    return {
        "maps": encode_maps(maps, map_encoding),
        "u_topo": u_topo,
        "u_nav": np.concatenate(u_nav) if u_nav else np.zeros((0, size, size), np.uint8),
        "pair_snapshot": np.concatenate(pair_snapshot) if pair_snapshot else np.zeros(0, np.int32),
        "pair_goal": np.concatenate(pair_goal) if pair_goal else np.zeros(0, np.int8),
        "nodes": np.concatenate(nodes) if nodes else np.zeros((0, 2), np.float32),
        "node_offsets": offsets,
        "rooms": rooms,
        "room_ids": room_ids,
        "pose": np.array([r.pose for r in records], dtype=np.float64).reshape(n, 3),
        "pose_estimate": np.array([r.pose_estimate for r in records], dtype=np.float64).reshape(n, 3),
        "map_origin": np.array([r.map_origin for r in records], dtype=np.float64).reshape(n, 2),
        "step": np.array([r.step for r in records], dtype=np.int32),
        "trajectory": np.asarray(trajectories, dtype=np.int32),
        "kind": np.array([KINDS.index(r.kind) for r in records], dtype=np.uint8),
    }


def shard_bytes(arrays: dict[str, np.ndarray], meta: dict) -> bytes:
    """The shard file's bytes: a deterministic zip of .npy members plus the JSON meta."""
    buf = io.BytesIO()
    members = {"meta": np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8), **arrays}
    with zipfile.ZipFile(buf, "w") as zf:
        for name, arr in members.items():
            npy = io.BytesIO()
            np.lib.format.write_array(npy, np.asarray(arr, order="C"), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.external_attr = 0o644 << 16
            zf.writestr(info, npy.getvalue(), compress_type=zipfile.ZIP_DEFLATED, compresslevel=6)
    return buf.getvalue()


def write_shard(path: str | Path, arrays: dict[str, np.ndarray], meta: dict) -> dict:
    """Write a shard (temporary name, then rename) and return its manifest entry (without 'file')."""
    return write_shard_bytes(path, shard_bytes(arrays, meta))


def write_shard_bytes(path: str | Path, data: bytes) -> dict:
    """Write a shard's bytes (made by shard_bytes, perhaps elsewhere) atomically: its size and sha256."""
    atomic_write_bytes(Path(path), data)
    return {"bytes": len(data), "sha256": hashlib.sha256(data).hexdigest()}


# ------------------------------------------------------------------------------------- reading
@dataclass(frozen=True)
class Shard:
    """The decoded-on-demand content of one shard (arrays as stored)."""

    path: Path
    meta: dict
    arrays: dict[str, np.ndarray]

    @property
    def num_pairs(self) -> int:
        return len(self.arrays["pair_goal"])

    @property
    def num_snapshots(self) -> int:
        return len(self.arrays["step"])

    def map(self, snapshot: int) -> np.ndarray:
        return decode_maps(self.arrays["maps"][snapshot], self.meta["map_encoding"], self.meta["size"])

    def pair(self, k: int) -> dict[str, np.ndarray | int]:
        """Pair k: map (C, S, S) float32, goal int, target (2, S, S) float32, nodes (N, 2) float32, and its
        snapshot's layout targets: rooms and room_ids (S, S) uint8, nav_all (6, S, S) float32, nav_known (6,) bool."""
        a = self.arrays
        i = int(a["pair_snapshot"][k])
        lo, hi = a["node_offsets"][i], a["node_offsets"][i + 1]
        target = np.stack([dequantise(a["u_topo"][i]), dequantise(a["u_nav"][k])])
        nav_all, known = self.snapshot_fields(i)
        return {"map": self.map(i), "goal": int(a["pair_goal"][k]), "target": target, "nodes": a["nodes"][lo:hi],
                "rooms": a["rooms"][i], "room_ids": a["room_ids"][i], "nav_all": nav_all, "nav_known": known}

    def snapshot_fields(self, snapshot: int) -> tuple[np.ndarray, np.ndarray]:
        """Every goal's U_nav on a snapshot's grid (NUM_GOALS, S, S) float32 and which are known (bool):
        the snapshot's pairs' fields, zero fields for the goals the scene lacks; the goals present but
        unreachable (or not drawn for a pair) are unknown, their fields zero."""
        a, size = self.arrays, int(self.meta["size"])
        out = np.zeros((NUM_GOALS, size, size), dtype=np.float32)
        known = np.zeros(NUM_GOALS, dtype=bool)
        known[list(self.meta["absent_goals"])] = True
        for k in np.flatnonzero(a["pair_snapshot"] == snapshot):
            g = int(a["pair_goal"][k])
            out[g], known[g] = dequantise(a["u_nav"][k]), True
        return out, known

    def pair_info(self, k: int) -> dict:
        """What a pair came from: scene, split, trajectory, kind, step, poses, grid placement."""
        a = self.arrays
        i = int(a["pair_snapshot"][k])
        return {"scene": self.meta["scene"], "split": self.meta["split"], "shard": self.path.name,
                "snapshot": i, "trajectory": int(a["trajectory"][i]), "kind": KINDS[int(a["kind"][i])],
                "step": int(a["step"][i]), "pose": a["pose"][i].copy(), "pose_estimate": a["pose_estimate"][i].copy(),
                "map_origin": tuple(float(v) for v in a["map_origin"][i]), "cell_size": self.meta["cell_size"],
                "goal": int(a["pair_goal"][k])}


_MEMBERS = ("maps", "u_topo", "u_nav", "pair_snapshot", "pair_goal", "nodes", "node_offsets", "rooms", "room_ids",
            "pose", "pose_estimate", "map_origin", "step", "trajectory", "kind")
_READ_ERRORS = (zipfile.BadZipFile, zlib.error, ValueError, KeyError, EOFError, OSError, UnicodeDecodeError)


def _meta(raw: np.ndarray) -> dict:
    if raw.dtype != np.uint8 or raw.ndim != 1:
        raise ValueError(f"meta is {raw.dtype} {raw.shape}, expected UTF-8 bytes")
    return parse_json_bytes(raw.tobytes(), "meta", max_containers=100_000)


def read_shard_meta(path: str | Path) -> dict:
    """Only the meta member (cheap: no pair data is decompressed)."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = _meta(z["meta"])
    except FileNotFoundError:
        raise ShardError(f"{path}: shard file is missing") from None
    except _READ_ERRORS as e:
        raise ShardError(f"{path}: corrupt shard ({type(e).__name__}: {e})") from None
    _check_format(meta, path)
    return meta


def _check_format(meta: Any, path: Path) -> None:
    if isinstance(meta, dict) and meta.get("format") in OLD_FORMATS:
        raise ShardError(f"{path}: {meta['format']} shard {REBUILD}")
    if not isinstance(meta, dict) or meta.get("format") != SHARD_FORMAT:
        raise ShardError(f"{path}: not a {SHARD_FORMAT} shard")


def read_shard(path: str | Path, sha256: str | None = None, size: int | None = None) -> Shard:
    """Load and check a whole shard. ``sha256`` / ``size`` (from the manifest) are checked first."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ShardError(str(path), "<file>", "shard file is missing") from None
    except OSError as e:
        raise ShardError(str(path), "<file>", f"cannot read shard ({e})") from None
    if size is not None and len(data) != size:
        raise ShardError(str(path), "<file>", f"corrupt shard: {len(data)} bytes, the manifest says {size} "
                         "(truncated or replaced)")
    if sha256 is not None and hashlib.sha256(data).hexdigest() != sha256:
        raise ShardError(str(path), "<file>", "corrupt shard: its sha256 differs from the manifest's")
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            meta = _meta(z["meta"])
            arrays = {name: z[name] for name in _MEMBERS}  # full reads: zipfile checks each CRC-32
    except _READ_ERRORS as e:
        raise ShardError(str(path), "<file>", f"corrupt shard ({type(e).__name__}: {e})") from None
    shard = Shard(path, meta, arrays)
    _check_shard(shard)
    return shard


def _check_shard(s: Shard) -> None:
    """Arrays that disagree with the meta or with each other would make garbage tensors: refuse."""
    m, a, p = s.meta, s.arrays, s.path
    _check_format(m, p)
    try:
        n, npairs, size, enc = int(m["snapshots"]), int(m["pairs"]), int(m["size"]), m["map_encoding"]
    except (KeyError, TypeError, ValueError) as e:
        raise ShardError(f"{p}: corrupt shard meta ({e})") from None
    c = NUM_MAP_CHANNELS
    side = (size + 7) // 8 if enc == "bits" else size
    expect = {
        "maps": ((n, c, size, side), np.uint8), "u_topo": ((n, size, size), np.uint8),
        "u_nav": ((npairs, size, size), np.uint8), "rooms": ((n, size, size), np.uint8),
        "room_ids": ((n, size, size), np.uint8),
        "pair_snapshot": ((npairs,), np.int32),
        "pair_goal": ((npairs,), np.int8), "node_offsets": ((n + 1,), np.int64), "pose": ((n, 3), np.float64),
        "pose_estimate": ((n, 3), np.float64), "map_origin": ((n, 2), np.float64), "step": ((n,), np.int32),
        "trajectory": ((n,), np.int32), "kind": ((n,), np.uint8),
    }
    if enc not in ("bits", "uint8"):
        raise ShardError(f"{p}: unknown map encoding {enc!r}")
    for name, (shape, dtype) in expect.items():
        if a[name].shape != shape or a[name].dtype != dtype:
            raise ShardError(f"{p}: corrupt shard: {name} is {a[name].dtype} {a[name].shape}, expected "
                             f"{np.dtype(dtype)} {shape}")
    nodes, off = a["nodes"], a["node_offsets"]
    if nodes.ndim != 2 or nodes.shape[1] != 2 or nodes.dtype != np.float32 or not np.isfinite(nodes).all():
        raise ShardError(f"{p}: corrupt shard: nodes must be finite float32 (m, 2), got {nodes.dtype} {nodes.shape}")
    if off[0] != 0 or off[-1] != len(nodes) or np.any(np.diff(off) < 0):
        raise ShardError(f"{p}: corrupt shard: node_offsets do not index the {len(nodes)} nodes")
    if npairs and (a["pair_snapshot"].min() < 0 or a["pair_snapshot"].max() >= n):
        raise ShardError(f"{p}: corrupt shard: pair_snapshot outside 0..{n - 1}")
    if npairs and (a["pair_goal"].min() < 0 or a["pair_goal"].max() >= NUM_GOALS):
        raise ShardError(f"{p}: corrupt shard: pair_goal outside 0..{NUM_GOALS - 1}")
    if n and a["kind"].max() >= len(KINDS):
        raise ShardError(f"{p}: corrupt shard: unknown trajectory kind")
    rooms = a["rooms"]
    if n and np.any((rooms >= NUM_ROOM_CLASSES) & (rooms != ROOM_UNKNOWN)):
        raise ShardError(f"{p}: corrupt shard: rooms holds a class outside 0..{NUM_ROOM_CLASSES - 1} "
                         f"(or {ROOM_UNKNOWN} for unknown)")
    absent = m.get("absent_goals")
    if (not isinstance(absent, list) or any(type(g) is not int or not 0 <= g < NUM_GOALS for g in absent)
            or (npairs and bool(np.isin(a["pair_goal"], absent).any()))):
        raise ShardError(f"{p}: corrupt shard meta: absent_goals must list goal indices 0..{NUM_GOALS - 1} "
                         "that no pair of the shard has")


# ------------------------------------------------------------------------------------ manifest
MANIFEST_MAX_BYTES = 256 * 2**20
MAX_SHARDS = 1_000_000


class _ManifestFields(Fields):
    error = DatasetError


def read_manifest(root: str | Path) -> dict:
    """The manifest of a dataset folder, validated (validate_manifest); DatasetError when it is
    missing, unreadable or not a valid dipp-pairs file, naming the file and the field."""
    path = Path(root) / MANIFEST
    if not path.exists():
        raise DatasetError(f"{path}: no manifest (not a dataset folder, or its build has not finished: "
                           "run the build again to resume it)")
    try:
        doc = read_json(path, max_bytes=MANIFEST_MAX_BYTES, max_containers=40 * MAX_SHARDS, what="dataset manifest")
    except InputError as e:
        raise DatasetError(e.source, e.field, f"unreadable manifest: {e.problem}") from None
    validate_manifest(doc, str(path))
    return doc


def validate_manifest(doc: Any, source: str) -> None:
    """Every field a reader of the dataset uses: format, the pair layout, and each split's shard
    entries (a file inside the split's folder, counts, size and sha256)."""
    p = _ManifestFields(source)
    p.obj(doc, "<root>")
    if doc.get("format") in OLD_FORMATS:
        p.fail("format", f"{doc['format']}: this dataset was {REBUILD}")
    p.format(doc, MANIFEST_FORMAT, "dipp-pairs")
    if doc.get("fingerprint") is not None:
        p.string(doc, "fingerprint", max_len=200)
    if "complete" in doc:
        p.boolean(doc, "complete")
    for key in ("samples", "seed", "count", "bytes"):
        if key in doc:
            p.integer(doc, key, lo=0, hi=MAX_COUNT)
    pair = p.obj(p.get(doc, "pair"), "pair")
    p.integer(pair, "size", "pair", lo=1, hi=4096)
    p.number(pair, "cell_size", "pair", positive=True, hi=10.0, unit=" m")
    for key in ("channels", "goals"):
        for k, v in enumerate(p.array(pair, key, "pair", max_len=1000)):
            p.check_string(v, f"pair.{key}[{k}]", max_len=200)
    splits = p.obj(p.get(doc, "splits"), "splits")
    for name, split in splits.items():
        where = f"splits.{name}"
        if name not in ("train", "val"):
            p.fail(where, "unknown split; expected train or val")
        p.obj(split, where)
        for k, e in enumerate(p.array(split, "shards", where, default=[], max_len=MAX_SHARDS)):
            w = f"{where}.shards[{k}]"
            p.obj(e, w)
            f = p.string(e, "file", w, max_len=1000)
            parts = Path(f).parts
            if Path(f).is_absolute() or ".." in parts or len(parts) != 2 or parts[0] != name or not f.endswith(".npz"):
                p.fail(f"{w}.file", f"must be {name}/<name>.npz inside the dataset folder, got {show(f)}")
            for key in ("pairs", "snapshots", "trajectories", "bytes"):
                p.integer(e, key, w, lo=0, hi=MAX_COUNT)
            digest = p.string(e, "sha256", w, max_len=64)
            if not _SHA256.fullmatch(digest):
                p.fail(f"{w}.sha256", f"must be a sha256 in hex, got {show(digest)}")


MAX_COUNT = 10**12
_SHA256 = re.compile(r"[0-9a-f]{64}")
