"""Grid paths pulled straight (planning/path_shortcuts.py)."""

from __future__ import annotations

import math

import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.planning.path_shortcuts import shortcut_path
from aerrnav.planning.paths import path_length_m, shortest_path

CELL = 0.05


def _room_with_pillar() -> tuple[np.ndarray, GridFrame]:
    """A 4 m square room, a 1 m pillar in its middle."""
    frame = GridFrame((0.0, 0.0), CELL, (80, 80))
    free = np.ones(frame.shape, bool)
    free[30:50, 30:50] = False
    return free, frame


def _heading(path: np.ndarray, ahead_m: float = 0.6) -> float:
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    k = int(np.searchsorted(along, ahead_m))
    d = path[min(k, len(path) - 1)] - path[0]
    return math.degrees(math.atan2(d[1], d[0]))


def test_a_straightened_path_keeps_its_ends_stays_free_and_is_no_longer() -> None:
    free, frame = _room_with_pillar()
    grid = shortest_path(free, frame, np.array([0.3, 0.5]), np.array([3.7, 3.2]))
    assert grid is not None
    straight = shortcut_path(grid, free, frame, horizon_m=10.0)
    assert np.allclose(straight[0], grid[0]) and np.allclose(straight[-1], grid[-1])
    assert path_length_m(straight) <= path_length_m(grid) + 1e-9
    i, j, inside = frame.ij_from_xy(straight)
    assert inside.all() and free[i, j].all()
    steps = np.linalg.norm(np.diff(straight, axis=0), axis=1)
    assert steps.max() <= CELL + 1e-9, "resampled at cell spacing"


def test_a_straightened_path_aims_along_its_stretch() -> None:
    """In an open room, 25° off the nearest grid direction: the grid path's first 0.6 m runs along
    grid directions (the follower's look-ahead point off the bearing to the goal); pulled straight,
    it aims at the goal from any start."""
    free = np.ones((120, 120), bool)
    frame = GridFrame((0.0, 0.0), CELL, free.shape)
    goal = np.array([4.5, 2.1])
    for start in (np.array([0.5, 0.3]), np.array([0.55, 0.3]), np.array([0.6, 0.35])):
        grid = shortest_path(free, frame, start, goal)
        assert grid is not None
        bearing = math.degrees(math.atan2(goal[1] - grid[0][1], goal[0] - grid[0][0]))
        assert abs(_heading(grid) - bearing) > 8.0
        assert abs(_heading(shortcut_path(grid, free, frame)) - bearing) < 3.0


def test_only_the_horizon_is_straightened() -> None:
    free, frame = _room_with_pillar()
    grid = shortest_path(free, frame, np.array([0.3, 0.5]), np.array([3.7, 3.2]))
    assert grid is not None
    short = shortcut_path(grid, free, frame, horizon_m=0.5)
    tail = grid[np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(grid, axis=0), axis=1))]) > 0.5 + CELL]
    assert np.allclose(short[-len(tail):], tail)
