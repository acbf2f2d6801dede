"""Ground-truth geodesic distance to an episode's goal view points (for metrics and the oracle)."""

from __future__ import annotations

import math

import numpy as np
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import NavGraph
from numpy.typing import NDArray


class GoalDistance:
    """Distance field (m) on the walkable graph from the nearest view point of any goal.

    limit_m: only nodes within this distance get theirs (the others stay at inf; the field is
    the same within); a shorter limit is a faster field.
    """

    def __init__(self, navgraph: NavGraph, episode: Episode, limit_m: float = math.inf) -> None:
        self.navgraph = navgraph
        self.limit_m = limit_m
        view_points = [vp.xyz_world for goal in episode.goals for vp in goal.view_points]
        nodes = navgraph.locate_many(np.array(view_points, float).reshape(-1, 3))
        self.source_nodes = np.unique(nodes[nodes >= 0]).astype(np.int64)
        self.field_m, self.predecessors = navgraph.distance_field(self.source_nodes, limit_m)

    def node_at(self, xyz_world: NDArray[np.float64]) -> int:
        return self.navgraph.locate(np.asarray(xyz_world, float))

    def at(self, xyz_world: NDArray[np.float64]) -> float:
        """Geodesic distance from a world point to the goals' view points; inf off the graph."""
        node = self.node_at(xyz_world)
        return float(self.field_m[node]) if node >= 0 else float("inf")

    def path_from(self, node: int) -> list[int]:
        return self.navgraph.path_to_source(node, self.predecessors)
