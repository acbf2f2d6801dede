"""Where a flight's foot should be when the detector saw only its upper part (world xy, m).

An L or U flight whose first run lies in a pocket behind its landing, or a flight seen side-on
from its head's end, shows the detector only treads well above the floor. Its stair sighting is
then a landing or an upper tread, and a look from there maps no tread line. The flight still
comes down to the floor. The highest stair point of each sighting cell rises along the flight,
so a plane fitted to them gives the up-flight direction, and a line fitted to those above the
lowest level (a landing's flat cells tilt the plane) the slope. The foot then lies
(height / slope) from the lowest cell: down the flight (a straight flight), or to either side
(an L's first run leaves its landing at a right angle), along the cells' principal axes. A guess whose way from the lowest cell
crosses floor the map has seen flat is dropped (no flight stands there), and so is one beyond
everything the floor has seen (outside the building) or beside a sighted tread (all of them are
high: that is the flight's high part).
"""

from __future__ import annotations

import numpy as np
from aerrnav.mapping3d.layers import FloorLayers
from numpy.typing import NDArray

TYPICAL_SLOPE = 0.6  # rise over run of a house flight: risers 0.15-0.19 m on treads 0.25-0.30 m
SLOPE_RANGE = (0.35, 1.0)  # a fitted slope outside this is no flight's: TYPICAL_SLOPE instead
MIN_GRADIENT_CELLS = 4  # cells a plane fit needs to give a direction
MIN_DIRECTION_SLOPE = 0.15  # a plane fitted flatter than this gives no direction (a landing, seen alone)
FOOT_CLEARANCE_M = 0.5  # stand this far beyond where the flight meets the floor
LANDING_TOLERANCE_M = 0.1  # cells this close to the lowest one's height are its landing
UNDER_FLIGHT_M = 1.0  # a guess this close to a sighting cell (all of them high) is under the flight, no foot


def _run_slope(along_m: NDArray[np.float64], rise_m: NDArray[np.float64]) -> float:
    """Rise over run of the cells above the lowest level (a landing's flat cells left out), along the
    flight; TYPICAL_SLOPE when too few cells or a slope outside SLOPE_RANGE."""
    sloped = rise_m > rise_m.min() + LANDING_TOLERANCE_M
    if sloped.sum() < MIN_GRADIENT_CELLS or np.ptp(along_m[sloped]) == 0:
        return TYPICAL_SLOPE
    slope = float(np.polyfit(along_m[sloped], rise_m[sloped], 1)[0])
    return slope if SLOPE_RANGE[0] <= slope <= SLOPE_RANGE[1] else TYPICAL_SLOPE


def _up_flight(cells_xyr: NDArray[np.float64]) -> tuple[list[NDArray[np.float64]], float]:
    """Unit directions (2,) to look for the foot in, from the lowest cell, and the slope to use.

    With a fitted gradient: down the flight and to its two sides. Without one (too few cells, or
    all at one height, a landing seen alone): the cells' two principal axes, both ways."""
    xy, rise = cells_xyr[:, :2], cells_xyr[:, 2]
    if len(xy) < 2 or np.ptp(xy, axis=0).max() == 0:
        return [np.array(d, float) for d in ((1, 0), (-1, 0), (0, 1), (0, -1))], TYPICAL_SLOPE
    centred = xy - xy.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)  # rows: the cells' long axis, then across
    if len(xy) >= MIN_GRADIENT_CELLS:
        (gx, gy, _), *_ = np.linalg.lstsq(np.column_stack([centred, np.ones(len(xy))]), rise, rcond=None)
        if np.hypot(gx, gy) >= MIN_DIRECTION_SLOPE:
            # A landing's flat cells tilt the fit: the flight runs along one of the cells' axes.
            k = int(np.argmax(np.abs(axes @ [gx, gy])))
            up = axes[k] * np.sign(axes[k] @ [gx, gy])
            side = np.array([-up[1], up[0]])
            return [-up, side, -side], _run_slope(centred @ up, rise)
    return [axes[0], -axes[0], axes[1], -axes[1]], TYPICAL_SLOPE


def crosses_seen_floor(layers: FloorLayers, from_xy: NDArray[np.float64], to_xy: NDArray[np.float64],
                       max_share: float = 0.5) -> bool:
    """Whether over `max_share` of the cells between the two points (the middle 80 %) are floor the
    map has seen free: explored, no obstacle, no stairs."""
    frame = layers.frame
    n = max(2, int(np.ceil(np.linalg.norm(to_xy - from_xy) / frame.cell_m)))
    t = np.linspace(0.1, 0.9, n)[:, None]
    i, j, inside = frame.ij_from_xy(from_xy[None] * (1 - t) + to_xy[None] * t)
    if not inside.any():
        return False
    i, j = i[inside], j[inside]
    free = layers.explored[i, j] & ~layers.obstacle[i, j] & ~layers.stairs[i, j]
    return bool(free.mean() > max_share)


def within_seen_extent(layers: FloorLayers, xy_m: NDArray[np.float64], margin_m: float = 0.5) -> bool:
    """Whether a point lies within `margin_m` of the box around the floor's explored cells: a guess
    beyond everything the floor has seen lies outside the building."""
    explored_i, explored_j = np.nonzero(layers.explored)
    i, j, inside = layers.frame.ij_from_xy(np.asarray(xy_m, float)[None])
    if not (inside[0] and len(explored_i)):
        return False
    margin = margin_m / layers.frame.cell_m
    return bool(explored_i.min() - margin <= i[0] <= explored_i.max() + margin
                and explored_j.min() - margin <= j[0] <= explored_j.max() + margin)


def foot_guesses(cells_xyr: NDArray[np.float64], min_rise_m: float) -> list[tuple[tuple[float, float], tuple[float, float]]]:
    """(guessed foot, lowest sighting cell) pairs, world xy (m), for a flight whose sighting cells
    (N, 3: centre x, y and highest stair point above the floor, m) show no point lower than
    `min_rise_m`; [] when one is (its foot is in sight already) or there are no cells."""
    cells = np.asarray(cells_xyr, float).reshape(-1, 3)
    if len(cells) == 0 or cells[:, 2].min() < min_rise_m:
        return []
    lowest = cells[int(np.argmin(cells[:, 2]))]
    directions, slope = _up_flight(cells)
    reach_m = float(lowest[2]) / slope + FOOT_CLEARANCE_M
    start = (float(lowest[0]), float(lowest[1]))
    out = []
    for d in directions:
        guess = lowest[:2] + reach_m * d
        if np.hypot(*(cells[:, :2] - guess).T).min() > UNDER_FLIGHT_M:  # next to a sighted tread: under the flight
            out.append(((float(guess[0]), float(guess[1])), start))
    return out


__all__ = ["crosses_seen_floor", "foot_guesses", "within_seen_extent"]
