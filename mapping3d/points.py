"""Depth image → world points, with the up-facing (walkable-top) surfaces marked."""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray


def width_scaled_stride(stride_px: int, reference_width_px: int | None, width_px: int) -> int:
    """A back-projection stride (px) that grows with the image: `stride_px` at `reference_width_px`
    and below, a multiple of it for wider images (None: `stride_px` at any width)."""
    if reference_width_px is None:
        return stride_px
    return stride_px * max(1, round(width_px / reference_width_px))


def strided_rays_cam(shape_px: tuple[int, ...], K: NDArray[np.float64], stride_px: int) -> NDArray[np.float64]:
    """Camera-frame rays (h, w, 3) of every `stride_px`-th pixel, scaled to z = 1 (point = ray · planar depth)."""
    rows = np.arange(0, shape_px[0], stride_px, dtype=np.float64)
    cols = np.arange(0, shape_px[1], stride_px, dtype=np.float64)
    rays = np.empty((rows.size, cols.size, 3))
    rays[..., 0] = ((cols - K[0, 2]) / K[0, 0])[None, :]
    rays[..., 1] = ((rows - K[1, 2]) / K[1, 1])[:, None]
    rays[..., 2] = 1.0
    return rays


def backproject_depth(depth_m: NDArray[np.float32], K: NDArray[np.float64], T_world_cam: NDArray[np.float64],
                      stride_px: int, max_depth_m: float) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World points of a strided depth grid and a validity mask, both on the (h, w) grid.

    Returns `points_world` (h, w, 3) metres and `valid` (h, w): depth in (0, max_depth_m].
    """
    depth = depth_m[::stride_px, ::stride_px]
    points_cam = strided_rays_cam(depth_m.shape, K, stride_px) * depth.astype(np.float64)[..., None]
    points_world = points_cam @ T_world_cam[:3, :3].T + T_world_cam[:3, 3]
    valid = (depth > 0) & (depth <= max_depth_m)
    return points_world, valid


def floor_crossings_xy(depth_m: NDArray[np.float32], K: NDArray[np.float64], T_world_cam: NDArray[np.float64],
                       stride_px: int, floor_z_m: float, max_depth_m: float,
                       below_m: float, near_return_m: float = 1.0,
                       need_return_below: bool = True) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """World xy (N, 2) where camera rays went down through the plane z = floor_z_m, and whether
    each ray had no return (N,).

    A strided pixel's ray counts when it crosses the plane within `max_depth_m` (planar
    depth) and its return lies more than `below_m` under the plane, or there is no return
    (depth 0: nothing within the sensor's range, where the floor would have been): the ray
    passed through a hole in the floor. NaN depth is unknown and never counts. Depth 0 also
    means "nearer than the sensor's minimum" (0.5 m in Habitat): callers check that nothing
    stood between the camera and a no-return crossing. No-return pixels within two strided
    pixels of a return nearer than `near_return_m`, or with no return farther than their
    crossing above them in their column, are left out for the same reason; with
    `need_return_below`, so are those with no return at all below them in their column (an
    object nearer than the minimum range fills the bottom of the view: the floor in front of a
    hole, seen from 1.2 m out by a level camera, would have returned).
    """
    depth = depth_m[::stride_px, ::stride_px].astype(np.float64)
    rays = strided_rays_cam(depth_m.shape, K, stride_px) @ T_world_cam[:3, :3].T  # planar depth is the ray parameter
    c = T_world_cam[:3, 3]
    down = rays[..., 2] < -1e-6
    with np.errstate(divide="ignore", invalid="ignore"):
        d_cross = np.where(down, (floor_z_m - c[2]) / rays[..., 2], np.inf)
    return_z = c[2] + depth * rays[..., 2]
    # No return may also be the near side of the sensor's range (a wall too close). It counts
    # only away from near returns and below a return in its image column farther than its
    # crossing: the line of sight in that direction runs on past where the floor should be.
    near = ((depth > 0) & (depth < near_return_m)).astype(np.uint8)
    beside_near = cv2.dilate(near, np.ones((5, 5), np.uint8)).astype(bool)
    valid = np.where(np.isfinite(depth), depth, 0.0)
    farthest_above = np.vstack([np.zeros((1, depth.shape[1])), np.maximum.accumulate(valid, axis=0)[:-1]])
    open_view = (depth == 0) & ~beside_near & (farthest_above > d_cross)
    if need_return_below:
        returned = valid > 0
        any_below = np.flipud(np.logical_or.accumulate(np.flipud(returned), axis=0))
        open_view &= np.vstack([any_below[1:], np.zeros((1, depth.shape[1]), bool)])
    through = np.isfinite(depth) & (d_cross > 0) & (d_cross <= max_depth_m) & (
        open_view | (return_z < floor_z_m - below_m))
    return c[None, :2] + d_cross[through][:, None] * rays[..., :2][through], depth[through] == 0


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
