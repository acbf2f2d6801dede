"""Recovery state (planning/recovery.py): stuck detector, OMPL far path, waypoints, near actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
from aerrnav.planning.paths import obstacle_distance_m, path_length_m
from aerrnav.planning.recovery import (
    RecoveryConfig,
    clearance_map_m,
    densify,
    interval_waypoints,
    is_stuck,
    near_recovery_actions,
    ompl_grid_path,
    polyline_valid,
    recovery_kind,
    segment_clear,
    valid_cells,
)

CELL = 0.05
BODY = AgentBody()


def make_layers(obstacle: np.ndarray, explored: np.ndarray | None = None) -> FloorLayers:
    n = obstacle.shape[0]
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), CELL, (n, n)), config=LayerConfig(),
                         door_config=DoorConfig())
    layers.obstacle_counts = np.where(obstacle, 3, 0).astype(np.int32)
    layers.explored = np.ones(obstacle.shape, bool) if explored is None else explored
    return layers


def room(n: int = 200) -> np.ndarray:
    """n × n cells walled round (one-cell walls)."""
    obstacle = np.zeros((n, n), bool)
    obstacle[0, :] = obstacle[-1, :] = obstacle[:, 0] = obstacle[:, -1] = True
    return obstacle


def room_with_door() -> np.ndarray:
    """10 m × 10 m; a wall at x ∈ [4.9, 5.1) with a 1 m door at y ∈ [7, 8)."""
    obstacle = room()
    obstacle[98:102, :] = True
    obstacle[98:102, 140:160] = False
    return obstacle


# ---------------------------------------------------------------- stuck detector


def straight(n: int, step: float = 0.25) -> np.ndarray:
    return np.column_stack([np.arange(n) * step, np.zeros(n)])


STUCK_CASES = [
    ("moving straight", straight(20), False),
    ("moving every other step (turns between)", np.repeat(straight(10), 2, axis=0), False),
    ("oscillating between two cells", np.array([[0.0, 0.0], [0.25, 0.0]] * 10), True),
    ("oscillating around a corner", np.array([[0.0, 0.0], [0.25, 0.0], [0.25, 0.25], [0.0, 0.25]] * 5), True),
    ("stationary", np.zeros((20, 2)), True),
    ("stationary, but fewer than N_rec positions", np.zeros((19, 2)), False),
    ("stationary after a long walk", np.vstack([straight(40), np.full((20, 2), [9.75, 0.0])]), True),
    ("just stopped after a long walk", np.vstack([straight(40), np.full((5, 2), [9.75, 0.0])]), False),
    ("xyz positions", np.column_stack([np.zeros((20, 2)), np.ones(20)]), True),
]


@pytest.mark.parametrize(("name", "positions", "stuck"), STUCK_CASES, ids=[c[0] for c in STUCK_CASES])
def test_is_stuck(name, positions, stuck):
    c = RecoveryConfig()
    assert is_stuck(positions, c.n_rec, c.d_rec_m) is stuck


@pytest.mark.parametrize(("goal", "kind"), [((1.0, 0.0), "near"), ((2.0, 0.0), "near"), ((2.1, 0.0), "far"),
                                            ((3.0, 4.0), "far")])
def test_recovery_kind(goal, kind):
    assert recovery_kind(np.zeros(2), np.array(goal), RecoveryConfig()) == kind


# ---------------------------------------------------------------- far recovery: OMPL


def assert_keeps_clearance(layers: FloorLayers, path: np.ndarray) -> None:
    samples = densify(path, CELL / 8)
    clearance = clearance_map_m(layers.obstacle, CELL)
    i, j, inside = layers.frame.ij_from_xy(samples)
    assert inside.all()
    # the validity rule: centre clearance of every sample's cell > radius + half a cell
    assert (clearance[i, j] > BODY.radius_m + 0.5 * CELL).all()
    # and, measured to the obstacle cells' edges, the body never touches an obstacle square
    # closer than radius − half a cell (the rule's residual for points off cell centres)
    d = obstacle_distance_m(layers.obstacle, layers.frame, samples, 1.0)
    assert d.min() > BODY.radius_m - 0.5 * CELL


def test_ompl_path_through_door_keeps_clearance():
    layers = make_layers(room_with_door())
    start, goal = np.array([2.0, 2.0]), np.array([8.0, 2.0])
    path = ompl_grid_path(layers, start, goal, RecoveryConfig())
    assert path is not None
    np.testing.assert_allclose(path[0], start)
    np.testing.assert_allclose(path[-1], goal)
    assert_keeps_clearance(layers, path)
    # through the door: the path crosses the wall's line at 7 m < y < 8 m
    crossing = densify(path, 0.01)
    at_wall = crossing[np.abs(crossing[:, 0] - 5.0) < 0.02]
    assert ((at_wall[:, 1] > 7.0) & (at_wall[:, 1] < 8.0)).all()
    # near the shortest any-angle route (≈ 12.2 m); simplified, so only a few vertices
    assert path_length_m(path) < 13.5
    assert len(path) <= 12


@pytest.mark.parametrize("planner", ["RRTConnect", "RRT"])
def test_ompl_same_seed_same_path(planner):
    layers = make_layers(room_with_door())
    start, goal = np.array([2.0, 2.0]), np.array([8.0, 2.0])
    c = RecoveryConfig(planner=planner, seed=7)
    a = ompl_grid_path(layers, start, goal, c)
    ompl_grid_path(layers, goal, start, RecoveryConfig(planner=planner, seed=3))  # other use of the RNG between
    b = ompl_grid_path(layers, start, goal, c)
    assert a is not None and b is not None
    np.testing.assert_array_equal(a, b)


def test_ompl_around_a_pillar():
    obstacle = room()
    obstacle[80:120, 80:120] = True  # a 2 m pillar in the middle
    layers = make_layers(obstacle)
    start, goal = np.array([3.0, 5.0]), np.array([7.0, 5.0])
    path = ompl_grid_path(layers, start, goal)  # its speed is a figure of benchmarks/planning.py
    assert path is not None
    assert_keeps_clearance(layers, path)
    assert path_length_m(path) < 2 * 4.0


def test_ompl_unreachable_and_snapping():
    obstacle = room()
    obstacle[98:102, :] = True  # no door
    layers = make_layers(obstacle)
    assert ompl_grid_path(layers, np.array([2.0, 2.0]), np.array([8.0, 2.0]), RecoveryConfig(planner_time_s=0.05)) is None
    # a goal on unexplored ground (a frontier) is snapped onto the seen free space
    explored = np.zeros((200, 200), bool)
    explored[:, :120] = True
    layers = make_layers(room(), explored)
    goal = np.array([5.0, 6.3])  # 0.3 m past the explored edge at y = 6.0
    path = ompl_grid_path(layers, np.array([5.0, 2.0]), goal)
    assert path is not None
    assert np.linalg.norm(path[-1] - goal) < 0.4
    assert path[-1][1] < 6.0
    assert ompl_grid_path(layers, np.array([5.0, 2.0]), goal, RecoveryConfig(snap_m=0.1)) is None
    assert ompl_grid_path(layers, np.array([5.0, 2.0]), goal, RecoveryConfig(allow_unknown=True)) is not None
    # a start pressed against a wall (inside the clearance band) is snapped out of it
    path = ompl_grid_path(layers, np.array([0.15, 2.0]), np.array([5.0, 2.0]))
    assert path is not None and path[0][0] > 0.15


def test_restarts_keep_the_shortest_and_discrete_motion_check():
    layers = make_layers(room_with_door())
    start, goal = np.array([2.0, 2.0]), np.array([8.0, 2.0])
    one = ompl_grid_path(layers, start, goal, RecoveryConfig(restarts=1, seed=5))
    three = ompl_grid_path(layers, start, goal, RecoveryConfig(restarts=3, seed=5))
    assert one is not None and three is not None
    assert path_length_m(three) <= path_length_m(one) + 1e-12  # the first of the three is `one`
    discrete = ompl_grid_path(layers, start, goal, RecoveryConfig(motion_check="discrete"))
    assert discrete is not None
    assert polyline_valid(valid_cells(layers, BODY.radius_m, False, RecoveryConfig().clearance_margin_m),
                          layers.frame, discrete)


def test_segment_clear_is_the_exact_cell_walk():
    """Against very dense sampling of random segments on random masks."""
    rng = np.random.default_rng(0)
    for _ in range(300):
        valid = rng.random((12, 12)) < 0.85
        a, b = rng.uniform(0, 12, 2), rng.uniform(0, 12, 2)
        pts = a + np.linspace(0.0, 1.0, 20001)[:, None] * (b - a)
        cells = np.floor(pts).astype(int)
        dense = bool(valid[cells[:, 0], cells[:, 1]].all())
        assert segment_clear(valid.astype(np.uint8).tobytes(), (12, 12), tuple(a), tuple(b)) is dense
    # a segment that clips a blocked cell's corner by 0.02 cell is caught; one passing 0.02 cell beside is not
    valid = np.ones((4, 4), bool)
    valid[2, 2] = False  # the square [2, 3) × [2, 3)
    vb = valid.astype(np.uint8).tobytes()
    assert not segment_clear(vb, (4, 4), (1.5, 2.54), (2.54, 1.5))  # x + y = 4.04
    assert segment_clear(vb, (4, 4), (1.5, 2.46), (2.46, 1.5))  # x + y = 3.96
    samples = (1.5, 2.54) + np.linspace(0, 1, 4)[:, None] * np.array([1.04, -1.04])  # every 0.49 cell
    assert valid[tuple(np.floor(samples).astype(int).T)].all()  # ... would miss the clip
    assert not segment_clear(vb, (4, 4), (1.0, 1.0), (5.0, 1.0))  # leaves the grid


# ---------------------------------------------------------------- waypoints


WAYPOINT_CASES = [
    ("straight 3.5 m", [[0, 0], [3.5, 0]], 1.0, None, [[1, 0], [2, 0], [3, 0], [3.5, 0]]),
    ("last interval point too close to the goal", [[0, 0], [3.05, 0]], 1.0, None, [[1, 0], [2, 0], [3.05, 0]]),
    ("shorter than the interval", [[0, 0], [0.4, 0]], 1.0, None, [[0.4, 0]]),
    ("around a corner by arc length", [[0, 0], [1.5, 0], [1.5, 1.5]], 1.0, None, [[1, 0], [1.5, 0.5], [1.5, 1.5]]),
    ("corner kept", [[0, 0], [1.5, 0], [1.5, 1.5]], 1.0, 30.0, [[1, 0], [1.5, 0], [1.5, 1], [1.5, 1.5]]),
    ("gentle bend not kept", [[0, 0], [1.5, 0], [3.0, 0.2]], 1.0, 30.0, None),
    ("single point", [[2, 2]], 1.0, None, [[2, 2]]),
]


@pytest.mark.parametrize(("name", "path", "interval", "corner", "expected"), WAYPOINT_CASES,
                         ids=[c[0] for c in WAYPOINT_CASES])
def test_interval_waypoints(name, path, interval, corner, expected):
    path = np.asarray(path, float)
    got = interval_waypoints(path, interval, corner)
    np.testing.assert_allclose(got[-1], path[-1])  # always ends at the goal
    if expected is not None:
        np.testing.assert_allclose(got, np.asarray(expected, float), atol=1e-9)
    else:
        assert not any(np.allclose(w, path[1]) for w in got)


def test_interval_waypoint_spacing_on_a_planned_path():
    layers = make_layers(room_with_door())
    path = ompl_grid_path(layers, np.array([2.0, 2.0]), np.array([8.0, 2.0]))
    assert path is not None
    wps = interval_waypoints(path, 0.75)
    along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(densify(path, 0.005), axis=0), axis=1))])
    # arc length of every waypoint along the path: multiples of the interval, then the goal
    pts = densify(path, 0.005)
    s = np.array([along[np.argmin(np.linalg.norm(pts - w, axis=1))] for w in wps])
    np.testing.assert_allclose(s[:-1], 0.75 * np.arange(1, len(wps)), atol=0.01)
    assert 0.075 <= s[-1] - s[-2] <= 0.75 + 0.01
    assert len(wps) == math.ceil(path_length_m(path) / 0.75 - 0.1)


# ---------------------------------------------------------------- near recovery


def simulate(layers: FloorLayers, xy: np.ndarray, yaw: float, actions: list[Action]) -> tuple[np.ndarray, float, int]:
    """Apply actions kinematically; a MOVE_FORWARD whose swept disc touches an obstacle cell fails.
    Returns the final pose and the number of blocked moves."""
    blocked = 0
    turn = math.radians(BODY.turn_angle_deg)
    for a in actions:
        if a == Action.TURN_LEFT:
            yaw += turn
        elif a == Action.TURN_RIGHT:
            yaw -= turn
        elif a == Action.MOVE_FORWARD:
            new = xy + BODY.forward_step_m * np.array([math.cos(yaw), math.sin(yaw)])
            seg = densify(np.vstack([xy, new]), 0.01)[1:]
            if obstacle_distance_m(layers.obstacle, layers.frame, seg, 1.0).min() < BODY.radius_m:
                blocked += 1
            else:
                xy = new
    return xy, yaw, blocked


def test_near_recovery_backs_out_of_a_dead_end():
    """Facing the end wall of a 0.6 m wide corridor, the goal through that wall: back out, re-aim."""
    obstacle = room(100)
    obstacle[40:70, 40] = obstacle[40:70, 52] = True  # corridor walls y = 2.0 and y = 2.6, along x
    obstacle[70, 40:53] = True  # dead end at x = 3.5
    layers = make_layers(obstacle)
    pose, yaw = np.array([3.25, 2.325]), 0.0  # 0.25 m from the dead end, facing it
    goal = np.array([4.5, 2.3])
    actions = near_recovery_actions(layers, pose, yaw, goal)
    assert actions[0] in (Action.TURN_LEFT, Action.TURN_RIGHT)
    assert Action.MOVE_FORWARD in actions
    assert Action.STOP not in actions
    end, end_yaw, blocked = simulate(layers, pose, yaw, actions)
    assert blocked == 0
    assert end[0] < pose[0] - 0.2  # backed out along the corridor
    bearing = math.atan2(goal[1] - end[1], goal[0] - end[0])
    assert abs((end_yaw - bearing + math.pi) % (2 * math.pi) - math.pi) <= math.radians(15) + 1e-9
    assert near_recovery_actions(layers, pose, yaw, goal) == actions  # pure


NEAR_CASES = [
    # (name, yaw, goal, expected actions)
    ("goal straight ahead and clear", 0.0, (6.0, 5.0), [Action.MOVE_FORWARD]),
    ("goal to the left", 0.0, (5.0, 6.0), [Action.TURN_LEFT] * 3 + [Action.MOVE_FORWARD]),
    ("goal behind, right", math.radians(90), (5.5, 4.0), [Action.TURN_RIGHT] * 5 + [Action.MOVE_FORWARD]),
]


@pytest.mark.parametrize(("name", "yaw", "goal", "expected"), NEAR_CASES, ids=[c[0] for c in NEAR_CASES])
def test_near_recovery_in_the_open(name, yaw, goal, expected):
    layers = make_layers(room(200))
    assert near_recovery_actions(layers, np.array([5.0, 5.0]), yaw, np.array(goal)) == expected


def test_near_recovery_boxed_in_only_turns():
    obstacle = room(100)
    obstacle[45:56, 45] = obstacle[45:56, 55] = obstacle[45, 45:56] = obstacle[55, 45:56] = True  # 0.5 m box
    layers = make_layers(obstacle)
    actions = near_recovery_actions(layers, np.array([2.525, 2.525]), 0.0, np.array([4.0, 2.5]))
    assert actions and all(a in (Action.TURN_LEFT, Action.TURN_RIGHT) for a in actions)
