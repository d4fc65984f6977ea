import numpy as np
import pytest

from dipp.data.pairs import SnapshotPairs
from dipp.data.shards import (
    ShardError,
    decode_maps,
    read_shard,
    read_shard_meta,
    shard_arrays,
    shard_bytes,
    write_shard,
)

S = 16


def record(rng: np.random.Generator, goals, n_nodes: int, step: int) -> SnapshotPairs:
    m = (rng.random((19, S, S)) < 0.2).astype(np.float32)
    nodes = rng.random((n_nodes, 2)).astype(np.float32) * S
    return SnapshotPairs(m, rng.random((S, S), dtype=np.float32), np.asarray(goals, np.int64),
                         rng.random((len(goals), S, S), dtype=np.float32), nodes,
                         rng.integers(0, 8, (S, S)).astype(np.uint8), rng.integers(0, 5, (S, S)).astype(np.uint8),
                         np.array([1.0, 2.0, 0.5]), np.array([1.1, 2.0, 0.4]), (-3.0, -4.0), step, "frontier")


def make(tmp_path, encoding="bits"):
    rng = np.random.default_rng(0)
    recs = [record(rng, [0, 3, 5], 4, 10), record(rng, [1], 0, 20), record(rng, [2, 4], 7, 30)]
    arrays = shard_arrays(recs, [0, 0, 1], encoding, S)
    meta = {"format": "dipp-pair-shard/2", "split": "train", "scene": "x.json", "index": 0, "trajectories": [0, 1],
            "snapshots": 3, "pairs": 6, "size": S, "cell_size": 0.25, "map_encoding": encoding, "absent_goals": []}
    path = tmp_path / "shard-00000.npz"
    info = write_shard(path, arrays, meta)
    return recs, arrays, meta, path, info


@pytest.mark.parametrize("encoding", ["bits", "uint8"])
def test_round_trip(tmp_path, encoding):
    recs, _, _, path, info = make(tmp_path, encoding)
    shard = read_shard(path, sha256=info["sha256"], size=info["bytes"])
    assert shard.num_pairs == 6 and shard.num_snapshots == 3
    k = 0
    for i, r in enumerate(recs):
        np.testing.assert_array_equal(shard.map(i), r.map)  # 0/1 maps survive both encodings exactly
        for j, g in enumerate(r.goals):
            p = shard.pair(k)
            assert p["goal"] == g
            np.testing.assert_allclose(p["target"][0], r.u_topo, atol=0.5 / 255 + 1e-6)  # quantised to 1/255
            np.testing.assert_allclose(p["target"][1], r.u_nav[j], atol=0.5 / 255 + 1e-6)
            np.testing.assert_array_equal(p["nodes"], r.nodes)
            info_k = shard.pair_info(k)
            assert info_k["step"] == r.step and info_k["kind"] == "frontier" and info_k["snapshot"] == i
            k += 1
    assert shard.pair_info(5)["trajectory"] == 1
    assert read_shard_meta(path)["pairs"] == 6


def test_mean_pooled_maps_keep_fractions():
    m = np.array([[[0.0, 0.04, 0.5, 1.0] * 2] * 8], np.float32)
    from dipp.data.shards import encode_maps

    back = decode_maps(encode_maps(m, "uint8"), "uint8", 8)
    np.testing.assert_allclose(back, m, atol=0.5 / 255 + 1e-6)


def test_equal_content_gives_equal_bytes(tmp_path):
    _, arrays, meta, path, info = make(tmp_path)
    assert shard_bytes(arrays, meta) == path.read_bytes()
    _, _, _, _, info2 = make(tmp_path / "again")  # a second write elsewhere: the same bytes
    assert info2["sha256"] == info["sha256"]


def test_truncated_shard_is_named(tmp_path):
    _, _, _, path, info = make(tmp_path)
    path.write_bytes(path.read_bytes()[: info["bytes"] // 2])
    for read in (lambda: read_shard(path), lambda: read_shard(path, size=info["bytes"]), lambda: read_shard_meta(path)):
        with pytest.raises(ShardError, match="shard-00000.npz"):
            read()


def test_flipped_byte_is_caught_without_and_with_the_manifest_hash(tmp_path):
    _, _, _, path, info = make(tmp_path)
    data = bytearray(path.read_bytes())
    data[len(data) // 3] ^= 0xFF  # inside some member's compressed data
    path.write_bytes(bytes(data))
    with pytest.raises(ShardError, match="shard-00000.npz.*corrupt"):
        read_shard(path)  # zip CRC-32 / inflate error
    with pytest.raises(ShardError, match="sha256"):
        read_shard(path, sha256=info["sha256"])


def test_inconsistent_arrays_are_refused(tmp_path):
    _, arrays, meta, path, _ = make(tmp_path)
    bad = dict(arrays, pair_goal=np.array([0, 1, 2, 3, 4, 9], np.int8))  # goal 9 does not exist
    write_shard(path, bad, meta)
    with pytest.raises(ShardError, match="pair_goal"):
        read_shard(path)
    write_shard(path, arrays, dict(meta, pairs=7))  # meta disagrees with the arrays
    with pytest.raises(ShardError, match="u_nav"):
        read_shard(path)


def test_missing_shard(tmp_path):
    with pytest.raises(ShardError, match="missing"):
        read_shard(tmp_path / "nope.npz")


def test_layout_members_round_trip_and_are_checked(tmp_path):
    recs, arrays, meta, path, info = make(tmp_path)
    shard = read_shard(path, sha256=info["sha256"], size=info["bytes"])
    np.testing.assert_array_equal(shard.pair(3)["rooms"], recs[1].rooms)
    np.testing.assert_array_equal(shard.pair(3)["room_ids"], recs[1].room_ids)
    nav_all, known = shard.snapshot_fields(0)  # goals 0, 3, 5 stored; nothing said absent
    assert known.tolist() == [True, False, False, True, False, True]
    np.testing.assert_allclose(nav_all[3], recs[0].u_nav[1], atol=0.5 / 255 + 1e-6)
    assert nav_all[1].max() == 0
    bad = dict(arrays, rooms=np.full_like(arrays["rooms"], 9))
    write_shard(path, bad, meta)
    with pytest.raises(ShardError, match="rooms holds a class"):
        read_shard(path)
    write_shard(path, arrays, dict(meta, absent_goals=[0]))  # a goal with pairs cannot be absent
    with pytest.raises(ShardError, match="absent_goals"):
        read_shard(path)
    write_shard(path, arrays, dict(meta, format="dipp-pair-shard/1"))
    with pytest.raises(ShardError, match="rebuild it"):
        read_shard(path)
