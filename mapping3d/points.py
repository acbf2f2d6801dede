"""Depth image → world points, with the up-facing (walkable-top) surfaces marked."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray


def backproject_depth(depth_m: NDArray[np.float32], K: NDArray[np.float64], T_world_cam: NDArray[np.float64],
                      stride_px: int, max_depth_m: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World points of a strided depth grid and a validity mask, both on the (h, w) grid.

    Returns `points_world` (h, w, 3) metres and `valid` (h, w): depth in (0, max_depth_m].
    """
    depth = depth_m[::stride_px, ::stride_px]
    rows = np.arange(0, depth_m.shape[0], stride_px, dtype=np.float64)
    cols = np.arange(0, depth_m.shape[1], stride_px, dtype=np.float64)
    x_over_z = (cols - K[0, 2]) / K[0, 0]
    y_over_z = (rows - K[1, 2]) / K[1, 1]
    z = depth.astype(np.float64)
    points_cam = np.empty((*depth.shape, 3))
    points_cam[..., 0] = x_over_z[None, :] * z
    points_cam[..., 1] = y_over_z[:, None] * z
    points_cam[..., 2] = z
    points_world = points_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    valid = (depth > 0) & (depth <= max_depth_m)
    return points_world, valid


def up_facing_mask(points_world: NDArray[np.float64], valid: NDArray[np.bool_], camera_z_m: float,
                   max_slope_deg: float, max_gap_m: float = 0.25) -> NDArray[np.bool_]:
    """Points on near-horizontal surfaces seen from above (floors, treads, table tops).

    A grid point qualifies when its right and lower neighbours are valid, closer than
    `max_gap_m` (no depth edge), and the surface they span rises less than `max_slope_deg`
    in both directions; the surface must lie below the camera (a horizontal surface above
    it is a ceiling, seen from below).
    """
    up = np.zeros(valid.shape, bool)
    p = points_world
    d_col = p[:-1, 1:] - p[:-1, :-1]
    d_row = p[1:, :-1] - p[:-1, :-1]
    ok = valid[:-1, :-1] & valid[:-1, 1:] & valid[1:, :-1]
    tan_max = math.tan(math.radians(max_slope_deg))
    for d in (d_col, d_row):
        horizontal = np.hypot(d[..., 0], d[..., 1])
        ok &= (np.abs(d[..., 2]) <= tan_max * horizontal) & (np.linalg.norm(d, axis=-1) <= max_gap_m)
    ok &= p[:-1, :-1, 2] < camera_z_m
    up[:-1, :-1] = ok
    return up
