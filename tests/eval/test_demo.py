"""The demo's pure parts: which episode is pictured and the table it prints."""

from __future__ import annotations

from dipp.eval.demo import demo_time, episode_table, evaluation_time, pick_episode


def _rec(eid, success, steps, nr=0.5):
    return {"id": eid, "category": "bed", "success": success, "spl": 0.5 if success else 0.0, "dts": 0.0 if success
            else 2.0, "steps": steps, "num_nodes": 3, "node_recall": nr}


def test_pick_episode_prefers_the_longest_success():
    assert pick_episode([_rec("a", True, 40), _rec("b", False, 500), _rec("c", True, 90)]) == "c"
    assert pick_episode([_rec("a", False, 40), _rec("b", False, 500)]) == "b"


def test_episode_table_has_a_row_per_episode_and_the_means():
    recs = [_rec("a", True, 40), _rec("b", False, 500, None)]
    summary = {"n": 2, "sr": 0.5, "spl": 0.25, "dts": 1.0, "node_recall": 0.5,
               "ci": {"sr": [0.0, 1.0], "spl": [0.0, 0.5], "dts": [0.0, 2.0], "node_recall": None}}
    rows = episode_table(recs, summary)
    assert len(rows) == 2 + 2 + 1
    assert "| a | bed | yes | 0.500 | 0.00 | 40 | 3 | 0.50 |" in rows
    assert "| b | bed | no | 0.000 | 2.00 | 500 | 3 | - |" in rows
    assert rows[-1].startswith("| **mean of 2** | | SR 0.500 [0.00, 1.00] | 0.250 [0.00, 0.50]")


def test_each_duration_says_what_it_counts():
    line = evaluation_time({"n": 6, "seconds": 52.4}, 22.2, 2)
    assert line.startswith("6 episodes: 52 s of episode time (each episode from its start to its end, summed over "
                           "2 worker(s)); this run's evaluation took 22 s of wall clock")
    assert demo_time(32.4, 22.2) == ("in 32 s of wall clock (the evaluation 22 s, then the recorded replay with its "
                                     "picture and video 10 s)")
