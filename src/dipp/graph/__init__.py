"""The online topological graph (paper Sec. IV-D-b): candidate nodes from Û_topo and the skeleton,
DBSCAN merging, RNG edges validated by grid A*, persistence per scene."""

from dipp.graph.astar import GridPath, astar, coarse_spec, coarsen, segment_clear, segments_clear
from dipp.graph.candidates import (
    Candidates,
    Traversability,
    centrality_prior,
    extract_candidates,
    resample_field,
    skeleton_candidates,
    topo_candidates,
)
from dipp.graph.topograph import (
    GRAPH_FORMAT,
    EdgeCheck,
    EdgeValidator,
    GraphFormatError,
    GraphUpdate,
    TopoGraph,
    dbscan_labels,
    relative_neighbourhood_from_lengths,
    relative_neighbourhood_graph,
)

__all__ = [
    "GRAPH_FORMAT", "Candidates", "EdgeCheck", "EdgeValidator", "GraphFormatError", "GraphUpdate", "GridPath",
    "TopoGraph", "Traversability", "astar", "centrality_prior", "coarse_spec", "coarsen", "dbscan_labels",
    "extract_candidates", "relative_neighbourhood_from_lengths",
    "relative_neighbourhood_graph", "resample_field", "segment_clear", "segments_clear",
    "skeleton_candidates", "topo_candidates",
]
