"""The bilateral filter on inverse depth (mapping3d/depth_filter.py)."""

from __future__ import annotations

import numpy as np
import pytest
from aerrnav.datasets.depth_noise import DepthNoise, noisy_depth
from aerrnav.mapping3d.depth_filter import bilateral_inverse_depth


def step_wall(height_px: int = 120, width_px: int = 160) -> np.ndarray:
    """A wall at 2 m on the left half and at 3 m on the right half (m)."""
    depth = np.full((height_px, width_px), 2.0, dtype=np.float32)
    depth[:, width_px // 2:] = 3.0
    return depth


def test_noise_on_a_plane_shrinks_and_the_edge_stays() -> None:
    truth = step_wall()
    noisy = noisy_depth(truth, DepthNoise(enabled=True, edge_hole_probability=0.0), np.random.default_rng(0))
    smooth = bilateral_inverse_depth(noisy, 5, 0.01, 2.0)
    inner = (slice(4, -4), slice(4, 76))
    assert np.abs(smooth - truth)[inner].std() < 0.5 * np.abs(noisy - truth)[inner].std()
    # the step is not blurred: every pixel stays within 5 cm of its own side's depth
    assert np.abs(smooth - truth)[4:-4].max() < 0.05


def test_invalid_pixels_stay_invalid_and_do_not_bleed() -> None:
    depth = step_wall()
    depth[50:60, 30:40] = 0.0
    depth[10, 10] = np.nan
    smooth = bilateral_inverse_depth(depth, 5, 0.01, 2.0)
    assert (smooth[50:60, 30:40] == 0).all() and smooth[10, 10] == 0
    valid = depth > 0
    assert np.abs(smooth - depth)[valid].max() < 1e-3  # exact planes and their neighbours are unchanged


def test_a_wrong_shape_is_refused() -> None:
    with pytest.raises(ValueError, match="depth_m"):
        bilateral_inverse_depth(np.ones((4, 4, 3)), 5, 0.01, 2.0)


def test_a_floor_running_out_of_the_image_keeps_its_depth_at_the_border() -> None:
    # A floor's inverse depth rises linearly towards the bottom row; OpenCV's even reflection
    # folds that ramp at the border, and the bottom rows came out centimetres too far.
    from tests.planes import ROOM, plane_depth

    floor = plane_depth([ROOM[0]], np.eye(4))
    smooth = bilateral_inverse_depth(floor, 7, 0.02, 3.0)
    valid = floor > 0
    assert np.abs(smooth - floor)[valid].max() < 1e-4
