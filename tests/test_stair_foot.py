"""Guessing a flight's foot from stair sightings that show only its landing and upper run
(agent/stair_foot.py, `StairSearch.foot_guess`, `ReminisceConfig.foot_guesses` and `new_sightings`)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.reminisce_plan import VisitKind
from aerrnav.agent.stair_foot import crosses_seen_floor, foot_guesses, within_seen_extent

from tests.agent_support import empty_layers, small_world, stage2_after_sighting

CELL_M = 0.25
FOOT_XY = (0.6, 1.0)  # where the L flight's first run meets the floor


def _l_flight_cells(rise_m: float = 0.58) -> np.ndarray:
    """(N, 3) sighting cells of an L flight seen by its landing (x 0-1.2, y 3.1-4.3, 1.3 m up) and its
    upper run (rising along +x from x 1.3 to 3.3); its first run, hidden, comes down along -y to y 1.1."""
    cells = []
    for x in np.arange(0.125, 3.3, CELL_M):
        for y in np.arange(3.125, 4.3, CELL_M):
            height = 1.3 if x < 1.25 else 1.3 + rise_m * (x - 1.25)
            cells.append((x, y, height))
    return np.array(cells)


@pytest.fixture(scope="module")
def world():
    return small_world()


def test_the_foot_of_an_l_flight_seen_by_its_landing_is_guessed_beside_it() -> None:
    cells = _l_flight_cells()
    guesses = foot_guesses(cells, min_rise_m=0.5)
    assert len(guesses) == 3  # down the flight, and to either side of it
    lowest = np.array(guesses[0][1])
    for guess, start in guesses:
        offset = np.array(guess) - np.array(start)
        assert min(abs(offset[0]), abs(offset[1])) < 0.05, "along the cells' axes, not tilted by the landing"
    assert min(math.dist(g, FOOT_XY) for g, _ in guesses) < 1.0
    reach = [math.dist(g, lowest) for g, _ in guesses]
    assert 2.2 < reach[0] < 3.2  # the landing's height over the run's slope, plus room to stand


def test_no_guess_when_the_sighting_shows_a_low_tread() -> None:
    cells = np.vstack([_l_flight_cells(), [[0.6, 2.0, 0.2]]])
    assert foot_guesses(cells, min_rise_m=0.5) == []
    assert foot_guesses(np.zeros((0, 3)), min_rise_m=0.5) == []


def test_a_landing_seen_alone_gives_guesses_along_its_axes() -> None:
    flat = np.array([(x, y, 1.3) for x in np.arange(0.125, 1.2, CELL_M) for y in np.arange(3.125, 3.9, CELL_M)])
    guesses = foot_guesses(flat, min_rise_m=0.5)
    assert len(guesses) == 4


def test_a_guess_across_seen_floor_is_crossing_it_and_one_across_unknown_is_not() -> None:
    layers = empty_layers((200, 200))  # 10 m x 10 m
    layers.explored[:, 100:] = True  # y >= 5 m seen, free
    assert crosses_seen_floor(layers, np.array([2.0, 4.0]), np.array([2.0, 8.0]))
    assert not crosses_seen_floor(layers, np.array([2.0, 4.0]), np.array([2.0, 1.0]))
    assert within_seen_extent(layers, np.array([2.0, 4.8]))
    assert not within_seen_extent(layers, np.array([2.0, 3.0]))  # beyond everything seen, by 2 m


@pytest.mark.parametrize("on", [True, False])
def test_stage_2_walks_to_the_guessed_foot_of_a_flight_sighted_by_its_landing(world, on: bool) -> None:
    """The sighting visited, no flight mapped, every stair point over 1 m up: with `foot_guesses` the next
    visit is the guessed foot (on the side the floor has not been seen flat); without, a frontier beside
    the sightings."""
    layers = empty_layers((200, 200))
    layers.explored[:, :] = True
    layers.explored[0:70, 0:90] = False  # the stairwell and its pocket: x 0-3.5 m, y 0-4.5 m unknown
    ctx, reminisce = stage2_after_sighting(world, layers, (5.0, 8.0), (0.6, 3.6), 1.3, {"foot_guesses": on})
    sightings = reminisce.stairs.sightings
    sightings.cells[0].update({(int(x // CELL_M), int(y // CELL_M), 1): [10, z, 2] for x, y, z in _l_flight_cells()})
    sightings.mark_visited(0, (3.0, 3.6))
    reminisce.enter(ctx)
    reminisce.step(ctx)
    head = reminisce.state.queue[0]
    if on:
        assert head.kind is VisitKind.STAIR_FOOT
        assert head.xy[1] < 3.0, "below the landing, where the floor is unknown; not the hallway seen flat"
        assert reminisce.state.foot_guesses[0] == [head.xy]
    else:
        assert head.kind is VisitKind.STAIR_FRONTIER


@pytest.mark.parametrize("on", [True, False])
def test_a_stair_sighting_made_during_stage_2_is_visited(world, on: bool) -> None:
    """A sighting near the floor's level appears while stage 2 searches (a flight's foot glimpsed from a
    place beside the sightings): it is visited next, before any guessed foot or frontier."""
    layers = empty_layers((200, 200))
    layers.explored[:, :] = True
    ctx, reminisce = stage2_after_sighting(world, layers, (5.0, 8.0), (0.6, 3.6), 1.3, {"new_sightings": on})
    reminisce.enter(ctx)
    reminisce.step(ctx)  # the plan built: nothing to visit
    reminisce.stairs.sightings.cells[0][(int(1.4 // CELL_M), int(1.1 // CELL_M), 1)] = [10, 0.17, 2]
    reminisce.state.started, reminisce.state.queue = True, []  # past its plan
    reminisce.step(ctx)
    heads = [q.kind for q in reminisce.state.queue[:1]]
    assert (heads == [VisitKind.STAIR_SIGHTING]) is on
    if on:
        assert math.dist(reminisce.state.queue[0].xy, (1.375, 1.125)) < 0.3
