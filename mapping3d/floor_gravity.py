"""The world's up measured from the up-facing surfaces a frame sees, to level an estimated pose.

Frame-to-frame odometry has no absolute reference for tilt: a tenth of a degree of pitch or
roll taken wrong stays in every later pose, and each later step the depth measures (0.25 m
straight ahead) then rises or falls in the estimated world by its length times that tilt.
Indoors the floors, treads and table tops are level, so their normals in the camera frame are
the world's up there, as an IMU's gravity would be:

    up_cam = floor_up_cam(target, up_cam_estimated)          # a plane fitted to the level surfaces below
    R_world_cam = levelled_rotation(R_world_cam, up_cam, gain)  # tilt only; heading kept

Frames: the camera frame of frames.py (OpenCV: x right, y down, z forward); the world's z is up.
"""

from __future__ import annotations

import numpy as np
from aerrnav.mapping3d.damped_icp import PlaneTarget, rotation_onto
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


def floor_up_cam(target: PlaneTarget, up_cam: FloatArray, max_angle_deg: float = 5.0, min_below_m: float = 0.3,
                 min_fraction: float = 0.02, inlier_m: float = 0.02) -> FloatArray | None:
    """The world's up in the camera frame (unit): the normal of the plane that Open3D's RANSAC
    (`segment_plane`, points within `inlier_m` of it) fits to the `target`'s pixels whose normal is
    within `max_angle_deg` of the estimated `up_cam` (unit, camera frame) and which lie at least
    `min_below_m` below the camera along it (a floor or a tread, not a ceiling; the largest of
    them). None where fewer than `min_fraction` of the target's pixels are such or on the plane,
    or where its normal is not within `max_angle_deg` of `up_cam`."""
    import open3d as o3d

    up = np.asarray(up_cam, dtype=float)
    min_pixels = max(int(min_fraction * target.normals.shape[0] * target.normals.shape[1]), 3)
    normals, points = target.normals.reshape(-1, 3), target.points.reshape(-1, 3)
    level = (normals @ up >= np.cos(np.radians(max_angle_deg))) & (points @ up <= -min_below_m)
    if np.count_nonzero(level) < min_pixels:
        return None
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[level]))
    o3d.utility.random.seed(0)  # the same frame gives the same plane
    plane, inliers = cloud.segment_plane(inlier_m, 3, 100)
    normal = np.asarray(plane[:3], dtype=float)
    normal /= np.linalg.norm(normal)
    normal = normal if normal @ up > 0 else -normal
    if len(inliers) < min_pixels or normal @ up < np.cos(np.radians(max_angle_deg)):
        return None
    return np.asarray(normal, dtype=np.float64)


def levelled_rotation(R_world_cam: FloatArray, up_cam_measured: FloatArray, gain: float = 1.0) -> FloatArray:
    """`R_world_cam` (3x3) turned about the camera's centre by `gain` (0-1) of the smallest
    rotation that makes the world's up in the camera frame (its third row) `up_cam_measured`
    (unit); the rotation's axis is level, so the heading stays."""
    R = np.asarray(R_world_cam, dtype=float)
    up_estimated = R[2, :3]  # R^T (0, 0, 1): the world's up in the camera frame, as estimated
    return np.asarray(R @ rotation_onto(up_cam_measured, up_estimated, gain), dtype=np.float64)

__all__ = ["floor_up_cam", "levelled_rotation"]
