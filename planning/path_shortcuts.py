"""Straightening grid paths: the 8-connected shortest path's jogs pulled into straight segments.

A shortest path on the grid moves only along the 8 neighbour directions, so a path at any
other angle is a staircase of straight and diagonal runs, and two plans from neighbouring
cells put their diagonal steps in different places. A pure-pursuit follower aiming 0.6 m
ahead sees those jogs as bearings 20–45° apart from one plan to the next, and on 30°-spaced
headings answers with a turn that the next plan undoes. Pulled straight (each kept vertex
joined to the farthest later one the segment to which crosses only traversable cells), the
same stretch gives the same direction from any start on it.
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from numpy.typing import NDArray


def shortcut_path(path_xy: NDArray[np.float64], traversable: NDArray[np.bool_], frame: GridFrame,
                  horizon_m: float = 5.0) -> NDArray[np.float64]:
    """The path (K, 2; world m) with the corners of its first `horizon_m` pulled straight over
    `traversable` cells (sampled every half cell), resampled there at cell spacing; the rest as
    it was. Same ends, never longer."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) <= 2:
        return p
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    last = int(np.searchsorted(along, horizon_m, side="right")) - 1
    last = min(max(last, 1), len(p) - 1)
    corners, i = [p[0]], 0
    while i < last:
        i = _farthest_in_sight(p, i, last, traversable, frame)
        corners.append(p[i])
    return np.vstack([_resampled(np.array(corners), frame.cell_m), p[last + 1:]])


def _farthest_in_sight(p: NDArray[np.float64], i: int, last: int, traversable: NDArray[np.bool_],
                       frame: GridFrame) -> int:
    """The index of the last vertex in i+1..last before the first whose segment from p[i] leaves the
    traversable cells (at least i + 1)."""
    ends = p[i + 1:last + 1]
    reach = float(np.linalg.norm(ends - p[i], axis=1).max())
    t = np.linspace(0.0, 1.0, max(2, math.ceil(reach / (0.5 * frame.cell_m)) + 1))
    samples = (p[i][None, None, :] + t[None, :, None] * (ends - p[i])[:, None, :]).reshape(-1, 2)
    si, sj, inside = frame.ij_from_xy(samples)
    ok = inside.copy()
    ok[inside] = traversable[si[inside], sj[inside]]
    blocked = ~ok.reshape(len(ends), len(t)).all(axis=1)
    first_blocked = int(np.argmax(blocked)) if blocked.any() else len(ends)
    return i + max(1, first_blocked)


def _resampled(corners: NDArray[np.float64], spacing_m: float) -> NDArray[np.float64]:
    """The polyline through `corners` as points every `spacing_m` (its corners kept)."""
    out = [corners[:1]]
    for a, b in itertools.pairwise(corners):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / spacing_m))
        out.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
    return np.vstack(out)
