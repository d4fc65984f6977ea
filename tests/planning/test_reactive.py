import numpy as np
import pytest

from dipp.config import PlannerConfig
from dipp.geometry.grid import GridSpec
from dipp.graph import Traversability
from dipp.planning import ReactivePlanner, fuse_potentials

SPEC = GridSpec((0.0, 0.0), 0.05, (160, 160))  # 8 x 8 m map
FIELDS = GridSpec((0.0, 0.0), 0.5, (16, 16))


def _bump(cx, cy, height=1.0, width=1.0):
    xy = FIELDS.cell_to_world(np.indices(FIELDS.shape).transpose(1, 2, 0))
    return height * np.exp(-((xy[..., 0] - cx) ** 2 + (xy[..., 1] - cy) ** 2) / (2 * width ** 2))


def test_fusion_is_the_weighted_sum():
    a, b = np.full((4, 4), 0.2), np.full((4, 4), 1.0)
    assert np.allclose(fuse_potentials(a, b, 0.0), 0.2)
    assert np.allclose(fuse_potentials(a, b, 0.3), 0.7 * 0.2 + 0.3)
    assert np.allclose(fuse_potentials(a, b, 1.0), 1.0)
    with pytest.raises(ValueError, match="alpha"):
        fuse_potentials(a, b, 1.5)
    with pytest.raises(ValueError, match="shape"):
        fuse_potentials(a, b[:2], 0.5)


def test_alpha_moves_the_waypoint_from_nav_to_topo_peaks():
    u_nav = _bump(6.5, 6.5, 1.0)  # the goal's direction
    u_topo = _bump(1.5, 6.5, 1.0)  # a structural node elsewhere
    planner = ReactivePlanner(PlannerConfig())
    agent = [4.0, 1.0]
    picks = {a: planner.plan(u_nav, u_topo, FIELDS, agent, alpha=a).xy for a in (0.0, 0.3, 0.5, 0.7)}
    assert np.hypot(*(picks[0.0] - [6.5, 6.5])) < 0.5
    assert np.hypot(*(picks[0.3] - [6.5, 6.5])) < 0.5
    assert np.hypot(*(picks[0.7] - [1.5, 6.5])) < 0.5
    assert planner.plan(u_nav, u_topo, FIELDS, agent).alpha == PlannerConfig().alpha


def test_waypoint_avoids_the_agents_surroundings_and_blocked_cells():
    u_nav = _bump(4.0, 4.0, 1.0, 2.0)
    planner = ReactivePlanner(PlannerConfig(reactive_exclude_radius_m=1.0))
    wp = planner.plan(u_nav, np.zeros_like(u_nav), FIELDS, [4.0, 4.0], alpha=0.0)
    d = np.hypot(*(wp.xy - [4.0, 4.0]))
    assert 1.0 < d < 1.5  # the ring just outside the excluded disc
    obstacle = np.zeros(SPEC.shape, dtype=bool)
    obstacle[:, 100:] = True  # everything east of x = 5 m is blocked
    trav = Traversability.from_masks(obstacle, SPEC, 0.18)
    wp = planner.plan(_bump(6.5, 4.0), np.zeros_like(u_nav), FIELDS, [2.0, 4.0], trav, alpha=0.0)
    rc = SPEC.world_to_cell(wp.xy)
    assert not trav.blocked[rc[0], rc[1]] and wp.xy[0] < 5.0 and wp.xy[0] > 4.5
