"""The ground under a walking camera (mapping3d/ground_heights.py): up-facing surfaces filed on a
grid, the camera's height above them, and the rise the odometry's prior takes from them."""

from __future__ import annotations

import numpy as np
import pytest
from aerrnav.mapping3d.ground_heights import GroundHeights, rise_to_ground_m

UP = np.array([0.0, 0.0, 1.0])


def _patch(x0: float, x1: float, z: float, normal: np.ndarray = UP, n: int = 40) -> tuple[np.ndarray, np.ndarray]:
    """Points of a horizontal patch x in [x0, x1), y in [-0.5, 0.5), at height z (world m)."""
    x, y = np.meshgrid(np.linspace(x0, x1, n, endpoint=False), np.linspace(-0.5, 0.5, n, endpoint=False))
    points = np.stack([x.ravel(), y.ravel(), np.full(x.size, z)], axis=1)
    return points, np.repeat(normal[None], len(points), axis=0)


def test_up_facing_surfaces_below_the_camera_are_filed_and_the_rest_is_not() -> None:
    ground = GroundHeights(cell_m=0.1)
    floor, up = _patch(0.0, 1.0, 0.0)
    ceiling, down = _patch(0.0, 1.0, 2.5, -UP)  # faces down, above the camera: not ground
    wall = np.array([[2.0, 0.0, 0.5]])
    ground.add_frame(np.vstack([floor, ceiling, wall]), np.vstack([up, down, [[1.0, 0.0, 0.0]]]), np.array([0, 0, 0.9]))
    assert ground.height_at(np.array([0.55, 0.05])) == pytest.approx(0.0)
    assert ground.height_at(np.array([2.0, 0.0])) is None  # the wall's point faces sideways
    ground.add_frame(*_patch(0.0, 1.0, 0.18), np.array([0.0, 0.0, 0.9]))  # seen again, higher: the latest holds
    assert ground.height_at(np.array([0.55, 0.05])) == pytest.approx(0.18)


def test_the_camera_height_is_the_median_over_frames_standing_on_seen_ground() -> None:
    ground = GroundHeights(cell_m=0.1, min_samples=3)
    ground.add_frame(*_patch(0.0, 2.0, 0.0), np.array([-1.0, 0.0, 0.88]))  # standing off the patch: no sample
    assert ground.camera_height_m() is None and ground.camera_heights_m == []
    for z in (0.88, 0.87, 1.5):  # one wrong pose among them
        ground.add_frame(np.zeros((0, 3)), np.zeros((0, 3)), np.array([0.5, 0.0, z]))
    assert ground.camera_height_m() == pytest.approx(0.88)


def test_the_rise_puts_the_camera_at_its_height_above_the_tread_ahead() -> None:
    ground = GroundHeights(cell_m=0.1, min_samples=1)
    ground.add_frame(*_patch(0.0, 0.5, 0.0), np.array([-1.0, 0.0, 0.88]))
    ground.add_frame(*_patch(0.5, 0.8, 0.18), np.array([-1.0, 0.0, 0.88]))  # a tread, seen from the floor
    ground.add_frame(np.zeros((0, 3)), np.zeros((0, 3)), np.array([0.25, 0.0, 0.88]))  # standing on the floor
    assert rise_to_ground_m(ground, np.array([0.6, 0.0, 0.88]), 0.25) == pytest.approx(0.18)  # onto the tread
    assert rise_to_ground_m(ground, np.array([0.25, 0.0, 0.88]), 0.25) == pytest.approx(0.0)
    assert rise_to_ground_m(ground, np.array([3.0, 0.0, 0.88]), 0.25) == 0.0  # never seen: level
    assert rise_to_ground_m(ground, np.array([0.6, 0.0, 3.5]), 0.25) == 0.0  # 2.7 m: no step; not the ground
