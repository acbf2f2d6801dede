"""Every frame convention and conversion of the project, in one place.

World frame ("world"): right-handed, z up, metres. The floor of the ground storey is
near z = 0. An agent pose is the point on the walkable surface under the agent's centre
(`xyz_world`), its heading `yaw_rad` (counter-clockwise about +z, 0 = facing +x) and the
camera tilt `pitch_rad` (positive looks up).

Camera frame ("cam"): OpenCV, x right, y down, z forward (optical axis). Pixels are
(row, col) = (v, u) with u along x; `K` maps cam points to pixels, pixel centres at
integer coordinates.

Habitat world ("hab"): y up, the agent looks along -z at zero rotation; positions
[x, y, z] and rotations as quaternions [x, y, z, w] (yaw about +y). glTF files use the
same y-up axes, so mesh loading goes through the same conversion.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

# Rotation taking Habitat / glTF y-up coordinates to our z-up world: (x, y, z)_hab -> (x, -z, y).
R_WORLD_HAB = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def intrinsics_from_hfov(width_px: int, height_px: int, hfov_deg: float) -> FloatArray:
    """Pinhole K (3x3) for square pixels with the given horizontal field of view.

    REFERENCE.md: 640x480, HFOV 79 deg gives fx = fy = 640 / (2 tan 39.5 deg) = 388.2.
    """
    if width_px <= 0 or height_px <= 0 or not 0.0 < hfov_deg < 180.0:
        raise ValueError(f"bad camera: {width_px}x{height_px} px, hfov {hfov_deg} deg")
    fx = width_px / (2.0 * math.tan(math.radians(hfov_deg) / 2.0))
    return np.array([[fx, 0.0, (width_px - 1) / 2.0], [0.0, fx, (height_px - 1) / 2.0], [0.0, 0.0, 1.0]])


def R_world_cam_from_yaw_pitch(yaw_rad: float, pitch_rad: float) -> FloatArray:
    """Rotation whose columns are the camera's right, down and forward axes in the world."""
    cy, sy, cp, sp = math.cos(yaw_rad), math.sin(yaw_rad), math.cos(pitch_rad), math.sin(pitch_rad)
    forward = np.array([cy * cp, sy * cp, sp])
    right = np.array([sy, -cy, 0.0])
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1)


def T_world_cam_from_pose(
    xyz_world: FloatArray, yaw_rad: float, pitch_rad: float, camera_height_m: float
) -> FloatArray:
    """4x4 camera-to-world transform for an agent standing at `xyz_world`."""
    T = np.eye(4)
    T[:3, :3] = R_world_cam_from_yaw_pitch(yaw_rad, pitch_rad)
    T[:3, 3] = np.asarray(xyz_world, dtype=float) + np.array([0.0, 0.0, camera_height_m])
    return T


def yaw_from_T_world_cam(T_world_cam: FloatArray) -> float:
    """Heading of the camera's optical axis projected on the ground plane (rad)."""
    forward = T_world_cam[:3, 2]
    return math.atan2(forward[1], forward[0])


def wrap_angle_rad(angle_rad: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def points_world_from_hab(points_hab: FloatArray) -> FloatArray:
    """(N,3) or (3,) Habitat/glTF y-up points to world z-up points."""
    return np.asarray(points_hab, dtype=float) @ R_WORLD_HAB.T


def points_hab_from_world(points_world: FloatArray) -> FloatArray:
    """(N,3) or (3,) world z-up points to Habitat y-up points."""
    return np.asarray(points_world, dtype=float) @ R_WORLD_HAB


def yaw_world_from_quat_hab(quat_xyzw_hab: FloatArray) -> float:
    """World yaw (rad) of an agent whose Habitat rotation is `quat_xyzw_hab`.

    Habitat agents face -z_hab at identity, which is +y in the world (yaw = pi/2); a yaw
    theta about +y_hab turns that to world yaw theta + pi/2. Only the yaw part is used.
    """
    x, y, z, w = (float(v) for v in quat_xyzw_hab)
    # Heading of the rotated -z axis, in the hab x/z plane.
    fwd_x = -(2.0 * (x * z + w * y))
    fwd_z = -(1.0 - 2.0 * (x * x + y * y))
    fwd_world = points_world_from_hab(np.array([fwd_x, 0.0, fwd_z]))
    return math.atan2(fwd_world[1], fwd_world[0])


def pitch_world_from_quat_hab(quat_xyzw_hab: FloatArray) -> float:
    """Tilt (rad, positive looks up) of a Habitat camera whose world rotation is `quat_xyzw_hab`.

    The camera looks along its rotated -z axis; the tilt is that axis' elevation above the
    ground plane (world z up).
    """
    x, y, z, w = (float(v) for v in quat_xyzw_hab)
    fwd_hab = -np.array([2.0 * (x * z + w * y), 2.0 * (y * z - w * x), 1.0 - 2.0 * (x * x + y * y)])
    fwd_world = points_world_from_hab(fwd_hab)
    return math.atan2(fwd_world[2], math.hypot(fwd_world[0], fwd_world[1]))


def quat_hab_from_yaw_world(yaw_rad: float) -> list[float]:
    """Habitat quaternion [x, y, z, w] for a world heading `yaw_rad` (inverse of the above)."""
    theta = wrap_angle_rad(yaw_rad - math.pi / 2.0)
    return [0.0, math.sin(theta / 2.0), 0.0, math.cos(theta / 2.0)]


def pixel_rays_cam(K: FloatArray, width_px: int, height_px: int) -> FloatArray:
    """(H*W, 3) ray directions in the camera frame, z = 1, row-major pixel order.

    With z = 1 the ray parameter of a hit is its planar depth.
    """
    u, v = np.meshgrid(np.arange(width_px, dtype=float), np.arange(height_px, dtype=float))
    x = (u - K[0, 2]) / K[0, 0]
    y = (v - K[1, 2]) / K[1, 1]
    return np.stack([x, y, np.ones_like(x)], axis=-1).reshape(-1, 3)


def pixels_from_points_world(
    points_world: FloatArray, K: FloatArray, T_world_cam: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """(N, 2) pixel (u, v) and (N,) planar depth (z in the camera frame, m) of (N, 3) world points.

    A point with depth ≤ 0 is behind the camera; its pixel is meaningless (check the depth first).
    """
    T_cam_world = np.linalg.inv(np.asarray(T_world_cam, float))
    points_cam = np.asarray(points_world, float).reshape(-1, 3) @ T_cam_world[:3, :3].T + T_cam_world[:3, 3]
    depth = points_cam[:, 2]
    homogeneous = points_cam @ np.asarray(K, float).T
    safe = np.where(np.abs(depth) > 1e-9, depth, 1e-9)
    return homogeneous[:, :2] / safe[:, None], depth
