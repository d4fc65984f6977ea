"""Hundreds of bad input files, each fed to the ``dipp`` command that reads it, counting how each
ends: refused in one line naming the file and the field (right), a traceback, a hang, a silent
acceptance, or an error that does not name the file and the field (all wrong).

    python -m tests.bad_inputs [--out DIR] [--only KIND] [--sample N] [--seed S] [--timeout SECONDS] [--list]

KIND: scene, episodes, checkpoint, manifest, output, train or flags.

The kinds follow the report of a new user's attempts (docs/RESULTS and the formats' docs): for
each format, every field given values of the wrong type, non-finite and overlong numbers, physically
impossible sizes and places, unknown format versions; broken files (truncated gzip, invalid UTF-8,
200,000 nested brackets, not JSON); and each format's own faults (a start inside a wall, a goal
the scene lacks, weights whose config was edited after training, a shard changed on disk). The
options are fed the same way: every ``dipp train`` option and ``--set`` field (the error names the
option as its file), a training state with a field of the wrong type, outputs that cannot be
written, and sampler flags given for a regression model.
Every case is run in this process through ``dipp.cli.main`` (as the shell would run it), with a
timeout. Exit status 1 when any case ends wrong.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import gzip
import io
import json
import os
import random
import shutil
import signal
import sys
import tempfile
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
FLAT = REPO / "src" / "dipp" / "assets" / "scenes" / "flat-2bed.json"
DELETE = object()  # a mutation value: remove the key
NAN, INF, HUGE_FLOAT = "@@NaN@@", "@@Infinity@@", "@@1e400@@"  # literals json.dumps cannot write
BIG_INT = 10**400  # a 401-digit integer
OUTCOMES = ("refused", "traceback", "hang", "accepted", "unnamed")
KINDS = ("scene", "episodes", "checkpoint", "manifest", "output", "train", "flags")


@dataclass
class Case:
    name: str
    kind: str
    file: Path | str  # the file the error must name (an option, for a bad option)
    field: str  # the field it must name ("<file>" for the file as a whole, "" for an option without fields)
    argv: list[str]
    write: Callable[[], None]  # makes the bad input on disk


# ------------------------------------------------------------------------------------ writing
def dumps(doc: Any) -> str:
    text = json.dumps(doc)
    for marker, literal in ((NAN, "NaN"), (INF, "Infinity"), (HUGE_FLOAT, "1e400")):
        text = text.replace(json.dumps(marker), literal)
    return text


def mutated(doc: Any, path: tuple, value: Any) -> Any:
    out = copy.deepcopy(doc)
    node = out
    for key in path[:-1]:
        node = node[key]
    if value is DELETE:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


def field_name(path: tuple) -> str:
    text = ""
    for key in path:
        text += f"[{key}]" if isinstance(key, int) else (f".{key}" if text else key)
    return text


# ---------------------------------------------------------------------------------- fixtures
class Base:
    """The valid inputs every case starts from: a scene, an episode file on it, a checkpoint
    (the shipped weights re-saved with their config recorded) and a small dataset."""

    def __init__(self, root: Path):
        from dipp.model.checkpoint import EMA_WEIGHTS, SHIPPED_CHECKPOINT, load_weights, read_config, write_checkpoint
        from dipp.sim.episodes import generate_episodes, save_episodes
        from dipp.sim.world import load_world
        from tests.data.conftest import chair_room_dataset

        self.root = root
        self.scenes = root / "scenes"
        self.scenes.mkdir(parents=True)
        self.scene_doc = json.loads(FLAT.read_text())
        (self.scenes / "flat.json").write_text(json.dumps(self.scene_doc))
        chair = {"format": "dipp-scene/1", "name": "chair-room", "rooms": [
            {"id": "r", "type": "living_room", "polygon": [[0, 0], [4, 0], [4, 3], [0, 3]]}],
            "objects": [{"category": "chair", "center": [3.0, 1.5], "size": [0.5, 0.5, 0.9]}]}
        (self.scenes / "chair-room.json").write_text(json.dumps(chair))
        world = load_world(self.scenes / "flat.json")
        eps = generate_episodes(world, "flat.json", 2, seed=0, map_size_cells=world.config.grid.map_size_cells)
        self.episodes = root / "episodes.json.gz"
        save_episodes(self.episodes, eps, self.scenes, {"size_cells": world.config.grid.map_size_cells,
                                                        "resolution": world.config.grid.resolution})
        self.episodes_doc = json.loads(gzip.decompress(self.episodes.read_bytes()))
        self.world = world
        raw = read_config(SHIPPED_CHECKPOINT)
        ema = load_weights(SHIPPED_CHECKPOINT, EMA_WEIGHTS, raw)
        config = {k: v for k, v in raw.items() if k not in ("format", "files", "exported_from")}
        self.checkpoint = root / "ckpt"
        write_checkpoint(self.checkpoint, config=config, model_state=ema, ema_state=ema)
        self.checkpoint_doc = json.loads((self.checkpoint / "config.json").read_text())
        self.dataset = chair_room_dataset(root / "ds")[1].out_dir
        self.manifest_doc = json.loads((self.dataset / "manifest.json").read_text())
        self._run: Path | None = None

    @property
    def run(self) -> Path:
        """A training run stopped after one step (made when a case first needs it)."""
        if self._run is None:
            from dipp.train import train_command

            self._run = self.root / "run"
            train_command("synthetic:4", str(self._run), **RUN_OPTIONS, max_steps=1, progress=False)
        return self._run

    def wall_point(self) -> list[float]:
        line = self.world.scene.walls()[0]
        p = line.interpolate(0.5, normalized=True)
        return [p.x, p.y, 0.0]


# ---------------------------------------------------------------------------------- the cases
WRONG_TYPES = [None, True, "abc", [], {}]
BAD_NUMBERS = [None, True, "abc", [], {}, NAN, INF, HUGE_FLOAT, BIG_INT, -BIG_INT, 1e308]
BAD_SIZES = BAD_NUMBERS + [0, -1, -0.5]


def scene_cases(base: Base, root: Path) -> list[Case]:
    doc = base.scene_doc
    wall = base.wall_point()
    specs: list[tuple[str, tuple, Any, str | None]] = []  # (name, path, value, expected field or None = path)

    def add(path: tuple, values: list, field: str | None = None) -> None:
        for v in values:
            specs.append((f"{field_name(path)}={_short(v)}", path, v, field))

    add(("format",), [None, 5, "", "dipp-scene/2", "dipp-scene/99", "habitat", [], DELETE])
    add(("name",), [None, 5, "", [], {}, True, DELETE, "x" * 5000])
    add(("wall_height",), BAD_SIZES + [1000.0, 11])
    add(("wall_thickness",), BAD_SIZES + [5.0])
    add(("rooms",), [None, 5, "abc", [], {}, [5], True, DELETE])
    add(("rooms", 0), [5, "abc", None, [], True])
    add(("rooms", 0, "id"), [None, 5, "", [], {}, DELETE])
    add(("rooms", 1, "id"), [doc["rooms"][0]["id"]])  # a duplicate id
    add(("rooms", 0, "type"), [None, 5, "garage", "", [], DELETE])
    add(("rooms", 0, "polygon"), [None, 5, [], [[0, 0], [1, 0]], "abc", {}, DELETE,
                                  [[0, 3], [9, 4.4], [9, 3], [0, 4.4]],  # a bow tie
                                  [[0, 3], [4, 3], [9, 3]]])  # collinear: no area
    add(("rooms", 0, "polygon", 0), [None, 5, [], [1], [1, 2, 3], ["a", "b"], {}])
    add(("rooms", 0, "polygon", 0, 0), BAD_NUMBERS + [-1e6, 1e6, -1e308])
    add(("rooms", 0, "polygon", 2, 1), [1e308, 1e6, INF])  # a corner far away: that corner is blamed
    specs.append(("a room 1000 km across", ("rooms", 0, "polygon"),
                  [[0, 3], [9999, 3], [9999, 4.4], [0, 4.4]], "rooms[0].polygon"))
    specs.append(("a room 150 m across", ("rooms", 0, "polygon"),
                  [[-141, 3], [9, 3], [9, 4.4], [-141, 4.4]], "rooms[0].polygon"))
    specs.append(("overlapping rooms", ("rooms", 1, "polygon"), [[0, 4], [5.5, 4], [5.5, 9], [0, 9]],
                  "rooms[1].polygon"))
    add(("doors",), [None, 5, "abc", {}, True])
    add(("doors", 0), [5, None, "x", [], True])
    add(("doors", 0, "rooms"), [None, 5, [], ["hall"], ["hall", "hall"], ["zz", "living"], [1, 2], DELETE])
    add(("doors", 0, "center"), [None, 5, [], [1], [NAN, 0], [1e308, 0], ["a", 0], [INF, 4.4], DELETE,
                                 [2.5, 6.0]])  # off the wall
    add(("doors", 0, "width"), BAD_SIZES + [1000.0, 100.0, DELETE])
    specs.append(("doors removed: rooms cut off", ("doors",), [], "doors"))
    add(("objects",), [None, 5, "abc", {}, True])
    add(("objects", 0), [5, None, "abc", [], True])
    add(("objects", 0, "category"), [None, 5, "", "unicorn", [], DELETE])
    add(("objects", 0, "center"), [None, 5, [], [1], [NAN, 0], [INF, 0], [1e308, 0], ["a", 0], [BIG_INT, 0],
                                   [50.0, 50.0], [-3.0, 6.0], DELETE])
    add(("objects", 0, "center"), [wall[:2]], "objects[0].center")  # on a wall
    add(("objects", 0, "size"), [None, 5, [], [1, 1], [0, 1, 1], [-1, 1, 1], [1, 1, NAN], [1e308, 1, 1],
                                 [1, 1, 100], ["a", 1, 1], [1, 1, INF], [2000, 0.5, 0.5], DELETE])
    add(("objects", 0, "yaw"), [None, "abc", NAN, INF, 1e308, True, [], HUGE_FLOAT])
    add(("objects", 0, "elevation"), [None, "abc", -1, NAN, 1e308, 100, [], INF])
    specs.append(("two objects in one place", ("objects", 1), dict(doc["objects"][0]), "objects[1]"))
    cases = []
    for name, path, value, field in specs:
        expected = field or field_name(path)
        cases.append(_doc_case("scene", name, mutated(doc, path, value), expected, root, _scene_argv))
    # whole-file faults
    text = json.dumps(doc)
    files: list[tuple[str, bytes, str]] = [
        ("200,000 nested brackets", b"[" * 200_000 + b"]" * 200_000, "<file>"),
        ("deep nesting in an extra key", dumps({**doc, "notes": _nested(100)}).encode(), "<file>"),
        ("invalid UTF-8", text.encode()[:100] + b"\xff\xfe" + text.encode()[100:], "<file>"),
        ("a Latin-1 name", dumps({**doc, "name": "@@NAME@@"}).encode().replace(b"@@NAME@@", "Küche".encode("latin-1")),
         "name"),
        ("truncated JSON", text.encode()[: len(text) // 2], "<file>"),
        ("empty file", b"", "<file>"),
        ("not JSON", b"rooms: many\n", "<file>"),
        ("gzip data in a .json file", gzip.compress(text.encode()), "<file>"),
        ("a JSON array", b"[1, 2, 3]", "<root>"),
        ("a JSON string", b'"scene"', "<root>"),
        ("a 5000-digit number", dumps({**doc, "wall_height": "@@BIG@@"}).encode().replace(b'"@@BIG@@"', b"9" * 5000),
         "wall_height"),
        ("10,001 rooms", dumps({**doc, "rooms": [doc["rooms"][0]] * 10_001}).encode(), "rooms"),
        ("a polygon of 10,001 points", dumps(mutated(doc, ("rooms", 0, "polygon"), [[0, 3]] * 10_001)).encode(),
         "rooms[0].polygon"),
        ("UTF-16 text", text.encode("utf-16"), "<file>"),
        ("a folder instead of a file", b"", "<file>"),
    ]
    for name, data, field in files:
        cases.append(_bytes_case("scene", name, data, field, root, _scene_argv, folder=name.startswith("a folder")))
    return cases


def episode_cases(base: Base, root: Path) -> list[Case]:
    doc = base.episodes_doc
    wall = base.wall_point()
    ep0 = doc["episodes"][0]
    obj = base.scene_doc["objects"][0]["center"]
    specs: list[tuple[str, tuple, Any, str | None]] = []

    def add(path: tuple, values: list, field: str | None = None) -> None:
        for v in values:
            specs.append((f"{field_name(path)}={_short(v)}", path, v, field))

    add(("format",), [None, 5, "", "dipp-episodes/99", "dipp-episodes/2", "habitat", []])
    add(("scene_dataset",), [None, 5, [], {}, ""])
    add(("map",), [5, "abc", [], True, {}])
    add(("map", "size_cells"), [None, "abc", 0, -5, 1.5, 1e308, BIG_INT, NAN, [], DELETE, 240])
    add(("map", "resolution"), [None, "abc", 0, -1, NAN, INF, 1e308, [], DELETE, 0.1])
    add(("episodes",), [None, 5, "abc", {}, [], True, DELETE])
    add(("episodes", 0), [5, None, "abc", [], True])
    add(("episodes", 0, "episode_id"), [None, 5, "", [], {}, DELETE])
    add(("episodes", 1, "episode_id"), [ep0["episode_id"]])  # a duplicate
    add(("episodes", 0, "scene_id"), [None, 5, "", [], DELETE, "missing.json"])
    add(("episodes", 0, "start_position"), [None, 5, [], [1], [NAN, 0, 0], [INF, 0, 0], [1e308, 0, 0],
                                            ["a", 0, 0], [BIG_INT, 0, 0], [1, 2, 3, 4], DELETE, "abc"])
    add(("episodes", 0, "start_position"), [[100.0, 100.0, 0.0], [-5.0, 6.0, 0.0]])  # outside the house
    add(("episodes", 0, "start_position"), [wall])  # inside a wall
    add(("episodes", 0, "start_position"), [[obj[0], obj[1], 0.0]])  # inside an object
    add(("episodes", 0, "start_rotation"), [None, 5, [], [0, 0, 0, 0], [0, 0, 0, 2], [1, 0, 0, 0],
                                            [NAN, 0, 0, 1], ["a", 0, 0, 1], [0, 0, 0], [0, 0, INF, 1], DELETE,
                                            [0.0, 0.0, 0.6, 0.6]])
    add(("episodes", 0, "object_category"), [None, 5, "", "unicorn", "dining_table", [], DELETE])
    add(("episodes", 0, "info"), [None, 5, "abc", [], {}, DELETE])
    add(("episodes", 0, "info", "geodesic_distance"), [None, "abc", -1, 0, NAN, INF, 1e308, BIG_INT, True, 1e6,
                                                       [], DELETE, -0.5])
    cases = []
    for name, path, value, field in specs:
        expected = field or field_name(path)
        if path == ("map", "size_cells") and value == 240:
            expected = "map"
        if path == ("map", "resolution") and value == 0.1:
            expected = "map"
        if path == ("episodes",) and value == []:
            expected = "episodes"
        if path[-1] == "scene_id" and value == "missing.json":
            expected = "episodes[0].scene_id"
        cases.append(_episode_case(name, mutated(doc, path, value), expected, root, base))
    # a goal the scene lacks, a scene that does not load, a scene folder that is missing
    lacking = mutated(mutated(doc, ("episodes", 0, "scene_id"), "chair-room.json"),
                      ("episodes", 0, "start_position"), [1.0, 1.5, 0.0])
    lacking["episodes"][0]["object_category"] = "bed"
    cases.append(_episode_case("a goal the scene lacks", lacking, "episodes[0].object_category", root, base))
    cases.append(_episode_case("a scene that does not load", copy.deepcopy(doc), "episodes[0].scene_id", root, base,
                               broken_scene=True))
    cases.append(_episode_case("a scene folder that is missing", mutated(doc, ("scene_dataset",), "no-such-folder"),
                               "episodes[0].scene_id", root, base))
    text = json.dumps(doc).encode()
    files = [
        ("truncated gzip", gzip.compress(text)[:-20], "<file>"),
        ("gzip of invalid UTF-8", gzip.compress(text[:50] + b"\xff" + text[50:]), "scene_dataset"),
        ("200,000 nested brackets", gzip.compress(b"[" * 200_000 + b"]" * 200_000), "<file>"),
        ("not JSON", gzip.compress(b"episodes: 5"), "<file>"),
        ("empty file", b"", "<file>"),
        ("empty gzip", gzip.compress(b""), "<file>"),
        ("a JSON array", gzip.compress(b"[]"), "<root>"),
        ("random bytes", bytes(random.Random(0).randrange(256) for _ in range(500)), "<file>"),
        ("a 5000-digit number", gzip.compress(dumps(mutated(doc, ("episodes", 0, "info", "geodesic_distance"),
                                                            "@@BIG@@")).encode().replace(b'"@@BIG@@"', b"9" * 5000)),
         "episodes[0].info.geodesic_distance"),
    ]
    for name, data, field in files:
        cases.append(_bytes_case("episodes", name, data, field, root, lambda f, d: _eval_argv(f, d), suffix=".json.gz"))
    return cases


def checkpoint_cases(base: Base, root: Path) -> list[Case]:
    import dataclasses
    import typing

    from dipp.config import DiffusionConfig, ModelConfig

    doc = base.checkpoint_doc
    specs: list[tuple[str, tuple, Any, str | None]] = []

    def add(path: tuple, values: list, field: str | None = None) -> None:
        for v in values:
            specs.append((f"{field_name(path)}={_short(v)}", path, v, field))

    add(("format",), [None, 5, "", "dipp-checkpoint/99", "dipp-checkpoint/2", []])
    add(("model",), [None, 5, [], "abc", DELETE])
    add(("diffusion",), [None, 5, [], "abc", DELETE])
    for section, cls in (("model", ModelConfig), ("diffusion", DiffusionConfig)):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            tp = hints[f.name]
            if tp is int:
                values = [0, -1, "abc", 1.5, None, True, 10**9, BIG_INT]
            elif tp is float:
                values = [-1.0, "abc", None, NAN, INF, True, 1e308]
            elif tp is bool:
                values = ["yes", 1, None]
            elif tp is str:
                values = [5, "", None, "no-such-" + f.name]
            else:
                values = [5, "abc", [0], [-1, "x"]]
            if f.name == "map_concat":
                values = ["yes", 1, None]
            add((section, f.name), values)
        add((section, "bogus_field"), [1])
    add(("files",), [5, "abc", []])
    add(("files", "ema.safetensors"), [5, "abc", None])
    add(("step",), [-1, "abc", NAN])
    add(("model", "input_size"), [64], "model.input_size")  # differs from the weights' recorded config
    add(("model", "block_out_channels"), [[32, 64, 128]], "model")  # another layout than the weights
    cases = []
    for name, path, value, field in specs:
        expected = field or field_name(path)
        if path[-1] == "map_extent_m" and isinstance(value, float) and value == -1.0:
            expected = "model.map_extent_m"
        if path[-1] == "bogus_field":
            expected = field_name(path)
        cases.append(_checkpoint_case(name, mutated(doc, path, value), expected, root, base))
    # the weights: flipped bytes, truncated, missing, no recorded sha256
    cases.append(_checkpoint_case("weights with a flipped byte", doc, "<file>", root, base, weights="flip"))
    cases.append(_checkpoint_case("truncated weights", doc, "<file>", root, base, weights="truncate"))
    cases.append(_checkpoint_case("weights missing (EMA and live)", doc, "<file>", root, base, weights="delete"))
    no_sha = {k: v for k, v in doc.items() if k != "files"}
    cases.append(_checkpoint_case("flipped weights, no sha256", no_sha, "files.ema.safetensors", root, base,
                                  weights="flip"))
    for name, data, field in (("not JSON", b"{not json", "<file>"), ("invalid UTF-8", b'{"format": "\xff"}', "format"),
                              ("empty", b"", "<file>"), ("200,000 nested brackets", b"[" * 200_000 + b"]" * 200_000,
                                                         "<file>"), ("a JSON array", b"[]", "<root>")):
        cases.append(_checkpoint_case(f"config.json {name}", data, field, root, base))
    return cases


def manifest_cases(base: Base, root: Path) -> list[Case]:
    doc = base.manifest_doc
    specs: list[tuple[str, tuple, Any, str | None]] = []

    def add(path: tuple, values: list, field: str | None = None) -> None:
        for v in values:
            specs.append((f"{field_name(path)}={_short(v)}", path, v, field))

    shard = ("splits", "train", "shards", 0)
    add(("format",), [None, 5, "dipp-pairs/99", "dipp-pairs/1", "dipp-pairs/3", "", DELETE])
    add(("pair",), [None, 5, [], "abc", DELETE])
    add(("pair", "size"), [0, -1, "abc", 1e308, NAN, 1.5, 100_000, None, DELETE])
    add(("pair", "cell_size"), [0, -1, NAN, INF, "abc", None, 1e308])
    add(("pair", "channels"), [5, [1], None, ["x"]])
    add(("pair", "goals"), [5, [1], None])
    add(("splits",), [None, 5, [], DELETE])
    add(("splits", "train"), [5, "abc", []])
    add(("splits", "test"), [{}])
    add(("splits", "train", "shards"), [5, "abc", {}])
    add(shard, [5, "abc", None])
    add(shard + ("file",), ["../../etc/passwd", "/abs/shard.npz", 5, "train/x.txt", None, "val/shard-00000.npz",
                            DELETE])
    add(shard + ("pairs",), [-1, "abc", NAN, 1.5, None, DELETE])
    add(shard + ("bytes",), [-1, "abc", NAN, None, DELETE])
    add(shard + ("sha256",), ["abc", 5, None, "0" * 63, DELETE])
    add(("complete",), ["yes", 5])
    add(("fingerprint",), [5, []])
    cases = []
    for name, path, value, field in specs:
        expected = field or field_name(path)
        if path == ("pair", "channels") and value == ["x"] or path == ("pair", "goals") and value == [1]:
            expected = "pair"
        cases.append(_manifest_case(name, mutated(doc, path, value), expected, root, base))
    cases.append(_manifest_case("a shard changed on disk", doc, "<file>", root, base, corrupt_shard=True))
    for name, data, field in (("not JSON", b"{", "<file>"), ("invalid UTF-8", b'{"format": "\xff"}', "format"),
                              ("200,000 nested brackets", b"[" * 200_000 + b"]" * 200_000, "<file>")):
        cases.append(_manifest_case(f"manifest {name}", data, field, root, base))
    return cases


def output_cases(base: Base, root: Path) -> list[Case]:
    """An output that exists is kept unless --overwrite."""
    d = root / "output-episodes"

    def write() -> None:
        d.mkdir(parents=True, exist_ok=True)
        (d / "eps.json.gz").write_bytes(b"precious")

    cases = [Case("episodes generate --out an existing file", "output", d / "eps.json.gz", "<file>",
                  ["episodes", "generate", "--scenes", str(base.scenes), "--out", str(d / "eps.json.gz")], write)]
    # outputs that cannot be written: refused before the work, not after it
    folder = _case_dir(root, "output")
    blocker = folder / "a-file"
    for name, out in (("under a file", blocker / "out.json"), ("a folder", folder)):
        cases.append(Case(f"episodes generate --out {name} --overwrite", "output", out, "<file>",
                          ["episodes", "generate", "--scenes", str(base.scenes), "--out", str(out), "--overwrite"],
                          lambda: _write(blocker, b"x")))
        cases.append(Case(f"model quality --out {name}", "output", out, "<file>",
                          ["model", "quality", "--checkpoint", str(base.checkpoint), "--data", str(base.dataset),
                           "--pairs", "1", "--out", str(out)], lambda: _write(blocker, b"x")))
    # a system error is one line naming the path, not "[Errno 17] File exists: ..."
    cases.append(Case("scenes generate --out under a file", "output", blocker / "scenes", "",
                      ["scenes", "generate", "--out", str(blocker / "scenes"), "--count", "1"],
                      lambda: _write(blocker, b"x")))
    return cases


RUN_OPTIONS = {"preset": "cpu-paper", "batch_size": 2}  # the run's options, which a resume must repeat
TRAIN_ARGV = ["--preset", "cpu-paper", "--batch-size", "2", "--max-steps", "1"]


def train_cases(base: Base, root: Path) -> list[Case]:
    """dipp train: every TrainConfig field given through --set values of the wrong type, NaN, Infinity and
    out of range, some of the model's and the schedule's, every option's limits, a run that is not there
    to resume, an output that is a file, a damaged shard, and a training state with bad fields."""
    import dataclasses
    import typing

    from dipp.config import StageConfig, TrainConfig

    specs: list[tuple[str, str]] = []  # (--set item, the field named)

    def add(key: str, values: list, field: str | None = None) -> None:
        specs.extend((f"{key}={v}", field or key) for v in values)

    hints = typing.get_type_hints(TrainConfig)
    for f in dataclasses.fields(TrainConfig):
        tp, key = hints[f.name], f"train.{f.name}"
        optional = type(None) in typing.get_args(tp)
        if optional:  # X | None: None is a value; the rest as for X
            tp = next(a for a in typing.get_args(tp) if a is not type(None))
        if tp is int:
            add(key, ["abc", "1.5", "null", "true", "-1", "9" * 20])
        elif tp is float:
            add(key, ["abc", "nan", "true", "NaN", "Infinity", "1e400", "-1"] + ([] if optional else ["null"]))
        elif tp is bool:
            add(key, ['"yes"', "1", "null"])
        elif tp is StageConfig:
            add(key, ["5", "{}"])
            add(f"{key}.epochs", ["abc", "0", "-1", "1.5"])
            add(f"{key}.lambda_topo", ["abc", "-1", "NaN"])
            add(f"{key}.goal_drop_prob", ["1.5", "-0.1", "abc"])
            add(f"{key}.mask_nav", ['"yes"', "1"])
        else:
            add(key, ["5", "[]", "no-such-" + f.name])
    add("train.adam_betas", ["[0.9]", '[0.9, "x"]'])
    add("train.adam_betas", ["[0.9, 1.5]"], "train.adam_betas[1]")
    add("train.ema_decay", ["1.0", "2"])
    add("train.snr_gamma", ["0"])
    add("train.batch_size", ["0"])
    add("model.input_size", ["abc", "0", "33", "NaN"])
    add("model.map_concat", ['"yes"'])
    add("model.block_out_channels", ['"abc"', "[16, -1]"], "model.block_out_channels")
    add("diffusion.guidance_scale", ["NaN", "abc"])
    add("diffusion.prediction_type", ["x0"])
    add("train.no_such_field", ["1"])
    cases = [_train_case(f"--set {item}", f"--set {item!r}", field, root, ["--set", item]) for item, field in specs]
    options = [("--max-steps", ["-1", "0"]), ("--epochs-scale", ["nan", "0", "-1", "inf"]),
               ("--max-minutes", ["inf", "nan", "0", "-5"])]
    cases += [_train_case(f"{o} {v}", o, "", root, [o, v]) for o, values in options for v in values]
    cases += [_train_case(f"--seed {v}", f"--seed {v}", "train.seed", root, ["--seed", v]) for v in ("-1", str(2**40))]
    cases += [_train_case("--mixed-precision fp8", "--mixed-precision fp8", "train.mixed_precision", root,
                          ["--mixed-precision", "fp8"])]
    cases += [_train_case("--data synthetic:0", "--data 'synthetic:0'", "", root, [], data="synthetic:0")]
    d = _case_dir(root, "train")
    cases.append(Case("--resume a run that is not there", "train", d / "run", "<folder>",
                      ["train", "--data", "synthetic:4", "--out", str(d / "run"), *TRAIN_ARGV, "--resume"],
                      lambda: None))
    d = _case_dir(root, "train")
    cases.append(Case("--out an existing file", "train", d / "run", "<folder>",
                      ["train", "--data", "synthetic:4", "--out", str(d / "run"), *TRAIN_ARGV],
                      lambda d=d: _write(d / "run", b"not a folder")))
    d = _case_dir(root, "train")
    cases.append(Case("--val a folder that is not there", "train", f"--val {d / 'none'}", "",
                      ["train", "--data", "synthetic:4", "--out", str(d / "run"), *TRAIN_ARGV, "--val",
                       str(d / "none")], lambda: None))
    for name, how in (("a shard whose sha256 differs from the manifest", "flip"), ("a truncated shard", "cut")):
        cases.append(_shard_case(name, how, root, base))
    for name, path, value in (("epoch='abc'", ("epoch",), "abc"), ("epoch=-1", ("epoch",), -1),
                              ("step=None", ("step",), None), ("epoch deleted", ("epoch",), DELETE),
                              ("stage=5", ("stage",), 5), ("ema.decay=2.0", ("ema", "decay"), 2.0),
                              ("ema.num_updates='x'", ("ema", "num_updates"), "x"),
                              ("rng.torch='x'", ("rng", "torch"), "x"), ("optimizer deleted", ("optimizer",), DELETE),
                              ("complete='yes'", ("complete",), "yes")):
        cases.append(_train_state_case(f"train_state.pt {name}", path, value, field_name(path), root, base))
    cases.append(_train_state_case("train_state.pt of another optimizer", ("optimizer", "param_groups", 0, "params"),
                                   [0], "<file>", root, base))
    return cases


def flag_cases(base: Base, root: Path) -> list[Case]:
    """Sampler flags given for a regression model (one forward pass: they would be ignored)."""
    from dipp.model.checkpoint import SHIPPED_REGRESSION

    flags = [["--sampler", "ddim"], ["--steps", "3"], ["--guidance", "2.0"], ["--samples", "2"],
             ["--sampler", "ddim", "--steps", "3"]]
    cases = []
    for given in flags:
        field = ", ".join(f"{a} {b}" for a, b in zip(given[::2], given[1::2]))
        d = _case_dir(root, "flags")
        cases.append(Case(f"eval --agent dipp-regress {' '.join(given)}", "flags", SHIPPED_REGRESSION.resolve(), field,
                          _eval_argv(base.episodes, d, "dipp-regress") + given, lambda: None))
        cases.append(Case(f"model quality on a regression model {' '.join(given)}", "flags", SHIPPED_REGRESSION,
                          field, ["model", "quality", "--checkpoint", str(SHIPPED_REGRESSION), "--data",
                                  str(base.dataset), *given], lambda: None))
    d = _case_dir(root, "flags")
    cases.append(Case("eval --agent dipp-hier on a regression model --steps 3", "flags", SHIPPED_REGRESSION.resolve(),
                      "--steps 3", _eval_argv(base.episodes, d, "dipp-hier", SHIPPED_REGRESSION) + ["--steps", "3"],
                      lambda: None))
    return cases


def _train_case(name: str, file: str, field: str, root: Path, extra: list[str], data: str = "synthetic:4") -> Case:
    d = _case_dir(root, "train")
    return Case(name, "train", file, field, ["train", "--data", data, "--out", str(d / "run"), *TRAIN_ARGV, *extra],
                lambda: None)


def _shard_case(name: str, how: str, root: Path, base: Base) -> Case:
    d = _case_dir(root, "train")
    ds = d / "ds"
    shard = base.manifest_doc["splits"]["train"]["shards"][0]["file"]

    def write() -> None:
        shutil.copytree(base.dataset, ds)
        data = bytearray((ds / shard).read_bytes())
        if how == "flip":
            data[len(data) // 2] ^= 0xFF
        else:
            data = data[:-100]
        (ds / shard).write_bytes(bytes(data))

    return Case(name, "train", ds / shard, "<file>", ["train", "--data", str(ds), "--out", str(d / "run"),
                                                      *TRAIN_ARGV], write)


def _train_state_case(name: str, path: tuple, value: Any, field: str, root: Path, base: Base) -> Case:
    """The run's checkpoint with one field of its train_state.pt changed (its sha256 recorded anew)."""
    d = _case_dir(root, "train")
    run = d / "run"
    ck = run / "checkpoints" / "stage1-step00000001"  # where the one step of Base.run was saved
    state_file = ck / "train_state.pt"

    def write() -> None:
        import torch

        from dipp.fileio import file_sha256

        shutil.copytree(base.run, run)
        state = torch.load(state_file, weights_only=True)
        torch.save(mutated(state, path, value), state_file)
        cfg = json.loads((ck / "config.json").read_text())
        cfg["files"][state_file.name] = file_sha256(state_file)
        (ck / "config.json").write_text(json.dumps(cfg))

    return Case(name, "train", state_file, field, ["train", "--data", "synthetic:4", "--out", str(run), *TRAIN_ARGV,
                                                   "--resume"], write)


# ------------------------------------------------------------------------------- case makers
_COUNTER = [0]


def _case_dir(root: Path, kind: str) -> Path:
    _COUNTER[0] += 1
    return root / "cases" / f"{kind}-{_COUNTER[0]:04d}"


def _scene_argv(file: Path, d: Path) -> list[str]:
    return ["scenes", "show", str(file), "--out", str(d / "o.png")]


def _eval_argv(file: Path, d: Path, agent: str = "fbe", checkpoint: Path | None = None) -> list[str]:
    argv = ["eval", "--agent", agent, "--episodes", str(file), "--out", str(d / "out"), "--max-steps", "3",
            "--limit", "1"]
    return argv + (["--checkpoint", str(checkpoint)] if checkpoint is not None else [])


def _doc_case(kind, name, doc, field, root, argv_of) -> Case:
    d = _case_dir(root, kind)
    file = d / "scene.json"
    return Case(name, kind, file, field, argv_of(file, d), lambda: _write(file, dumps(doc).encode()))


def _bytes_case(kind, name, data, field, root, argv_of, suffix=".json", folder=False) -> Case:
    d = _case_dir(root, kind)
    file = d / f"input{suffix}"

    def write() -> None:
        if folder:
            file.mkdir(parents=True)
        else:
            _write(file, data)

    return Case(name, kind, file, field, argv_of(file, d), write)


def _episode_case(name, doc, field, root, base: Base, broken_scene: bool = False) -> Case:
    d = _case_dir(root, "episodes")
    file = d / "episodes.json.gz"

    def write() -> None:
        out = copy.deepcopy(doc)
        if isinstance(out, dict) and out.get("scene_dataset") == base.episodes_doc["scene_dataset"]:
            scenes = d / "scenes" if broken_scene else base.scenes
            out["scene_dataset"] = os.path.relpath(scenes, d)
        if broken_scene:
            (d / "scenes").mkdir(parents=True)
            (d / "scenes" / "flat.json").write_text(dumps(mutated(base.scene_doc, ("rooms", 0, "type"), "garage")))
        _write(file, gzip.compress(dumps(out).encode(), mtime=0))

    return Case(name, "episodes", file, field, _eval_argv(file, d), write)


def _checkpoint_case(name, doc, field, root, base: Base, weights: str | None = None) -> Case:
    d = _case_dir(root, "checkpoint")
    ck = d / "ckpt"
    weights_file = "model.safetensors" if weights == "delete" else "ema.safetensors"  # with no EMA: the live ones
    file = ck / (weights_file if weights in ("flip", "truncate", "delete") and field == "<file>" else "config.json")

    def write() -> None:
        shutil.copytree(base.checkpoint, ck)
        (ck / "config.json").write_bytes(doc if isinstance(doc, bytes) else dumps(doc).encode())
        w = ck / "ema.safetensors"
        if weights == "flip":
            data = bytearray(w.read_bytes())
            data[-100] ^= 0xFF
            w.write_bytes(bytes(data))
        elif weights == "truncate":
            w.write_bytes(w.read_bytes()[:-1000])
        elif weights == "delete":
            w.unlink()
            (ck / "model.safetensors").unlink()

    return Case(name, "checkpoint", file, field, _eval_argv(base.episodes, d, "dipp-hier", ck), write)


def _manifest_case(name, doc, field, root, base: Base, corrupt_shard: bool = False) -> Case:
    d = _case_dir(root, "manifest")
    ds = d / "ds"
    shard = base.manifest_doc["splits"]["train"]["shards"][0]["file"]
    file = ds / (shard if corrupt_shard else "manifest.json")

    def write() -> None:
        shutil.copytree(base.dataset, ds)
        (ds / "manifest.json").write_bytes(doc if isinstance(doc, bytes) else dumps(doc).encode())
        if corrupt_shard:
            data = bytearray((ds / shard).read_bytes())
            data[len(data) // 2] ^= 0xFF
            (ds / shard).write_bytes(bytes(data))

    pairs = str(base.manifest_doc["count"])  # every pair shown: every shard read
    return Case(name, "manifest", file, field, ["dataset", "show", str(ds), "--out", str(d / "d.png"), "--n", pairs],
                write)


def _write(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(data)


def _nested(n: int) -> Any:
    v: Any = 1
    for _ in range(n):
        v = [v]
    return v


def _short(v: Any) -> str:
    if v is DELETE:
        return "<deleted>"
    text = repr(v)
    return text if len(text) < 30 else text[:27] + "..."


def all_cases(root: Path) -> list[Case]:
    base = Base(root / "base")
    return (scene_cases(base, root) + episode_cases(base, root) + checkpoint_cases(base, root)
            + manifest_cases(base, root) + output_cases(base, root) + train_cases(base, root) + flag_cases(base, root))


# ------------------------------------------------------------------------------------ running
class _Hang(Exception):
    pass


def run_case(case: Case, timeout: float = 60.0) -> tuple[str, str]:
    """(outcome, what was printed) for one case, run through dipp.cli.main in this process."""
    from dipp.cli import main

    case.write()
    err, out = io.StringIO(), io.StringIO()

    def alarm(signum, frame):
        raise _Hang()

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, timeout)
    argv = sys.argv
    sys.argv = ["dipp", *case.argv]
    code: Any = 0
    try:
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            main()
    except SystemExit as e:
        code = e.code
    except _Hang:
        return "hang", err.getvalue()
    except BaseException as e:  # noqa: BLE001 - what escapes main() is a traceback for the user
        return "traceback", f"{type(e).__name__}: {e}"
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)
        sys.argv = argv
    text = err.getvalue()
    if code in (0, None):
        return "accepted", text
    lines = [line for line in text.splitlines() if line.strip()]
    # the file as a whole is named by the file alone ("FILE: no such file")
    named = f"{case.file}: {case.field}" if case.field not in ("", "<file>") else f"{case.file}: "
    ok = len(lines) == 1 and lines[0].startswith("error: ") and named in lines[0]
    return ("refused" if ok else "unnamed"), text


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path, default=None, help="work folder (default: a temporary one, removed)")
    ap.add_argument("--only", choices=KINDS, default=None)
    ap.add_argument("--sample", type=int, default=None, help="run only N cases, drawn with --seed")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=60.0, help="seconds before a case counts as a hang")
    ap.add_argument("--list", action="store_true", help="list the cases and exit")
    ap.add_argument("--verbose", action="store_true", help="print every case's outcome and message")
    args = ap.parse_args()
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    root = args.out or Path(tempfile.mkdtemp(prefix="dipp-bad-inputs-"))
    root = root.resolve()
    try:
        cases = all_cases(root)
        if args.only:
            cases = [c for c in cases if c.kind == args.only]
        if args.sample is not None:
            cases = random.Random(args.seed).sample(cases, min(args.sample, len(cases)))
        if args.list:
            for c in cases:
                print(f"{c.kind:10s} {c.name}  ->  {c.field}")
            print(f"{len(cases)} cases")
            return
        counts: Counter = Counter()
        per_kind: dict[str, Counter] = {}
        t0 = time.perf_counter()
        for c in cases:
            outcome, text = run_case(c, args.timeout)
            counts[outcome] += 1
            per_kind.setdefault(c.kind, Counter())[outcome] += 1
            if args.verbose or outcome != "refused":
                shown = " | ".join(text.strip().splitlines())[:300]
                print(f"[{outcome}] {c.kind}: {c.name} (expected {c.field}): {shown}")
        print(f"{len(cases)} bad inputs in {time.perf_counter() - t0:.0f} s")
        for kind, k in per_kind.items():
            print(f"  {kind:10s} " + "  ".join(f"{o} {k[o]}" for o in OUTCOMES))
        print("tracebacks {traceback} / hangs {hang} / silently accepted {accepted} / errors not naming file and "
              "field {unnamed}; refused in one line naming both: {refused}".format(**{o: counts[o] for o in OUTCOMES}))
        if any(counts[o] for o in OUTCOMES if o != "refused"):
            sys.exit(1)
    finally:
        if args.out is None:
            shutil.rmtree(root, ignore_errors=True)


if __name__ == "__main__":
    main()
