"""mapping3d/floor_gravity.py: the world's up from the level surfaces in view levels a pose's tilt."""

from __future__ import annotations

import numpy as np
import pytest
from aerrnav.mapping3d.damped_icp import plane_target, so3_exp
from aerrnav.mapping3d.floor_gravity import floor_up_cam, levelled_rotation
from aerrnav.mapping3d.rgbd_odometry import RgbdOdometry, RgbdOdometryConfig

from tests.planes import K, plane_depth

# A z-up world: a floor, a wall 6 m ahead (+y) and one 1 m to the left (-x); the ceiling 1.6 m up.
FLOOR = (np.array([0.0, 0.0, 1.0]), 0.0)
CEILING = (np.array([0.0, 0.0, -1.0]), -2.5)
WALLS = [(np.array([0.0, 1.0, 0.0]), 6.0), (np.array([-1.0, 0.0, 0.0]), 1.0)]
LEVEL_CAMERA = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])  # OpenCV camera, looking along +y


def camera_pose(tilt_deg: float = 0.0, heading_deg: float = 0.0) -> np.ndarray:
    """T_world_cam 0.9 m above the floor, turned by `heading_deg` about z and pitched down by `tilt_deg`."""
    T = np.eye(4)
    T[:3, :3] = (so3_exp(np.radians([0.0, 0.0, heading_deg])) @ LEVEL_CAMERA
                 @ so3_exp(np.radians([-tilt_deg, 0.0, 0.0])))
    T[:3, 3] = (0.0, 0.0, 0.9)
    return T


def up_in_camera(T_world_cam: np.ndarray) -> np.ndarray:
    return np.asarray(T_world_cam[2, :3])


def test_the_floor_gives_the_true_up_of_a_camera_whose_tilt_was_taken_wrong() -> None:
    T_true = camera_pose(tilt_deg=20.0)
    target = plane_target(plane_depth([FLOOR, CEILING, *WALLS], T_true), K)
    estimated = up_in_camera(camera_pose(tilt_deg=21.5))  # 1.5 degrees off
    up = floor_up_cam(target, estimated)
    assert up is not None
    assert np.degrees(np.arccos(np.clip(up @ up_in_camera(T_true), -1, 1))) < 0.01


def test_no_level_surface_below_no_up() -> None:
    T_true = camera_pose(tilt_deg=-10.0)  # looking up: walls and the ceiling, no floor
    target = plane_target(plane_depth([CEILING, *WALLS], T_true), K)
    assert floor_up_cam(target, up_in_camera(T_true)) is None


def test_levelled_rotation_turns_the_tilt_and_keeps_the_heading() -> None:
    T_true, T_tilted = camera_pose(tilt_deg=5.0, heading_deg=30.0), camera_pose(tilt_deg=7.0, heading_deg=30.0)
    R = levelled_rotation(T_tilted[:3, :3], up_in_camera(T_true))
    assert np.allclose(R, T_true[:3, :3], atol=1e-9)  # the pitch error was about the camera's level x axis
    half = levelled_rotation(T_tilted[:3, :3], up_in_camera(T_true), gain=0.5)
    assert np.allclose(half, camera_pose(tilt_deg=6.0, heading_deg=30.0)[:3, :3], atol=1e-9)


@pytest.mark.parametrize("floor_gravity", [True, False])
def test_odometry_levels_a_start_tilted_wrong(floor_gravity: bool) -> None:
    # A camera standing still and level; the tracker is told it starts pitched by 1 degree.
    T_true = camera_pose()
    depth = plane_depth([FLOOR, CEILING, *WALLS], T_true)
    rgb = np.full((*depth.shape, 3), 128, np.uint8)
    odometry = RgbdOdometry(RgbdOdometryConfig(floor_gravity=floor_gravity), camera_pose(tilt_deg=1.0))
    for _ in range(8):
        T = odometry.register(rgb, depth, K)
    tilt_deg = np.degrees(np.arccos(np.clip(up_in_camera(T) @ up_in_camera(T_true), -1, 1)))
    assert (tilt_deg < 0.01) if floor_gravity else (tilt_deg == pytest.approx(1.0, abs=0.05))
