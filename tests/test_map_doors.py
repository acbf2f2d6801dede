"""The slow-thinking trigger from the map's geometric doors (agent/doorframes.py `split_by_map_doors`,
agent/slow_thinking.py with `SlowThinkingConfig.trigger: map_doors`, mapping3d/frames.py
`pixels_from_points_world`), on a synthetic view: a wall 3 m ahead with one doorway in it."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace

import numpy as np
import pytest
from aerrnav.agent.aerr_config import SlowThinkingConfig
from aerrnav.agent.commonsense_reasoner import CommonsenseReasoner
from aerrnav.agent.doorframes import MapDoorView, split_by_map_doors
from aerrnav.agent.embedded_perception import (
    SemanticDetector,
    SemanticRoomClassifier,
    SemanticScorer,
    SemanticTagger,
)
from aerrnav.agent.perceive import Backends
from aerrnav.agent.slow_thinking import SlowThinking
from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Observation, Pose
from aerrnav.mapping3d.doors import DoorDetection
from aerrnav.mapping3d.frames import T_world_cam_from_pose, intrinsics_from_hfov, pixels_from_points_world
from aerrnav.planning.frontiers import Frontier

H, W, HFOV_DEG, CAMERA_M = 60, 80, 90.0, 1.5
K = intrinsics_from_hfov(W, H, HFOV_DEG)
WALL_X = 3.0  # the wall ahead (world x, m); the agent stands at the origin facing +x
DOOR = DoorDetection(center_xy_m=(WALL_X, 1.0), width_m=1.0, normal_yaw_rad=0.0, floor_id=0, confidence=0.9,
                     n_cells=8)  # the opening spans y in [0.5, 1.5]: left of the heading


def _column(y_world: float, x_world: float = WALL_X) -> float:
    """Image column of a world point at the camera's height, for the agent at the origin facing +x."""
    return float(K[0, 2] - K[0, 0] * y_world / x_world)


def view(depth_ahead_m: float = WALL_X, door_open: bool = True, yaw_rad: float = 0.0, step: int = 0) -> Observation:
    """The wall `depth_ahead_m` ahead; the doorway's columns see past the sensor's range (depth 0)."""
    depth = np.full((H, W), depth_ahead_m, np.float32)
    if door_open:
        depth[:, math.ceil(_column(1.5)) : math.floor(_column(0.5)) + 1] = 0.0
    T = T_world_cam_from_pose(np.zeros(3), yaw_rad, 0.0, CAMERA_M)
    return Observation(np.zeros((H, W, 3), np.uint8), depth, K.copy(), T, Pose((0.0, 0.0, 0.0), yaw_rad), step,
                       np.zeros((H, W), np.int32))


def test_pixels_from_points_world_inverts_the_camera() -> None:
    T = T_world_cam_from_pose(np.array([1.0, 2.0, 0.0]), 0.7, -0.3, CAMERA_M)
    uv_true = np.array([[10.0, 20.0], [70.5, 3.0], [39.5, 29.5]])
    depth_true = np.array([1.0, 2.5, 4.0])
    rays = np.c_[(uv_true - K[:2, 2]) / np.diag(K)[:2], np.ones(3)] * depth_true[:, None]
    points_world = rays @ T[:3, :3].T + T[:3, 3]
    uv, depth = pixels_from_points_world(points_world, K, T)
    assert np.allclose(uv, uv_true) and np.allclose(depth, depth_true)
    _, behind = pixels_from_points_world(np.array([[-5.0, 0.0, 1.5]]), K, T_world_cam_from_pose(np.zeros(3), 0.0, 0.0, 1.5))
    assert behind[0] < 0


def test_a_map_door_in_view_gives_a_door_band_between_its_jambs() -> None:
    regions = split_by_map_doors(view(), [DOOR], floor_z_m=0.0)
    assert [r.kind for r in regions] == ["side", "door", "side"]
    door = regions[1]
    assert door.col_start == math.floor(_column(1.5) + 0.5) and door.col_end == math.floor(_column(0.5) + 0.5) + 1
    assert door.door_instance_id is None
    assert door.bearing_rad == pytest.approx(math.atan2(1.0, WALL_X), abs=0.03)  # left of the heading
    assert (regions[0].col_start, regions[-1].col_end) == (0, W)
    assert all(a.col_end == b.col_start for a, b in itertools.pairwise(regions))  # they tile


@pytest.mark.parametrize(
    ("case", "obs", "door"),
    [
        ("a wall in front hides it", view(depth_ahead_m=1.5, door_open=False), DOOR),
        ("behind the camera", view(), DoorDetection((-WALL_X, 1.0), 1.0, 0.0, 0, 0.9, 8)),
        ("beyond the range", view(), DoorDetection((6.0, 1.0), 1.0, 0.0, 0, 0.9, 8)),
        ("out of the field of view", view(yaw_rad=math.pi / 2 + 0.9), DOOR),
    ],
)
def test_a_map_door_not_in_view_gives_one_view_band(case: str, obs: Observation, door: DoorDetection) -> None:
    regions = split_by_map_doors(obs, [door], floor_z_m=0.0)
    assert [(r.col_start, r.col_end, r.kind) for r in regions] == [(0, W, "view")], case


def test_something_just_in_front_of_the_door_hides_it_beyond_the_margin() -> None:
    blocked = view(depth_ahead_m=WALL_X - 0.5, door_open=False)  # a cupboard 0.5 m before the doorway
    assert [r.kind for r in split_by_map_doors(blocked, [DOOR], 0.0)] == ["view"]
    lenient = MapDoorView(occlusion_margin_m=0.6)
    assert [r.kind for r in split_by_map_doors(blocked, [DOOR], 0.0, lenient)] == ["side", "door", "side"]
    at_the_jambs = view(door_open=False)  # the depth shows the wall's own plane (a leaf in the opening)
    assert [r.kind for r in split_by_map_doors(at_the_jambs, [DOOR], 0.0)] == ["side", "door", "side"]


def test_overlapping_map_doors_merge() -> None:
    second = DoorDetection((WALL_X, 0.9), 1.0, 0.0, 0, 0.5, 8)
    regions = split_by_map_doors(view(), [DOOR, second], 0.0)
    assert [r.kind for r in regions].count("door") == 1


def _backends() -> Backends:
    return Backends(SemanticDetector({}), SemanticScorer({}), SemanticRoomClassifier({}), SemanticTagger({}),
                    CommonsenseReasoner(), {})


def _context(obs: Observation, doors: list[DoorDetection]) -> StepContext:
    layers = SimpleNamespace(doors=doors, z_m=0.0)  # what the trigger reads of the floor's layers
    return StepContext(obs, obs.step, "toilet", 0, np.zeros(2), 0.0, layers, math.radians(HFOV_DEG))  # type: ignore[arg-type]


def test_slow_thinking_trigger_switch() -> None:
    obs = view()
    pixels = SlowThinking(SlowThinkingConfig(), _backends())
    assert [r.kind for r in pixels.regions(_context(obs, [DOOR]))] == ["view"]  # no door-frame pixels
    maps = SlowThinking(SlowThinkingConfig(trigger="map_doors"), _backends())
    assert [r.kind for r in maps.regions(_context(obs, [DOOR]))] == ["side", "door", "side"]
    assert [r.kind for r in maps.regions(_context(obs, []))] == ["view"]
    assert SlowThinkingConfig().trigger == "door_pixels"  # the default is unchanged


def test_slow_thinking_on_map_doors_asks_the_reasoner() -> None:
    obs = view()
    frontiers = [Frontier(0, 0, "floor", (WALL_X + 1.0, 1.0), np.zeros((0, 2), np.int64), 1.0),  # through the door
                 Frontier(1, 0, "floor", (2.0, -1.5), np.zeros((0, 2), np.int64), 1.0)]  # this side, right
    asked: list[list[str]] = []

    class Recorder(CommonsenseReasoner):
        def choose_waypoint(self, target, candidates):  # type: ignore[no-untyped-def]
            asked.append([c.direction for c in candidates])
            return 0, "the door"

    backends = _backends()
    backends.reasoner = Recorder()
    slow = SlowThinking(SlowThinkingConfig(trigger="map_doors"), backends)
    chosen = slow.choose(_context(obs, [DOOR]), frontiers, np.array([4.0, 2.5]))
    assert asked == [["door", "side"]] and chosen == 0
    assert slow.holding()
    without = SlowThinking(SlowThinkingConfig(trigger="map_doors"), backends)
    assert without.choose(_context(obs, []), frontiers, np.array([4.0, 2.5])) is None
