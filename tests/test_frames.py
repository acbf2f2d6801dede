"""Frame conventions and conversions (mapping3d/frames.py)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.mapping3d import frames


def test_hab_point_to_world_known_value() -> None:
    assert frames.points_world_from_hab(np.array([1.0, 2.0, 3.0])).tolist() == [1.0, -3.0, 2.0]
    assert frames.points_hab_from_world(np.array([1.0, -3.0, 2.0])).tolist() == [1.0, 2.0, 3.0]


def test_points_roundtrip_exactly() -> None:
    rng = np.random.default_rng(0)
    points_hab = rng.normal(scale=10.0, size=(100, 3))
    points_world = frames.points_world_from_hab(points_hab)
    assert points_world.shape == (100, 3)
    assert np.array_equal(points_world[:, 2], points_hab[:, 1])  # world z = hab y (up)
    assert np.array_equal(frames.points_hab_from_world(points_world), points_hab)
    assert np.array_equal(frames.points_world_from_hab(frames.points_hab_from_world(points_hab)), points_hab)


def test_r_world_hab_is_a_proper_rotation() -> None:
    R = frames.R_WORLD_HAB
    assert np.allclose(R @ R.T, np.eye(3))
    assert np.linalg.det(R) == pytest.approx(1.0)
    assert (R @ np.array([0.0, 1.0, 0.0])).tolist() == [0.0, 0.0, 1.0]  # hab up is world up


def test_identity_rotation_faces_world_plus_y() -> None:
    assert frames.yaw_world_from_quat_hab([0.0, 0.0, 0.0, 1.0]) == pytest.approx(math.pi / 2)
    assert frames.quat_hab_from_yaw_world(math.pi / 2) == pytest.approx([0.0, 0.0, 0.0, 1.0])


@pytest.mark.parametrize("theta_rad", [0.0, 0.3, math.pi / 2, 2.0, -1.0, -2.9])
def test_hab_yaw_about_y_adds_to_world_yaw(theta_rad: float) -> None:
    quat = [0.0, math.sin(theta_rad / 2), 0.0, math.cos(theta_rad / 2)]
    expected = frames.wrap_angle_rad(theta_rad + math.pi / 2)
    assert frames.wrap_angle_rad(frames.yaw_world_from_quat_hab(quat) - expected) == pytest.approx(
        0.0, abs=1e-12
    )


def test_yaw_quat_roundtrip() -> None:
    for yaw in np.linspace(-math.pi + 1e-9, math.pi - 1e-9, 37):
        quat = frames.quat_hab_from_yaw_world(float(yaw))
        assert np.linalg.norm(quat) == pytest.approx(1.0)
        assert frames.yaw_world_from_quat_hab(quat) == pytest.approx(yaw, abs=1e-12)
    # the sign of the quaternion does not matter
    quat = frames.quat_hab_from_yaw_world(0.7)
    assert frames.yaw_world_from_quat_hab([-q for q in quat]) == pytest.approx(0.7)


def test_intrinsics_reference_camera() -> None:
    K = frames.intrinsics_from_hfov(640, 480, 79.0)
    assert K[0, 0] == pytest.approx(388.2, abs=0.05)
    assert K[1, 1] == K[0, 0]
    assert (K[0, 2], K[1, 2]) == (319.5, 239.5)
    with pytest.raises(ValueError):
        frames.intrinsics_from_hfov(640, 480, 180.0)


@pytest.mark.parametrize(("yaw_rad", "pitch_rad"), [(0.0, 0.0), (1.0, 0.3), (-2.5, -0.5236), (math.pi, 0.0)])
def test_t_world_cam_from_pose(yaw_rad: float, pitch_rad: float) -> None:
    T = frames.T_world_cam_from_pose(np.array([1.0, 2.0, 0.5]), yaw_rad, pitch_rad, 0.88)
    R = T[:3, :3]
    assert np.allclose(R.T @ R, np.eye(3))
    assert np.linalg.det(R) == pytest.approx(1.0)
    forward = [
        math.cos(yaw_rad) * math.cos(pitch_rad),
        math.sin(yaw_rad) * math.cos(pitch_rad),
        math.sin(pitch_rad),
    ]
    assert R[:, 2] == pytest.approx(forward)
    assert R[2, 0] == pytest.approx(0.0)  # the camera's x (right) axis stays level
    assert T[:3, 3] == pytest.approx([1.0, 2.0, 1.38])
    assert T[3].tolist() == [0.0, 0.0, 0.0, 1.0]
    yaw_error_rad = frames.wrap_angle_rad(frames.yaw_from_T_world_cam(T) - yaw_rad)
    assert yaw_error_rad == pytest.approx(0.0, abs=1e-12)


def test_camera_down_axis_points_down_when_level() -> None:
    R = frames.R_world_cam_from_yaw_pitch(0.0, 0.0)
    assert R[:, 1] == pytest.approx([0.0, 0.0, -1.0])
    assert R[:, 0] == pytest.approx([0.0, -1.0, 0.0])  # facing +x, right is -y


@pytest.mark.parametrize(("width_px", "height_px"), [(5, 3), (641, 481)])
def test_pixel_rays_centre_ray_is_optical_axis(width_px: int, height_px: int) -> None:
    K = frames.intrinsics_from_hfov(width_px, height_px, 79.0)
    rays = frames.pixel_rays_cam(K, width_px, height_px)
    assert rays.shape == (width_px * height_px, 3)
    assert np.all(rays[:, 2] == 1.0)
    centre = (height_px // 2) * width_px + width_px // 2
    assert rays[centre].tolist() == [0.0, 0.0, 1.0]
    assert rays[0, 0] < 0 and rays[0, 1] < 0  # top-left pixel: left (-x) and up (-y)


def test_wrap_angle() -> None:
    assert frames.wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert frames.wrap_angle_rad(math.pi) == pytest.approx(-math.pi)
    assert frames.wrap_angle_rad(-0.25) == pytest.approx(-0.25)
