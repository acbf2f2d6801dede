"""Depth frames of a few planes seen by an 80x60 pinhole camera (OpenCV camera frame, m), for
the odometry tests: no scene, no simulator."""

from __future__ import annotations

import numpy as np
from aerrnav.mapping3d.motion_search import candidate_motions

K = np.array([[100.0, 0.0, 39.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])

# A room corner in a camera-like world (y down): a floor, a wall ahead and one to the left.
ROOM = [(np.array([0.0, -1.0, 0.0]), -0.6),  # floor 0.6 m below the camera (y down)
        (np.array([0.0, 0.0, 1.0]), 3.0),  # wall 3 m ahead
        (np.array([-1.0, 0.0, 0.0]), 0.8)]  # wall 0.8 m to the left
WALL = [(np.array([0.0, 0.0, 1.0]), 2.0)]  # only a wall 2 m ahead


def motion(t: tuple[float, float, float], yaw_deg: float = 0.0) -> np.ndarray:
    """T_prev_cur turning by `yaw_deg` about the camera's up axis and moving by `t` (camera frame, m)."""
    T = candidate_motions(np.array([yaw_deg]), np.zeros(1))[0]
    T[:3, 3] = t
    return T


def plane_depth(planes: list[tuple[np.ndarray, float]], T_world_cam: np.ndarray,
                shape: tuple[int, int] = (60, 80)) -> np.ndarray:
    """Depth (m, 0 beyond 8 m) of the nearest of `planes` (unit normal n, offset d: n . x = d,
    world frame) seen from camera pose T_world_cam (OpenCV camera, K above)."""
    height, width = shape
    v, u = np.mgrid[0:height, 0:width]
    rays_cam = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u, float)], axis=-1)
    rays = rays_cam @ T_world_cam[:3, :3].T
    origin = T_world_cam[:3, 3]
    depth = np.full(shape, np.inf)
    for n, d in planes:
        denom = rays @ n
        with np.errstate(divide="ignore", invalid="ignore"):
            s = (d - origin @ n) / denom
        depth = np.where((s > 0) & (s < depth), s, depth)  # s is the planar depth: rays have z = 1
    return np.where(np.isfinite(depth) & (depth < 8.0), depth, 0.0).astype(np.float32)
