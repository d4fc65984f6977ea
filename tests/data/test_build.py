import json
import shutil
from collections import namedtuple
from dataclasses import replace

import pytest

from dipp.categories import GOAL_CATEGORIES
from dipp.data import build_dataset, parse_shard_spec, plan_build
from dipp.data.shards import DatasetError, read_manifest
from dipp.sim.scene import SceneError
from tests.data.conftest import TINY

SAMPLES, SEED = 40, 3


def shard_hashes(manifest: dict) -> dict[str, str]:
    return {e["file"]: e["sha256"] for split in manifest["splits"].values() for e in split["shards"]}


def counts(manifest: dict) -> dict:
    return {k: {f: v[f] for f in ("pairs", "snapshots", "trajectories", "pairs_by_goal", "skipped", "scenes")}
            for k, v in manifest["splits"].items()}


def test_plan_splits_scenes_and_pairs(scenes_dir):
    plan = plan_build(scenes_dir, SAMPLES, SEED, TINY)
    assert not set(plan.splits["train"]) & set(plan.splits["val"])
    assert len(plan.splits["val"]) == 1 and len(plan.splits["train"]) == 3
    assert plan.pairs == {"train": 30, "val": 10}
    for split in ("train", "val"):
        shards = [s for s in plan.shards if s.split == split]
        assert sum(s.planned_pairs for s in shards) == plan.pairs[split]
        assert {s.scene for s in shards} <= set(plan.splits[split])
        assert "no-goals.json" not in {s.scene for s in shards}  # nothing to learn there
    assert plan == plan_build(scenes_dir, SAMPLES, SEED, TINY)  # deterministic
    assert plan.fingerprint != plan_build(scenes_dir, SAMPLES, SEED + 1, TINY).fingerprint


def test_manifest_counts_and_skipped_goals(built):
    m = read_manifest(built.out_dir)
    assert m == built.manifest and m["complete"] and m["count"] == SAMPLES
    assert m["versions"]["numpy"] and m["config"]["cell_size"] == 0.25 and m["pair"]["size"] == 96
    train, val = m["splits"]["train"], m["splits"]["val"]
    assert not set(train["scenes"]) & set(val["scenes"])
    assert {e["scene"] for e in train["shards"]} <= set(train["scenes"])
    for split in (train, val):
        assert split["pairs"] == split["pairs_planned"] == sum(split["pairs_by_goal"].values())
    everywhere = {**{s: split for split in ("train", "val") for s in m["splits"][split]["scenes"]}}
    chair_split = m["splits"][everywhere["chair-room.json"]]
    # The chair-only room gives no pair for the five other goals: each is counted, per snapshot, as skipped.
    chair_snaps = sum(e["snapshots"] for e in chair_split["shards"] if e["scene"] == "chair-room.json")
    assert chair_snaps > 0
    for name in GOAL_CATEGORIES[1:]:
        assert chair_split["skipped"][name]["absent"] >= chair_snaps
        assert chair_split["skipped"][name]["scenes_without"] >= 1
    assert m["splits"][everywhere["no-goals.json"]]["scenes_without_goals"] == ["no-goals.json"]
    for e in chair_split["shards"]:
        if e["scene"] == "chair-room.json":
            assert set(k for k, v in e["pairs_by_goal"].items() if v) == {"chair"}


def test_same_seed_same_pairs_and_two_workers_agree(built, scenes_dir, tmp_path):
    again = build_dataset(scenes_dir, tmp_path / "a", SAMPLES, workers=2, seed=SEED, cfg=TINY, progress=False)
    assert shard_hashes(again.manifest) == shard_hashes(built.manifest)
    assert counts(again.manifest) == counts(built.manifest)
    other = build_dataset(scenes_dir, tmp_path / "b", SAMPLES, seed=SEED + 1, cfg=TINY, progress=False)
    assert shard_hashes(other.manifest) != shard_hashes(built.manifest)


def test_killed_build_resumes_with_nothing_lost_or_duplicated(built, scenes_dir, tmp_path):
    out = tmp_path / "killed"

    def kill(k: int) -> None:
        if k == 3:
            raise KeyboardInterrupt  # as a Ctrl-C after the third shard

    with pytest.raises(KeyboardInterrupt):
        build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False, after_shard=kill)
    partial = read_manifest(out)
    assert not partial["complete"] and sum(s["shards_done"] for s in partial["splits"].values()) == 3
    # A killed writer's leftover temporary file does not survive the resume.
    leftover = out / "val" / ".shard-00000.npz.abc.tmp"
    leftover.write_bytes(b"half a shard")
    resumed = build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False)
    assert resumed.reused == 3 and resumed.built == len(shard_hashes(built.manifest)) - 3
    assert shard_hashes(resumed.manifest) == shard_hashes(built.manifest)  # byte-identical shards
    assert counts(resumed.manifest) == counts(built.manifest)
    assert resumed.manifest["complete"] and not leftover.exists()
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*.npz"))
    assert files == sorted(shard_hashes(built.manifest))  # no duplicates, no strays
    # Running it once more builds nothing.
    assert build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False).built == 0


def test_slices_join_into_the_whole(built, scenes_dir, tmp_path):
    out = tmp_path / "sliced"
    first = build_dataset(scenes_dir, out, SAMPLES, shard="0/2", seed=SEED, cfg=TINY, progress=False)
    assert not first.manifest["complete"]
    last = build_dataset(scenes_dir, out, SAMPLES, shard=(1, 2), seed=SEED, cfg=TINY, progress=False)
    assert last.manifest["complete"] and first.built + last.built == len(shard_hashes(built.manifest))
    assert shard_hashes(last.manifest) == shard_hashes(built.manifest)


def test_refused_before_any_work(scenes_dir, tmp_path, monkeypatch):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(DatasetError, match="not a folder"):
        build_dataset(scenes_dir, blocker, SAMPLES, cfg=TINY, progress=False)
    with pytest.raises(DatasetError, match="not writable"):
        build_dataset(scenes_dir, blocker / "sub", SAMPLES, cfg=TINY, progress=False)
    # A full disk: the estimate does not fit, so nothing is built.
    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr(shutil, "disk_usage", lambda p: usage(10**9, 10**9 - 1000, 1000))
    full = tmp_path / "full"
    with pytest.raises(DatasetError, match="MB free"):
        build_dataset(scenes_dir, full, SAMPLES, cfg=TINY, progress=False)
    assert not list(full.rglob("*.npz")) and not (full / "manifest.json").exists()


def test_a_folder_of_another_build_is_refused(built, scenes_dir, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(built.out_dir, out)
    with pytest.raises(DatasetError, match="other scenes, samples, seed or config"):
        build_dataset(scenes_dir, out, SAMPLES + 1, seed=SEED, cfg=TINY, progress=False)
    with pytest.raises(DatasetError, match="other scenes"):
        build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=replace(TINY, snapshots_per_trajectory=3),
                      progress=False)
    assert json.loads((out / "manifest.json").read_text()) == built.manifest  # left as it was


def test_val_split_first_then_the_rest(built, scenes_dir, tmp_path):
    out = tmp_path / "by-split"
    first = build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False, split="val")
    m = first.manifest
    assert not m["complete"] and m["splits"]["train"]["pairs"] == 0
    assert m["splits"]["val"]["pairs"] == built.manifest["splits"]["val"]["pairs"] > 0
    rest = build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False)
    assert rest.reused == first.built and rest.manifest["complete"]
    assert shard_hashes(rest.manifest) == shard_hashes(built.manifest)
    with pytest.raises(DatasetError, match="split 'test'"):
        build_dataset(scenes_dir, out, SAMPLES, seed=SEED, cfg=TINY, progress=False, split="test")


@pytest.mark.parametrize("bad", ["1", "2/2", "a/b", "-1/3"])
def test_bad_shard_spec(bad):
    with pytest.raises(DatasetError, match="--shard"):
        parse_shard_spec(bad)


def test_bad_inputs(scenes_dir, tmp_path):
    with pytest.raises(DatasetError, match="samples"):
        plan_build(scenes_dir, 0, 0, TINY)
    with pytest.raises(DatasetError, match="no scene files"):
        plan_build(tmp_path, 10, 0, TINY)
    with pytest.raises(DatasetError, match="workers"):
        build_dataset(scenes_dir, tmp_path / "w", 10, workers=0, cfg=TINY, progress=False)
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "broken.json").write_text(json.dumps({"format": "dipp-scene/1", "name": "b", "rooms": []}))
    with pytest.raises(SceneError, match="broken.json"):  # refused at planning, before any work
        build_dataset(bad, tmp_path / "o", 10, cfg=TINY, progress=False)
    assert not (tmp_path / "o").exists()
