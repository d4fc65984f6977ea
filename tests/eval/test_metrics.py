import math

import numpy as np
import pytest

from dipp.eval.metrics import bootstrap_ci, dts, node_recall, spl, success


def test_success_needs_stop_inside_the_zone():
    assert success(True, True)
    assert not success(False, True)  # in the zone at the step limit without STOP
    assert not success(True, False)


def test_spl_on_known_geodesics():
    assert spl(True, 4.0, 8.0) == 0.5
    assert spl(True, 4.0, 4.0) == 1.0
    assert spl(True, 4.0, 3.5) == 1.0  # a path shorter than l* (zone edge cut) is capped at 1
    assert spl(False, 4.0, 4.0) == 0.0
    with pytest.raises(ValueError):
        spl(True, -1.0, 2.0)


def test_dts_zero_inside():
    assert dts(0.0) == 0.0 and dts(2.5) == 2.5


def test_node_recall_at_1_5_m():
    gt = np.array([[0, 0], [5, 0], [10, 0], [0, 10]])
    gen = np.array([[1.0, 1.0], [5.0, 1.6], [10.5, 0.2]])
    # (0,0): 1.41 m yes; (5,0): 1.6 no; (10,0): 0.54 yes; (0,10) no
    assert node_recall(gt, gen) == 0.5
    assert node_recall(gt, np.zeros((0, 2))) == 0.0
    assert math.isnan(node_recall(np.zeros((0, 2)), gen))


def test_bootstrap_interval_brackets_the_mean():
    x = np.r_[np.ones(60), np.zeros(40)]
    lo, hi = bootstrap_ci(x, seed=1)
    assert lo < 0.6 < hi and hi - lo < 0.25
    assert bootstrap_ci(x, seed=1) == (lo, hi)
