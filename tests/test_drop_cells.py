"""Drop cells: rays that went down through a floor's walking surface (a stairwell seen from above)."""

from __future__ import annotations

import math

import numpy as np
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.frames import T_world_cam_from_pose, intrinsics_from_hfov
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
from aerrnav.mapping3d.points import floor_crossings_xy

W, H = 64, 48


def _camera(pitch_deg: float = -30.0):
    K = intrinsics_from_hfov(W, H, 79.0)
    T = T_world_cam_from_pose(np.zeros(3), 0.0, math.radians(pitch_deg), 0.88)
    return K, T


def _rays_world(K, T):
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], -1) @ T[:3, :3].T
    return rays


def _floor_depth(K, T) -> np.ndarray:
    """Planar depth (m) of the plane z = 0 per pixel (0 where a ray does not go down)."""
    rays = _rays_world(K, T)
    return np.where(rays[..., 2] < 0, -T[2, 3] / np.minimum(rays[..., 2], -1e-9), 0.0).astype(np.float32)


def test_rays_through_a_hole_cross_where_the_floor_is_missing() -> None:
    K, T = _camera()
    rays = _rays_world(K, T)
    c = T[:3, 3]
    d_floor = np.where(rays[..., 2] < 0, -c[2] / np.minimum(rays[..., 2], -1e-9), 0.0)  # planar depth to z = 0
    hit_x = c[0] + d_floor * rays[..., 0]
    hole = (hit_x > 1.5) & (hit_x < 2.5)  # a 1 m strip of floor is missing: those rays see 3 m further down
    depth = np.where(rays[..., 2] < 0, d_floor, 0.0).astype(np.float32)
    depth[hole] = (d_floor * (c[2] + 3.0) / c[2])[hole]
    xy, no_return = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)
    assert len(xy) == int(hole.sum()) and not no_return.any()
    assert xy[:, 0].min() > 1.5 - 1e-6 and xy[:, 0].max() < 2.5 + 1e-6

    # No return (beyond the sensor's range) counts too; NaN is unknown and does not.
    depth[hole] = 0.0
    depth[0, :] = 4.9  # a far wall seen above the hole
    xy0, no_return0 = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)
    assert len(xy0) == int(hole.sum()) and no_return0.all()
    depth[hole] = np.nan
    assert len(floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)[0]) == 0


def test_no_return_beside_a_near_return_is_not_a_hole() -> None:
    """A wall closer than the sensor's minimum range also returns 0: pixels next to near returns are left out."""
    K, T = _camera()
    depth = np.zeros((H, W), np.float32)
    assert len(floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)[0]) == 0, "nothing seen past the floor: no evidence"
    depth[:2, :] = 4.9  # the top rows see a far wall: the view runs on past the floor
    depth[-2:, :] = _floor_depth(K, T)[-2:, :]  # the bottom rows see the floor in front of the hole
    depth[:, : W // 2] = 0.6  # a wall filling the left half, just beyond the minimum range
    xy, _ = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)
    assert len(xy) > 0 and (xy[:, 1] < 0).all(), "only the right half, away from the wall, counts"
    frame = GridFrame.centred(np.zeros(2), 10.0, 0.05)
    layers = FloorLayers(0, 0.0, frame, LayerConfig(), DoorConfig())
    layers.obstacle_counts[frame.ij_from_xy(np.array([[0.3, -1.0]]))[0][0], :] = 5  # a wall across x = 0.3 m
    xy_all, no_return = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)
    layers.add_drop_crossings(T[:2, 3], xy_all, no_return)
    assert not layers.drops.any(), "no-return rays that would have crossed a mapped wall are not counted"


def test_no_return_with_nothing_returned_below_is_not_a_hole() -> None:
    """An object nearer than the minimum range fills the bottom of the view (no return there
    either): the no-return rays above it are no evidence of a hole."""
    K, T = _camera()
    depth = np.zeros((H, W), np.float32)
    depth[:2, :] = 4.9  # a far wall above the near object
    assert len(floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)[0]) == 0
    xy, no_return = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12, need_return_below=False)
    assert len(xy) > 0 and no_return.all(), "the switch off: the old reading, a hole"
    depth[-2:, W // 2:] = _floor_depth(K, T)[-2:, W // 2:]  # the right half's bottom rows see the floor
    xy, _ = floor_crossings_xy(depth, K, T, 1, 0.0, 5.0, 0.12)
    assert len(xy) > 0 and (xy[:, 1] < 0).all(), "only columns with a return below count"


def test_drop_cells_block_paths_but_not_stairs() -> None:
    frame = GridFrame.centred(np.zeros(2), 10.0, 0.05)
    layers = FloorLayers(0, 0.0, frame, LayerConfig(), DoorConfig())
    xy = np.array([[2.0, 0.0]] * 3 + [[2.05, 0.0]] * 2)
    layers.add_drop_crossings(np.zeros(2), xy, np.zeros(len(xy), bool))
    i, j, _ = frame.ij_from_xy(np.array([[2.0, 0.0], [2.05, 0.0]]))
    assert layers.drops[i[0], j[0]] and not layers.drops[i[1], j[1]], "a cell needs min_drop_points rays"
    assert layers.blocked[i[0], j[0]] and layers.inflated[i[0], j[0]]
    layers.paint_stairs(layers.drops.copy())
    assert not layers.drops.any() and not layers.blocked[i[0], j[0]], "stairs found there take over"
