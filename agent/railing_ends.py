"""Where a railing ends: the place to look down a flight fenced by it.

A flight going down is fenced on its floor by a railing, open only at the flight's head. A
level camera sees the railing from everywhere around the stairwell but the treads below it
from nowhere: the railing hides them, and a look over it would need a camera above its top.
The way in is at one end of the railing, so the look has to be taken there.

The railing's cells (`StairSightings.railing_xy`, a 0.25 m grid, world xy m) are joined into
fences by 8-neighbourhood (networkx). A fence's ends are the two ends of its longest shortest
path (one cell from another and back: a chain's two ends, however thick the chain is). At an
end, the fence runs in the direction from the mean of its cells within `run_m` of the end
toward the end. The well lies on the side of the fence where the rest of the railing is (the
mean of all railing cells within `well_radius_m`: an L or U fence's inside, the space between
two parallel fences). The spot to look from lies `reach_m` past the end and up to `inset_m`
toward the well, so that the look back along the fence goes into the open end, not into the
railing's side. A fence of fewer than `min_cells` cells (2 m at 0.25 m) is a part seen so far,
not a stairwell's railing: its ends are none yet.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import networkx as nx
import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class RailingEnd:
    """A fence end, the spot past it to look from and the point to face from there (world xy, m)."""

    end_xy_m: tuple[float, float]
    spot_xy_m: tuple[float, float]
    face_xy_m: tuple[float, float]


def _fence_graph(cells_ij: list[tuple[int, int]]) -> nx.Graph:
    """Railing cells joined to their 8 neighbours (edge weights in cells)."""
    graph = nx.Graph()
    graph.add_nodes_from(cells_ij)
    present = set(cells_ij)
    for i, j in cells_ij:
        for di, dj in ((0, 1), (1, -1), (1, 0), (1, 1)):
            if (i + di, j + dj) in present:
                graph.add_edge((i, j), (i + di, j + dj), weight=math.hypot(di, dj))
    return graph


def railing_ends(rails_xy_m: NDArray[np.float64], cell_m: float, reach_m: float = 0.9, run_m: float = 0.75,
                 inset_m: float = 0.5, well_radius_m: float = 5.0, min_cells: int = 8) -> list[RailingEnd]:
    """The ends of every fence of at least `min_cells` cells, with their look spots (module docstring)."""
    xy = np.asarray(rails_xy_m, float).reshape(-1, 2)
    if len(xy) == 0:
        return []
    cells = [(int(i), int(j)) for i, j in np.floor(xy / cell_m).astype(int)]
    graph = _fence_graph(cells)
    ends: list[RailingEnd] = []
    for group in nx.connected_components(graph):
        if len(group) < min_cells:
            continue
        fence = graph.subgraph(group)
        first = next(iter(sorted(group)))
        a = _farthest(fence, first)
        b = _farthest(fence, a)
        for end in (a, b) if a != b else (a,):
            near = nx.single_source_dijkstra_path_length(fence, end, cutoff=run_m / cell_m)
            centre = (np.array(end, float) + 0.5) * cell_m
            behind = (np.array(list(near), float) + 0.5).mean(axis=0) * cell_m
            direction = centre - behind
            norm = float(np.linalg.norm(direction))
            if norm < 1e-6:
                continue
            along = direction / norm
            across = np.array([-along[1], along[0]])
            near_rails = xy[np.linalg.norm(xy - centre, axis=1) <= well_radius_m]
            toward_well = float(np.dot(near_rails.mean(axis=0) - centre, across))
            spot = centre + reach_m * along + math.copysign(min(inset_m, abs(toward_well)), toward_well) * across
            face = spot - along
            ends.append(RailingEnd(_xy(centre), _xy(spot), _xy(face)))
    return ends


def _xy(p: NDArray[np.float64]) -> tuple[float, float]:
    return float(p[0]), float(p[1])


def _farthest(graph: nx.Graph, source: tuple[int, int]) -> tuple[int, int]:
    """The node farthest from `source` along the fence (the smallest on ties)."""
    lengths = nx.single_source_dijkstra_path_length(graph, source)
    return max(sorted(lengths), key=lambda node: lengths[node])
