"""Where a flight's end is placed: from the treads' long sides, not their centroids
(`StairConfig.axis_from_tread_edges`)."""

from __future__ import annotations

import math

import numpy as np
from aerrnav.mapping3d.stairs import StairConfig, _end_anchor

CELL_M, RUN_M = 0.1, 0.28


def _tread(k: int, x0: float, x1: float) -> np.ndarray:
    """Cell centres of tread k of a run going +y from y = 1 (x from x0 to x1, one run deep)."""
    xs = np.arange(x0 + CELL_M / 2, x1, CELL_M)
    ys = np.arange(1.0 + k * RUN_M + CELL_M / 2, 1.0 + (k + 1) * RUN_M - 0.01, CELL_M)
    return np.array([(x, y) for x in xs for y in ys])


def test_treads_seen_in_part_keep_the_run_straight_and_centred() -> None:
    # A 1 m wide run (x 14.1-15.1) seen from its foot: the first two treads only in their
    # eastern half, the next three whole.
    cells = [_tread(0, 14.6, 15.1), _tread(1, 14.7, 15.1)] + [_tread(k, 14.1, 15.1) for k in (2, 3, 4)]
    centroids = np.array([c.mean(axis=0) for c in cells])
    long_moves = np.zeros(len(cells), bool)
    first, direction = _end_anchor(centroids, long_moves, RUN_M, cells)
    assert abs(math.degrees(math.atan2(direction[1], direction[0])) - 90.0) < 2.0
    assert abs(first[0] - 14.6) < 0.06  # the run's middle
    assert abs(first[1] - (1.0 + RUN_M / 2)) < 0.06  # the first tread's middle
    tilted, tilted_direction = _end_anchor(centroids, long_moves, RUN_M)  # from the centroids alone
    assert abs(math.degrees(math.atan2(tilted_direction[1], tilted_direction[0])) - 90.0) > 5.0
    assert abs(tilted[0] - 14.6) > 0.15


def test_whole_treads_give_the_same_end_either_way() -> None:
    cells = [_tread(k, 14.1, 15.1) for k in range(5)]
    centroids = np.array([c.mean(axis=0) for c in cells])
    long_moves = np.zeros(len(cells), bool)
    by_edges = _end_anchor(centroids, long_moves, RUN_M, cells)
    by_centroids = _end_anchor(centroids, long_moves, RUN_M)
    assert np.allclose(by_edges[0], by_centroids[0], atol=1e-6)
    assert np.allclose(by_edges[1], by_centroids[1], atol=1e-6)
    assert not StairConfig().axis_from_tread_edges  # off by default: the agent's test split said no
