"""Where to stand to reach a target: a walkable cell within STOP reach, on a side it was seen from.

Pure functions of a floor's layers and a target candidate; positions are world xy (m).
"""

from __future__ import annotations

import itertools

import cv2
import numpy as np
from aerrnav.agent.targets import TargetCandidate
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.planning.paths import distance_field, nearest_reachable, nearest_traversable, traversable_mask
from numpy.typing import NDArray
from scipy.spatial import cKDTree


def nearest_point(target: TargetCandidate, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """The object's point nearest `xy` (world xy, m)."""
    return target.points_world[np.argmin(np.linalg.norm(target.points_world[:, :2] - xy, axis=1)), :2]


def approach_goal(layers: FloorLayers, target: TargetCandidate, xy: NDArray[np.float64], near_m: float, far_m: float,
                  side_max_deg: float, search_radius_m: float) -> tuple[NDArray[np.float64], bool]:
    """Where to walk to reach `target` from `xy`, and whether it is an approach cell (True) or a
    fallback (False): a walkable cell within STOP reach of the object, geodesically nearest the
    agent, on a side it was seen from when one is walkable.

    Preferred in order: cells within `near_m` of the object (arrival within the follower's goal
    tolerance is then within STOP reach), then within `far_m`; on the known map, then with
    unknown cells counted free (the seen side not mapped yet). Among those, the first whose line
    to the object is clear, else the first found. With none, the walkable cell nearest the
    object's nearest point: aiming at that point from wherever the agent stands can swap sides
    of a wall."""
    if layers.frame.ij_from_xy(target.points_world[:, :2])[2].any():
        fields: dict[bool, tuple[NDArray[np.bool_], NDArray[np.float64] | None]] = {}

        def walkable(allow_unknown: bool) -> tuple[NDArray[np.bool_], NDArray[np.float64] | None]:
            if allow_unknown not in fields:
                mask = traversable_mask(layers, allow_unknown=allow_unknown, stairs=False)
                start = nearest_traversable(mask, layers.frame, xy, 0.6)
                dist = None if start is None else distance_field(mask, layers.frame, start, search_radius_m).dist_m
                fields[allow_unknown] = (mask, dist)
            return fields[allow_unknown]

        for facing_only in (True, False):
            choice = None  # the first cell found with a clear line to the object, else the first found
            for allow_unknown, reach_m in itertools.product((False, True), (near_m, far_m)):
                mask, dist = walkable(allow_unknown)
                found = None if dist is None else approach_cell(layers, target, mask, dist, reach_m,
                                                                side_max_deg if facing_only else None)
                if found is not None and (found[1] or choice is None):
                    choice = found[0]
                    if found[1]:
                        break
            if choice is not None:
                return choice, True
    nearest = nearest_point(target, xy)
    snapped = nearest_reachable(traversable_mask(layers, allow_unknown=True), layers.frame, xy, nearest, 1.0)
    return (snapped if snapped is not None else nearest), False


def approach_cell(layers: FloorLayers, target: TargetCandidate, walkable: NDArray[np.bool_], dist_m: NDArray[np.float64],
                  reach_m: float, side_max_deg: float | None) -> tuple[NDArray[np.float64], bool] | None:
    """The approach cell (world xy m) among `walkable` cells within `reach_m` of the object's points,
    reached by `dist_m` (geodesic from the agent) and, with `side_max_deg`, on a side the object was
    seen from, and whether its line to the object is clear; None when there is none."""
    reach = max(1, int(reach_m / layers.frame.cell_m))
    i, j, inside = layers.frame.ij_from_xy(target.points_world[:, :2])
    i0, j0 = max(0, int(i[inside].min()) - reach), max(0, int(j[inside].min()) - reach)
    i1 = min(layers.frame.shape[0], int(i[inside].max()) + reach + 1)
    j1 = min(layers.frame.shape[1], int(j[inside].max()) + reach + 1)
    ring = np.zeros((i1 - i0, j1 - j0), np.uint8)
    ring[i[inside] - i0, j[inside] - j0] = 1
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * reach + 1, 2 * reach + 1))
    d = np.where(cv2.dilate(ring, kernel).astype(bool) & walkable[i0:i1, j0:j1], dist_m[i0:i1, j0:j1], np.inf)
    ri, rj = np.nonzero(np.isfinite(d))
    if len(ri) == 0:
        return None
    if side_max_deg is not None:
        facing = target.faces(layers.frame.xy_from_ij(ri + i0, rj + j0).reshape(-1, 2), side_max_deg)
        if not facing.any():
            return None
        d[ri[~facing], rj[~facing]] = np.inf
    return nearest_in_sight(layers, target, d, (i0, j0))


def nearest_in_sight(layers: FloorLayers, target: TargetCandidate, distance_m: NDArray[np.float64],
                     origin_ij: tuple[int, int]) -> tuple[NDArray[np.float64], bool]:
    """The cell of least finite `distance_m` (a window at `origin_ij`) whose straight line to the
    object's nearest point crosses no obstacle but the object's own cells (a view point sees its
    object; one behind a wall does not), and True; the least-distance cell and False if none does."""
    finite = np.flatnonzero(np.isfinite(distance_m))
    order = finite[np.argsort(distance_m.ravel()[finite], kind="stable")]
    cells = np.column_stack(np.unravel_index(order, distance_m.shape)) + np.array(origin_ij)
    xy = layers.frame.xy_from_ij(cells[:, 0], cells[:, 1]).reshape(-1, 2)
    clear = clear_lines(layers, target, xy)
    return (xy[int(np.argmax(clear))], True) if clear.any() else (xy[0], False)


def clear_lines(layers: FloorLayers, target: TargetCandidate, xy: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Per point of `xy` (N, 2; world m): whether its straight line to the object's nearest point
    crosses no obstacle cell but the object's own."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    width = layers.frame.shape[1]
    oi, oj, inside = layers.frame.ij_from_xy(target.points_world[:, :2])
    object_cells = np.unique(oi[inside] * width + oj[inside])
    points = target.points_world[:, :2]
    nearest = points[cKDTree(points).query(xy)[1]]  # cells × points distances would not fit a big object
    steps = max(2, int(np.ceil(np.linalg.norm(nearest - xy, axis=1).max() / (0.5 * layers.frame.cell_m))) + 1)
    t = np.linspace(0.0, 1.0, steps)[None, :, None]
    samples = (xy[:, None, :] + t * (nearest - xy)[:, None, :]).reshape(-1, 2)
    si, sj, ok = layers.frame.ij_from_xy(samples)
    hit = np.zeros(len(samples), bool)  # an obstacle cell that is not the object's
    hit[ok] = ((layers.obstacle_counts[si[ok], sj[ok]] >= layers.config.min_obstacle_points)
               & ~np.isin(si[ok] * width + sj[ok], object_cells))
    return np.logical_not(hit.reshape(len(xy), steps).any(axis=1))
