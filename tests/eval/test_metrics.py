import math

import numpy as np
import pytest

from dipp.eval.metrics import bootstrap_ci, dts, node_recall, paired_bootstrap_ci, spl, success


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


def test_the_paired_interval_is_above_zero_where_the_two_runs_intervals_overlap():
    """The same episodes: b's spread is each episode's difficulty, and a is 5 points better on each."""
    b = np.linspace(0.0, 0.9, 60)
    a = b + 0.05 + np.tile([0.02, -0.02], 30)
    la, ha = bootstrap_ci(a)
    lb, hb = bootstrap_ci(b)
    assert la < hb and lb < ha  # side by side, the two runs are not told apart
    lo, hi = paired_bootstrap_ci(a, b)
    assert 0.0 < 0.03 <= lo < 0.05 < hi <= 0.07


def test_the_paired_interval_of_successes():
    a = np.r_[np.ones(70), np.zeros(30)]
    b = np.r_[np.ones(60), np.zeros(40)]  # a succeeds wherever b does, and on 10 more
    lo, hi = paired_bootstrap_ci(a, b, seed=3)
    assert 0.0 < lo < 0.10 < hi
    # each wins 5 episodes the other fails: no difference shown
    a = np.r_[np.ones(5), np.zeros(5), np.ones(50), np.zeros(40)]
    b = np.r_[np.zeros(5), np.ones(5), np.ones(50), np.zeros(40)]
    lo, hi = paired_bootstrap_ci(a, b, seed=3)
    assert lo < 0.0 < hi


def test_the_paired_interval_is_seeded_and_takes_pairs():
    rng = np.random.default_rng(0)
    a, b = rng.random(40), rng.random(40)
    assert paired_bootstrap_ci(a, b, seed=5) == paired_bootstrap_ci(a, b, seed=5)
    assert paired_bootstrap_ci(a, b, seed=5) != paired_bootstrap_ci(a, b, seed=6)
    lo, hi = paired_bootstrap_ci(a, b, seed=5)
    assert paired_bootstrap_ci(b, a, seed=5) == pytest.approx((-hi, -lo))
    b[3] = np.nan  # a pair with a missing value is left out, not the run's whole column
    assert paired_bootstrap_ci(a, b) == paired_bootstrap_ci(np.delete(a, 3), np.delete(b, 3))
    with pytest.raises(ValueError, match="one length"):
        paired_bootstrap_ci(a, b[:-1])
    assert all(math.isnan(x) for x in paired_bootstrap_ci([], []))
