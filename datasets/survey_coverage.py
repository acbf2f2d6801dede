"""Survey targets of a scene without a room list or a staircase list, from its walkable graph.

A mesh scene (HM3D, MP3D, any PLY/OBJ/GLB without our sidecar) has floor levels
(`floor_levels.complete_scene_levels`) but may know no rooms and no staircases. The
survey walker is privileged, so it reads them off the navigation graph instead:

- `coverage_nodes`: viewpoints of one floor such that every walkable cell of that floor
  lies within a geodesic radius (through the floor's own cells) of one of them. A greedy
  farthest-point cover (k-center) in geodesic distance gives their number and a first
  placement; a few geodesic k-means steps (each cell to its nearest viewpoint along the
  floor, each viewpoint to the well-cleared cell of its cluster nearest to the cluster's
  mean) pull them off walls and corners into the middle of what they see; cells left
  outside the radius afterwards get viewpoints of their own. Geodesic, not straight-line,
  distance keeps a viewpoint on the side of a wall it is meant to see.
- `staircases_from_navgraph`: connected walkable cells lying between floor levels (more
  than `band_m` from every level) that border cells of two floors form a staircase (a
  straight, L or U flight, a ramp) joining them. Each end's entry is a cell of that floor
  about `entry_offset_m` (geodesic) off the flight, the one nearest along the graph to the
  other end: straight out from the first or last step.

Both are pure functions of the graph (scipy's sparse graph routines do the searching).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Floor
from numpy.typing import NDArray
from scipy import sparse
from scipy.sparse import csgraph


@dataclass(frozen=True)
class GraphStaircase:
    """A staircase found on the walkable graph: `floors` (bottom, top) indices of `Scene.floors`,
    the entry node on each floor, and how many cells lie between the two levels."""

    stair_id: int
    floors: tuple[int, int]
    bottom_node: int
    top_node: int
    n_cells: int


def symmetric_graph(navgraph: NavGraph) -> sparse.csr_matrix:
    """The walkable graph with every edge stored both ways (the built graph holds each edge once)."""
    graph = navgraph.graph
    return (graph + graph.T).tocsr()


def coverage_nodes(graph: sparse.csr_matrix, node_xy: NDArray[np.float64], clearance_m: NDArray[np.float64],
                   radius_m: float, refine_iterations: int = 4) -> list[int]:
    """Indices (into the rows of `graph`) of viewpoints covering every node within `radius_m` (module docstring).

    `graph`: symmetric adjacency of one floor's nodes, edge weights in metres; `node_xy` (N,2)
    their positions (m); `clearance_m` (N,) their distance to the edge of the walkable region
    (m). Nodes the graph does not connect to any viewpoint get their own. Deterministic.
    """
    n = graph.shape[0]
    if n == 0:
        return []
    if len(node_xy) != n or len(clearance_m) != n:
        raise ValueError(f"coverage_nodes: {n} graph nodes but {len(node_xy)} positions, {len(clearance_m)} clearances")
    if not radius_m > 0:
        raise ValueError(f"coverage_nodes: radius_m must be > 0, got {radius_m}")
    # First viewpoint: the node farthest from node 0 (an extreme of the floor), as k-center does.
    far = csgraph.dijkstra(graph, directed=False, indices=0)
    centres = [int(np.argmax(np.where(np.isfinite(far), far, -1.0)))]
    centres = _cover(graph, centres, radius_m)
    for _ in range(refine_iterations):
        moved = _recentre(graph, node_xy, clearance_m, centres)
        if moved == centres:
            break
        centres = moved
    return _cover(graph, centres, radius_m)


def _cover(graph: sparse.csr_matrix, centres: list[int], radius_m: float) -> list[int]:
    """`centres` plus the farthest node, again and again, until every node is within `radius_m`."""
    centres = list(dict.fromkeys(centres))
    distance = csgraph.dijkstra(graph, directed=False, indices=centres, min_only=True)
    while True:
        worst = int(np.argmax(distance))  # inf (not connected to any centre) first
        if distance[worst] <= radius_m:
            return centres
        centres.append(worst)
        distance = np.minimum(distance, csgraph.dijkstra(graph, directed=False, indices=worst))


def _recentre(graph: sparse.csr_matrix, node_xy: NDArray[np.float64], clearance_m: NDArray[np.float64],
              centres: list[int]) -> list[int]:
    """One geodesic k-means step: each centre moves to the cell of its cluster, among those with at
    least half the cluster's best clearance, nearest to the cluster's mean position."""
    _, _, sources = csgraph.dijkstra(graph, directed=False, indices=centres, min_only=True,
                                     return_predecessors=True)
    moved: list[int] = []
    for centre in centres:
        members = np.flatnonzero(sources == centre)
        if members.size == 0:
            moved.append(centre)
            continue
        mean_xy = node_xy[members].mean(axis=0)
        clear = members[clearance_m[members] >= 0.5 * clearance_m[members].max()]
        moved.append(int(clear[int(np.argmin(np.linalg.norm(node_xy[clear] - mean_xy, axis=1)))]))
    return list(dict.fromkeys(moved))


def floor_coverage_nodes(navgraph: NavGraph, floor_nodes: NDArray[np.int64], clearance_m: NDArray[np.float64],
                         radius_m: float, refine_iterations: int = 4) -> list[int]:
    """Node ids of `coverage_nodes` over one floor's nodes `floor_nodes` (geodesic through them only)."""
    nodes = np.asarray(floor_nodes, dtype=np.int64)
    if nodes.size == 0:
        return []
    graph = symmetric_graph(navgraph)[nodes][:, nodes]
    local = coverage_nodes(graph, navgraph.node_xyz[nodes, :2], clearance_m[nodes], radius_m, refine_iterations)
    return [int(nodes[i]) for i in local]


def staircases_from_navgraph(navgraph: NavGraph, floors: list[Floor], candidates: NDArray[np.bool_],
                             band_m: float, entry_offset_m: float) -> list[GraphStaircase]:
    """Staircases among the `candidates` nodes joining two of `floors` (module docstring), numbered
    from 0 by bottom floor, then position; consecutive floors only (a region bordering three floors
    gives two staircases)."""
    if len(floors) < 2 or navgraph.n_nodes == 0:
        return []
    if not (band_m > 0 and entry_offset_m >= 0):
        raise ValueError(f"staircases_from_navgraph: band_m must be > 0 and entry_offset_m >= 0, got {band_m}, "
                         f"{entry_offset_m}")
    floors_sorted = sorted(floors, key=lambda f: f.z_m)
    floor_z = np.array([f.z_m for f in floors_sorted])
    dz = np.abs(navgraph.node_xyz[:, 2, None] - floor_z[None, :])
    level = np.argmin(dz, axis=1)  # position in floors_sorted
    on_floor = candidates & (dz.min(axis=1) <= band_m)
    between = candidates & ~on_floor
    adjacency = symmetric_graph(navgraph)
    between_ids = np.flatnonzero(between)
    if between_ids.size == 0:
        return []
    _, labels = csgraph.connected_components(adjacency[between_ids][:, between_ids], directed=False)
    region_of = np.full(navgraph.n_nodes, -1, np.int64)
    region_of[between_ids] = labels
    coo = adjacency.tocoo()
    touch = between[coo.row] & on_floor[coo.col]
    touch_region, touch_node = region_of[coo.row[touch]], coo.col[touch].astype(np.int64)
    touch_level = level[touch_node]

    found: list[tuple[tuple[int, float, float], tuple[int, int], int, int, int]] = []
    for region in np.unique(touch_region):
        in_region = touch_region == region
        levels = np.unique(touch_level[in_region])
        if levels.size < 2:
            continue
        cells = np.flatnonzero(region_of == region)
        centre = navgraph.node_xyz[cells, :2].mean(axis=0)
        for lo, hi in itertools.pairwise(levels):
            boundary_lo = np.unique(touch_node[in_region & (touch_level == lo)])
            boundary_hi = np.unique(touch_node[in_region & (touch_level == hi)])
            bottom = _entry_node(navgraph, adjacency, on_floor & (level == lo), boundary_lo, boundary_hi, entry_offset_m)
            top = _entry_node(navgraph, adjacency, on_floor & (level == hi), boundary_hi, boundary_lo, entry_offset_m)
            key = (int(lo), round(float(centre[0]), 3), round(float(centre[1]), 3))
            found.append((key, (floors_sorted[lo].index, floors_sorted[hi].index), bottom, top, int(cells.size)))
    found.sort(key=lambda f: f[0])
    return [GraphStaircase(i, floor_pair, bottom, top, n) for i, (_, floor_pair, bottom, top, n) in enumerate(found)]


def _entry_node(navgraph: NavGraph, adjacency: sparse.csr_matrix, floor_mask: NDArray[np.bool_],
                boundary: NDArray[np.int64], other_end: NDArray[np.int64], offset_m: float) -> int:
    """The floor cell about `offset_m` from the flight (along the floor's cells) nearest along the graph
    to the flight's other end; the nearest boundary cell when the floor ends closer than that."""
    floor_ids = np.flatnonzero(floor_mask)
    local = np.searchsorted(floor_ids, boundary)
    limit = offset_m + 2.0 * navgraph.cell_m
    off = csgraph.dijkstra(adjacency[floor_ids][:, floor_ids], directed=False, indices=local, min_only=True,
                           limit=limit)
    to_other = csgraph.dijkstra(adjacency, directed=False, indices=other_end, min_only=True)[floor_ids]
    ring = np.flatnonzero(np.abs(off - offset_m) <= navgraph.cell_m)
    if ring.size == 0:  # the floor ends nearer: the farthest cell within reach
        reach = np.flatnonzero(np.isfinite(off))
        ring = reach[off[reach] >= off[reach].max() - navgraph.cell_m]
    best = ring[np.argmin(np.where(np.isfinite(to_other[ring]), to_other[ring], math.inf))]
    return int(floor_ids[best])
