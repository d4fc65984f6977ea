"""Training pairs for the potential diffusion model: exploration trajectories in the
simulator, (partial map, goal, [U_topo, U_nav]) pairs, shards on disk and the torch Dataset.

``build_dataset`` is ``dipp dataset build``; ``dipp.viz.dataset_plot.show_dataset`` is
``dipp dataset show``.
"""

from dipp.data.build import (
    BuildPlan,
    BuildResult,
    ShardPlan,
    build_dataset,
    build_summary,
    pairs_per_second_per_core,
    parse_shard_spec,
    plan_build,
)
from dipp.data.pairs import SceneTargets, SnapshotPairs, scene_targets, snapshot_pairs
from dipp.data.shards import DatasetError, ShardError, read_manifest, read_shard
from dipp.data.trajectories import FRONTIER, KINDS, RANDOM_GOALS, Snapshot, run_trajectory

_TORCH_NAMES = ("PairDataset", "collate_pairs", "d4_grid", "d4_points")


def __getattr__(name: str):
    # The Dataset needs torch; build workers (spawned processes) import this package and need not.
    if name in _TORCH_NAMES:
        from dipp.data import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'dipp.data' has no attribute {name!r}")


__all__ = [
    "FRONTIER", "KINDS", "RANDOM_GOALS", "BuildPlan", "BuildResult", "DatasetError", "PairDataset", "SceneTargets",
    "ShardError", "ShardPlan", "Snapshot", "SnapshotPairs", "build_dataset", "build_summary", "collate_pairs",
    "d4_grid", "d4_points", "pairs_per_second_per_core", "parse_shard_spec", "plan_build", "read_manifest",
    "read_shard", "run_trajectory", "scene_targets", "snapshot_pairs",
]
