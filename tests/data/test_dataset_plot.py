import numpy as np
import pytest

from dipp.viz.dataset_plot import pick_pairs, show_dataset


def test_show_writes_a_grid_of_pairs(built, tmp_path):
    import matplotlib.image as mpimg

    img = mpimg.imread(show_dataset(built.out_dir, tmp_path / "pairs.png", n=3, seed=1))
    val = mpimg.imread(show_dataset(built.out_dir, tmp_path / "val.png", n=2, split="val"))
    # One row of (map, U_topo, U_nav) panels per pair, not blank.
    assert img.shape[1] == val.shape[1] and img.shape[0] > 1.3 * val.shape[0]
    assert np.std(img[..., :3]) > 0.1


def test_pick_pairs():
    assert pick_pairs(10, 4, 0) == pick_pairs(10, 4, 0)
    picks = pick_pairs(10, 4, 0)
    assert len(set(picks)) == 4 and picks == sorted(picks) and max(picks) < 10
    assert pick_pairs(3, 8, 0) == [0, 1, 2] and pick_pairs(0, 3, 0) == []
    with pytest.raises(ValueError, match="n must be"):
        show_dataset(".", "x.png", n=0)
