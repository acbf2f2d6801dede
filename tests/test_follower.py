"""Waypoint following (planning/follower.py) in a tiny kinematic loop, the PointNav hook, blocking."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.mapping3d.doors import DoorConfig
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
from aerrnav.planning.follower import (
    FollowerConfig,
    GeometricPointNav,
    WaypointFollower,
    point_at_arclength,
    project_on_path,
    to_agent_frame,
)
from aerrnav.planning.paths import obstacle_distance_m, path_length_m, shortest_path, traversable_mask
from aerrnav.planning.recovery import RecoveryConfig, interval_waypoints, ompl_grid_path

CELL = 0.05
BODY = AgentBody()


def make_layers(obstacle: np.ndarray) -> FloorLayers:
    n = obstacle.shape[0]
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), CELL, (n, n)), config=LayerConfig(),
                         door_config=DoorConfig())
    layers.obstacle_counts = np.where(obstacle, 3, 0).astype(np.int32)
    layers.explored = np.ones(obstacle.shape, bool)
    return layers


def room(n: int = 200) -> np.ndarray:
    obstacle = np.zeros((n, n), bool)
    obstacle[0, :] = obstacle[-1, :] = obstacle[:, 0] = obstacle[:, -1] = True
    return obstacle


class Kinematics:
    """The world for the test: turns by the body's angle; MOVE_FORWARD moves 0.25 m unless the
    disc swept along the step touches an obstacle cell (then the agent stays put, no sliding)."""

    def __init__(self, layers: FloorLayers, xy: np.ndarray, yaw: float) -> None:
        self.layers, self.xy, self.yaw = layers, np.asarray(xy, float), yaw
        self.collisions = 0

    def apply(self, action: Action) -> None:
        turn = math.radians(BODY.turn_angle_deg)
        if action == Action.TURN_LEFT:
            self.yaw += turn
        elif action == Action.TURN_RIGHT:
            self.yaw -= turn
        elif action == Action.MOVE_FORWARD:
            new = self.xy + BODY.forward_step_m * np.array([math.cos(self.yaw), math.sin(self.yaw)])
            seg = self.xy + np.linspace(0.0, 1.0, 26)[1:, None] * (new - self.xy)
            if obstacle_distance_m(self.layers.obstacle, self.layers.frame, seg, 1.0).min() < BODY.radius_m:
                self.collisions += 1
            else:
                self.xy = new


def drive(follower: WaypointFollower, world: Kinematics, path: np.ndarray, budget: int) -> tuple[str, list[Action]]:
    actions: list[Action] = []
    for _ in range(budget):
        d = follower.step(world.layers.obstacle, world.layers.frame, world.xy, world.yaw, path)
        path = d.path_xy
        if d.action is None:
            return d.status, actions
        actions.append(d.action)
        world.apply(d.action)
    return "budget", actions


def no_dithering(actions: list[Action]) -> bool:
    """Never a turn immediately undone by the opposite turn."""
    pairs = {(Action.TURN_LEFT, Action.TURN_RIGHT), (Action.TURN_RIGHT, Action.TURN_LEFT)}
    return not any((a, b) in pairs for a, b in itertools.pairwise(actions))


PILLAR_CASES = [
    # (name, start, yaw (deg), goal)
    ("straight across, facing the pillar", (2.0, 5.0), 0.0, (8.0, 5.0)),
    ("facing away from the goal", (2.0, 5.0), 180.0, (8.0, 5.0)),
    ("diagonal past a corner", (2.0, 2.5), 90.0, (7.5, 8.0)),
    ("hugging the pillar's side", (5.0, 3.4), 0.0, (5.0, 6.7)),
]


@pytest.mark.parametrize(("name", "start", "yaw", "goal"), PILLAR_CASES, ids=[c[0] for c in PILLAR_CASES])
def test_follower_reaches_goal_around_a_pillar(name, start, yaw, goal):
    obstacle = room()
    obstacle[80:120, 80:120] = True  # pillar x, y ∈ [4, 6)
    layers = make_layers(obstacle)
    trav = traversable_mask(layers, allow_unknown=False, margin_m=0.05)
    path = shortest_path(trav, layers.frame, np.array(start), np.array(goal))
    assert path is not None
    world = Kinematics(layers, np.array(start), math.radians(yaw))
    follower = WaypointFollower()
    # budget: forward steps for the path plus a full turn per metre
    budget = int(path_length_m(path) / BODY.forward_step_m * 1.5) + 12
    status, actions = drive(follower, world, path, budget)
    assert status == "reached", (status, len(actions))
    assert np.linalg.norm(world.xy - np.array(goal)) <= FollowerConfig().goal_tolerance_m + CELL
    assert world.collisions == 0
    assert no_dithering(actions)
    assert Action.STOP not in actions


def test_follower_on_an_ompl_path_through_a_door_with_waypoints():
    obstacle = room()
    obstacle[98:102, :] = True
    obstacle[98:102, 140:160] = False  # 1 m door at y ∈ [7, 8)
    layers = make_layers(obstacle)
    start, goal = np.array([2.0, 2.0]), np.array([8.0, 2.0])
    path = ompl_grid_path(layers, start, goal, RecoveryConfig())
    assert path is not None
    waypoints = interval_waypoints(path, RecoveryConfig().waypoint_interval_m, corner_deg=20.0)
    route = np.vstack([path[:1], waypoints])  # the waypoints, read as a polyline from the start
    world = Kinematics(layers, start, 0.0)
    status, actions = drive(WaypointFollower(), world, route, 150)
    assert status == "reached"
    assert world.collisions == 0
    assert no_dithering(actions)


def test_blocked_without_and_with_a_replanner():
    obstacle = room(100)
    obstacle[60, :] = True
    obstacle[60, 80:95] = False  # a gap far to the side
    layers = make_layers(obstacle)
    f = layers.frame
    pose, yaw = np.array([2.75, 2.0]), 0.0  # 0.25 m before the wall, facing it
    through_wall = np.array([[2.75, 2.0], [4.0, 2.0]])
    blocked = WaypointFollower().step(layers.obstacle, f, pose, yaw, through_wall)
    assert blocked.action is None and blocked.status == "blocked"

    trav = traversable_mask(layers, allow_unknown=False, margin_m=0.05)
    calls = []

    def replan(a, b):
        calls.append((a, b))
        return shortest_path(trav, f, a, b, snap_m=0.3)

    d = WaypointFollower(replanner=replan).step(layers.obstacle, f, pose, yaw, through_wall)
    assert len(calls) == 1
    np.testing.assert_allclose(calls[0][1], through_wall[-1])
    assert d.action in (Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD)
    assert d.path_xy is not through_wall and len(d.path_xy) > 2


def test_reached_and_deterministic():
    layers = make_layers(room(100))
    path = np.array([[1.0, 1.0], [3.0, 1.0]])
    fol = WaypointFollower()
    d = fol.step(layers.obstacle, layers.frame, np.array([2.9, 1.1]), 0.3, path)
    assert d.status == "reached" and d.action is None
    a = fol.step(layers.obstacle, layers.frame, np.array([1.0, 1.0]), 2.0, path)
    b = fol.step(layers.obstacle, layers.frame, np.array([1.0, 1.0]), 2.0, path)
    assert a.action == b.action == Action.TURN_RIGHT  # heading error 2 rad > 15°: turn toward the path
    assert a.status == "turning"
    c = fol.step(layers.obstacle, layers.frame, np.array([1.0, 1.0]), math.radians(10), path)
    assert c.action == Action.MOVE_FORWARD and c.status == "moving"  # within half a turn step


# ---------------------------------------------------------------- PointNav hook


class RecordingPolicy:
    def __init__(self, answer: Action) -> None:
        self.answer = answer
        self.seen: list[tuple[np.ndarray, object]] = []

    def act(self, goal_in_agent_frame_xy, depth):
        self.seen.append((np.asarray(goal_in_agent_frame_xy), depth))
        return self.answer


def test_pointnav_hook_gets_the_lookahead_in_the_agent_frame():
    layers = make_layers(room(100))
    path = np.array([[1.0, 1.0], [1.0, 4.0]])
    policy = RecordingPolicy(Action.MOVE_FORWARD)
    depth = np.ones((4, 4), np.float32)
    fol = WaypointFollower(FollowerConfig(lookahead_m=0.5), policy=policy)
    d = fol.step(layers.obstacle, layers.frame, np.array([1.0, 1.0]), math.pi / 2, path, depth=depth)
    assert d.action == Action.MOVE_FORWARD and d.status == "moving"
    goal_agent, seen_depth = policy.seen[0]
    np.testing.assert_allclose(goal_agent, [0.5, 0.0], atol=1e-12)  # facing +y: the look-ahead is straight ahead
    assert seen_depth is depth
    stop = WaypointFollower(policy=RecordingPolicy(Action.STOP)).step(
        layers.obstacle, layers.frame, np.array([1.0, 1.0]), 0.0, path)
    assert stop.action is None and stop.status == "reached"


GEOMETRIC_POINTNAV_CASES = [
    ("ahead", (2.0, 0.1), Action.MOVE_FORWARD),
    ("left", (1.0, 1.0), Action.TURN_LEFT),
    ("right", (0.5, -2.0), Action.TURN_RIGHT),
    ("behind", (-1.0, 0.01), Action.TURN_LEFT),
    ("just inside half a turn step", (1.0, math.tan(math.radians(14.9))), Action.MOVE_FORWARD),
    ("just outside half a turn step", (1.0, -math.tan(math.radians(15.1))), Action.TURN_RIGHT),
    ("within tolerance", (0.1, 0.1), Action.STOP),
]


@pytest.mark.parametrize(("name", "goal", "expected"), GEOMETRIC_POINTNAV_CASES,
                         ids=[c[0] for c in GEOMETRIC_POINTNAV_CASES])
def test_geometric_pointnav(name, goal, expected):
    assert GeometricPointNav().act(np.array(goal), None) == expected


def test_path_helpers():
    path = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0]])
    assert project_on_path(path, np.array([1.0, 0.5])) == pytest.approx(1.0)
    assert project_on_path(path, np.array([2.5, 1.0])) == pytest.approx(3.0)
    np.testing.assert_allclose(point_at_arclength(path, 2.5), [2.0, 0.5])
    np.testing.assert_allclose(point_at_arclength(path, 9.0), [2.0, 2.0])
    np.testing.assert_allclose(to_agent_frame(np.array([1.0, 1.0]), math.pi / 2, np.array([0.0, 1.0])), [0.0, 1.0],
                               atol=1e-12)


@pytest.mark.parametrize("keep_deg", [0.0, 20.0])
def test_a_path_between_two_headings_is_followed_without_a_turn_per_step(keep_deg: float) -> None:
    """A straight path 15° off the two nearest 30° headings: kept headings take under one turn per five
    steps forward; the nearest-heading rule (keep_heading_deg = 0) turns once every step or two."""
    layers = make_layers(room())
    start, goal = np.array([1.0, 5.0]), np.array([9.0, 5.0])
    path = np.vstack([start, goal])
    world = Kinematics(layers, start, math.radians(15.0))  # the headings are 15° + k·30°: 0° lies between two
    status, actions = drive(WaypointFollower(FollowerConfig(keep_heading_deg=keep_deg)), world, path, 200)
    assert status == "reached" and world.collisions == 0
    turns, forward = sum(a != Action.MOVE_FORWARD for a in actions), actions.count(Action.MOVE_FORWARD)
    if keep_deg:
        assert turns * 5 < forward, (turns, forward)
    else:
        assert turns * 3 >= forward, (turns, forward)  # the oscillation the kept heading removes
