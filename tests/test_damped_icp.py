"""mapping3d/damped_icp.py: point-to-plane alignment of depth frames that keeps the start where
the geometry says nothing (the fallback of rgbd_odometry.py where Open3D's solve is singular)."""

from __future__ import annotations

import numpy as np
import pytest
from aerrnav.mapping3d.damped_icp import (
    DepthLevels,
    anchor_step,
    damped_align,
    damped_point_to_plane,
    normals_from_depth,
    plane_target,
    points_from_depth,
    se3_exp,
    se3_log_approx,
    so3_exp,
    so3_log,
)
from aerrnav.mapping3d.trajectory import rotation_angle_deg

from tests.planes import ROOM, WALL, K, motion, plane_depth


def test_normals_of_a_floor_face_the_camera() -> None:
    depth = plane_depth([ROOM[0]], np.eye(4))
    normals = normals_from_depth(depth, K)
    valid = np.abs(normals).sum(axis=-1) > 0
    assert valid.mean() > 0.3
    assert np.allclose(normals[valid], [0.0, -1.0, 0.0], atol=1e-6)  # up, towards the camera above it


def test_se3_exp_of_zero_is_identity_and_rotation_vector_is_kept() -> None:
    assert np.allclose(se3_exp(np.zeros(6)), np.eye(4))
    T = se3_exp(np.array([0.1, 0.0, 0.0, 0.0, np.radians(10.0), 0.0]))
    assert float(rotation_angle_deg(T[:3, :3])) == pytest.approx(10.0) and T[0, 3] == pytest.approx(0.1)


def test_damped_point_to_plane_recovers_a_motion_in_a_room_corner() -> None:
    T_true = motion((0.05, 0.02, 0.15), 4.0)
    depth_prev, depth_cur = plane_depth(ROOM, np.eye(4)), plane_depth(ROOM, T_true)
    points_cur = points_from_depth(depth_cur, K)[depth_cur > 0]
    T, inliers = damped_point_to_plane(points_cur, plane_target(depth_prev, K), np.eye(4), iterations=30)
    error = np.linalg.inv(T_true) @ T
    assert inliers > 1000
    assert np.linalg.norm(error[:3, 3]) < 0.01 and float(rotation_angle_deg(error[:3, :3])) < 0.3


def test_damped_point_to_plane_keeps_the_guess_where_a_wall_says_nothing() -> None:
    # Facing a wall: the distance to it is fixed, a slide along it is not; the slide stays at the
    # guess's, the distance comes from the depth.
    T_true = motion((0.0, 0.0, 0.3))
    depth_prev, depth_cur = plane_depth(WALL, np.eye(4)), plane_depth(WALL, T_true)
    points_cur = points_from_depth(depth_cur, K)[depth_cur > 0]
    guess = motion((0.12, 0.0, 0.25))  # within the outlier distance along the normal
    T, _ = damped_point_to_plane(points_cur, plane_target(depth_prev, K), guess, iterations=30)
    assert T[2, 3] == pytest.approx(0.3, abs=0.01)  # along the normal: from the depth
    assert T[0, 3] == pytest.approx(0.12, abs=0.01)  # along the wall: the guess's


def test_damped_point_to_plane_without_points_returns_the_start() -> None:
    T, inliers = damped_point_to_plane(np.zeros((0, 3)), plane_target(np.zeros((60, 80), np.float32), K),
                                       motion((0, 0, 0.2)))
    assert inliers == 0 and np.allclose(T, motion((0, 0, 0.2)))


def test_damped_point_to_plane_ends_at_the_anchor_where_a_wall_says_nothing() -> None:
    # Started off to the side, anchored at the prior's: the slide along the wall goes to the
    # anchor's, the distance to the wall still comes from the depth.
    T_true = motion((0.0, 0.0, 0.3))
    depth_prev, depth_cur = plane_depth(WALL, np.eye(4)), plane_depth(WALL, T_true)
    points_cur = points_from_depth(depth_cur, K)[depth_cur > 0]
    T, _ = damped_point_to_plane(points_cur, plane_target(depth_prev, K), motion((0.12, 0.05, 0.25)), iterations=30,
                                 T_anchor=motion((0.0, 0.0, 0.2)))
    assert T[2, 3] == pytest.approx(0.3, abs=0.01)  # along the normal: from the depth, not the anchor's 0.2
    assert T[0, 3] == pytest.approx(0.0, abs=0.01) and T[1, 3] == pytest.approx(0.0, abs=0.01)  # the anchor's


def test_se3_log_approx_inverts_se3_exp() -> None:
    xi = np.array([0.1, -0.2, 0.3, 0.05, np.radians(20.0), -0.02])
    assert np.allclose(se3_log_approx(se3_exp(xi)), xi)


def test_depth_levels_sample_valid_points_once_and_align_coarse_to_fine() -> None:
    T_true = motion((0.04, 0.0, 0.12), 3.0)
    depth_prev, depth_cur = plane_depth(ROOM, np.eye(4)), plane_depth(ROOM, T_true)
    depth_cur[:10] = 0.0  # invalid rows are not sampled
    current, previous = DepthLevels(depth_cur, K, 500), DepthLevels(depth_prev, K, 500)
    points = current.points(2)
    assert len(points) == 500 and np.all(points[:, 2] > 0)
    assert current.points(2) is points and previous.target(2) is previous.target(2)  # computed once
    T = damped_align(current, previous, np.eye(4), ((4, 0.25, 10), (2, 0.07, 10)), 1e-3)
    error = np.linalg.inv(T_true) @ T
    assert np.linalg.norm(error[:3, 3]) < 0.01 and float(rotation_angle_deg(error[:3, :3])) < 0.3


@pytest.mark.parametrize("rotvec", [(0.0, 0.0, 0.0), (1e-8, 0.0, 0.0), (0.1, -0.2, 0.3), (0.0, 3.0, 0.0),
                                    (0.0, np.pi, 0.0)])
def test_so3_exp_and_log_match_scipy(rotvec: tuple[float, float, float]) -> None:
    from scipy.spatial.transform import Rotation

    R = so3_exp(np.array(rotvec))
    assert np.allclose(R, Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-12)
    assert np.allclose(so3_exp(so3_log(R)), R, atol=1e-9)


def test_anchor_step_moves_only_what_the_geometry_leaves_free() -> None:
    # Facing a wall, at the true distance but slid 0.12 m along it: the step takes the slide to
    # the anchor's and leaves the distance, which the wall pins, where it was.
    T = motion((0.12, 0.0, 0.3))
    depth_prev, depth_cur = plane_depth(WALL, np.eye(4)), plane_depth(WALL, motion((0.0, 0.0, 0.3)))
    points_cur = points_from_depth(depth_cur, K)[depth_cur > 0]
    moved = anchor_step(points_cur, plane_target(depth_prev, K), T, motion((0.0, 0.0, 0.2)))
    assert moved[0, 3] == pytest.approx(0.0, abs=0.005)  # along the wall: the anchor's
    assert moved[2, 3] == pytest.approx(0.3, abs=0.005)  # the distance: kept, not the anchor's 0.2
    corner = plane_target(plane_depth(ROOM, np.eye(4)), K)
    room_points = points_from_depth(plane_depth(ROOM, T), K)
    room_points = room_points[room_points[..., 2] > 0]
    assert np.allclose(anchor_step(room_points, corner, T, np.eye(4)), T, atol=0.01)  # all pinned: stays (within 1 cm)


def sphere_depth(radius_m: float = 1.0, centre_z_m: float = 2.5) -> tuple[np.ndarray, np.ndarray]:
    """Depth (m) of a sphere ahead of the camera and its true unit normals facing the camera (0 off it)."""
    v, u = np.mgrid[0:60, 0:80]
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones((60, 80))], axis=-1)
    a = (rays * rays).sum(-1)
    b, c = -2.0 * centre_z_m * rays[..., 2], centre_z_m ** 2 - radius_m ** 2
    disc = b * b - 4 * a * c
    hit = disc > 0
    z = np.where(hit, (-b - np.sqrt(np.where(hit, disc, 0.0))) / (2 * a), 0.0)  # rays have z = 1: s is depth
    normals = np.where(hit[..., None], (rays * z[..., None] - [0.0, 0.0, centre_z_m]) / radius_m, 0.0)
    return z.astype(np.float32), normals


def test_central_normals_belong_to_their_pixel() -> None:
    # One-sided differences give the normal of the patch half a pixel to the lower right.
    depth, truth = sphere_depth()
    errors = {}
    for central in (True, False):
        normals = normals_from_depth(depth, K, max_jump_per_m=1.0, central=central)
        valid = np.abs(normals).sum(axis=-1) > 0
        cosines = np.clip((normals[valid] * truth[valid]).sum(axis=-1), -1.0, 1.0)
        errors[central] = float(np.degrees(np.arccos(cosines)).mean())
    assert errors[True] < 0.1 * errors[False]
