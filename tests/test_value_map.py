"""The value map M_val and V(f) (planning/value_map.py): hand-computed fusions and scores."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.planning.value_map import (
    ValueMapConfig,
    cone_confidence,
    distance_score,
    frontier_semantic_score,
    frontier_semantic_scores,
    frontier_value,
    fuse_values,
    update_value_map,
)

HFOV = math.radians(79.0)


@pytest.mark.parametrize(("theta", "expected"), [
    (0.0, 1.0),                                          # on the optical axis
    (HFOV / 2, 0.25),                                    # at the edge of the view
    (-HFOV / 2, 0.25),
    (HFOV / 4, 0.25 + 0.75 * math.cos(math.pi / 4) ** 2),  # halfway: 0.625
    (HFOV / 2 + 0.01, 0.0),                              # outside the view
])
def test_cone_confidence(theta, expected):
    assert float(cone_confidence(theta, HFOV)) == pytest.approx(expected)


@pytest.mark.parametrize(("v0", "c0", "s", "c1", "mode", "v", "c"), [
    (0.0, 0.0, 0.8, 1.0, "vlfm", 0.8, 1.0),                       # first observation
    (0.2, 1.0, 0.8, 0.25, "vlfm", 0.4 / 1.25, 1.0625 / 1.25),     # (1·0.2 + 0.25·0.8)/1.25, (1 + 0.0625)/1.25
    (0.2, 1.0, 0.8, 0.25, "sum", 0.4 / 1.25, 1.25),
    (0.5, 0.0, 0.9, 0.0, "vlfm", 0.5, 0.0),                       # nothing seen: unchanged
])
def test_fuse_values(v0, c0, s, c1, mode, v, c):
    value, confidence = fuse_values(np.array([v0]), np.array([c0]), s, np.array([c1]), mode)
    assert value[0] == pytest.approx(v)
    assert confidence[0] == pytest.approx(c)


def test_two_observations_fuse_to_the_hand_computed_weighted_average():
    frame = GridFrame((0.0, 0.0), 1.0, (5, 5))
    camera = np.array([0.5, 2.5])  # centre of cell (0, 2)
    hfov = math.radians(90.0)
    mask = np.zeros((5, 5), bool)
    mask[3, 2] = mask[2, 4] = True  # cell centres (3.5, 2.5): bearing 0°; (2.5, 4.5): bearing 45°
    value = np.zeros((5, 5), np.float32)
    confidence = np.zeros((5, 5), np.float32)
    v1, c1 = update_value_map(value, confidence, frame, camera, 0.0, hfov, 0.6, mask)
    assert (v1[3, 2], c1[3, 2]) == pytest.approx((0.6, 1.0))
    assert (v1[2, 4], c1[2, 4]) == pytest.approx((0.6, 0.25))
    v2, c2 = update_value_map(v1, c1, frame, camera, math.pi / 4, hfov, 0.2, mask)
    # (3, 2) now at the edge (c = 0.25), (2, 4) on the axis (c = 1).
    assert v2[3, 2] == pytest.approx((1.0 * 0.6 + 0.25 * 0.2) / 1.25)  # 0.52
    assert v2[2, 4] == pytest.approx((0.25 * 0.6 + 1.0 * 0.2) / 1.25)  # 0.28
    assert c2[3, 2] == pytest.approx(0.85) and c2[2, 4] == pytest.approx(0.85)
    assert np.count_nonzero(c2) == 2 and not value.any() and not confidence.any()  # inputs untouched
    assert v2.dtype == np.float32


def test_cells_in_the_mask_but_outside_the_fov_are_left_alone():
    frame = GridFrame((0.0, 0.0), 1.0, (5, 5))
    mask = np.zeros((5, 5), bool)
    mask[0, 0] = True  # behind the camera
    v, c = update_value_map(np.zeros((5, 5), np.float32), np.zeros((5, 5), np.float32), frame,
                            np.array([2.5, 2.5]), 0.0, HFOV, 0.7, mask)
    assert not v.any() and not c.any()


def disk_layers(inside: float, outside: float) -> tuple[np.ndarray, GridFrame, np.ndarray]:
    frame = GridFrame((0.0, 0.0), 0.05, (60, 60))
    xy = frame.xy_from_ij(30, 30)
    centres = frame.xy_from_ij(*np.meshgrid(np.arange(60), np.arange(60), indexing="ij"))
    r = np.hypot(centres[..., 0] - xy[0], centres[..., 1] - xy[1])
    return np.where(r <= 0.5, inside, outside).astype(np.float32), frame, xy


def test_semantic_score_is_the_median_within_half_a_metre():
    value, frame, xy = disk_layers(0.3, 0.9)
    assert frontier_semantic_score(value, frame, xy) == pytest.approx(0.3)
    assert frontier_semantic_score(value, frame, xy, radius_m=2.0) == pytest.approx(0.9)  # most cells are outside


def test_semantic_score_with_confidence_counts_observed_cells_only():
    frame = GridFrame((0.0, 0.0), 0.05, (60, 60))
    xy = frame.xy_from_ij(30, 30)
    value = np.zeros((60, 60), np.float32)
    confidence = np.zeros((60, 60), np.float32)
    value[:26] = 0.8  # the observed side ends 4 cells (0.2 m) short of the point: a minority of the disk
    confidence[:26] = 1.0
    assert frontier_semantic_score(value, frame, xy) == pytest.approx(0.0)
    assert frontier_semantic_score(value, frame, xy, confidence=confidence) == pytest.approx(0.8)
    assert frontier_semantic_score(value, frame, xy, confidence=np.zeros_like(confidence)) == 0.0
    scores = frontier_semantic_scores(value, confidence, frame, np.array([xy, frame.xy_from_ij(5, 5)]), ValueMapConfig())
    assert scores.tolist() == pytest.approx([0.8, 0.8])


@pytest.mark.parametrize(("d", "expected"), [(0.0, 1.0), (5.0, 0.5), (10.0, 0.0), (15.0, 0.0), (math.inf, 0.0)])
def test_distance_score(d, expected):
    assert float(distance_score(d, 10.0)) == pytest.approx(expected)


@pytest.mark.parametrize(("s_sem", "d", "w_sem", "w_dist", "expected"), [
    (0.5, 5.0, 0.7, 0.3, 0.7 * 0.5 + 0.3 * 0.5),
    (1.0, 0.0, 1.0, 0.0, 1.0),
    (0.0, 2.0, 0.0, 1.0, 0.8),
    (0.4, math.inf, 0.5, 0.5, 0.2),
])
def test_frontier_value(s_sem, d, w_sem, w_dist, expected):
    assert float(frontier_value(s_sem, d, 10.0, w_sem, w_dist)) == pytest.approx(expected)


def test_fusing_a_view_window_in_place_equals_fusing_the_whole_grid_mask():
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
    from aerrnav.planning.information import fov_cells, fov_window
    from aerrnav.planning.value_map import fuse_frame_in_place

    layers = FloorLayers(0, 0.0, GridFrame((0.0, 0.0), 0.1, (120, 120)), LayerConfig(), DoorConfig())
    layers.obstacle_counts[60:64, 80:90] = 10  # a box in view casts a shadow
    camera, yaw, hfov = np.array([6.0, 6.0]), 0.3, math.radians(79.0)
    rng = np.random.default_rng(0)
    value = rng.random((120, 120)).astype(np.float32)
    confidence = rng.random((120, 120)).astype(np.float32)
    whole_v, whole_c = update_value_map(value, confidence, layers.frame, camera, yaw, hfov, 0.7,
                                        fov_cells(layers, camera, yaw, hfov, 3.0))
    window, origin = fov_window(layers.obstacle, layers.frame, camera, yaw, hfov, 3.0)
    assert window.shape[0] < 120 and origin != (0, 0)
    n = fuse_frame_in_place(value, confidence, layers.frame, camera, yaw, hfov, 0.7, window, origin)
    assert n == int(window.sum()) > 0
    np.testing.assert_array_equal(value, whole_v)
    np.testing.assert_array_equal(confidence, whole_c)
