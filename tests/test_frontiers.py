"""Frontier extraction (planning/frontiers.py): hand-built floors with known frontiers."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import UNKNOWN, FloorLayers, LayerConfig
from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.planning.frontiers import (
    FrontierConfig,
    fill_small_pockets,
    floor_frontiers,
    segment_geometry,
    stair_frontiers,
)

CELL_M = 0.05


def make_layers(n: int = 200, floor_id: int = 0) -> FloorLayers:
    return FloorLayers(floor_id=floor_id, z_m=0.0, frame=GridFrame((0.0, 0.0), CELL_M, (n, n)), config=LayerConfig(),
                       door_config=DoorConfig())


def walled_room(layers: FloorLayers, lo: int = 20, hi: int = 180) -> None:
    """Walls (obstacle cells) on the square ring i, j ∈ {lo, hi}."""
    o = layers.obstacle_counts
    o[lo: hi + 1, lo] = o[lo: hi + 1, hi] = 5
    o[lo, lo: hi + 1] = o[hi, lo: hi + 1] = 5


# ---------------------------------------------------------------- floor frontiers


def test_half_explored_room_has_one_frontier_on_the_boundary():
    layers = make_layers()
    walled_room(layers)
    layers.explored[21:100, 21:180] = True  # the room's lower half in i
    frontiers = floor_frontiers(layers)
    assert len(frontiers) == 1
    f = frontiers[0]
    # Inflation radius round(0.18/0.05) = 4 cells: cells j ≤ 24 and j ≥ 176 are inflated.
    assert set(np.unique(f.cells_ij[:, 0])) == {99}
    assert f.cells_ij[:, 1].min() == 25 and f.cells_ij[:, 1].max() == 175
    assert f.size_m == pytest.approx(151 * CELL_M)
    assert f.xy_m == pytest.approx((99.5 * CELL_M, 100.5 * CELL_M))  # the midpoint, cell (99, 100)
    assert (f.frontier_id, f.floor_id, f.kind, f.stair, f.direction) == (0, 0, "floor", None, None)
    i, j, _ = layers.frame.ij_from_xy(f.xy)
    assert layers.navigable[i[0], j[0]]


@pytest.mark.parametrize(("hole_cells", "expected"), [
    (10, 0),   # 0.5 m × 0.5 m = 0.25 m² < 1.5 m²: a pocket, ignored
    (24, 0),   # 1.2 m × 1.2 m = 1.44 m²
    (26, 1),   # 1.3 m × 1.3 m = 1.69 m² ≥ 1.5 m²: one ring-shaped frontier
])
def test_small_unknown_pockets_are_dropped(hole_cells, expected):
    layers = make_layers()
    walled_room(layers)
    layers.explored[21:180, 21:180] = True
    layers.explored[80: 80 + hole_cells, 80: 80 + hole_cells] = False
    assert len(floor_frontiers(layers)) == expected


@pytest.mark.parametrize(("side_cells", "min_length_m", "expected"), [
    (3, 0.4, 0),    # a 3 × 3 explored patch: its ring is ~0.15 m long
    (20, 0.4, 1),   # a 1 m × 1 m patch: one closed ring
    (20, 5.0, 0),   # ... shorter than a 5 m minimum
])
def test_short_segments_are_dropped(side_cells, min_length_m, expected):
    layers = make_layers()
    layers.explored[50: 50 + side_cells, 50: 50 + side_cells] = True  # in open unknown space, no obstacles
    frontiers = floor_frontiers(layers, FrontierConfig(min_length_m=min_length_m))
    assert len(frontiers) == expected


def test_two_openings_give_two_frontiers_in_cell_order_with_ids_from_first_id():
    layers = make_layers()
    walled_room(layers)
    layers.explored[21:180, 21:180] = True
    # Two openings in the wall at i = 180 and unknown space behind them.
    layers.obstacle_counts[180, 40:80] = 0
    layers.obstacle_counts[180, 120:170] = 0
    layers.explored[180, 40:80] = layers.explored[180, 120:170] = True
    frontiers = floor_frontiers(layers, first_id=7)
    assert [f.frontier_id for f in frontiers] == [7, 8]
    ij = [tuple(layers.frame.ij_from_xy(f.xy)[k][0] for k in range(2)) for f in frontiers]
    assert ij == sorted(ij)
    assert ij[0][1] < 80 <= 120 <= ij[1][1]
    again = floor_frontiers(layers, first_id=7)
    assert [f.xy_m for f in again] == [f.xy_m for f in frontiers]


def test_unexplored_floor_has_no_frontiers():
    assert floor_frontiers(make_layers()) == []


def test_frontiers_after_a_view_sweep_touch_unknown_and_are_navigable():
    layers = make_layers()
    walled_room(layers)
    layers.obstacle_counts[100, 20:90] = 5  # an inner wall
    layers.sweep_view(np.array([5.0, 7.0]), -math.pi / 2, math.radians(79.0))
    frontiers = floor_frontiers(layers)
    assert frontiers
    unknown = layers.visibility == UNKNOWN
    nav = layers.navigable
    for f in frontiers:
        i, j = f.cells_ij[:, 0], f.cells_ij[:, 1]
        assert nav[i, j].all()
        near = unknown[i + 1, j] | unknown[i - 1, j] | unknown[i, j + 1] | unknown[i, j - 1]
        assert near.all()
        ti, tj, _ = layers.frame.ij_from_xy(f.xy)
        assert any((f.cells_ij == [ti[0], tj[0]]).all(axis=1))


# ---------------------------------------------------------------- pieces


@pytest.mark.parametrize(("cells", "length", "mid"), [
    ([(0, j) for j in range(9)], 9.0, (0, 4)),                                   # straight run
    ([(k, k) for k in range(5)], 4 * math.sqrt(2) + 1, (2, 2)),                   # diagonal run
    ([(0, j) for j in range(5)] + [(i, 4) for i in range(1, 5)], 7 + math.sqrt(2), (0, 4)),  # L (cuts its corner)
])
def test_segment_length_and_midpoint(cells, length, mid):
    cells_ij = np.array(cells, np.int64)
    labels, mids, lengths = segment_geometry(cells_ij)
    assert labels.tolist() == [0] * len(cells)
    assert lengths[0] == pytest.approx(length)
    assert tuple(cells_ij[mids[0]]) == mid


def test_segment_geometry_separates_components_in_given_order():
    cells = np.array([(0, 0), (0, 1), (5, 5), (5, 6), (5, 7)], np.int64)
    labels, mids, lengths = segment_geometry(cells)
    assert labels.tolist() == [0, 0, 1, 1, 1]
    assert lengths.tolist() == pytest.approx([2.0, 3.0])
    assert tuple(cells[mids[1]]) == (5, 6)


def test_fill_small_pockets_keeps_regions_touching_the_edge():
    unknown = np.zeros((10, 10), bool)
    unknown[0:2, 0:2] = True   # 4 cells on the edge: kept
    unknown[5:7, 5:7] = True   # 4 enclosed cells: filled
    out = fill_small_pockets(unknown, 10)
    assert out[0:2, 0:2].all() and not out[5:7, 5:7].any()
    assert unknown[5:7, 5:7].all()  # input untouched


# ---------------------------------------------------------------- stair frontiers


def stair(confidence: float = 0.9, top: tuple[float, float, float] | None = (3.0, 4.0, 2.8)) -> StairDetection:
    return StairDetection(
        lower_floor_id=0, upper_floor_id=1, footprint_xy_m=np.array([[1.0, 2.5], [2.0, 2.5], [2.0, 4.0], [1.0, 4.0]]),
        cells_ij=np.zeros((0, 2), np.int64), bottom_entry_xyz_m=(1.0, 2.0, 0.0), top_entry_xyz_m=top,
        bottom_yaw_rad=math.pi / 2, top_yaw_rad=math.pi / 2, rise_m=0.175, run_m=0.28, n_treads=16,
        z_range_m=(0.175, 2.625), confidence=confidence)


@pytest.mark.parametrize(("floor_id", "top", "expected"), [
    (0, (3.0, 4.0, 2.8), [((1.0, 2.0), "up")]),
    (1, (3.0, 4.0, 2.8), [((3.0, 4.0), "down")]),
    (1, None, []),          # the top end was not seen
    (2, (3.0, 4.0, 2.8), []),  # not a floor this staircase joins
])
def test_stair_entry_becomes_a_stair_frontier(floor_id, top, expected):
    s = stair(top=top)
    frontiers = stair_frontiers([s], floor_id)
    assert [(f.xy_m, f.direction) for f in frontiers] == expected
    for f in frontiers:
        assert (f.kind, f.floor_id, f.stair, f.size_m, f.cells_ij.shape) == ("stair", floor_id, s, 0.0, (0, 2))


def test_stair_frontiers_order_and_confidence_filter():
    weak, strong = stair(confidence=0.3), stair(confidence=0.8)
    frontiers = stair_frontiers([weak, strong], 0, first_id=4)
    assert [f.stair for f in frontiers] == [strong, weak]
    assert [f.frontier_id for f in frontiers] == [4, 5]
    assert [f.stair for f in stair_frontiers([weak, strong], 0, FrontierConfig(min_stair_confidence=0.5))] == [strong]
