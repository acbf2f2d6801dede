"""Geodesic distance fields and shortest paths on one floor's grid (scipy.sparse.csgraph).

The graph: nodes are traversable cells, edges join 8-neighbours, weighted by the distance
between cell centres (cell_m, or √2·cell_m on a diagonal). A diagonal edge exists only when
both cells it passes between are traversable too (no squeezing through a corner), so two
cells are connected exactly when they are 4-connected.

    traversable_mask  layers → bool [i, j]: where the agent's centre may go
    distance_field    Dijkstra from one point: metres to every cell (inf = unreachable)
                      and the predecessor of each cell on its shortest path
    shortest_path     start → goal as (K, 2) world xy of cell centres, or None
    path_length_m     length of a polyline
    nearest_traversable   snap a point onto the traversable cells
    nearest_reachable     snap a point onto the cells reachable from a start (its component)

Speed (per-step use). The graph is built only over a window of the grid:
`distance_field` crops to the bounding box of the traversable cells (exact) and, given
`max_m`, to the square of half-side `max_m` about the source (cells beyond are inf);
`shortest_path` searches the bounding box of start and goal grown by `margin_m`. A path
that leaves that window must touch the first row or column outside a side that cuts the
traversable area, so it is at least as long as the straight line start → goal reflected in
that line; Dijkstra runs with that bound as its `limit`, and a goal reached within it is
reached by the shortest path. Otherwise the goal's reachability is tested once
(cv2.connectedComponents, 4-connectivity = the graph's), the search is confined to the
start's component, and the margin doubled until the window holds the whole component.
The graph is built straight into CSR (eight slots per cell, self-loops for missing edges).

Timings on this 2-core machine, 800 × 800 cells of 4 m rooms with 1 m doors (measured by
`benchmarks/planning.py`, latest figures in docs/BENCHMARKS.md): shortest path over 4 m ≈ 2.5 ms,
13.7 m through two doors ≈ 13 ms, unreachable goal ≈ 10 ms (the component test); a field
with max_m = 5 m ≈ 7 ms; an unwindowed field over the whole 800 × 800 ≈ 220 ms (Dijkstra
itself ≈ 150 ms of it) — per-step callers pass max_m or rely on the traversable bounding
box (the explored area) being small.
"""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers
from numpy.typing import NDArray
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra


class DistanceField(NamedTuple):
    """Dijkstra result on the full grid of a `GridFrame`.

    dist_m: (H, W) float64 geodesic distance (m) from the source cell's centre, inf where
    unreachable or not computed. predecessor: (H, W) int64 flat index (i·W + j) of the
    previous cell on the shortest path from the source, −1 at the source and where
    unreachable. source_ij: the source cell.
    """

    dist_m: NDArray[np.float64]
    predecessor: NDArray[np.int64]
    source_ij: tuple[int, int]


def traversable_mask(layers: FloorLayers, allow_unknown: bool, margin_m: float = 0.0,
                     stairs: bool = True) -> NDArray[np.bool_]:
    """Cells the agent's centre may occupy, [i, j].

    allow_unknown=False: the explored, non-inflated cells and stairs (`layers.navigable`),
    for paths that must stay on the seen map (recovery). allow_unknown=True: every cell not
    inflated (unknown counts as free) and stairs — the optimistic assumption of frontier
    exploration, where the goal itself lies on the edge of the unknown.
    margin_m: extra clearance (m) beyond the layer's inflation radius; > 0 replaces the
    layer's inflation by "centre distance to the nearest obstacle cell > inflation + margin".
    stairs=False: a flight is no way through (paths on the floor itself: one along a flight
    climbs it) and counts as an obstacle, inflated like one. From below it is a solid block of
    treads, from above a hole; the simulator, like Habitat's navmesh, keeps the body's radius
    from its sides (a path hugging the foot of a flight bumps into its first tread).
    """
    avoid_stairs = not stairs and bool(layers.stairs.any())
    if margin_m > 0:
        obstacle = layers.obstacle | layers.drops | (layers.stairs if avoid_stairs else False)
        if obstacle.any():
            free = (~obstacle).astype(np.uint8)
            clearance = cv2.distanceTransform(free, cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * layers.frame.cell_m
            blocked = clearance <= layers.config.inflation_radius_m + margin_m
        else:
            blocked = np.zeros(layers.frame.shape, bool)
    elif avoid_stairs:
        blocked = layers.inflated | layers.inflated_stairs
    else:
        blocked = layers.inflated
    free_cells = ~blocked if allow_unknown else layers.explored & ~blocked
    if not stairs:
        return free_cells & ~layers.stairs
    return free_cells | layers.stairs


def path_length_m(path_xy: NDArray[np.float64]) -> float:
    """Sum of the segment lengths of a (K, 2) polyline (m); 0 for fewer than two points."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())


def nearest_traversable(
    traversable: NDArray[np.bool_], frame: GridFrame, xy: NDArray[np.float64], max_m: float
) -> NDArray[np.float64] | None:
    """Centre (2,) of the traversable cell nearest to `xy` within `max_m` (m), or None.

    A point on a traversable cell returns that cell's centre. Ties go to the lowest (i, j).
    """
    p = np.asarray(xy, float).reshape(2)
    i, j, _ = frame.ij_from_xy(p[None])
    ci, cj = int(i[0]), int(j[0])
    r = int(np.ceil(max_m / frame.cell_m)) + 1
    i0, i1 = max(ci - r, 0), min(ci + r + 1, frame.shape[0])
    j0, j1 = max(cj - r, 0), min(cj + r + 1, frame.shape[1])
    if i0 >= i1 or j0 >= j1:
        return None
    ii, jj = np.nonzero(traversable[i0:i1, j0:j1])
    if ii.size == 0:
        return None
    centres = frame.xy_from_ij(ii + i0, jj + j0)
    d2 = ((centres - p) ** 2).sum(axis=1)
    k = int(np.argmin(d2))
    if d2[k] > max_m**2:
        return None
    return centres[k]


def nearest_reachable(
    traversable: NDArray[np.bool_], frame: GridFrame, from_xy: NDArray[np.float64], xy: NDArray[np.float64],
    max_m: float, snap_m: float = 0.6,
) -> NDArray[np.float64] | None:
    """Centre (2,) of the cell nearest to `xy` (within `max_m`, m) that a path from `from_xy` can
    reach, or None. The start is snapped within `snap_m` as `shortest_path` snaps it; reachable
    means in the start's 4-connected component (the path graph's connectivity). A target's
    nearest traversable cell can be a pocket behind it that no path enters."""
    start = nearest_traversable(traversable, frame, np.asarray(from_xy, float), snap_m)
    if start is None:
        return None
    _, labels = cv2.connectedComponents(traversable.astype(np.uint8), connectivity=4)
    i, j, _ = frame.ij_from_xy(start[None])
    return nearest_traversable(labels == labels[i[0], j[0]], frame, xy, max_m)


def _window_graph(traversable: NDArray[np.bool_], window: tuple[int, int, int, int], cell_m: float) -> csr_matrix:
    """The grid graph over every cell of window (i0, i1, j0, j1); node = window-flat index.

    Built straight into CSR with eight slots per node (+i, −i, +j, −j, then the diagonals);
    a slot with no edge holds a self-loop, which never shortens a path, so there is no
    masking, counting or sorting (≈ 3 ms for a 200 × 200 window).
    """
    i0, i1, j0, j1 = window
    sub = traversable[i0:i1, j0:j1]
    h, w = sub.shape
    idx = np.arange(h * w, dtype=np.int32).reshape(h, w)
    nbrs = np.empty((h, w, 8), np.int32)
    nbrs[:] = idx[..., None]
    down = sub[1:, :] & sub[:-1, :]  # edge (i, j)–(i+1, j)
    right = sub[:, 1:] & sub[:, :-1]  # edge (i, j)–(i, j+1)
    # A diagonal needs all four cells of its 2 × 2 block: no squeezing through a corner.
    block = down[:, :-1] & down[:, 1:] & right[:-1, :] & right[1:, :]
    for k, (src, dst, ok) in enumerate((
        ((slice(None, -1), slice(None)), (slice(1, None), slice(None)), down),
        ((slice(1, None), slice(None)), (slice(None, -1), slice(None)), down),
        ((slice(None), slice(None, -1)), (slice(None), slice(1, None)), right),
        ((slice(None), slice(1, None)), (slice(None), slice(None, -1)), right),
        ((slice(None, -1), slice(None, -1)), (slice(1, None), slice(1, None)), block),
        ((slice(1, None), slice(1, None)), (slice(None, -1), slice(None, -1)), block),
        ((slice(None, -1), slice(1, None)), (slice(1, None), slice(None, -1)), block),
        ((slice(1, None), slice(None, -1)), (slice(None, -1), slice(1, None)), block),
    )):
        nbrs[..., k][src][ok] = idx[dst][ok]
    weights = np.array([cell_m] * 4 + [float(np.sqrt(2.0)) * cell_m] * 4)
    indptr = np.arange(0, 8 * h * w + 1, 8, dtype=np.int32)
    return csr_matrix((np.tile(weights, h * w), nbrs.reshape(-1), indptr), shape=(h * w, h * w))


def _bbox(mask: NDArray[np.bool_]) -> tuple[int, int, int, int] | None:
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return None
    cols = np.flatnonzero(mask[rows[0] : rows[-1] + 1].any(axis=0))
    return int(rows[0]), int(rows[-1]) + 1, int(cols[0]), int(cols[-1]) + 1


def _cell_of(frame: GridFrame, xy: NDArray[np.float64]) -> tuple[int, int] | None:
    i, j, inside = frame.ij_from_xy(np.asarray(xy, float).reshape(1, 2))
    return (int(i[0]), int(j[0])) if inside[0] else None


def _dijkstra_window(
    traversable: NDArray[np.bool_],
    frame: GridFrame,
    source_ij: tuple[int, int],
    window: tuple[int, int, int, int],
    limit_m: float,
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Distances (m) and full-grid-flat predecessors (−1 = none) on the window, window-shaped."""
    i0, i1, j0, j1 = window
    h, w = i1 - i0, j1 - j0
    graph = _window_graph(traversable, window, frame.cell_m)
    src = (source_ij[0] - i0) * w + (source_ij[1] - j0)
    dist, pred = dijkstra(graph, directed=True, indices=src, return_predecessors=True, limit=limit_m)
    pred = pred.astype(np.int64)
    has = pred >= 0
    pred[has] = (pred[has] // w + i0) * frame.shape[1] + (pred[has] % w + j0)
    pred[~has] = -1
    return dist.reshape(h, w), pred.reshape(h, w)


def distance_field(
    traversable: NDArray[np.bool_],
    frame: GridFrame,
    source_xy: NDArray[np.float64],
    max_m: float | None = None,
) -> DistanceField:
    """Geodesic distance (m) from the centre of the cell under `source_xy` to every cell.

    The source must lie on a traversable cell (snap it with `nearest_traversable`); if it
    does not, every distance is inf. max_m (m): cells farther than this (geodesically) are
    left at inf, and the search is confined to the square of half-side max_m about the
    source — the per-step budget knob for large maps.
    """
    dist = np.full(frame.shape, np.inf)
    pred = np.full(frame.shape, -1, np.int64)
    src = _cell_of(frame, source_xy)
    if src is None or not traversable[src]:
        return DistanceField(dist, pred, src if src is not None else (-1, -1))
    box = _bbox(traversable)
    assert box is not None  # the source cell is traversable
    i0, i1, j0, j1 = box
    limit = np.inf
    if max_m is not None:
        r = int(np.ceil(max_m / frame.cell_m)) + 1
        i0, i1 = max(i0, src[0] - r), min(i1, src[0] + r + 1)
        j0, j1 = max(j0, src[1] - r), min(j1, src[1] + r + 1)
        limit = float(max_m)
    dist_w, pred_w = _dijkstra_window(traversable, frame, src, (i0, i1, j0, j1), limit)
    dist[i0:i1, j0:j1] = dist_w
    pred[i0:i1, j0:j1] = pred_w
    return DistanceField(dist, pred, src)


def path_from_field(field: DistanceField, frame: GridFrame, goal_xy: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """The (K, 2) cell-centre path from the field's source to the cell under `goal_xy`, or None."""
    goal = _cell_of(frame, goal_xy)
    if goal is None or not np.isfinite(field.dist_m[goal]):
        return None
    return _backtrack(field.predecessor, (0, 0), frame, goal)


def shortest_path(
    traversable: NDArray[np.bool_],
    frame: GridFrame,
    start_xy: NDArray[np.float64],
    goal_xy: NDArray[np.float64],
    margin_m: float = 2.0,
    snap_m: float = 0.0,
) -> NDArray[np.float64] | None:
    """Shortest 8-connected path start → goal as (K, 2) world xy of cell centres, or None.

    The path runs from the centre of the start cell to the centre of the goal cell (K = 1
    when they coincide). snap_m (m): a start or goal off the traversable cells is first moved
    to the nearest traversable cell within this distance (0 = no snapping: None).
    margin_m (m): initial growth of the start/goal bounding box for the search window;
    the result is the exact shortest path whatever the margin (see the module docstring).
    """
    ends = []
    for xy in (start_xy, goal_xy):
        cell = _cell_of(frame, xy)
        if cell is None or not traversable[cell]:
            if snap_m <= 0:
                return None
            snapped = nearest_traversable(traversable, frame, np.asarray(xy, float), snap_m)
            if snapped is None:
                return None
            cell = _cell_of(frame, snapped)
            assert cell is not None
        ends.append(cell)
    (si, sj), (gi, gj) = ends
    if (si, sj) == (gi, gj):
        return frame.xy_from_ij(si, sj).reshape(1, 2)
    mask = traversable
    container = _bbox(traversable)  # no path leaves the traversable cells' bounding box
    assert container is not None
    labelled = False
    margin = max(1, int(np.ceil(margin_m / frame.cell_m)))
    while True:
        window = (max(container[0], min(si, gi) - margin), min(container[1], max(si, gi) + margin + 1),
                  max(container[2], min(sj, gj) - margin), min(container[3], max(sj, gj) + margin + 1))
        accept_m = _exit_bound_m(window, container, (si, sj), (gi, gj), frame.cell_m)
        dist_w, pred_w = _dijkstra_window(mask, frame, (si, sj), window, accept_m)
        if np.isfinite(dist_w[gi - window[0], gj - window[2]]):
            return _backtrack(pred_w, (window[0], window[2]), frame, (gi, gj))
        if window == container:
            return None
        if not labelled:  # is the goal reachable at all? then search only the start's component
            i0, i1, j0, j1 = container
            _, labels = cv2.connectedComponents(traversable[i0:i1, j0:j1].astype(np.uint8), connectivity=4)
            lab = labels[si - i0, sj - j0]
            if labels[gi - i0, gj - j0] != lab:
                return None
            mask = np.zeros_like(traversable)
            mask[i0:i1, j0:j1] = labels == lab
            container = _bbox(mask)
            assert container is not None
            labelled = True
        margin *= 2


def _exit_bound_m(
    window: tuple[int, int, int, int],
    container: tuple[int, int, int, int],
    s: tuple[int, int],
    g: tuple[int, int],
    cell_m: float,
) -> float:
    """Lower bound (m) on any start → goal path through a cell outside the window.

    For each side of the window that cuts the container, the path must touch the first row
    (column) outside it; the shortest such polyline is the straight line to the goal
    reflected in that row: hypot(offset along the side, a + b) with a, b the start's and
    goal's distances to it. inf when the window is the whole container.
    """
    i0, i1, j0, j1 = window
    bounds = [np.inf]
    par_j, par_i = abs(s[1] - g[1]), abs(s[0] - g[0])
    if i0 > container[0]:
        bounds.append(np.hypot(par_j, s[0] - i0 + 1 + g[0] - i0 + 1))
    if i1 < container[1]:
        bounds.append(np.hypot(par_j, i1 - s[0] + i1 - g[0]))
    if j0 > container[2]:
        bounds.append(np.hypot(par_i, s[1] - j0 + 1 + g[1] - j0 + 1))
    if j1 < container[3]:
        bounds.append(np.hypot(par_i, j1 - s[1] + j1 - g[1]))
    return float(min(bounds)) * cell_m


def _backtrack(
    pred_w: NDArray[np.int64], corner: tuple[int, int], frame: GridFrame, goal_ij: tuple[int, int]
) -> NDArray[np.float64]:
    """Cell centres from the source to `goal_ij` by following full-grid-flat predecessors
    stored on a window whose cell (0, 0) is grid cell `corner`."""
    width = frame.shape[1]
    i, j = goal_ij
    ii, jj = [i], [j]
    while True:
        p = int(pred_w[i - corner[0], j - corner[1]])
        if p < 0:
            break
        i, j = divmod(p, width)
        ii.append(i)
        jj.append(j)
    return frame.xy_from_ij(np.asarray(ii[::-1]), np.asarray(jj[::-1])).reshape(-1, 2)


def obstacle_distance_m(
    obstacle: NDArray[np.bool_], frame: GridFrame, points_xy: NDArray[np.float64], reach_m: float
) -> NDArray[np.float64]:
    """Distance (m) from each of (N, 2) points to the nearest obstacle cell, capped at `reach_m`.

    Cells count as squares (the distance to a cell's nearest edge, 0 inside it), so moving
    parallel to a straight wall keeps the distance constant. Points off the grid get 0.
    Only the cells within reach of the points' bounding box are looked at.
    """
    p = np.asarray(points_xy, float).reshape(-1, 2)
    out = np.full(len(p), float(reach_m))
    if len(p) == 0:
        return out
    pi, pj, inside = frame.ij_from_xy(p)
    out[~inside] = 0.0
    r = int(np.ceil(reach_m / frame.cell_m)) + 1
    i0, i1 = max(int(pi.min()) - r, 0), min(int(pi.max()) + r + 1, frame.shape[0])
    j0, j1 = max(int(pj.min()) - r, 0), min(int(pj.max()) + r + 1, frame.shape[1])
    if i0 >= i1 or j0 >= j1:
        return out
    oi, oj = np.nonzero(obstacle[i0:i1, j0:j1])
    if oi.size == 0:
        return out
    centres = frame.xy_from_ij(oi + i0, oj + j0).reshape(-1, 2)
    gap = np.maximum(np.abs(p[:, None, :] - centres[None, :, :]) - 0.5 * frame.cell_m, 0.0)
    d = np.sqrt((gap**2).sum(axis=2)).min(axis=1)
    return np.where(inside, np.minimum(d, reach_m), 0.0)


def free_run_m(
    obstacle: NDArray[np.bool_],
    frame: GridFrame,
    start_xy: NDArray[np.float64],
    heading_rad: float,
    radius_m: float,
    max_m: float,
) -> float:
    """How far (m, ≤ max_m) a disc of `radius_m` can slide from `start_xy` along a heading.

    The disc may touch no obstacle cell; a start already closer than `radius_m` (map noise,
    a body pressed against a wall) may move as long as it gets no closer than it is.
    Sampled every quarter cell.
    """
    step = 0.25 * frame.cell_m
    s = np.arange(0.0, max_m + 0.5 * step, step)
    s[-1] = min(s[-1], max_m)
    u = np.array([np.cos(heading_rad), np.sin(heading_rad)])
    pts = np.asarray(start_xy, float).reshape(1, 2) + s[:, None] * u
    d = obstacle_distance_m(obstacle, frame, pts, radius_m + frame.cell_m)
    if not frame.contains_xy(pts[:1])[0]:
        return 0.0
    floor_m = min(radius_m, float(d[0])) - 1e-9
    bad = np.flatnonzero(d[1:] < floor_m)
    return float(max_m) if bad.size == 0 else float(s[bad[0]])


def swept_free(
    obstacle: NDArray[np.bool_], frame: GridFrame, start_xy: NDArray[np.float64], end_xy: NDArray[np.float64],
    radius_m: float,
) -> bool:
    """True when the disc of `radius_m` moved in a straight line start → end hits no obstacle
    cell (with the same allowance as `free_run_m` for a start already too close)."""
    a = np.asarray(start_xy, float).reshape(2)
    b = np.asarray(end_xy, float).reshape(2)
    length = float(np.linalg.norm(b - a))
    if length == 0.0:
        return True
    heading = float(np.arctan2(b[1] - a[1], b[0] - a[0]))
    return free_run_m(obstacle, frame, a, heading, radius_m, length) >= length - 1e-9


