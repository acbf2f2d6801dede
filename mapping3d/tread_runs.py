"""Tread centres put back on their flight's axis, one straight run at a time.

A tread seen in part (at the edge of the view, behind a newel, under the camera at a flight's
head) has its cell centroid off the flight's axis, and entries extrapolated from such centroids
land beside the flight. Every cell of a run says where the axis lies: heights rise along it,
so the gradient of a plane fitted to the cells' heights is the walking direction, and the run's
cells together span its width across. World xy (m), z up.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def straightened_centroids(centroids_xy_m: NDArray[np.float64], tread_cells_xy_m: list[NDArray[np.float64]],
                           tread_z_m: NDArray[np.float64], landing_after: NDArray[np.bool_], min_run_treads: int = 3,
                           width_percentiles: tuple[float, float] = (2.0, 98.0)) -> NDArray[np.float64]:
    """Tread centres (N, 2), each run's on its axis. `tread_cells_xy_m[k]`: tread k's cell centres
    (M_k, 2); `tread_z_m` (N,): their heights, lowest first; `landing_after` (N-1,): the move from
    tread k to k+1 crosses a landing (ends a run). A tread's place along the axis is its cells' mean
    there; across, the middle of the run's cells between `width_percentiles` (a few cells of what
    borders the flight left out). Runs of fewer than `min_run_treads` treads are kept as they are."""
    out = np.array(centroids_xy_m, float, copy=True)
    for run in np.split(np.arange(len(out)), np.flatnonzero(landing_after) + 1):
        if run.size < min_run_treads:
            continue
        xy = np.concatenate([tread_cells_xy_m[k] for k in run])
        z = np.concatenate([np.full(len(tread_cells_xy_m[k]), tread_z_m[k]) for k in run])
        design = np.column_stack([xy - xy.mean(axis=0), np.ones(len(xy))])
        gradient = np.linalg.lstsq(design, z, rcond=None)[0][:2]
        if float(np.linalg.norm(gradient)) < 1e-6:
            continue
        along = gradient / np.linalg.norm(gradient)
        across = np.array([-along[1], along[0]])
        middle = float(np.mean(np.percentile(xy @ across, width_percentiles)))
        for k in run:
            out[k] = float(np.mean(tread_cells_xy_m[k] @ along)) * along + middle * across
    return out


def without_minor_levels(treads: list[NDArray[np.int64]], tread_z_m: NDArray[np.float64],
                         min_rise_m: float) -> tuple[list[NDArray[np.int64]], NDArray[np.float64]]:
    """Tread levels (cell index arrays, lowest first) and their heights (m), with each pair of levels
    closer than `min_rise_m` resolved by leaving out the one of fewer cells: a few cells between two
    treads (a nosing seen at a grazing angle, heights of two treads mixed in one cell) are no tread."""
    kept, z = list(treads), np.asarray(tread_z_m, float)
    while len(kept) >= 2 and (close := np.flatnonzero(np.diff(z) < min_rise_m)).size:
        k = int(close[0])
        drop = k if len(kept[k]) < len(kept[k + 1]) else k + 1
        del kept[drop]
        z = np.delete(z, drop)
    return kept, z
