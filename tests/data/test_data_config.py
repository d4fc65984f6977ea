from dataclasses import replace

import pytest

from dipp.config import DataConfig, GridConfig, SimConfig, from_dict, to_dict


def test_defaults_give_96_cells_of_25_cm():
    cfg = DataConfig()
    assert (cfg.pool_factor, cfg.pair_size) == (5, 96)
    assert from_dict(DataConfig, to_dict(cfg)) == cfg
    coarse = replace(cfg, cell_size=0.4)
    assert (coarse.pool_factor, coarse.pair_size) == (8, 60)


@pytest.mark.parametrize("change, match", [
    ({"cell_size": 0.12}, "whole multiple"),
    ({"cell_size": 0.35}, "blocks"),  # 7 does not divide 480
    ({"map_pool": "median"}, "map_pool"),
    ({"snapshot_steps": (0, 10)}, "snapshot_steps"),
    ({"snapshot_steps": (10, 600)}, "snapshot_steps"),
    ({"snapshots_per_trajectory": 12, "snapshot_steps": (1, 5)}, "snapshots_per_trajectory"),
    ({"frontier_fraction": 1.5}, "frontier_fraction"),
    ({"val_fraction": 1.0}, "val_fraction"),
    ({"goals_per_snapshot": -1}, "goals_per_snapshot"),
    ({"trajectories_per_shard": 0}, "trajectories_per_shard"),
    ({"arrive_radius": 0.0}, "arrive_radius"),
])
def test_bad_values_are_named(change, match):
    with pytest.raises(ValueError, match=match):
        replace(DataConfig(), **change)


def test_cell_size_follows_the_map_resolution():
    sim = replace(SimConfig(), grid=replace(GridConfig(), resolution=0.1, map_size_cells=240))
    assert replace(DataConfig(), sim=sim, cell_size=0.2).pool_factor == 2
    with pytest.raises(ValueError, match="whole multiple"):
        replace(DataConfig(), sim=sim)  # 0.25 m is not a whole number of 10 cm cells
