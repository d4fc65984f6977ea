"""Ground truth for the potential diffusion model (paper Sec. IV-B): skeleton nodes V_topo, U_topo
(Eq. 3) and U_nav (Eq. 4) from a complete map."""

from dipp.potentials.fields import (
    goal_success_zone,
    ground_truth_potentials,
    nav_potential,
    topo_potential,
    traversable_space,
)
from dipp.potentials.nodes import KINDS, SkeletonGraph, prune_spurs, room_label_map, smooth_traversable, topo_nodes

__all__ = [
    "KINDS", "SkeletonGraph", "goal_success_zone", "ground_truth_potentials", "nav_potential", "prune_spurs",
    "room_label_map", "smooth_traversable", "topo_nodes", "topo_potential", "traversable_space",
]
