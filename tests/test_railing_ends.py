"""agent/railing_ends.py and INSPECT's look past a railing's end: a flight going down fenced by a
railing is found from the railing's open end."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.railing_ends import railing_ends
from aerrnav.datasets.env import Action

CELL_M = 0.25


def _cells(*runs: tuple[tuple[float, float], tuple[float, float], int]) -> np.ndarray:
    """Cell centres along straight runs: (first centre, step, count)."""
    return np.array([(x + k * dx, y + k * dy) for (x, y), (dx, dy), n in runs for k in range(n)], float)


def test_an_l_fence_has_two_ends_and_its_looks_go_into_the_well() -> None:
    # A fence along y = 4.875 (x 0.125 -> 2.375) and down x = 2.375 to y = 1.125: the well lies
    # to the south-west of the corner, its open end south of y = 1.
    fence = _cells(((0.125, 4.875), (CELL_M, 0.0), 10), ((2.375, 4.625), (0.0, -CELL_M), 15))
    ends = {e.end_xy_m: e for e in railing_ends(fence, CELL_M, reach_m=0.9)}
    assert set(ends) == {(0.125, 4.875), (2.375, 1.125)}
    south = ends[(2.375, 1.125)]
    assert south.spot_xy_m[1] == pytest.approx(1.125 - 0.9)  # past the end, along the fence
    assert 1.85 < south.spot_xy_m[0] < 2.375  # moved toward the well, by at most the inset
    assert south.face_xy_m[1] > south.spot_xy_m[1]  # it looks back north, into the open end
    west = ends[(0.125, 4.875)]
    assert west.spot_xy_m[0] == pytest.approx(0.125 - 0.9)


def test_between_two_parallel_fences_the_looks_move_inward() -> None:
    left = _cells(((1.125, 1.125), (0.0, CELL_M), 12))
    right = _cells(((2.125, 1.125), (0.0, CELL_M), 12))
    ends = railing_ends(np.vstack([left, right]), CELL_M, reach_m=0.9)
    assert len(ends) == 4
    for end in ends:
        assert 1.125 <= end.spot_xy_m[0] <= 2.125  # between the fences: the flight's head


def test_a_short_piece_of_railing_has_no_ends_yet() -> None:
    assert railing_ends(_cells(((1.125, 1.125), (0.0, CELL_M), 5)), CELL_M) == []
    assert railing_ends(np.zeros((0, 2)), CELL_M) == []


def test_a_railed_flight_going_down_is_found_from_the_railings_open_end() -> None:
    """On the upper floor of a U stairwell, behind its railing: no ray reaches the hole and no tread
    is in view. Once the floor budget is spent with nothing else known, the agent walks past the
    railing's open end, looks down, and the mapper finds the staircase going down."""
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    from tests.synthetic import STOREY_M, staircase_scene

    scene = staircase_scene("U", riser_m=0.175)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    episode = Episode("railing", scene.name, (4.5, 6.0, STOREY_M), 0.0, "piano", (), 10.0, 10.0)
    overrides = {"explore": {"floor_budget_steps": 20, "floor_change_min_steps_left": 0}}
    agent = make_aerr_agent(scene, "aerr", strict=True, overrides=overrides)
    agent.reset(episode)
    observation = sim.reset(episode)
    mapper, found = agent.parts.mapper, []
    while not found and agent.step < 300:
        observation = sim.step(agent.act(observation))
        floor = mapper.floor_id
        found = [st for st in mapper.stairs_from(floor) if st.direction_from(floor) == "down"]
    events = [e for r in agent.records for e in r.events]
    assert "railing_end" in events and "drop_seen" not in events
    looks = [r for r in agent.records if r.mode == "inspect" and r.action == Action.LOOK_DOWN.name]
    assert looks and math.dist(looks[0].xy_m, truth.top_entry_xyz[:2]) < 1.0  # looked from the open end
    assert found, "the staircase going down is found from above"
    assert np.linalg.norm(np.subtract(found[0].top_entry_xyz_m[:2], truth.top_entry_xyz[:2])) < 0.5


def test_railing_ends_can_be_switched_off() -> None:
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    from tests.synthetic import STOREY_M, staircase_scene

    scene = staircase_scene("U", riser_m=0.175)
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120))
    episode = Episode("railing", scene.name, (4.5, 6.0, STOREY_M), 0.0, "piano", (), 10.0, 10.0)
    overrides = {"explore": {"floor_budget_steps": 20}, "inspect": {"railing_ends": False}}
    agent = make_aerr_agent(scene, "aerr", strict=True, overrides=overrides)
    agent.reset(episode)
    observation = sim.reset(episode)
    while agent.step < 120:
        observation = sim.step(agent.act(observation))
    assert "railing_end" not in [e for r in agent.records for e in r.events]
