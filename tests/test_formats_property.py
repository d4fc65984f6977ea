"""Property-based checks of every input format (hypothesis): any JSON value in any field of a
valid scene, episode file, checkpoint config or dataset manifest either loads or is refused with
one InputError line that names the file, never another exception, never a hang."""

from __future__ import annotations

import gzip
import itertools
import json
import shutil
import signal
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dipp.validation import InputError
from tests.bad_inputs import DELETE, mutated
from tests.conftest import EXAMPLE_SCENE

JSON_SCALARS = (st.none() | st.booleans() | st.integers(min_value=-(10**30), max_value=10**30)
                | st.sampled_from([0, -1, 1, 10**400, -(10**400), 2**63])
                | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12))
JSON_VALUES = st.recursive(JSON_SCALARS, lambda c: st.lists(c, max_size=4)
                           | st.dictionaries(st.text(max_size=6), c, max_size=4), max_leaves=8)
SETTINGS = settings(deadline=None, derandomize=True, database=None,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
_COUNT = itertools.count()


def paths(doc: Any, prefix: tuple = (), items: int = 2) -> list[tuple]:
    """Every field path of a document (the first ``items`` entries of each list)."""
    out = [prefix] if prefix else []
    if isinstance(doc, dict):
        for k, v in doc.items():
            out += paths(v, prefix + (k,), items)
    elif isinstance(doc, list):
        for i, v in enumerate(doc[:items]):
            out += paths(v, prefix + (i,), items)
    return out


def mutations(doc: Any, items: int = 2):
    return st.tuples(st.sampled_from(paths(doc, items=items)), JSON_VALUES | st.just(DELETE))


class _Hang(Exception):
    pass


def loads_or_one_line(load, file: Path, seconds: int = 30) -> None:
    """``load()`` returns, or raises an InputError of one line starting with the file; within ``seconds``."""

    def alarm(signum, frame):
        raise _Hang(f"{file}: no answer within {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.alarm(seconds)
    try:
        load()
    except InputError as e:
        text = str(e)
        assert "\n" not in text and text.startswith(f"{file}: "), text
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)


def _dump(doc: Any) -> str:
    return json.dumps(doc, allow_nan=True)


# ----------------------------------------------------------------------------------------- scenes
SCENE = json.loads(EXAMPLE_SCENE.read_text())


@SETTINGS
@given(mutations(SCENE))
def test_scene_fields(tmp_path, change):
    from dipp.sim.scene import load_scene

    path, value = change
    f = tmp_path / f"s{next(_COUNT)}.json"
    f.write_text(_dump(mutated(SCENE, path, value)))
    loads_or_one_line(lambda: load_scene(f), f)


@SETTINGS
@given(st.binary(max_size=300) | st.text(max_size=200).map(str.encode))
def test_scene_bytes(tmp_path, data):
    from dipp.sim.scene import load_scene

    f = tmp_path / f"b{next(_COUNT)}.json"
    f.write_bytes(data)
    loads_or_one_line(lambda: load_scene(f), f)


# --------------------------------------------------------------------------------------- episodes
@pytest.fixture(scope="module")
def episode_doc(tmp_path_factory) -> tuple[Path, dict]:
    from dipp.sim.episodes import generate_episodes, save_episodes
    from dipp.sim.world import load_world

    root = tmp_path_factory.mktemp("episodes")
    shutil.copy(EXAMPLE_SCENE, root / "flat.json")
    world = load_world(root / "flat.json")
    save_episodes(root / "e.json.gz", generate_episodes(world, "flat.json", 2, seed=0, map_size_cells=480), root,
                  {"size_cells": 480, "resolution": 0.05})
    return root, json.loads(gzip.decompress((root / "e.json.gz").read_bytes()))


@settings(SETTINGS, max_examples=60)
@given(change=mutations({"format": 0, "scene_dataset": 0, "map": {"size_cells": 0, "resolution": 0},
                         "episodes": [{"episode_id": 0, "scene_id": 0, "start_position": [0, 0, 0],
                                       "start_rotation": [0, 0, 0, 0], "object_category": 0,
                                       "info": {"geodesic_distance": 0}}]}))
def test_episode_fields(episode_doc, change):
    from dipp.eval.runner import check_episode_window
    from dipp.sim.episodes import check_episodes, read_episode_file

    root, doc = episode_doc
    path, value = change
    f = root / f"e{next(_COUNT)}.json.gz"
    f.write_bytes(gzip.compress(_dump(mutated(doc, path, value)).encode()))

    def load() -> None:
        eps, window = read_episode_file(f)
        check_episode_window(window, str(f))
        for problem in check_episodes(eps):  # what eval refuses (or skips) before the run
            assert problem.field.startswith("episodes[") and "\n" not in problem.problem

    loads_or_one_line(load, f)


# ------------------------------------------------------------------------------------ checkpoints
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from dipp.model.checkpoint import EMA_WEIGHTS, SHIPPED_CHECKPOINT, load_weights, read_config, write_checkpoint

    raw = read_config(SHIPPED_CHECKPOINT)
    ema = load_weights(SHIPPED_CHECKPOINT, EMA_WEIGHTS, raw)
    config = {k: v for k, v in raw.items() if k not in ("format", "files", "exported_from")}
    out = tmp_path_factory.mktemp("ckpt") / "c"
    write_checkpoint(out, config=config, ema_state=ema, model_state={"x": ema[next(iter(ema))][:1]})
    return out


@settings(SETTINGS, max_examples=40)
@given(data=st.data())
def test_checkpoint_config_fields(checkpoint, tmp_path, data):
    from dipp.model.inference import check_weights

    doc = json.loads((checkpoint / "config.json").read_text())
    doc.pop("train", None)  # the training section is the trainer's to read
    path, value = data.draw(mutations(doc, items=4))
    d = tmp_path / f"c{next(_COUNT)}"
    d.mkdir()
    (d / "ema.safetensors").symlink_to(checkpoint / "ema.safetensors")
    f = d / "config.json"
    f.write_text(_dump(mutated(doc, path, value)))

    def load() -> None:
        try:
            check_weights(d, "ema")
        except InputError as e:  # the weights file is named for a problem of the weights themselves
            if not str(e).startswith(f"{d / 'ema.safetensors'}: "):
                raise

    loads_or_one_line(load, f)


# --------------------------------------------------------------------------------------- datasets
@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    from tests.data.conftest import chair_room_dataset

    return chair_room_dataset(tmp_path_factory.mktemp("ds"))[1].out_dir


@settings(SETTINGS, max_examples=80)
@given(data=st.data())
def test_manifest_fields(dataset, data):
    from dipp.data.dataset import PairDataset

    doc = json.loads((dataset / "manifest.json").read_text())
    path, value = data.draw(mutations(doc, items=2))
    f = dataset / "manifest.json"
    original = f.read_text()
    f.write_text(_dump(mutated(doc, path, value)))

    def load() -> None:
        ds = PairDataset(dataset, augment=False)
        for i in range(len(ds)):
            ds[i]

    try:
        if path[:1] == ("splits",) and len(path) >= 5:  # a shard's own entry
            _shard_or_manifest(load, dataset)
        else:
            loads_or_one_line(load, f)
    finally:
        f.write_text(original)


def _shard_or_manifest(load, dataset: Path) -> None:
    """A changed shard entry is refused naming the manifest, or the shard file it disagrees with."""
    try:
        load()
    except InputError as e:
        text = str(e)
        assert "\n" not in text and text.startswith(str(dataset)), text
