"""Stairs the detector saw: the foot of a flight is where its highest stair points are lowest; a box seen once
is no sighting."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.stair_sightings import StairSightingConfig, StairSightings

W, H, F = 160, 120, 80.0
K = np.array([[F, 0, W / 2], [0, F, H / 2], [0, 0, 1]])
# Camera 0.88 m up looking along world +x: camera x → −y, camera y → −z, camera z → +x.
T_WORLD_CAM = np.array([[0, 0, 1, 0], [-1, 0, 0, 0], [0, -1, 0, 0.88], [0, 0, 0, 1]], float)


def _side_face(wall_x_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a wall at x = wall_x_m and the mask of a flight's side face on it, whose top edge
    rises from 0.2 m at y = −1 m to 1.2 m at y = +1 m (the foot at y = −1)."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    y = -(u - W / 2) / F * wall_x_m
    z = 0.88 - (v - H / 2) / F * wall_x_m
    depth = np.full((H, W), wall_x_m, np.float32)
    mask = (np.abs(y) <= 1.0) & (z >= 0.0) & (z <= 0.2 + 0.5 * (y + 1.0))
    return depth, mask


def test_the_goal_is_the_foot_of_the_flight() -> None:
    depth, mask = _side_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1))
    for _ in range(2):  # two frames
        assert sightings.add(mask, depth, K, T_WORLD_CAM, floor_id=0, floor_z_m=0.0) > 0
    goal = sightings.goal(0)
    assert goal is not None and not goal.going_down
    assert goal.xy_m[0] == pytest.approx(2.0, abs=0.25) and goal.xy_m[1] == pytest.approx(-1.0, abs=0.3)


def test_the_goal_below_the_floor_is_the_head_of_the_flight() -> None:
    depth, mask = _side_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1))
    for _ in range(2):
        assert sightings.add(mask, depth, K, T_WORLD_CAM, floor_id=0, floor_z_m=1.3) > 0  # the face is below this floor
    goal = sightings.goal(0)
    assert goal is not None and goal.going_down
    assert goal.xy_m[1] == pytest.approx(1.0, abs=0.3)  # the highest treads: the head


def test_visited_and_avoided_places_are_skipped_and_visits_capped() -> None:
    depth, mask = _side_face()
    config = StairSightingConfig(stride_px=1, max_visits=2)
    sightings = StairSightings(config)
    for _ in range(2):
        sightings.add(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    first = sightings.goal(0)
    assert first is not None
    assert sightings.goal(0, avoid_xy_m=[first.xy_m]) != first
    sightings.mark_visited(0, first.xy_m)
    second = sightings.goal(0)
    assert second is not None and math.dist(second.xy_m, first.xy_m) >= config.visited_radius_m
    sightings.mark_visited(0, second.xy_m)
    assert sightings.goal(0) is None  # max_visits reached
    assert sightings.goal(1) is None  # another floor saw nothing


def test_a_box_seen_once_is_no_sighting_nor_railing() -> None:
    """A hallucinated stairs or railing box is reported in one frame; a flight in view, in many."""
    depth, mask = _side_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1, min_cell_detections=2))
    sightings.add(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    sightings.add_railing(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    assert sightings.goal(0) is None and len(sightings.cells_xy(0)) == 0 and len(sightings.railing_xy(0)) == 0
    sightings.add(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    sightings.add_railing(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    assert sightings.goal(0) is not None and len(sightings.cells_xy(0)) > 0 and len(sightings.railing_xy(0)) > 0


def test_points_on_the_floor_or_a_storey_away_do_not_count() -> None:
    depth, mask = _side_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1))
    assert sightings.add(mask, depth, K, T_WORLD_CAM, 0, floor_z_m=5.0) == 0  # more than a storey above the face
    assert sightings.goal(0) is None
    flat = np.zeros((H, W), bool)
    assert sightings.add(flat, depth, K, T_WORLD_CAM, 0, 0.0) == 0


def _rail_face(wall_x_m: float = 2.0) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a wall at x = wall_x_m and the mask of a 1 m high guard rail on it, y in [−1, 1] m."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    y = -(u - W / 2) / F * wall_x_m
    z = 0.88 - (v - H / 2) / F * wall_x_m
    return np.full((H, W), wall_x_m, np.float32), (np.abs(y) <= 1.0) & (z >= 0.0) & (z <= 1.0)


def test_railing_cells_on_this_floor_are_kept_a_storey_up_not() -> None:
    depth, mask = _rail_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1))
    for _ in range(2):
        assert sightings.add_railing(mask, depth, K, T_WORLD_CAM, 0, floor_z_m=0.0) > 0
    xy = sightings.railing_xy(0)
    assert len(xy) >= 4 and np.all(np.abs(xy[:, 0] - 2.0) <= 0.25) and np.all(np.abs(xy[:, 1]) <= 1.25)
    assert sightings.goal(0) is None, "a railing is no stair sighting"
    assert sightings.add_railing(mask, depth, K, T_WORLD_CAM, 1, floor_z_m=-3.0) == 0  # the floor above's railing
    assert len(sightings.railing_xy(1)) == 0


def test_railing_cells_near_a_known_flight_are_left_out() -> None:
    depth, mask = _rail_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1))
    for _ in range(2):
        sightings.add_railing(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    assert len(sightings.railing_xy(0, avoid_xy_m=[(2.0, 0.0)], avoid_radius_m=2.5)) == 0
    kept = sightings.railing_xy(0, avoid_xy_m=[(2.0, 0.0)], avoid_radius_m=0.5)
    assert 0 < len(kept) < len(sightings.railing_xy(0))
    assert np.all(np.hypot(kept[:, 0] - 2.0, kept[:, 1]) > 0.5)


def test_one_frame_is_back_projected_once_for_stairs_and_railings(monkeypatch) -> None:
    import aerrnav.agent.stair_sightings as module

    calls = []
    real = module.backproject_depth
    monkeypatch.setattr(module, "backproject_depth", lambda *a: calls.append(1) or real(*a))
    depth, mask = _rail_face()
    sightings = StairSightings(StairSightingConfig(stride_px=1, min_cell_detections=1))
    sightings.add(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    sightings.add_railing(mask, depth, K, T_WORLD_CAM, 0, 0.0)
    assert len(calls) == 1
    moved = T_WORLD_CAM.copy()
    moved[0, 3] = 1.0
    sightings.add_railing(mask, depth, K, moved, 0, 0.0)  # the same buffer, another pose: a new frame
    assert len(calls) == 2 and np.all(np.abs(sightings.railing_xy(0)[:, 0] - 2.5) <= 0.75)


def test_the_stairwell_of_a_sighting_is_the_unknown_joined_to_it() -> None:
    """A 2 m x 3 m block left unknown inside a seen room, stair pixels on its side: the frontier at its far
    end is on the stairwell's edge; one at a separate unknown pocket 3 m off is not."""
    from aerrnav.agent.stair_search import stairwell_mask

    from tests.agent_support import empty_layers

    layers = empty_layers((200, 200))
    layers.explored[:, :] = True
    layers.explored[60:100, 60:120] = False  # the stairwell: x 3-5 m, y 3-6 m
    layers.explored[60:70, 160:170] = False  # another pocket: x 3-3.5 m, y 8-8.5 m
    side = np.array([[2.9, 4.0], [2.9, 5.0]])  # stair pixels on the block's side face
    well = stairwell_mask(layers, side, radius_m=1.0)
    ij = lambda x, y: tuple(int(v[0]) for v in layers.frame.ij_from_xy(np.array([[x, y]]))[:2])  # noqa: E731
    assert well[ij(4.0, 6.1)] and well[ij(5.1, 4.0)]  # the far end and the other side: on its edge
    assert not well[ij(3.2, 8.2)] and not well[ij(1.0, 1.0)]
