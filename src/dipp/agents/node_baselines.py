"""The Node Recall baselines of the paper (Sec. V-B): the random baseline, "which places nodes randomly
in explored space", and the frontier baseline, "which places nodes at exploration frontiers".

Both navigate exactly like ``fbe`` (nearest frontier, same mapper, local planner and stop rule), so
their SR / SPL are FBE's; what differs is the node set their ``diagnostics()`` report for Node
Recall, placed when it is asked for (at the end of the episode):

- ``random-nodes``: K cells drawn uniformly, without replacement, from the explored space the
  agent's centre can occupy (explored, clear of known obstacles by the agent radius) on the final
  map;
- ``frontier-nodes``: at every frontier re-targeting step (every ``retarget_every`` steps) each
  frontier group of the map then (8-connected, at least ``min_frontier_cells`` cells) contributes
  one point, its cell nearest the group's centroid, unless a point already recorded lies within
  ``frontier_merge_m``; K of the recorded points are drawn uniformly without replacement (all of
  them when fewer were recorded; ``diagnostics()["num_nodes"]`` then says how many).

K matches DIPP's node count: either one number for every episode (``num_nodes``) or, per episode,
the count a DIPP run reported for the same episode id (``node_counts``, e.g. from
``node_counts_from_records`` over that run's diagnostics records). The draws are seeded by
(``seed``, episode id), so a rerun places the same nodes.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dipp.agents.base import AgentConfig
from dipp.agents.fbe import FrontierAgent
from dipp.graph.candidates import Traversability
from dipp.mapping.frontier import frontier_clusters, frontier_mask
from dipp.mapping.mapper import SemanticMap
from dipp.seeding import derive_seed


def node_counts_from_records(records: Iterable[Mapping[str, Any]]) -> dict[str, int]:
    """{episode id: node count} from a DIPP run's per-episode records (dicts with ``episode_id`` or
    ``id``, and ``num_nodes`` or a ``nodes`` list)."""
    out: dict[str, int] = {}
    for k, rec in enumerate(records):
        eid = rec.get("episode_id", rec.get("id"))
        if eid is None:
            raise ValueError(f"record {k}: no 'episode_id' or 'id'")
        if "num_nodes" in rec:
            n = int(rec["num_nodes"])
        elif isinstance(rec.get("nodes"), list):
            n = len(rec["nodes"])
        else:
            raise ValueError(f"record {k} ({eid}): no 'num_nodes' or 'nodes'")
        out[str(eid)] = n
    return out


def load_node_counts(path: str | Path) -> dict[str, int]:
    """``node_counts_from_records`` over a JSON-lines file (one record per line)."""
    path = Path(path)
    try:
        lines = [ln for ln in path.read_text().splitlines() if ln.strip()]
        records = [json.loads(ln) for ln in lines]
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not JSON lines ({e})") from None
    return node_counts_from_records(records)


class NodePlacementAgent(FrontierAgent):
    """FBE navigation plus a node set of DIPP's size; subclasses implement ``place_nodes``."""

    name = "node-placement"

    def __init__(self, cfg: AgentConfig | None = None, num_nodes: int | None = None,
                 node_counts: Mapping[str, int] | None = None, seed: int = 0, **fbe_options):
        super().__init__(cfg, **fbe_options)
        if (num_nodes is None) == (node_counts is None):
            raise ValueError(f"{self.name}: give exactly one of num_nodes (one count for every episode) or "
                             "node_counts (a DIPP run's count per episode id)")
        if num_nodes is not None and int(num_nodes) < 0:
            raise ValueError(f"{self.name}: num_nodes must be >= 0, got {num_nodes}")
        self.num_nodes = None if num_nodes is None else int(num_nodes)
        self.node_counts = None if node_counts is None else {str(k): int(v) for k, v in node_counts.items()}
        self.seed = int(seed)

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "num_nodes": self.num_nodes}

    def node_count(self) -> int:
        """K for the current episode."""
        if self.num_nodes is not None:
            return self.num_nodes
        assert self.episode is not None and self.node_counts is not None
        try:
            return self.node_counts[self.episode.episode_id]
        except KeyError:
            raise ValueError(f"{self.name}: node_counts has no count for episode {self.episode.episode_id!r} "
                             "(run DIPP on the same episodes first)") from None

    def reset(self, episode) -> None:
        super().reset(episode)
        self.node_count()  # fail at the start of an episode, not at its end

    def rng(self) -> np.random.Generator:
        assert self.episode is not None
        return np.random.default_rng(derive_seed(self.seed, self.name, self.episode.episode_id))

    def place_nodes(self) -> np.ndarray:
        """The node set (K', 2) in world metres, K' <= K."""
        raise NotImplementedError

    def diagnostics(self) -> dict[str, Any]:
        d = super().diagnostics()
        if self.episode is None:
            return d
        nodes = self.place_nodes()
        d.update({"nodes": [[round(float(x), 4), round(float(y), 4)] for x, y in nodes], "num_nodes": len(nodes),
                  "target_nodes": self.node_count(),
                  "node_count_from": "num_nodes" if self.num_nodes is not None else "node_counts"})
        return d


def _draw(rng: np.random.Generator, points: np.ndarray, k: int) -> np.ndarray:
    if len(points) <= k:
        return points.copy()
    return points[np.sort(rng.choice(len(points), size=k, replace=False))]


class RandomNodesAgent(NodePlacementAgent):
    """Nodes drawn uniformly from the explored space the agent could stand in (final map)."""

    name = "random-nodes"

    def place_nodes(self) -> np.ndarray:
        smap = self.mapper.map
        trav = Traversability.from_map(smap.data, smap.spec, self.cfg.sim.task.agent_radius)
        cells = np.argwhere(trav.free)
        return smap.spec.cell_to_world(_draw(self.rng(), cells, self.node_count())).reshape(-1, 2)


class FrontierNodesAgent(NodePlacementAgent):
    """Nodes drawn from the frontier points recorded during exploration (see the module docstring)."""

    name = "frontier-nodes"

    def __init__(self, cfg: AgentConfig | None = None, num_nodes: int | None = None,
                 node_counts: Mapping[str, int] | None = None, seed: int = 0, frontier_merge_m: float = 0.5,
                 **fbe_options):
        super().__init__(cfg, num_nodes, node_counts, seed, **fbe_options)
        if frontier_merge_m < 0:
            raise ValueError(f"frontier-nodes: frontier_merge_m must be >= 0, got {frontier_merge_m}")
        self.frontier_merge_m = frontier_merge_m

    def settings(self) -> dict[str, Any]:
        return {**super().settings(), "frontier_merge_m": self.frontier_merge_m}

    def on_reset(self) -> None:
        super().on_reset()
        self.frontier_points = np.zeros((0, 2))

    def pick_frontier(self, smap: SemanticMap, pose: np.ndarray):
        self.record_frontiers(smap)
        return super().pick_frontier(smap, pose)

    def record_frontiers(self, smap: SemanticMap) -> None:
        """Add one point per frontier group of the map now (away from points already recorded)."""
        mask = frontier_mask(smap.explored, smap.obstacle)
        if not mask.any():
            return
        for group in frontier_clusters(mask, min_size=self.frontier_cfg.min_frontier_cells):
            xy = smap.spec.cell_to_world(group.nearest_cell(group.centroid))
            pts = self.frontier_points
            if len(pts) and np.min(np.hypot(pts[:, 0] - xy[0], pts[:, 1] - xy[1])) <= self.frontier_merge_m:
                continue
            self.frontier_points = np.vstack([pts, xy[None, :]])

    def place_nodes(self) -> np.ndarray:
        return _draw(self.rng(), self.frontier_points, self.node_count()).reshape(-1, 2)
