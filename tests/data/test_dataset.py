import numpy as np
import pytest
import torch

from dipp.data.dataset import SHARD_CHECKS, PairDataset, collate_pairs, d4_grid, d4_points
from dipp.data.shards import DatasetError, ShardError


@pytest.mark.parametrize("k", range(8))
def test_points_follow_the_grid_symmetry(k):
    size = 7
    rng = np.random.default_rng(k)
    pts = rng.integers(0, size, size=(5, 2)).astype(np.float32)
    grid = np.zeros((5, size, size), np.float32)
    for j, (r, c) in enumerate(pts.astype(int)):
        grid[j, r, c] = 1
    moved, moved_pts = d4_grid(grid, k), d4_points(pts, k, size)
    for j in range(5):
        np.testing.assert_array_equal(np.argwhere(moved[j])[0], moved_pts[j])
    if k:  # every symmetry but the identity moves an asymmetric pattern
        asym = np.arange(size * size, dtype=np.float32).reshape(size, size)
        assert not np.array_equal(d4_grid(asym, k), asym)
    assert len({d4_grid(np.arange(9).reshape(3, 3), j).tobytes() for j in range(8)}) == 8


def test_items(built):
    ds = PairDataset(built.out_dir, augment=False)
    assert len(ds) == built.manifest["splits"]["train"]["pairs"]
    for i in (0, len(ds) // 2, len(ds) - 1):
        it = ds[i]
        assert it["map"].shape == (19, 96, 96) and it["map"].dtype == torch.float32
        assert it["target"].shape == (2, 96, 96) and it["target"].dtype == torch.float32
        assert it["goal"].dtype == torch.int64 and it["goal"].ndim == 0 and 0 <= int(it["goal"]) < 6
        assert 0 <= float(it["map"].min()) and float(it["map"].max()) <= 1
        assert 0 <= float(it["target"].min()) and float(it["target"].max()) <= 1 and float(it["target"][0].max()) > 0.9
        assert it["nodes"].ndim == 2 and it["nodes"].shape[1] == 2 and len(it["nodes"]) > 0
        assert ds.info(i)["scene"] in built.manifest["splits"]["train"]["scenes"]
    with pytest.raises(IndexError):
        ds[len(ds)]


def test_val_split_and_its_folder(built):
    val = PairDataset(built.out_dir, split="val")
    same = PairDataset(built.out_dir / "val")
    assert len(val) == len(same) == built.manifest["splits"]["val"]["pairs"] > 0
    train_scenes = {PairDataset(built.out_dir).info(i)["scene"] for i in range(len(PairDataset(built.out_dir)))}
    assert not train_scenes & {val.info(i)["scene"] for i in range(len(val))}  # disjoint scenes
    both = PairDataset([built.out_dir / "train", built.out_dir / "val"])
    assert len(both) == built.manifest["count"]


def test_augmentation_is_one_symmetry_for_all_and_seeded(built):
    plain = PairDataset(built.out_dir, augment=False)
    aug = PairDataset(built.out_dir, augment=True, seed=5)
    seen = set()
    for i in range(len(plain)):
        a, p = aug[i], plain.item(i)
        matches = [k for k in range(8) if torch.equal(a["map"], torch.from_numpy(d4_grid(p["map"].numpy(), k)))]
        assert matches, "the augmented map is no symmetry of the stored one"
        k = next(k for k in matches if torch.equal(a["target"], torch.from_numpy(d4_grid(p["target"].numpy(), k))))
        np.testing.assert_allclose(a["nodes"].numpy(), d4_points(p["nodes"].numpy(), k, 96))
        seen.add(k)
    assert len(seen) > 2
    # Same seed, same reads: the same draws; a second read of an index (next epoch) draws anew.
    again = PairDataset(built.out_dir, augment=True, seed=5)
    assert all(torch.equal(PairDataset(built.out_dir, augment=True, seed=5)[i]["map"], again[i]["map"])
               for i in range(4))
    firsts = [again._draw_transform(0) for _ in range(12)]
    assert len(set(firsts)) > 1
    again.set_epoch(1)
    other = PairDataset(built.out_dir, augment=True, seed=5)
    other.set_epoch(2)
    assert [again._draw_transform(3) for _ in range(6)] != [other._draw_transform(3) for _ in range(6)]


def test_collate_variable_node_counts(built):
    ds = PairDataset(built.out_dir, augment=False)
    items = [ds[i] for i in range(len(ds))]
    batch = collate_pairs(items[:5])
    assert batch["map"].shape == (5, 19, 96, 96) and batch["goal"].shape == (5,)
    assert batch["target"].shape == (5, 2, 96, 96)
    counts = [len(it["nodes"]) for it in items[:5]]
    assert batch["nodes_count"].tolist() == counts and batch["nodes_padded"].shape == (5, max(counts), 2)
    for b, n in enumerate(counts):
        assert torch.equal(batch["nodes"][b], items[b]["nodes"])
        assert torch.equal(batch["nodes_padded"][b, :n], items[b]["nodes"])
        assert not batch["nodes_padded"][b, n:].any()
    loader = torch.utils.data.DataLoader(ds, batch_size=4, collate_fn=collate_pairs)
    assert sum(len(b["goal"]) for b in loader) == len(ds)


def test_the_trainer_loads_the_folder(built):
    from dipp.train import PairCollator, load_pairs

    ds = load_pairs(built.out_dir, 64)
    batch = PairCollator(64, 19)([ds[0], ds[1]])
    assert batch["map"].shape == (2, 19, 64, 64) and batch["target"].shape == (2, 2, 64, 64)


def test_goals_on_map_says_for_each_pair_what_its_map_shows(built):
    from dipp.categories import goal_on_map

    ds = PairDataset(built.out_dir, augment=False)
    flags = ds.goals_on_map()
    assert flags.shape == (len(ds),) and flags.dtype == bool
    assert [goal_on_map(ds[i]["map"].numpy(), int(ds[i]["goal"])) for i in range(len(ds))] == flags.tolist()


def test_off_map_weight_draws_the_unseen_goal_pairs_more_often(built):
    import dataclasses

    from dipp.config import TrainConfig
    from dipp.train import EpochSampler, _draw_weights

    ds = PairDataset(built.out_dir, augment=False)
    flags = ds.goals_on_map()
    assert _draw_weights(ds, TrainConfig()) is None  # the default: every pair once an epoch
    w = _draw_weights(ds, dataclasses.replace(TrainConfig(), off_map_weight=3.0))
    assert np.array_equal(w, np.where(flags, 1.0, 3.0))
    big = np.tile(w, 200)
    order = list(EpochSampler(len(big), seed=4, weights=big))
    assert order == list(EpochSampler(len(big), seed=4, weights=big))  # seeded
    off = ~np.tile(flags, 200)
    if off.any() and (~off).any():  # the share drawn from off-map pairs moves towards 3 / (3 + on / off)
        expected = 3 * off.sum() / (3 * off.sum() + (~off).sum())
        assert abs(off[order].mean() - expected) < 0.05
    with pytest.raises(ValueError, match="weights"):
        EpochSampler(3, seed=0, weights=np.zeros(3))
    from dipp.model.synthetic import SyntheticPairs

    with pytest.raises(ValueError, match="off_map_weight"):
        _draw_weights(SyntheticPairs(2, 16, 0), dataclasses.replace(TrainConfig(), off_map_weight=2.0))
    with pytest.raises(ValueError, match="off_map_weight"):
        TrainConfig(off_map_weight=0.0)


def test_corrupt_shard_is_named_on_load(built, tmp_path):
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(built.out_dir, out)
    entry = built.manifest["splits"]["train"]["shards"][0]
    path = out / entry["file"]
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x55  # same size: only the hash and the zip CRC can tell
    path.write_bytes(bytes(data))
    ds = PairDataset(out, augment=False)
    with pytest.raises(ShardError, match=entry["file"].split("/")[1]):
        ds[0]
    path.write_bytes(bytes(data[:100]))  # truncated: caught when the dataset opens
    with pytest.raises(ShardError, match="truncated"):
        PairDataset(out)
    path.unlink()
    with pytest.raises(ShardError, match="missing"):
        PairDataset(out)


def test_every_shard_is_hashed_before_use_and_a_checked_one_not_again(built, tmp_path):
    import os
    import shutil

    out = tmp_path / "copy"
    shutil.copytree(built.out_dir, out)
    (out / SHARD_CHECKS).unlink(missing_ok=True)  # another test's training may have checked the build
    entries = [e for e in built.manifest["splits"]["train"]["shards"] if e["pairs"]]
    assert PairDataset(out).check_shards() == len(entries) >= 2
    assert (out / SHARD_CHECKS).is_file()
    assert PairDataset(out).check_shards() == 0  # the same sizes and mtimes: nothing hashed again
    path = out / entries[-1]["file"]
    os.utime(path, ns=(path.stat().st_atime_ns, path.stat().st_mtime_ns + 10**9))  # touched: hashed again
    assert PairDataset(out).check_shards() == 1
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0x55  # same size, another mtime: found before any pair of it is read
    path.write_bytes(bytes(data))
    with pytest.raises(ShardError, match=rf"{path.name}: corrupt shard: its sha256 differs"):
        PairDataset(out).check_shards()
    (out / SHARD_CHECKS).write_text("{not json")  # an unreadable record: every shard hashed again
    with pytest.raises(ShardError, match="sha256 differs"):
        PairDataset(out).check_shards()


def test_not_a_dataset(tmp_path):
    with pytest.raises(DatasetError, match="no manifest"):
        PairDataset(tmp_path)
    with pytest.raises(DatasetError, match="no such"):
        PairDataset(tmp_path / "absent")
    (tmp_path / "manifest.json").write_text("{not json")
    with pytest.raises(DatasetError, match="unreadable"):
        PairDataset(tmp_path)


def test_items_carry_the_snapshot_s_dense_layout(built):
    plain = PairDataset(built.out_dir, augment=False)
    aug = PairDataset(built.out_dir, augment=True, seed=2)
    for i in range(len(plain)):
        p, a = plain.item(i), aug[i]
        assert p["rooms"].shape == (96, 96) and p["rooms"].dtype == torch.int64
        assert p["nav_all"].shape == (6, 96, 96) and p["nav_known"].dtype == torch.bool
        g = int(p["goal"])
        # the pair's own U_nav is its goal's entry of the every-goal fields
        assert p["nav_known"][g] and torch.equal(p["nav_all"][g], p["target"][1])
        # one symmetry for everything, the layout included
        k = next(k for k in range(8) if torch.equal(a["map"], torch.from_numpy(d4_grid(p["map"].numpy(), k)))
                 and torch.equal(a["target"], torch.from_numpy(d4_grid(p["target"].numpy(), k))))
        assert torch.equal(a["rooms"], torch.from_numpy(d4_grid(p["rooms"].numpy(), k)))
        assert torch.equal(a["room_ids"], torch.from_numpy(d4_grid(p["room_ids"].numpy(), k)))
        assert torch.equal(a["nav_all"], torch.from_numpy(d4_grid(p["nav_all"].numpy(), k)))


def test_the_chair_room_knows_every_other_goal_is_nowhere(tmp_path):
    from tests.data.conftest import chair_room_dataset

    _, result = chair_room_dataset(tmp_path)
    it = PairDataset(result.out_dir, augment=False)[0]
    assert int(it["goal"]) == 0 and bool(it["nav_known"].all())  # a chair, and no other goal category
    assert float(it["nav_all"][1:].abs().max()) == 0.0 and float(it["nav_all"][0].max()) > 0.9
    assert set(np.unique(it["rooms"].numpy())) <= {0, 1, 2, 3, 4, 5, 6, 7}


def test_a_build_of_the_old_format_is_refused_with_how_to_rebuild(built, tmp_path):
    import json
    import shutil

    out = tmp_path / "old"
    shutil.copytree(built.out_dir, out)
    doc = json.loads((out / "manifest.json").read_text())
    doc["format"] = "dipp-pairs/1"
    (out / "manifest.json").write_text(json.dumps(doc))
    with pytest.raises(DatasetError, match="dipp-pairs/1.*rebuild it into a new folder with 'dipp dataset build") as e:
        PairDataset(out)
    assert "\n" not in str(e.value)
