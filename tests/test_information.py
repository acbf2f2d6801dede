"""Information gain I(f | F) (planning/information.py): coverage, density, redundancy, normalisation, speed."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import UNKNOWN, FloorLayers, LayerConfig
from aerrnav.planning.frontiers import Frontier, floor_frontiers
from aerrnav.planning.information import (
    InformationConfig,
    boundary_density,
    fov_cells,
    frontier_yaw,
    information_gain,
    information_gains,
    mask_boundary,
    normalise_information,
)

CELL_M = 0.05


def make_layers(n: int = 200) -> FloorLayers:
    return FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), CELL_M, (n, n)), config=LayerConfig(),
                       door_config=DoorConfig())


def point_frontier(xy: tuple[float, float], frontier_id: int = 0, kind: str = "floor") -> Frontier:
    return Frontier(frontier_id, 0, kind, xy, np.zeros((0, 2), np.int64), 1.0)  # type: ignore[arg-type]


def band_layers(n: int = 200) -> FloorLayers:
    """Explored for y < 5 m (j < 100), unknown beyond, no obstacles: frontiers on j = 99 look along +y."""
    layers = make_layers(n)
    layers.explored[:, :100] = True
    return layers


# ---------------------------------------------------------------- S1(f)


def test_fov_in_open_space_is_the_view_sector():
    layers = make_layers()
    xy = (5.0, 5.0)
    s1 = fov_cells(layers, xy, 0.0, math.radians(90.0), 2.0)
    sector_cells = math.pi * 2.0**2 / 4 / CELL_M**2  # a quarter disk of 2 m: ~1257 cells
    assert s1.sum() == pytest.approx(sector_cells, rel=0.1)
    ij = lambda x, y: tuple(int(v[0]) for v in layers.frame.ij_from_xy(np.array([x, y]))[:2])  # noqa: E731
    assert s1[ij(6.9, 5.0)] and not s1[ij(7.2, 5.0)]  # on the axis: in up to 2 m
    assert not s1[ij(4.5, 5.0)]  # behind
    assert not s1[ij(5.5, 6.5)]  # 70° off the axis


def test_obstacles_block_the_view():
    layers = make_layers()
    layers.obstacle_counts[120, 60:140] = 5  # a wall across x = 6.0–6.05 m
    s1 = fov_cells(layers, (5.0, 5.0), 0.0, math.radians(79.0), 3.0)
    assert s1[120, 100]  # the wall cell itself is seen
    assert not s1[125:, 60:140].any()  # nothing behind it
    assert s1[110, 100]


@pytest.mark.parametrize(("unknown_side", "expected"), [
    ("x+", 0.0), ("y+", math.pi / 2), ("x-", math.pi), ("y-", -math.pi / 2), ("none", 0.0),
])
def test_frontier_yaw_points_into_the_unknown(unknown_side, expected):
    layers = make_layers()
    frame = layers.frame
    unknown = np.zeros(frame.shape, bool)
    c = 100  # the point is the corner between cells 99 and 100
    if unknown_side == "x+":
        unknown[c:, :] = True
    elif unknown_side == "x-":
        unknown[:c, :] = True
    elif unknown_side == "y+":
        unknown[:, c:] = True
    elif unknown_side == "y-":
        unknown[:, :c] = True
    assert frontier_yaw(unknown, frame, (5.0, 5.0)) == pytest.approx(expected, abs=1e-6)


# ---------------------------------------------------------------- d(p)


def test_mask_boundary():
    mask = np.zeros((6, 6), bool)
    mask[1:5, 1:5] = True
    boundary = mask_boundary(mask)
    assert boundary.sum() == 12 and not boundary[2:4, 2:4].any()


def test_constant_boundary_scores_give_a_constant_density():
    s1 = np.zeros((40, 40), bool)
    s1[5:35, 5:35] = True
    value = np.full((40, 40), 0.4)
    d = boundary_density(value, s1, sigma_m=0.5, cell_m=CELL_M)
    assert d[s1] == pytest.approx(np.full(s1.sum(), 0.4))
    coarse = boundary_density(value, s1, sigma_m=0.5, cell_m=CELL_M, block=4)
    assert coarse.shape == s1.shape and coarse[s1] == pytest.approx(np.full(s1.sum(), 0.4), rel=1e-5)


def test_density_follows_the_boundary_scores():
    s1 = np.zeros((40, 40), bool)
    s1[5:35, 5:35] = True
    value = np.zeros((40, 40))
    value[:, :20] = 1.0  # high scores on the left half of the boundary
    d = boundary_density(value, s1, sigma_m=0.3, cell_m=CELL_M)
    assert d[20, 7] > 0.9 and d[20, 32] < 0.1 and d.min() >= 0.0 and d.max() <= 1.0 + 1e-9
    observed = np.zeros_like(s1)
    assert not boundary_density(value, s1, 0.3, CELL_M, observed=observed).any()  # nothing observed: 0


# ---------------------------------------------------------------- I(f | F)


def test_shared_coverage_gives_each_frontier_less_than_disjoint_coverage():
    layers = band_layers()
    config = InformationConfig(range_m=2.0, density_floor=0.05)
    # Disjoint: 5 m apart, each cone spans ±1.65 m in x at 2 m.
    disjoint = information_gains([point_frontier((2.5, 4.975), 0), point_frontier((7.5, 4.975), 1)], layers, config)
    same = information_gains([point_frontier((2.5, 4.975), 0), point_frontier((2.5, 4.975), 1)], layers, config)
    assert disjoint.yaw_rad == pytest.approx([math.pi / 2] * 2, abs=1e-6)
    assert disjoint.revealable_cells[0] == disjoint.revealable_cells[1] == same.revealable_cells[0]
    # Blank value map: I = ρ·|S1 ∩ U|·a with ρ = density_floor; the identical pair splits it (λ = 0.5).
    alone = 0.05 * disjoint.revealable_cells[0] * CELL_M**2
    assert disjoint.raw == pytest.approx([alone, alone])
    assert same.raw == pytest.approx([0.5 * alone, 0.5 * alone])
    assert (same.raw < disjoint.raw).all()
    assert disjoint.union_revealable_cells == 2 * disjoint.revealable_cells[0]
    assert same.union_revealable_cells == same.revealable_cells[0]


@pytest.mark.parametrize(("overlap_weight", "n_copies", "expected_share"), [
    (0.0, 2, 1.0),    # no redundancy term
    (0.5, 2, 0.5),
    (0.5, 3, 0.0),    # 1 − 0.5·2 = 0
    (1.0, 2, 0.0),
])
def test_redundancy_term_table(overlap_weight, n_copies, expected_share):
    layers = band_layers()
    config = InformationConfig(range_m=2.0, overlap_weight=overlap_weight)
    alone = information_gains([point_frontier((5.0, 4.975))], layers, config).raw[0]
    copies = information_gains([point_frontier((5.0, 4.975), k) for k in range(n_copies)], layers, config).raw
    assert copies == pytest.approx([expected_share * alone] * n_copies)


def test_higher_scores_on_the_boundary_give_more_information():
    layers = band_layers()
    layers.confidence[:, :100] = 1.0
    layers.value[:100, :100] = 0.8  # observed side near the left frontier: high scores
    layers.value[100:, :100] = 0.1
    g = information_gains([point_frontier((2.5, 4.975), 0), point_frontier((7.5, 4.975), 1)], layers,
                          InformationConfig(range_m=2.0))
    assert g.revealable_cells[0] == g.revealable_cells[1]
    assert g.raw[0] > 3 * g.raw[1]
    assert g.normalised.tolist() == pytest.approx([1.0, g.raw[1] / g.raw[0]])


def test_stair_frontiers_get_no_information_and_single_call_matches_the_set():
    layers = band_layers()
    config = InformationConfig(range_m=2.0)
    frontiers = [point_frontier((2.5, 4.975), 0), point_frontier((3.5, 4.975), 1), point_frontier((3.0, 4.975), 2, "stair")]
    g = information_gains(frontiers, layers, config)
    assert g.raw[2] == 0.0 and g.revealable_cells[2] == 0
    assert information_gain(frontiers[0], frontiers, layers, config) == pytest.approx(g.raw[0])
    assert information_gain(frontiers[0], frontiers[1:], layers, config) == pytest.approx(g.raw[0])
    assert information_gains([], layers, config).raw.shape == (0,)


@pytest.mark.parametrize(("raw", "expected"), [
    ([2.0, 1.0, 0.0], [1.0, 0.5, 0.0]),
    ([0.0, 0.0], [0.0, 0.0]),
    ([], []),
])
def test_normalise_information(raw, expected):
    assert normalise_information(np.array(raw)).tolist() == pytest.approx(expected)


def test_information_on_a_large_grid():
    """An 800 × 800 floor (its speed is a figure of benchmarks/planning.py, not a test)."""
    n = 800
    layers = make_layers(n)
    o = layers.obstacle_counts
    o[200:600, 200] = o[200:600, 600] = o[200, 200:600] = o[600, 200:601] = 5
    o[400, 200:380] = o[400, 420:600] = 5
    for yaw in np.arange(0.0, 2 * math.pi, math.pi / 6):
        layers.sweep_view(np.array([15.0, 15.0]), yaw, math.radians(79.0))
    layers.sweep_view(np.array([22.0, 25.0]), 0.0, math.radians(79.0))
    layers.confidence[layers.explored] = 1.0
    layers.value[layers.explored] = 0.3
    frontiers = floor_frontiers(layers)
    assert len(frontiers) >= 3
    assert (layers.visibility == UNKNOWN).any()
    g = information_gains(frontiers, layers)
    assert g.normalised.max() == pytest.approx(1.0) and g.normalised.min() >= 0.0
