"""ER(k), α(k), β(k), J(f) and the frontier choice (planning/objective.py)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
from aerrnav.planning.frontiers import floor_frontiers
from aerrnav.planning.information import information_gains
from aerrnav.planning.objective import (
    FrontierChoice,
    ObjectiveConfig,
    alpha_beta,
    choose_frontier,
    count_new_frontiers,
    exploration_reward,
    exploration_reward_from,
    frontier_values,
    score_frontiers,
    score_records,
    travel_discounted_information,
)
from aerrnav.planning.value_map import frontier_semantic_scores
from pydantic import ValidationError


@pytest.mark.parametrize(("U", "E", "N", "N_total", "k", "expected"), [
    (100, 100, 5, 5, 0, 1.0),                        # start: everything open
    (0, 100, 0, 5, 500, 0.0),                        # done
    (50, 100, 2, 4, 250, 0.4 * 0.5 + 0.3 * 0.5 + 0.3 * 0.5),
    (0, 0, 0, 0, 0, 0.3),                            # empty denominators: those ratios are 0
    (10, 100, 3, 10, 600, 0.4 * 0.1 + 0.3 * 0.3),    # past the budget: time term 0
])
def test_exploration_reward(U, E, N, N_total, k, expected):
    assert exploration_reward(U, E, N, N_total, k, 500, (0.4, 0.3, 0.3)) == pytest.approx(expected)


def test_exploration_reward_decreases_with_k():
    er = [exploration_reward(30, 100, 3, 6, k, 500) for k in range(0, 501, 50)]
    assert all(a > b for a, b in itertools.pairwise(er))
    assert er[0] - er[-1] == pytest.approx(0.3)


def test_exploration_reward_from_config_uses_explored_plus_revealable():
    config = ObjectiveConfig(sigma1=1.0, sigma2=0.0, sigma3=0.0)
    assert exploration_reward_from(config, n_unexplored_cells=25, n_explored_cells=75, n_frontiers=1,
                                   n_frontiers_total=1, k=0) == pytest.approx(0.25)


@pytest.mark.parametrize(("mode", "er", "expected"), [
    ("dynamic", 0.8, (0.2, 0.8)),
    ("dynamic", 0.0, (1.0, 0.0)),
    ("dynamic", 1.0, (0.0, 1.0)),
    ("fixed", 0.8, (0.5, 0.5)),           # Table 4 (c, d)
    ("semantic_only", 0.8, (1.0, 0.0)),   # Table 4 (a)
    ("uncertainty_only", 0.8, (0.0, 1.0)),  # Table 4 (b)
])
def test_mode_presets(mode, er, expected):
    assert alpha_beta(er, ObjectiveConfig(mode=mode)) == pytest.approx(expected)


def test_alpha_never_exceeds_alpha_min():
    config = ObjectiveConfig(alpha_min=0.6, beta_max=0.9)
    for er in np.linspace(0.0, 1.0, 11):
        alpha, beta = alpha_beta(float(er), config)
        assert alpha <= 0.6 + 1e-12 and beta == pytest.approx(0.9 * er)


def test_sigmas_must_keep_er_in_the_unit_interval():
    with pytest.raises(ValidationError):
        ObjectiveConfig(sigma1=0.5, sigma2=0.5, sigma3=0.5)


@pytest.mark.parametrize(("mode", "er", "best"), [
    ("semantic_only", 0.5, 0),
    ("uncertainty_only", 0.5, 1),
    ("dynamic", 0.9, 1),   # α = 0.1, β = 0.9: J = [0.18, 0.92]
    ("dynamic", 0.1, 0),   # α = 0.9, β = 0.1: J = [0.82, 0.28]
    ("fixed", 0.1, 1),     # α = β = 0.5 whatever ER: J = [0.5, 0.6]
])
def test_argmax_of_j_picks_the_expected_frontier(mode, er, best):
    values, infos = np.array([0.9, 0.2]), np.array([0.1, 1.0])
    config = ObjectiveConfig(mode=mode)
    scores = score_frontiers(values, infos, config, er)
    alpha, beta = alpha_beta(er, config)
    assert scores.tolist() == pytest.approx((alpha * values + beta * infos).tolist())
    choice = choose_frontier(scores, np.array([[0.0, 0.0], [3.0, 0.0]]), config)
    assert choice is not None and choice.index == best and not choice.kept
    assert choice.reference_score == pytest.approx(scores[best])


def test_ties_go_to_the_first_candidate_and_no_candidates_give_none():
    config = ObjectiveConfig()
    choice = choose_frontier(np.array([0.3, 0.5, 0.5]), np.array([[0, 0], [1, 0], [2, 0]]), config)
    assert choice is not None and choice.index == 1
    assert choose_frontier(np.zeros(0), np.zeros((0, 2)), config) is None


@pytest.mark.parametrize(("scores", "current_xy", "expected_index", "kept"), [
    ([0.60, 0.495], (3.0, 0.1), 1, True),    # fell 0.005 ≤ 0.01: keep
    ([0.60, 0.48], (3.0, 0.1), 0, False),    # fell 0.02: switch to the best
    ([0.60, 0.55], (3.0, 0.1), 1, True),     # rose: keep
    ([0.60, 0.55], (3.0, 0.8), 0, False),    # the goal moved away (> 0.5 m): a fresh argmax
])
def test_hysteresis(scores, current_xy, expected_index, kept):
    config = ObjectiveConfig()
    current = FrontierChoice(index=4, xy_m=current_xy, reference_score=0.5, kept=False)
    choice = choose_frontier(np.array(scores), np.array([[0.0, 0.0], [3.0, 0.0]]), config, current)
    assert choice is not None and (choice.index, choice.kept) == (expected_index, kept)
    if kept:
        assert choice.reference_score == 0.5 and choice.xy_m == (3.0, 0.0)


def test_score_records_hold_every_term():
    config = ObjectiveConfig()
    records = score_records([3, 8], np.array([0.9, 0.2]), np.array([0.1, 1.0]), config, 0.9)
    assert [r.frontier_id for r in records] == [3, 8]
    r = records[1]
    assert (r.V, r.I, r.alpha, r.beta, r.ER) == pytest.approx((0.2, 1.0, 0.1, 0.9, 0.9))
    assert pytest.approx(0.1 * 0.2 + 0.9 * 1.0) == r.J


def test_frontier_values_use_the_config_weights():
    config = ObjectiveConfig(value_sem_weight=0.7, value_dist_weight=0.3, d_max_m=10.0)
    assert frontier_values(np.array([0.5, 1.0]), np.array([5.0, math.inf]), config).tolist() == pytest.approx(
        [0.5, 0.7])


@pytest.mark.parametrize(("seen", "current", "expected"), [
    ([], [(0, 0), (1, 1)], 2),
    ([(0, 0)], [(0.3, 0), (2, 0)], 1),
    ([(0, 0), (2, 0)], [(0.1, 0.1), (2.2, 0)], 0),
])
def test_count_new_frontiers(seen, current, expected):
    assert count_new_frontiers(np.array(seen, float), np.array(current, float), 0.5) == expected


def test_one_fast_thinking_step_on_a_swept_room():
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), 0.05, (200, 200)), config=LayerConfig(),
                         door_config=DoorConfig())
    o = layers.obstacle_counts
    o[20:181, 20] = o[20:181, 180] = o[20, 20:181] = o[180, 20:181] = 5
    o[100, 20:80] = o[100, 120:181] = 5  # a wall with a 2 m opening at j 80–120
    layers.sweep_view(np.array([3.0, 5.0]), 0.0, math.radians(79.0))
    layers.confidence[layers.explored] = 1.0
    layers.value[layers.explored] = 0.2
    frontiers = floor_frontiers(layers)
    assert frontiers
    xy = np.array([f.xy for f in frontiers])
    config = ObjectiveConfig()
    gains = information_gains(frontiers, layers)
    er = exploration_reward_from(config, gains.union_revealable_cells, int(layers.explored.sum()),
                                 len(frontiers), len(frontiers), k=10)
    assert 0.0 < er <= 1.0
    s_sem = frontier_semantic_scores(layers.value, layers.confidence, layers.frame, xy)
    values = frontier_values(s_sem, np.hypot(*(xy - [3.0, 5.0]).T), config)
    scores = score_frontiers(values, gains.normalised, config, er)
    choice = choose_frontier(scores, xy, config)
    assert choice is not None and choice.index == int(np.argmax(scores))


def test_travel_cost_lets_a_near_frontier_beat_a_slightly_larger_far_one() -> None:
    config = ObjectiveConfig()
    raw = np.array([0.8, 1.0])  # the far frontier would reveal 25 % more
    distance = np.array([1.0, 12.0])
    info = travel_discounted_information(raw, distance, config)
    assert info.max() == pytest.approx(1.0) and info[0] > info[1]
    lam = config.information_travel_scale_m
    assert info[1] / info[0] == pytest.approx((1.0 / 0.8) * math.exp(-(12.0 - 1.0) / lam))


def test_no_travel_cost_is_the_papers_information_term() -> None:
    config = ObjectiveConfig(information_travel_scale_m=0.0)
    info = travel_discounted_information(np.array([0.8, 1.0]), np.array([1.0, 12.0]), config)
    assert info.tolist() == pytest.approx([0.8, 1.0])


def test_an_unreachable_frontier_has_no_information_worth_travelling_for() -> None:
    info = travel_discounted_information(np.array([1.0, 0.1]), np.array([math.inf, 2.0]), ObjectiveConfig())
    assert info.tolist() == pytest.approx([0.0, 1.0])
    assert travel_discounted_information(np.zeros(2), np.ones(2), ObjectiveConfig()).tolist() == [0.0, 0.0]
