"""Geodesic fields and grid paths (planning/paths.py): hand-computed lengths, exactness of the
windowed search, snapping, swept-disc checks, timings."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
from aerrnav.planning.paths import (
    distance_field,
    free_run_m,
    nearest_reachable,
    nearest_traversable,
    obstacle_distance_m,
    path_from_field,
    path_length_m,
    shortest_path,
    swept_free,
    traversable_mask,
)

CELL = 0.05
SQ2 = math.sqrt(2.0)


def frame_of(n: int) -> GridFrame:
    return GridFrame((0.0, 0.0), CELL, (n, n))


def wall_grid(n: int = 100, wall_i: int | None = None, gap: tuple[int, int] | None = None) -> np.ndarray:
    """Traversable n × n grid with an optional one-cell wall at row i = wall_i, open on j in [gap)."""
    trav = np.ones((n, n), bool)
    if wall_i is not None:
        trav[wall_i, :] = False
        if gap is not None:
            trav[wall_i, gap[0] : gap[1]] = True
    return trav


def xy(frame: GridFrame, i: int, j: int) -> np.ndarray:
    return frame.xy_from_ij(i, j)


# Hand-computed octile lengths (cells). Through the door: (20,20) → (49,70) is 21 straight +
# 29 diagonal steps; two straight steps across the wall cell (50,70) (a diagonal into it would
# cut the wall's corner); (51,70) → (80,20) again 21 + 29·√2.
CASES = [
    ("open straight", None, None, (20, 20), (80, 20), 60.0),
    ("open diagonal", None, None, (20, 20), (60, 60), 40 * SQ2),
    ("open octile", None, None, (10, 10), (40, 90), 30 * SQ2 + 50),
    ("wall with door gap", 50, (70, 80), (20, 20), (80, 20), 44 + 58 * SQ2),
    ("door at the near end", 50, (15, 25), (20, 20), (80, 20), 60.0),
    ("closed wall", 50, None, (20, 20), (80, 20), math.inf),
]


@pytest.mark.parametrize(("name", "wall_i", "gap", "s", "g", "cells"), CASES, ids=[c[0] for c in CASES])
def test_hand_computed_lengths(name, wall_i, gap, s, g, cells):
    f = frame_of(100)
    trav = wall_grid(100, wall_i, gap)
    field = distance_field(trav, f, xy(f, *s))
    d = field.dist_m[g]
    path = shortest_path(trav, f, xy(f, *s), xy(f, *g))
    if math.isinf(cells):
        assert np.isinf(d)
        assert path is None
        assert path_from_field(field, f, xy(f, *g)) is None
        return
    expected_m = cells * CELL
    assert abs(d - expected_m) <= CELL  # within one cell (here: exact up to float error)
    assert d == pytest.approx(expected_m, abs=1e-9)
    assert path is not None
    assert path_length_m(path) == pytest.approx(d, abs=1e-9)
    np.testing.assert_allclose(path[0], xy(f, *s))
    np.testing.assert_allclose(path[-1], xy(f, *g))


def assert_valid_grid_path(trav: np.ndarray, f: GridFrame, path: np.ndarray) -> None:
    i, j, inside = f.ij_from_xy(path)
    assert inside.all()
    assert trav[i, j].all()
    di, dj = np.diff(i), np.diff(j)
    assert (np.maximum(abs(di), abs(dj)) == 1).all()  # 8-neighbour steps
    diag = (di != 0) & (dj != 0)
    # no corner cutting: both cells beside a diagonal step are traversable
    assert trav[i[:-1][diag] + di[diag], j[:-1][diag]].all()
    assert trav[i[:-1][diag], j[:-1][diag] + dj[diag]].all()


def random_blocks(rng: np.random.Generator, n: int, density: float, size: int) -> np.ndarray:
    seeds = (rng.random((n, n)) < density).astype(np.uint8)
    return cv2.dilate(seeds, np.ones((size, size), np.uint8)) == 0


def test_windowed_search_matches_full_field():
    """The start/goal window with its exit bound gives exactly the full Dijkstra result."""
    rng = np.random.default_rng(3)
    f = frame_of(160)
    checked = 0
    for _ in range(12):
        trav = random_blocks(rng, 160, 0.006, 13)
        cells = np.argwhere(trav)
        for _ in range(4):
            s, g = cells[rng.integers(len(cells))], cells[rng.integers(len(cells))]
            full = distance_field(trav, f, xy(f, *s)).dist_m[tuple(g)]
            path = shortest_path(trav, f, xy(f, *s), xy(f, *g), margin_m=0.3)
            if np.isinf(full):
                assert path is None
            else:
                assert path is not None
                assert path_length_m(path) == pytest.approx(full, abs=1e-9)
                assert_valid_grid_path(trav, f, path)
            checked += 1
    assert checked == 48


def test_max_m_window_agrees_inside_and_is_inf_beyond():
    f = frame_of(120)
    trav = wall_grid(120, 60, (90, 100))
    src = xy(f, 30, 30)
    full = distance_field(trav, f, src).dist_m
    near = distance_field(trav, f, src, max_m=1.5).dist_m
    inside = full <= 1.5
    np.testing.assert_allclose(near[inside], full[inside])
    assert np.isinf(near[~inside]).all()


def test_source_off_traversable_gives_all_inf():
    f = frame_of(50)
    trav = wall_grid(50, 25)
    field = distance_field(trav, f, xy(f, 25, 10))
    assert np.isinf(field.dist_m).all()
    assert (field.predecessor == -1).all()


def test_nearest_reachable_skips_a_pocket_behind_the_object():
    """An object (rows 30–33) against a wall (row 40): the cells between them are traversable
    but closed off; the reachable cell nearest the object's back is in front of it."""
    f = frame_of(60)
    trav = np.ones((60, 60), bool)
    trav[30:34, 10:50] = False  # the object
    trav[40, :] = False  # the wall behind it
    trav[34:40, [9, 50]] = False  # the pocket's ends
    back = xy(f, 34, 30)  # a point on the object's back face
    assert nearest_traversable(trav, f, back, 1.0) is not None  # the pocket
    got = nearest_reachable(trav, f, xy(f, 5, 5), back, 1.0)
    assert got is not None
    i, _, _ = f.ij_from_xy(got[None])
    assert i[0] < 30  # in front, where the start is
    assert nearest_reachable(trav, f, xy(f, 5, 5), back, 0.1) is None  # nothing reachable that near
    assert nearest_reachable(trav, f, xy(f, 36, 30), back, 1.0) is not None  # from inside the pocket: the pocket


def test_snapping_and_nearest_traversable():
    f = frame_of(60)
    trav = np.zeros((60, 60), bool)
    trav[:, 30:] = True
    p = np.array([1.025, 1.42])  # in cell (20, 28): two cells beside the free half
    got = nearest_traversable(trav, f, p, 0.3)
    np.testing.assert_allclose(got, xy(f, 20, 30))
    assert nearest_traversable(trav, f, p, 0.05) is None
    assert shortest_path(trav, f, p, xy(f, 50, 50)) is None
    path = shortest_path(trav, f, p, xy(f, 50, 50), snap_m=0.3)
    assert path is not None
    np.testing.assert_allclose(path[0], xy(f, 20, 30))
    assert len(shortest_path(trav, f, xy(f, 5, 40), xy(f, 5, 40))) == 1


def make_layers(n: int = 100) -> FloorLayers:
    return FloorLayers(floor_id=0, z_m=0.0, frame=frame_of(n), config=LayerConfig(), door_config=DoorConfig())


def test_traversable_mask_unknown_and_margin():
    layers = make_layers(100)
    counts = np.zeros((100, 100), np.int32)
    counts[50, 50] = 3
    layers.obstacle_counts = counts
    layers.explored[:, :60] = True
    known = traversable_mask(layers, allow_unknown=False)
    optimistic = traversable_mask(layers, allow_unknown=True)
    assert not known[:, 60:].any() and optimistic[:, 60:].any()
    assert not optimistic[50, 50] and not optimistic[50, 54]  # inflated by 0.18 m = 4 cells
    assert optimistic[50, 55]
    wider = traversable_mask(layers, allow_unknown=True, margin_m=0.1)
    assert not wider[50, 55] and wider[50, 56]  # free only where the centre distance > 0.18 + 0.1 m
    layers.stairs[0, 99] = True
    assert traversable_mask(layers, allow_unknown=False)[0, 99]


def test_a_flight_is_no_way_through_when_stairs_are_off():
    layers = make_layers(100)
    layers.explored[:] = True
    layers.stairs[40:60, :] = True  # a flight across the floor: the only way from row 30 to row 70
    start, goal = np.array([30.5, 50.5]) * CELL, np.array([70.5, 50.5]) * CELL
    assert shortest_path(traversable_mask(layers, allow_unknown=False), layers.frame, start, goal) is not None
    off = traversable_mask(layers, allow_unknown=False, stairs=False)
    # A flight counts as an obstacle, inflated by the body radius (0.18 m = 4 cells) on each side.
    assert not off[36:64].any() and off[:36].all() and off[64:].all()
    assert shortest_path(off, layers.frame, start, goal) is None


def test_path_length():
    assert path_length_m(np.zeros((0, 2))) == 0.0
    assert path_length_m(np.array([[0.0, 0.0]])) == 0.0
    assert path_length_m(np.array([[0.0, 0.0], [3.0, 4.0], [3.0, 5.0]])) == pytest.approx(6.0)


# ---------------------------------------------------------------- swept disc


SWEPT_CASES = [
    # (name, start, heading deg, expected free run (m) to 1 m) — one obstacle cell column at x∈[2.0, 2.05)
    ("toward the wall", (1.5, 2.5), 0.0, 0.5 - 0.18),
    ("away from the wall", (1.5, 2.5), 180.0, 1.0),
    ("parallel to the wall", (1.5, 2.5), 90.0, 1.0),
    ("pressed to the wall, sliding along", (1.9, 1.0), 90.0, 1.0),
    ("pressed to the wall, pushing in", (1.9, 1.0), 0.0, 0.0),
    ("pressed to the wall, backing out", (1.9, 1.0), 180.0, 1.0),
]


@pytest.mark.parametrize(("name", "start", "heading", "expected"), SWEPT_CASES, ids=[c[0] for c in SWEPT_CASES])
def test_free_run(name, start, heading, expected):
    f = frame_of(100)
    obstacle = np.zeros((100, 100), bool)
    obstacle[40, :] = True
    run = free_run_m(obstacle, f, np.array(start), math.radians(heading), 0.18, 1.0)
    assert run == pytest.approx(expected, abs=0.25 * CELL + 1e-9)


def test_obstacle_distance_and_swept_free():
    f = frame_of(100)
    obstacle = np.zeros((100, 100), bool)
    obstacle[40, 40] = True  # square [2.0, 2.05) × [2.0, 2.05)
    d = obstacle_distance_m(obstacle, f, np.array([[2.025, 2.025], [2.35, 2.025], [2.35, 2.35], [4.5, 4.5], [-1.0, 0]]), 1.0)
    np.testing.assert_allclose(d, [0.0, 0.3, math.hypot(0.3, 0.3), 1.0, 0.0])
    assert swept_free(obstacle, f, np.array([1.0, 2.3]), np.array([3.0, 2.3]), 0.18)  # passes 0.25 m beside
    assert not swept_free(obstacle, f, np.array([1.0, 2.1]), np.array([3.0, 2.1]), 0.18)


# ---------------------------------------------------------------- a large grid


def office_grid(n: int = 800) -> np.ndarray:
    """Rooms 4 m square (one-cell walls padded to 4 cells), 1 m doors in every wall."""
    trav = np.ones((n, n), bool)
    for k in range(80, n, 80):
        trav[k - 2 : k + 2, :] = False
        trav[:, k - 2 : k + 2] = False
        for m in range(40, n, 80):
            trav[k - 2 : k + 2, m - 10 : m + 10] = True
            trav[m - 10 : m + 10, k - 2 : k + 2] = True
    return trav


def test_paths_on_an_800_grid():
    """Through doors across an office, none across a wall without one (speed: benchmarks/planning.py)."""
    f = frame_of(800)
    trav = office_grid()
    src = np.array([21.0, 21.0])
    near = distance_field(trav, f, src, max_m=5.0)
    assert np.isfinite(near.dist_m).any() and np.nanmax(np.where(np.isfinite(near.dist_m), near.dist_m, 0)) <= 5.0 + 1e-6
    assert shortest_path(trav, f, src, np.array([30.0, 30.0])) is not None
    cut = trav.copy()
    cut[498:502, :] = False  # no door through this wall
    assert shortest_path(cut, f, src, np.array([30.0, 30.0])) is None


def test_the_inflated_flight_follows_painted_stairs():
    layers = make_layers(100)
    layers.explored[:] = True
    assert traversable_mask(layers, allow_unknown=False, stairs=False)[50, 50]
    flight = np.zeros((100, 100), bool)
    flight[45:55, 45:55] = True
    layers.paint_stairs(flight)  # the cached inflation is forgotten
    off = traversable_mask(layers, allow_unknown=False, stairs=False)
    assert not off[50, 50] and not off[42, 50] and off[40, 50]
    layers.clear_stairs()
    assert traversable_mask(layers, allow_unknown=False, stairs=False)[50, 50]
