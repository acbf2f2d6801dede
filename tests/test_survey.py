"""The survey walker: route planning, walking every room and staircase, budget, determinism, recording."""

from __future__ import annotations

import itertools
import json
import math

import numpy as np
import pytest
from aerrnav.datasets.env import Action
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.simulator import SimConfig
from aerrnav.datasets.survey import (
    SurveyConfig,
    order_open_path,
    points_in_polygon,
    polygon_centroid,
    start_survey,
)

SMALL_IMAGES = SimConfig(width_px=64, height_px=48)
SMALL_TWO_FLOORS = HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0))


# -- pure functions -----------------------------------------------------------------------

SQUARE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
L_SHAPE = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0.0, 2.0]])


@pytest.mark.parametrize(("polygon", "point", "inside"), [
    (SQUARE, (1.0, 1.0), True),
    (SQUARE, (2.5, 1.0), False),
    (SQUARE, (-0.1, 0.5), False),
    (L_SHAPE, (0.5, 1.5), True),
    (L_SHAPE, (1.5, 1.5), False),
    (L_SHAPE, (1.5, 0.5), True),
])
def test_points_in_polygon(polygon, point, inside):
    assert bool(points_in_polygon(np.array([point]), polygon)[0]) is inside


@pytest.mark.parametrize(("polygon", "centroid"), [
    (SQUARE, (1.0, 1.0)),
    (L_SHAPE, (5.0 / 6.0, 5.0 / 6.0)),
    (np.array([[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]), (1.0, 1.0)),  # degenerate: vertex mean
])
def test_polygon_centroid(polygon, centroid):
    np.testing.assert_allclose(polygon_centroid(polygon), centroid)


def _line_distances(positions: list[float]) -> np.ndarray:
    p = np.array(positions)
    return np.abs(p[:, None] - p[None, :])


@pytest.mark.parametrize(("positions", "start", "end", "stops", "expected"), [
    ([0, 3, 1, 2], 0, None, [1, 2, 3], [2, 3, 1]),  # walk outwards along the line
    ([0, 3, 1, 2, 4], 0, 4, [1, 2, 3], [2, 3, 1]),  # ... ending at a fixed end
    ([0, -1, 2, 5], 0, 3, [1, 2], [1, 2]),  # go back first, then on to the end
    ([0, 1], 0, None, [], []),
])
def test_order_open_path(positions, start, end, stops, expected):
    assert order_open_path(_line_distances(positions), start, end, stops) == expected


def test_order_open_path_two_opt_never_worse_than_greedy():
    rng = np.random.default_rng(3)
    xy = rng.uniform(0, 10, (9, 2))
    d = np.linalg.norm(xy[:, None] - xy[None], axis=2)
    order = order_open_path(d, 0, 8, list(range(1, 8)))
    assert sorted(order) == list(range(1, 8))

    def length(seq: list[int]) -> float:
        return float(sum(d[a, b] for a, b in itertools.pairwise(seq)))

    greedy, current, left = [], 0, set(range(1, 8))
    while left:
        current = min(left, key=lambda s: (d[current, s], s))
        greedy.append(current)
        left.remove(current)
    assert length([0, *order, 8]) <= length([0, *greedy, 8]) + 1e-9


# -- a whole survey of a small two-floor house ------------------------------------------------


def _floor_sequence(scene, trajectory_xyz: np.ndarray) -> list[int]:
    floors = [scene.floor_of_height(float(z)) for z in trajectory_xyz[:, 2]]
    return [floors[0]] + [b for a, b in itertools.pairwise(floors) if b != a]


@pytest.fixture(scope="module")
def two_floor_survey():
    scene = generate_house(1, SMALL_TWO_FLOORS)
    session = start_survey(scene, SMALL_IMAGES, SurveyConfig(seed=0))
    observations = list(session.observations())
    return scene, session, observations


def test_route_covers_rooms_and_every_staircase_both_ways(two_floor_survey):
    scene, session, _ = two_floor_survey
    route = session.route
    rooms = {t.room_id for t in route if t.kind == "room"}
    assert {r.floor for r in scene.rooms if r.room_id in rooms} == {0, 1}
    assert len(rooms) >= len(scene.rooms) - 1  # at most a furniture-filled room without a free cell
    kinds = [(t.kind, t.stair_id) for t in route if t.kind != "room"]
    assert kinds == [("stair_bottom", 0), ("stair_top", 0), ("stair_top", 0), ("stair_bottom", 0)]
    descent_top = [t for t in route if t.kind == "stair_top"][1]
    assert descent_top.look_down and not any(t.look_down for t in route if t is not descent_top)


def test_survey_visits_every_target_and_comes_back_down(two_floor_survey):
    scene, session, observations = two_floor_survey
    state = session.agent.state
    assert state.skipped == []
    assert state.reached == list(range(len(session.route)))
    assert session.actions[-1] == Action.STOP and session.actions.count(Action.STOP) == 1
    trajectory = np.array([o.extras["true_pose"].xyz_world for o in observations])
    assert _floor_sequence(scene, trajectory) == [0, 1, 0]
    by_id = {r.room_id: r for r in scene.rooms}
    for target in session.route:
        if target.kind != "room":
            continue
        room = by_id[target.room_id]
        on_floor = np.abs(trajectory[:, 2] - scene.floors[room.floor].z_m) < 0.3
        assert points_in_polygon(trajectory[on_floor, :2], np.array(room.polygon_xy)).any(), room


def test_survey_spins_looks_down_and_levels(two_floor_survey):
    _, session, observations = two_floor_survey
    n_rooms = sum(t.spin for t in session.route)
    spin_turns = sum(r.mode == "spin" for r in session.agent.state.records)
    assert spin_turns == n_rooms * SurveyConfig().spin_turns
    pitches = np.array([o.extras["true_pose"].pitch_rad for o in observations])
    assert pitches.min() == pytest.approx(-math.radians(30.0))
    assert pitches[-1] == pytest.approx(0.0)
    assert session.sim.state.collisions <= 5


def test_survey_respects_its_budget_and_the_sim_budget(two_floor_survey):
    _, session, observations = two_floor_survey
    assert len(session.actions) <= SurveyConfig().max_steps
    assert len(observations) == len(session.actions) + 1
    assert session.sim.config.max_steps >= SurveyConfig().max_steps  # raised from the default 500
    short = start_survey(session.sim.scene, SMALL_IMAGES, SurveyConfig(max_steps=40), navgraph=session.sim.navgraph)
    frames = list(short.observations())
    assert len(short.actions) == 40 and short.actions[-1] == Action.STOP
    assert len(frames) == 41


def test_survey_is_deterministic(two_floor_survey):
    scene, session, _ = two_floor_survey
    again = start_survey(scene, SMALL_IMAGES, SurveyConfig(seed=0), navgraph=session.sim.navgraph)
    for _ in again.observations():
        pass
    assert again.route == session.route
    assert again.actions == session.actions
    other = start_survey(scene, SMALL_IMAGES, SurveyConfig(seed=1, max_steps=5), navgraph=session.sim.navgraph)
    assert other.start != session.start


def test_record_sequence_writes_a_readable_tum_folder(tmp_path):
    from aerrnav.agent.record import ROUTE_FILE, TRAJECTORY_FILE, record_sequence
    from aerrnav.datasets.sequences import RgbdSequence

    scene = generate_house(1, SMALL_TWO_FLOORS)
    out = tmp_path / "survey"
    summary = record_sequence(scene, out, SimConfig(width_px=32, height_px=24), SurveyConfig(max_steps=25), seed=0)
    assert summary.frames == 26 and summary.steps == 25
    sequence = RgbdSequence.open(out)
    assert len(sequence) == 26
    np.testing.assert_allclose(sequence.timestamps_s, np.arange(26) * 0.1)
    assert all(T is not None for T in sequence.T_world_cam)
    route = json.loads((out / ROUTE_FILE).read_text())
    assert route["survey_config"]["max_steps"] == 25 and route["targets"]
    frames = json.loads((out / TRAJECTORY_FILE).read_text())["frames"]
    assert len(frames) == 26 and frames[-1]["action"] is None and frames[-2]["action"] == "STOP"
    np.testing.assert_allclose(sequence.T_world_cam[3][:3, 3][:2], frames[3]["true_pose"]["xyz_world"][:2], atol=1e-6)


@pytest.mark.slow
def test_three_floor_survey_walks_every_staircase_both_ways():
    scene = generate_house(2, HouseConfig(n_floors=(3, 3)))
    session = start_survey(scene, SMALL_IMAGES, SurveyConfig(max_steps=2500))
    observations = list(session.observations())
    state = session.agent.state
    assert state.skipped == [] and state.reached == list(range(len(session.route)))
    trajectory = np.array([o.extras["true_pose"].xyz_world for o in observations])
    assert _floor_sequence(scene, trajectory) == [0, 1, 2, 1, 0]
    assert len(session.actions) <= 2500


def test_more_laps_walk_the_route_back_and_forth(two_floor_survey):
    """`SurveyConfig.laps`: the second lap walks the route backwards, the third forwards again; a stair
    top looks down only before the flight is walked down from it."""
    from aerrnav.datasets.survey import laps_of

    scene, session, _ = two_floor_survey
    route = session.route
    for laps in (2, 3):
        walked = laps_of(route, laps, look_down_at_stair_top=True)
        assert len(walked) == laps * len(route) - (laps - 1)
        assert [t.node for t in walked[len(route) - 1:2 * len(route) - 1]] == [t.node for t in reversed(route)]
        stairs = "".join("T" if t.kind == "stair_top" else "B" for t in walked if t.kind != "room")
        # Lap 1 ends at the flight's bottom; lap 2 climbs from there, walks floor 1 back and comes down.
        assert stairs == {2: "BTTB" + "TTB", 3: "BTTB" + "TTB" + "BTTB"}[laps]
        downs = [k for k, t in enumerate(walked) if t.look_down]
        assert downs and all(walked[k].kind == "stair_top" and walked[k + 1].kind == "stair_bottom" for k in downs)
        assert len(downs) == laps  # one descent a lap
    assert laps_of(route, 1, True) == route
    longer = start_survey(scene, SMALL_IMAGES, SurveyConfig(seed=0, laps=2))
    assert [t.node for t in longer.route] == [t.node for t in laps_of(route, 2, True)]
