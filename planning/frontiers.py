"""Frontiers F = F_floor ∪ F_stair on one floor's layers (paper Sec. 3.2, "Visibility Map").

A floor frontier cell is a cell the agent may stand on (explored and not an inflated
obstacle) with a 4-neighbour that is still UNKNOWN in M_vis (not explored, not an
obstacle). Unknown pockets smaller than `min_pocket_area_m2` (holes behind a chair, a
table's shadow) are treated as known first, as VLFM does (REFERENCE.md, "VLFM maps"); a
pocket is an unknown region enclosed inside the explored cells' bounding box (the work
is done in that box, grown by two cells, to stay cheap on large grids).
Frontier cells are grouped into 8-connected segments; a segment shorter than
`min_length_m` is dropped. Its target point is the segment's midpoint along its length
(VLFM uses the midpoint): the two ends are found by a double sweep of shortest paths
inside the segment, the midpoint is the cell whose path distances to both ends are most
equal. Every frontier cell is navigable by construction, so the target is the
navigable frontier cell nearest to the midpoint.

Stair frontiers are the entry points of detected staircases seen from this floor.
Frontier ids are positions in the returned list (plus `first_id`): they are not stable
from one step to the next; match frontiers across steps by position.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import cv2
import numpy as np
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.mapping3d.stairs import StairDetection
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import sparse
from scipy.sparse import csgraph

FrontierKind = Literal["floor", "stair"]


class FrontierConfig(BaseModel):
    """Thresholds of frontier extraction."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_pocket_area_m2: float = Field(
        default=1.5, ge=0,
        description="Unknown regions (4-connected) smaller than this (m²) count as known; VLFM ignores pockets under 1.5 m².",
    )
    min_length_m: float = Field(
        default=0.4, ge=0,
        description="Segments shorter than this (m, along the segment) are dropped: just over the 0.36 m agent diameter, "
                    "so a frontier the agent could not pass through is not a goal.",
    )
    min_stair_confidence: float = Field(
        default=0.0, ge=0, le=1, description="Staircases below this detection confidence (0–1) give no stair frontier.",
    )


@dataclass(frozen=True, eq=False)
class Frontier:
    """One candidate goal f ∈ F.

    `xy_m` is the target point (world m); `cells_ij` (K, 2) the segment's cells (empty for
    stairs); `size_m` the segment's length along itself (0 for stairs); `stair` and
    `direction` ('up' / 'down') are set for stair frontiers only.
    """

    frontier_id: int
    floor_id: int
    kind: FrontierKind
    xy_m: tuple[float, float]
    cells_ij: NDArray[np.int64]
    size_m: float
    stair: StairDetection | None = None
    direction: Literal["up", "down"] | None = None

    @property
    def xy(self) -> NDArray[np.float64]:
        return np.asarray(self.xy_m, float)


def explored_window(explored: NDArray[np.bool_], margin: int = 2) -> tuple[int, int, int, int] | None:
    """(i0, i1, j0, j1): the explored cells' bounding box grown by `margin` cells (clipped); None if none."""
    rows = np.flatnonzero(explored.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(explored[rows[0]: rows[-1] + 1].any(axis=0))
    n_i, n_j = explored.shape
    return (max(0, int(rows[0]) - margin), min(n_i, int(rows[-1]) + margin + 1),
            max(0, int(cols[0]) - margin), min(n_j, int(cols[-1]) + margin + 1))


def fill_small_pockets(unknown: NDArray[np.bool_], min_cells: float) -> NDArray[np.bool_]:
    """`unknown` without its 4-connected regions of fewer than `min_cells` cells that do not touch the array's edge.

    A region touching the edge continues outside the array (the grid or the window cut
    from it), so its size is not known and it is kept.
    """
    unknown = unknown.copy()
    if min_cells <= 1 or not unknown.any():
        return unknown
    _, labels, stats, _ = cv2.connectedComponentsWithStats(unknown.astype(np.uint8), connectivity=4)
    n_i, n_j = unknown.shape
    for k in np.flatnonzero(stats[:, cv2.CC_STAT_AREA] < min_cells):
        x, y, w, h = (int(v) for v in stats[k, :4])  # cv2's x is our j (columns), y our i (rows)
        if k == 0 or x == 0 or y == 0 or x + w == n_j or y + h == n_i:  # 0: the known cells
            continue
        unknown[y: y + h, x: x + w] &= labels[y: y + h, x: x + w] != k
    return unknown


def frontier_cell_mask(standable: NDArray[np.bool_], unknown: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Cells of `standable` with at least one 4-neighbour in `unknown` (the grid's edge is not unknown)."""
    near = np.zeros_like(unknown)
    near[1:, :] |= unknown[:-1, :]
    near[:-1, :] |= unknown[1:, :]
    near[:, 1:] |= unknown[:, :-1]
    near[:, :-1] |= unknown[:, 1:]
    return standable & near


def segment_geometry(cells_ij: NDArray[np.int64]) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                                           NDArray[np.float64]]:
    """8-connected segments of the given cells: (label per cell, midpoint cell index per segment, length in cells).

    Path lengths inside a segment count 1 per side step and √2 per diagonal step; a
    segment's length is the path length between its two ends plus one cell (a straight
    run of n cells is n long). Labels are numbered in the order of the cells given.
    """
    n = cells_ij.shape[0]
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    i0, j0 = cells_ij.min(axis=0)
    local = cells_ij - np.array([i0, j0])
    index = np.full(tuple(local.max(axis=0) + 3), -1, np.int64)  # one spare row / column each side
    index[local[:, 0] + 1, local[:, 1] + 1] = np.arange(n)
    rows, cols, weights = [], [], []
    for di, dj, w in ((1, 0, 1.0), (0, 1, 1.0), (1, 1, math.sqrt(2.0)), (1, -1, math.sqrt(2.0))):
        other = index[local[:, 0] + 1 + di, local[:, 1] + 1 + dj]
        has = other >= 0
        rows.append(np.flatnonzero(has))
        cols.append(other[has])
        weights.append(np.full(int(has.sum()), w))
    rows_a, cols_a, weights_a = np.concatenate(rows), np.concatenate(cols), np.concatenate(weights)
    graph = sparse.csr_matrix((weights_a, (rows_a, cols_a)), shape=(n, n))
    n_seg, labels = csgraph.connected_components(graph, directed=False)
    # connected_components numbers components by their first node: renumber to be sure.
    _, first = np.unique(labels, return_index=True)
    renumber = np.empty(n_seg, np.int64)
    renumber[labels[np.sort(first)]] = np.arange(n_seg)
    labels = renumber[labels]
    order = np.argsort(labels, kind="stable")
    starts = np.searchsorted(labels[order], np.arange(n_seg))
    seeds = order[starts]  # first cell of each segment

    def farthest(dist: NDArray[np.float64]) -> NDArray[np.int64]:
        best = np.full(n_seg, -1, np.int64)
        for s in range(n_seg):
            members = order[starts[s]: starts[s + 1] if s + 1 < n_seg else n]
            best[s] = members[int(np.argmax(dist[members]))]
        return best

    d_seed = csgraph.dijkstra(graph, directed=False, indices=seeds, min_only=True)
    ends_a = farthest(d_seed)
    d_a = csgraph.dijkstra(graph, directed=False, indices=ends_a, min_only=True)
    ends_b = farthest(d_a)
    d_b = csgraph.dijkstra(graph, directed=False, indices=ends_b, min_only=True)
    mid = np.empty(n_seg, np.int64)
    for s in range(n_seg):
        members = order[starts[s]: starts[s + 1] if s + 1 < n_seg else n]
        mid[s] = members[int(np.argmin(np.abs(d_a[members] - d_b[members])))]
    return labels, mid, d_a[ends_b] + 1.0


def floor_frontiers(layers: FloorLayers, config: FrontierConfig | None = None, first_id: int = 0) -> list[Frontier]:
    """F_floor of one floor, ordered by target cell (i, then j); ids count from `first_id`."""
    config = config or FrontierConfig()
    window = explored_window(layers.explored)
    if window is None:
        return []
    i0, i1, j0, j1 = window
    sl = (slice(i0, i1), slice(j0, j1))
    explored = layers.explored[sl]
    unknown = ~explored & ~layers.obstacle[sl]  # M_vis == UNKNOWN
    unknown = fill_small_pockets(unknown, config.min_pocket_area_m2 / layers.frame.cell_m**2)
    standable = explored & ~layers.inflated[sl]
    cells = np.argwhere(frontier_cell_mask(standable, unknown)).astype(np.int64) + np.array([i0, j0])
    labels, mid, length_cells = segment_geometry(cells)
    cell_m = layers.frame.cell_m
    found = []
    for s in range(mid.size):
        size_m = float(length_cells[s] * cell_m)
        if size_m < config.min_length_m:
            continue
        target = cells[mid[s]]
        found.append((int(target[0]), int(target[1]), cells[labels == s], size_m))
    found.sort(key=lambda t: (t[0], t[1]))
    out = []
    for k, (i, j, seg_cells, size_m) in enumerate(found):
        seg_cells.setflags(write=False)
        xy = layers.frame.xy_from_ij(i, j)
        out.append(Frontier(first_id + k, layers.floor_id, "floor", (float(xy[0]), float(xy[1])), seg_cells, size_m))
    return out


def stair_frontiers(stairs: list[StairDetection], floor_id: int, config: FrontierConfig | None = None,
                    first_id: int = 0) -> list[Frontier]:
    """F_stair of a floor: one frontier at the entry point of every staircase reachable from it.

    Ordered by confidence (highest first), then x, then y; ids count from `first_id`.
    """
    config = config or FrontierConfig()
    found = []
    for stair in stairs:
        entry = stair.entry_from(floor_id)
        direction = stair.direction_from(floor_id)
        if entry is None or direction not in ("up", "down") or stair.confidence < config.min_stair_confidence:
            continue
        found.append((stair, (float(entry[0]), float(entry[1])), direction))
    found.sort(key=lambda t: (-t[0].confidence, t[1][0], t[1][1]))
    empty = np.zeros((0, 2), np.int64)
    empty.setflags(write=False)
    return [Frontier(first_id + k, floor_id, "stair", xy, empty, 0.0, stair, direction)
            for k, (stair, xy, direction) in enumerate(found)]
