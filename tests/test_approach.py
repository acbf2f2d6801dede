"""Where to stand to reach a target (agent/approach.py), and NAVIGATE keeping its choice."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.approach import approach_goal
from aerrnav.agent.modes import Mode
from aerrnav.agent.targets import TargetCandidate

from tests.agent_support import empty_layers, small_world, synthetic_context, warmed_agent

STOP_M, TOLERANCE_M, CELL_M = 0.75, 0.25, 0.05


def _goal(layers, target, xy):
    return approach_goal(layers, target, np.array(xy, float), STOP_M - TOLERANCE_M - CELL_M, STOP_M - CELL_M, 60.0, 25.0)


def test_a_target_behind_a_wall_is_approached_from_its_own_side() -> None:
    layers = empty_layers()
    layers.explored[:] = True
    layers.obstacle_counts[100, :170] = 5  # a wall across x = 5.0 m, a door at y > 8.5 m
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.1, 2.5, 1.0], [5.15, 2.6, 1.0]]), 0)
    goal, is_cell = _goal(layers, tv, (4.5, 2.5))
    assert is_cell and goal[0] > 5.0 + 0.18  # the tv's side of the wall, through the door
    assert tv.distance_xy_m(goal) + TOLERANCE_M <= STOP_M  # within STOP reach once the follower arrives


def test_a_target_is_approached_from_the_side_it_was_seen_from() -> None:
    """A TV against a wall, seen from the east: the wall behind it is unmapped (hidden by the TV)."""
    layers = empty_layers()
    layers.explored[:] = True
    layers.obstacle_counts[99, :170] = 5  # a wall across x = 4.95 m, a door at y > 8.5 m ...
    layers.obstacle_counts[99, 46:56] = 0  # ... not seen behind the TV (y 2.3–2.8)
    layers.obstacle_counts[101, 48:54] = 5  # the TV
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.05, 2.4, 1.0], [5.05, 2.7, 1.0]]), 0, seen_from_xy=[(7.5, 2.0)])
    goal, _ = _goal(layers, tv, (4.5, 2.5))
    assert goal[0] > 5.0 + 0.18, goal  # the seen side, through the door
    assert tv.distance_xy_m(goal) + TOLERANCE_M <= STOP_M


def test_a_target_whose_seen_side_is_unmapped_is_approached_through_the_unknown() -> None:
    """Seen across a room not mapped yet, from a corridor behind the wall beside it: the approach
    goes to the seen side through the unknown instead of stopping across the wall."""
    layers = empty_layers()
    layers.obstacle_counts[120, 20:160] = 5  # a wall along x = 6.0 m, y 1–8 m; the corridor east of it is known
    layers.explored[121:140, :] = True
    layers.explored[100:121, 20:30] = True  # and the room's south end, where the TV was seen from
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.5, 7.0, 0.8], [5.9, 7.0, 0.8]]), 0, seen_from_xy=[(5.5, 1.2)])
    goal, _ = _goal(layers, tv, (6.5, 5.0))
    assert goal[0] < 6.0 and goal[1] < 7.0, goal  # in front of it, on the room's side of the wall
    assert tv.distance_xy_m(goal) + TOLERANCE_M <= STOP_M


@pytest.fixture(scope="module")
def world():
    return small_world()


def test_navigate_keeps_its_approach_cell_while_the_choice_is_fresh(world) -> None:
    agent, obs = warmed_agent(world)
    layers = empty_layers()
    layers.explored[:] = True
    layers.obstacle_counts[100, :170] = 5
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.1, 2.5, 1.0], [5.15, 2.6, 1.0]]), 0, {1, 2}, 0.9)
    agent.parts.targets.candidates.append(tv)
    navigate = agent.parts.modes[Mode.NAVIGATE]
    navigate.step(synthetic_context(obs, layers, (3.0, 2.5)))
    assert navigate.state.target is tv and navigate.state.approach is not None
    step, cell = navigate.state.approach
    navigate.step(synthetic_context(obs, layers, (3.0, 3.5), step=step + 1))
    assert navigate.state.approach == (step, cell)  # kept while the choice is fresh
    assert math.dist(cell, (5.1, 2.5)) <= STOP_M
