"""The shared input machinery: bounded JSON reading, field checks, the folder lock, file modes,
kept outputs; and the format-specific refusals it serves (scene extent, episodes that cannot run,
checkpoint configs, reused shards)."""

from __future__ import annotations

import gzip
import json
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import shapely

from dipp.fileio import atomic_write_text
from dipp.sim.scene import SceneError, _overlapping_pairs, load_scene
from dipp.validation import (
    LOCK_NAME,
    InputError,
    LockError,
    check_output_file,
    folder_lock,
    json_shape,
    os_error_line,
    parse_json_bytes,
    read_json,
)
from tests.conftest import EXAMPLE_SCENE

REPO = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------ reading
def test_nesting_and_size_are_bounded_before_parsing(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_bytes(b"[" * 200_000 + b"]" * 200_000)
    with pytest.raises(InputError, match=r"deep.json: nested 200000 levels deep"):
        read_json(deep, max_bytes=10**7, max_containers=10**6)
    many = tmp_path / "many.json"
    many.write_text(json.dumps([[]] * 1000))
    with pytest.raises(InputError, match="1001 JSON objects and arrays, more than the 100"):
        read_json(many, max_bytes=10**7, max_containers=100)
    with pytest.raises(InputError, match="more than the 10 a"):
        read_json(many, max_bytes=10, max_containers=10**6)


def test_json_shape_skips_brackets_in_strings():
    assert json_shape(b'{"a": "[[[{", "b": [1, [2]]}') == (3, 3)
    assert json_shape(br'["\"[[", "\\", ["]"]]') == (2, 2)
    assert json_shape(b"") == (0, 0)


def test_gzip_utf8_and_numbers(tmp_path):
    doc = {"format": "x", "name": "Küche", "n": 10**400}
    gz = tmp_path / "a.json"
    gz.write_bytes(gzip.compress(json.dumps(doc).encode()))
    with pytest.raises(InputError, match="gzip-compressed"):
        read_json(gz, max_bytes=10**6, max_containers=10)
    assert read_json(gz, max_bytes=10**6, max_containers=10, gzip_allowed=True)["n"] == math.inf
    gz.write_bytes(gzip.compress(json.dumps(doc).encode())[:-8])
    with pytest.raises(InputError, match="truncated or corrupt gzip"):
        read_json(gz, max_bytes=10**6, max_containers=10, gzip_allowed=True)
    latin = json.dumps({"format": "x", "name": "@"}).encode().replace(b"@", "Küche".encode("latin-1"))
    with pytest.raises(InputError, match=r"^f.json: name: not UTF-8 text \(byte 0xfc at line 1\)$"):
        parse_json_bytes(latin, "f.json", max_containers=10)


def test_every_error_is_one_line():
    e = InputError("f.json", "a.b", "first\nsecond\tthird")
    assert str(e) == "f.json: a.b: first second third"


# ---------------------------------------------------------------------------------- the lock
def test_a_second_writer_is_refused_naming_the_holder(tmp_path):
    with folder_lock(tmp_path / "out", "test holder"):
        assert f"pid {os.getpid()} test holder" in (tmp_path / "out" / LOCK_NAME).read_text()
        code = ("import sys; from dipp.validation import folder_lock, LockError\n"
                "try:\n    folder_lock(sys.argv[1], 'second').__enter__()\n"
                "except LockError as e:\n    print(e); sys.exit(3)\n")
        p = subprocess.run([sys.executable, "-c", code, str(tmp_path / "out")], capture_output=True, text=True)
        assert p.returncode == 3, p.stderr
        assert f"out: {LOCK_NAME}: in use by another writer (pid {os.getpid()} test holder" in p.stdout
    with folder_lock(tmp_path / "out", "after release"):  # released on exit from the block
        pass


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    out = tmp_path / "out"
    code = "import sys, time; from dipp.validation import folder_lock\nwith folder_lock(sys.argv[1], 'x'):\n" \
           "    print('held', flush=True); time.sleep(60)\n"
    p = subprocess.Popen([sys.executable, "-c", code, str(out)], stdout=subprocess.PIPE, text=True)
    try:
        assert p.stdout.readline().strip() == "held"
        with pytest.raises(LockError, match=f"pid {p.pid}"):
            with folder_lock(out, "test"):
                pass
    finally:
        p.kill()
        p.wait()
    with folder_lock(out, "test"):  # the kernel dropped the killed process's lock
        pass


# ------------------------------------------------------------------------------ files written
def test_atomic_files_follow_the_umask(tmp_path):
    old = os.umask(0o027)
    try:
        atomic_write_text(tmp_path / "a.txt", "x")
        (tmp_path / "b.txt").write_text("x")
    finally:
        os.umask(old)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == (tmp_path / "b.txt").stat().st_mode & 0o777 == 0o640


def test_episodes_generate_keeps_an_existing_file(tmp_path):
    from typer.testing import CliRunner

    from dipp.cli import app

    scenes = tmp_path / "scenes"
    scenes.mkdir()
    shutil.copy(EXAMPLE_SCENE, scenes)
    out = tmp_path / "eps.json.gz"
    out.write_bytes(b"precious")
    r = CliRunner().invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(out),
                                 "--per-scene", "1"])
    assert r.exit_code != 0 and "exists; pass --overwrite" in str(r.exception)
    assert out.read_bytes() == b"precious"
    r = CliRunner().invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(out),
                                 "--per-scene", "1", "--overwrite"])
    assert r.exit_code == 0, r.output
    assert json.loads(gzip.decompress(out.read_bytes()))["format"] == "dipp-episodes/1"


def test_episodes_generate_that_draws_no_episode_is_an_error_naming_why(tmp_path, example_scene_dict):
    from typer.testing import CliRunner

    from dipp.cli import app

    scenes = tmp_path / "scenes"
    scenes.mkdir()
    bare = {**example_scene_dict, "objects": []}  # no goal object to find
    (scenes / "bare.json").write_text(json.dumps(bare))
    out = tmp_path / "eps.json.gz"
    r = CliRunner().invoke(app, ["episodes", "generate", "--scenes", str(scenes), "--out", str(out)])
    assert r.exit_code != 0 and not out.exists()
    assert f"{scenes}: no episode could be drawn in its 1 scene(s): none has a goal object" in str(r.exception)


def test_an_output_that_cannot_be_written_is_refused_before_the_work(tmp_path, monkeypatch, capsys):
    from dipp.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    check_output_file(tmp_path / "new" / "deeper" / "out.json")  # folders that can be made: fine
    assert not (tmp_path / "new").exists()  # and none is made by the check
    for out, problem in ((blocker / "out.json", f"cannot be made: {blocker} is not a folder"),
                         (tmp_path, "is a folder; give a file name")):
        with pytest.raises(InputError, match=f"{out}: {problem}"):
            check_output_file(out)

    def no_work(*args, **kwargs):
        raise AssertionError("the work ran before the output was checked")

    monkeypatch.setattr("dipp.eval.model_quality.model_quality", no_work)
    monkeypatch.setattr("dipp.sim.episodes.generate_episode_file", no_work)
    for argv in (["model", "quality", "--checkpoint", "x", "--data", "y", "--out", str(blocker / "q.json")],
                 ["episodes", "generate", "--scenes", "x", "--out", str(blocker / "e.json.gz")]):
        monkeypatch.setattr(sys, "argv", ["dipp", *argv])
        with pytest.raises(SystemExit) as e:
            main()
        err = capsys.readouterr().err.strip()
        assert e.value.code == 2 and err == f"error: {argv[-1]}: cannot be made: {blocker} is not a folder"


def test_a_missing_input_file_is_named_with_no_field(tmp_path, monkeypatch, capsys):
    from dipp.cli import main

    missing = tmp_path / "nope" / "episodes.json.gz"
    monkeypatch.setattr(sys, "argv", ["dipp", "eval", "--agent", "fbe", "--episodes", str(missing),
                                      "--out", str(tmp_path / "run")])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2 and capsys.readouterr().err.strip() == f"error: {missing}: no such file"


def test_system_errors_are_one_line_naming_the_path(tmp_path, monkeypatch, capsys):
    from dipp.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("x")
    try:
        (blocker / "sub").mkdir(parents=True)
    except OSError as e:
        assert os_error_line(e) == f"{blocker / 'sub'}: a part of the path is not a folder"
    assert os_error_line(FileExistsError(17, "File exists", str(blocker))) == f"{blocker}: exists already"
    assert os_error_line(PermissionError(13, "Permission denied", "/x")) == "/x: permission denied"
    assert os_error_line(OSError(5, "Input/output error", "/x", None, "/y")) == "/x -> /y: input/output error"
    assert os_error_line(FileNotFoundError("--init x: no such checkpoint")) == "--init x: no such checkpoint"
    monkeypatch.setattr(sys, "argv", ["dipp", "scenes", "generate", "--out", str(blocker / "scenes"), "--count", "1"])
    with pytest.raises(SystemExit) as e:
        main()
    assert e.value.code == 2
    assert capsys.readouterr().err.strip() == f"error: {blocker / 'scenes'}: a part of the path is not a folder"


# -------------------------------------------------------------------------------------- scenes
def test_a_house_beyond_the_stated_extent_is_refused(tmp_path, example_scene_dict):
    d = example_scene_dict
    d["rooms"][0]["polygon"] = [[-150, 3], [9, 3], [9, 4.4], [-150, 4.4]]
    (tmp_path / "wide.json").write_text(json.dumps(d))
    with pytest.raises(SceneError, match=r"wide.json: rooms\[0\].polygon: makes the house 159 m across along x, "
                                         r"more than the 100 m"):
        load_scene(tmp_path / "wide.json")
    d["rooms"][0]["polygon"] = [[0, 3], [9, 3], [9, 1e308], [0, 4.4]]  # one corner far away: that corner is named
    (tmp_path / "far.json").write_text(json.dumps(d))
    with pytest.raises(SceneError, match=r"far.json: rooms\[0\].polygon\[2\]\[1\]: must be a finite number of at "
                                         r"most 1e\+15 in size, got 1e\+308$"):
        load_scene(tmp_path / "far.json")
    d["rooms"][0]["polygon"][2][1] = 1e6  # 1000 km
    (tmp_path / "far.json").write_text(json.dumps(d))
    with pytest.raises(SceneError, match=r"rooms\[0\].polygon\[2\]\[1\]: must be <= 10000 m, got 1e\+06 m"):
        load_scene(tmp_path / "far.json")


def test_the_spatial_index_finds_the_pairs_a_pairwise_loop_finds():
    rng = np.random.default_rng(0)
    xy = rng.uniform(0, 10, size=(400, 2))
    wh = rng.uniform(0.05, 0.8, size=(400, 2))
    boxes = np.array([shapely.box(x, y, x + w, y + h) for (x, y), (w, h) in zip(xy, wh)], dtype=object)
    brute = [(i, j) for i in range(len(boxes)) for j in range(i + 1, len(boxes))
             if boxes[i].intersection(boxes[j]).area > 1e-3]
    assert brute and [tuple(p) for p in _overlapping_pairs(boxes)] == brute


def test_bulk_and_field_by_field_object_parsing_agree(example_scene_dict):
    from dipp.sim.scene import _objects_fast, _Parser

    fast = _objects_fast(example_scene_dict["objects"], 2.5)
    slow = tuple(_Parser("x").obj_(o, f"objects[{i}]", 2.5) for i, o in enumerate(example_scene_dict["objects"]))
    assert fast == slow and len(fast) > 10
    bad = [dict(o) for o in example_scene_dict["objects"]]
    bad[7]["size"] = [1, True, 1]
    assert _objects_fast(bad, 2.5) is None  # left to the field-by-field pass, which names it


# ------------------------------------------------------------------------------------ episodes
def _flat_episodes(tmp_path: Path, starts: list[tuple[float, float]]) -> Path:
    from dipp.sim.episodes import Episode, save_episodes

    eps = [Episode(f"e{i}", EXAMPLE_SCENE.name, s, 0.0, "toilet", 5.0) for i, s in enumerate(starts)]
    path = tmp_path / "eps.json.gz"
    save_episodes(path, eps, EXAMPLE_SCENE.parent, {"size_cells": 480, "resolution": 0.05})
    return path


def test_episodes_that_cannot_run_are_refused_before_the_run_or_skipped(tmp_path):
    from dipp.eval.runner import evaluate

    wall = (9.0, 3.7)  # on the house's east wall
    path = _flat_episodes(tmp_path, [(4.0, 2.0), wall, (50.0, 50.0)])
    out = tmp_path / "out"
    with pytest.raises(InputError, match=r"episodes\[1\].start_position: \[9, 3.7\] is not navigable .*\(e1\); "
                                         r"2 episode\(s\) cannot run: e1, e2; .*--skip-invalid"):
        evaluate("fbe", path, out, progress=False, max_steps=3)
    assert not out.exists()  # refused before any work
    s = evaluate("fbe", path, out, progress=False, max_steps=3, skip_invalid=True)
    assert s["n"] == 1 and s["total"] == 1 and s["complete"] and s["n_invalid"] == 2
    assert [(q["id"], q["field"]) for q in s["invalid"]] == [("e1", "episodes[1].start_position"),
                                                              ("e2", "episodes[2].start_position")]
    assert "outside the house" in s["invalid"][1]["problem"]


def test_episode_fields_are_checked(tmp_path):
    from dipp.sim.episodes import EpisodeError, read_episode_file

    path = _flat_episodes(tmp_path, [(4.0, 2.0)])
    doc = json.loads(gzip.decompress(path.read_bytes()))
    for mutate, field in [
        (lambda d: d.update(format="dipp-episodes/99"), "format: unknown format version"),
        (lambda d: d["episodes"][0].update(start_rotation=[0, 0, 0, 0]),
         r"episodes\[0\].start_rotation: not a unit quaternion"),
        (lambda d: d["episodes"][0]["info"].update(geodesic_distance=-1),
         r"episodes\[0\].info.geodesic_distance: must be positive"),
        (lambda d: d["map"].update(size_cells="abc"), "map.size_cells: must be an integer"),
        (lambda d: d.update(episodes=5), "episodes: must be a JSON array"),
        (lambda d: d["episodes"].__setitem__(0, 5), r"episodes\[0\]: must be a JSON object"),
    ]:
        bad = json.loads(json.dumps(doc))
        mutate(bad)
        p = tmp_path / "bad.json.gz"
        p.write_bytes(gzip.compress(json.dumps(bad).encode()))
        with pytest.raises(EpisodeError, match=f"bad.json.gz: {field}"):
            read_episode_file(p)


# --------------------------------------------------------------------------------- checkpoints
@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    from dipp.model.checkpoint import EMA_WEIGHTS, SHIPPED_CHECKPOINT, load_weights, read_config, write_checkpoint

    raw = read_config(SHIPPED_CHECKPOINT)
    ema = load_weights(SHIPPED_CHECKPOINT, EMA_WEIGHTS, raw)
    config = {k: v for k, v in raw.items() if k not in ("format", "files", "exported_from")}
    return write_checkpoint(tmp_path_factory.mktemp("ck") / "c", config=config, model_state=ema, ema_state=ema)


def _edited(src: Path, dst: Path, edit) -> Path:
    shutil.copytree(src, dst)
    cfg = json.loads((dst / "config.json").read_text())
    edit(cfg)
    (dst / "config.json").write_text(json.dumps(cfg))
    return dst


SHIPPED_INPUT_SIZE = json.loads((Path(__file__).resolve().parents[1] / "src/dipp/assets/checkpoints/topodiff-cpu"
                                 / "config.json").read_text())["model"]["input_size"]


@pytest.mark.parametrize("edit,field", [
    (lambda c: c["model"].update(attention_heads=0), "model.attention_heads: must be >= 1"),
    (lambda c: c["model"].update(norm_num_groups=0), "model.norm_num_groups: must be >= 1"),
    (lambda c: c["model"].update(input_size=64), "model.input_size: 64 here, but the weights in ema.safetensors "
                                                 f"were trained with {SHIPPED_INPUT_SIZE}"),
    (lambda c: c["model"].update(block_out_channels=[32, 64, 128]), "model.block_out_channels: (32, 64, 128) here"),
    (lambda c: c["model"].update(context_hidden_dim=100_000), "model.context_hidden_dim: 100000 here"),
    (lambda c: c["diffusion"].update(prediction_type="x"),
     "diffusion.prediction_type: DiffusionConfig.prediction_type must be one of"),
    (lambda c: c.pop("files"), "files.ema.safetensors: missing"),
    (lambda c: c["model"].update(bogus=1), "model.bogus: unknown field of ModelConfig"),
])
def test_checkpoint_configs_are_refused_naming_the_field(checkpoint, tmp_path, edit, field):
    from dipp.model.checkpoint import CheckpointError
    from dipp.model.inference import check_weights

    bad = _edited(checkpoint, tmp_path / "bad", edit)
    with pytest.raises(CheckpointError) as e:
        check_weights(bad)
    assert str(e.value).startswith(f"{bad / 'config.json'}: {field}"), str(e.value)


def test_a_valid_checkpoint_passes_and_records_its_config(checkpoint):
    from safetensors import safe_open

    from dipp.model.checkpoint import WEIGHTS_CONFIG_KEY
    from dipp.model.inference import check_weights

    assert check_weights(checkpoint)["model"]["input_size"] == SHIPPED_INPUT_SIZE
    with safe_open(str(checkpoint / "ema.safetensors"), "pt") as f:
        assert json.loads(f.metadata()[WEIGHTS_CONFIG_KEY])["input_size"] == SHIPPED_INPUT_SIZE


# ------------------------------------------------------------------------------------ datasets
def test_a_shard_changed_on_disk_is_rebuilt_not_hashed_in(tmp_path, capsys):
    from dipp.data.build import build_dataset
    from dipp.data.shards import read_manifest
    from tests.data.conftest import ONE_ROOM, chair_room_dataset

    scenes, first = chair_room_dataset(tmp_path)
    out, cfg = first.out_dir, ONE_ROOM
    entry = first.manifest["splits"]["train"]["shards"][0]
    shard = out / entry["file"]
    good = shard.read_bytes()
    for damage in ("flip", "swap"):
        data = bytearray(good)
        if damage == "flip":  # inside the deflated data: zip's CRC-32 catches it
            data[len(data) // 2] ^= 0xFF
        else:  # a whole valid shard of another slot: only the manifest's sha256 tells
            data = bytearray((out / first.manifest["splits"]["train"]["shards"][1]["file"]).read_bytes())
        shard.write_bytes(bytes(data))
        again = build_dataset(scenes, out, 4, cfg=cfg, progress=False)
        assert again.built == 1 and again.reused == 1
        assert shard.read_bytes() == good
        assert read_manifest(out)["splits"]["train"]["shards"][0]["sha256"] == entry["sha256"]
        assert "building it again" in capsys.readouterr().err


# ------------------------------------------------------------------------------- two writers
_HELD = """
import sys, time
from pathlib import Path
import {module} as m
go, real = Path(sys.argv[1]), m.{func}
def held(*args, **kwargs):  # the first unit of work waits until the test says go
    t = time.time()
    while not go.exists() and time.time() - t < 120:
        time.sleep(0.05)
    return real(*args, **kwargs)
m.{func} = held
from dipp.cli import main
sys.argv = ["dipp", *sys.argv[2:]]
main()
"""


def _start(argv: list[str], hold: tuple[str, str] | None = None, go: Path | None = None) -> subprocess.Popen:
    """``dipp ARGV`` in a new process; with ``hold`` (module, function) that function waits for ``go``."""
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = ["-m", "dipp.cli", *argv] if hold is None else ["-c", _HELD.format(module=hold[0], func=hold[1]),
                                                           str(go), *argv]
    return subprocess.Popen([sys.executable, *cmd], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env)


def _wait_for_lock(folder: Path, proc: subprocess.Popen, timeout: float = 120) -> None:
    t = time.time()
    while time.time() - t < timeout:
        lock = folder / LOCK_NAME
        if lock.is_file() and f"pid {proc.pid}" in lock.read_text():
            return
        if proc.poll() is not None:
            raise AssertionError(f"the first writer ended early: {proc.communicate()}")
        time.sleep(0.05)
    raise AssertionError("the first writer never took the lock")


def _one_runs(argv: list[str], out: Path, hold: tuple[str, str], command: str, go: Path) -> None:
    """The first writer takes the folder and is held at its first unit of work; a second writer with
    the same arguments is refused in one line naming the first's pid; then the first finishes."""
    first = _start(argv, hold, go)
    try:
        _wait_for_lock(out, first)
        second = _start(argv)
        _, err = second.communicate(timeout=120)
        assert second.returncode == 2, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith(f"error: {out}: {LOCK_NAME}: in use by another writer "
                                                       f"(pid {first.pid} {command} since "), err
        go.touch()
        _, err = first.communicate(timeout=600)
        assert first.returncode == 0, err
    finally:
        first.kill()


def test_two_concurrent_evals_into_one_folder_exactly_one_runs(tmp_path):
    path = _flat_episodes(tmp_path, [(4.0, 2.0), (2.0, 3.7)])
    out = tmp_path / "out"
    argv = ["eval", "--agent", "fbe", "--episodes", str(path), "--out", str(out), "--max-steps", "30"]
    _one_runs(argv, out, ("dipp.eval.workers", "run_episode"), "dipp eval", tmp_path / "go")
    lines = (out / "episodes.jsonl").read_text().splitlines()
    assert sorted(json.loads(line)["id"] for line in lines) == ["e0", "e1"]  # each once: one writer ran


def test_two_concurrent_dataset_builds_into_one_folder_exactly_one_runs(tmp_path):
    from tests.data.conftest import chair_room

    scenes = tmp_path / "scenes"
    scenes.mkdir()
    (scenes / "chair-room.json").write_text(json.dumps(chair_room()))
    out = tmp_path / "ds"
    argv = ["dataset", "build", "--scenes", str(scenes), "--out", str(out), "--samples", "4"]
    _one_runs(argv, out, ("dipp.data.build", "build_shard"), "dipp dataset build", tmp_path / "go")
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["complete"] and manifest["count"] == 4


def test_two_concurrent_trainings_into_one_folder_exactly_one_runs(tmp_path):
    out = tmp_path / "run"
    argv = ["train", "--data", "synthetic:4", "--out", str(out), "--preset", "cpu-paper", "--batch-size", "2",
            "--max-steps", "1"]
    _one_runs(argv, out, ("dipp.train", "_train_stage"), "dipp train", tmp_path / "go")
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["stage1-step00000001"]  # one writer's step


def test_weights_without_a_recorded_config_are_checked_by_their_shapes(tmp_path):
    import shutil

    from safetensors.torch import load_file

    from dipp.fileio import file_sha256
    from dipp.model.checkpoint import SHIPPED_CHECKPOINT, CheckpointError, save_weights
    from dipp.model.inference import check_weights

    # weights written before they recorded their model config (as older checkpoints are)
    old = tmp_path / "old"
    shutil.copytree(SHIPPED_CHECKPOINT, old)
    save_weights(load_file(str(old / "ema.safetensors")), old / "ema.safetensors")
    cfg = json.loads((old / "config.json").read_text())
    cfg["files"]["ema.safetensors"] = file_sha256(old / "ema.safetensors")
    (old / "config.json").write_text(json.dumps(cfg))
    check_weights(old)
    bad = _edited(old, tmp_path / "bad", lambda c: c["model"].update(context_hidden_dim=128))
    with pytest.raises(CheckpointError, match=r"config.json: model: does not match the weights in ema.safetensors: "
                                              r"\d+ shape mismatch"):
        check_weights(bad)


def test_a_mesh_house_beyond_the_stated_extent_is_refused(tmp_path):
    from dipp.sim.world import load_world
    from tests.sim.test_mesh_import import write_ply, write_sidecar

    ply = tmp_path / "room.ply"
    write_ply(ply)
    write_sidecar(tmp_path / "room.objects.json", {"12": "chair", "40": "potted_plant"})
    lines = ply.read_text().split("\n")
    first = lines.index("end_header") + 1
    lines[first] = "-500.0 0.0 0.0"  # one floor corner half a kilometre away
    ply.write_text("\n".join(lines))
    with pytest.raises(SceneError, match=r"room.ply: vertices: the mesh spans 504.05 m, more than the 100 m"):
        load_world(ply)
