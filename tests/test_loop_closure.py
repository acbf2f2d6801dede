"""Loop closure and pose-graph optimisation (mapping3d/loop_closure.py): candidate selection,
verification on clouds that do not overlap, the pose graph's line process, and a rendered walk
that spins, walks out and back and ends where it began, tracked with drift injected into its
odometry and with the rgbd odometry itself."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from aerrnav.mapping3d.loop_closure import (
    LoopClosure,
    LoopClosureConfig,
    LoopEdge,
    loop_candidates,
    optimise_pose_graph,
    path_lengths_m,
    translation_constraint,
    verify_loop,
)
from aerrnav.mapping3d.trajectory import absolute_trajectory_error, rotation_angle_deg

log = logging.getLogger(__name__)

CONFIG = LoopClosureConfig(candidate_radius_m=1.0, candidate_radius_per_m=0.1, min_gap_nodes=2, max_prechecks=2)


# -- candidates -----------------------------------------------------------------------------


@pytest.mark.parametrize(("positions", "expected"), [
    ([[0, 0, 0], [5, 0, 0], [0.5, 0, 0]], [0]),  # node 1 is too recent, node 0 near
    ([[3, 0, 0], [5, 0, 0], [0, 0, 0]], []),  # nothing near enough
    ([[0.9, 0, 0], [0.2, 0, 0], [9, 9, 9], [0, 0, 0]], [1, 0]),  # nearest first; node 2 too recent
    ([[0, 0, 0]], []),
])
def test_candidates_are_earlier_near_nodes_nearest_first(positions: list[list[float]], expected: list[int]) -> None:
    xyz = np.array(positions, dtype=float)
    assert loop_candidates(xyz, np.arange(len(xyz), dtype=float), CONFIG) == expected


def test_candidate_radius_grows_with_the_path_walked_since() -> None:
    xyz = np.array([[0.0, 0, 0], [0.0, 1.5, 0], [2.0, 0, 0], [1.4, 0, 0]])  # nodes 0, 1: 1.4 m, 2.05 m away
    near_path = np.array([0.0, 0.1, 0.2, 0.3])  # radii 1.03 m and 1.02 m
    far_path = np.array([0.0, 4.0, 8.0, 12.0])  # radii 2.2 m and 1.8 m
    assert loop_candidates(xyz, near_path, CONFIG) == []
    assert loop_candidates(xyz, far_path, CONFIG) == [0]
    assert np.allclose(path_lengths_m(xyz), [0.0, 1.5, 4.0, 4.6])


def test_translation_constraint_is_zero_for_one_wall_and_positive_for_a_corner() -> None:
    wall = np.tile([[1.0, 0.0, 0.0]], (50, 1))
    corner = np.concatenate([wall, np.tile([[0.0, 1.0, 0.0]], (50, 1)), np.tile([[0.0, 0.0, 1.0]], (50, 1))])
    assert translation_constraint(wall, wall) == pytest.approx(0.0, abs=1e-12)
    assert translation_constraint(corner, corner) == pytest.approx(1.0 / 3.0)
    assert translation_constraint(np.zeros((0, 3)), np.zeros((0, 3))) == 0.0


# -- verification ---------------------------------------------------------------------------


def _room_points(size_m: float = 3.0, step_m: float = 0.03, seed: int = 0) -> np.ndarray:
    """Points on the floor and three walls of a box room with a pillar (so every direction is pinned), in
    the frame of a camera standing in it (the normals face the camera, as a fragment's face its anchor)."""
    rng = np.random.default_rng(seed)
    u, v = np.meshgrid(np.arange(0, size_m, step_m), np.arange(0, 2.4, step_m))
    faces = [np.stack([u.ravel(), np.zeros(u.size), v.ravel()], 1),  # wall y = 0
             np.stack([np.zeros(u.size), u.ravel(), v.ravel()], 1),  # wall x = 0
             np.stack([u.ravel(), np.full(u.size, size_m), v.ravel()], 1)]  # wall y = size
    fu, fv = np.meshgrid(np.arange(0, size_m, step_m), np.arange(0, size_m, step_m))
    faces.append(np.stack([fu.ravel(), fv.ravel(), np.zeros(fu.size)], 1))  # floor
    pillar = np.stack([1.5 + 0.2 * np.cos(t := rng.uniform(0, 2 * np.pi, 3000)), 1.5 + 0.2 * np.sin(t),
                       rng.uniform(0, 2.4, 3000)], 1)
    points = np.concatenate([*faces, pillar]) + rng.normal(0, 0.002, (sum(len(f) for f in faces) + 3000, 3))
    return points - np.array([0.6, 1.0, 1.0])


def _clouds(points_target: np.ndarray, points_source: np.ndarray, config: LoopClosureConfig) -> tuple[Any, Any]:
    from aerrnav.mapping3d.loop_closure import fragment_cloud

    return fragment_cloud(points_source, config.voxel_size_m), fragment_cloud(points_target, config.target_voxel_m)


def _yaw(yaw_deg: float, xyz: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    a = math.radians(yaw_deg)
    T = np.eye(4)
    T[:2, :2] = [[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]]
    T[:3, 3] = xyz
    return T


def test_verification_recovers_a_small_offset_of_the_same_room() -> None:
    config = LoopClosureConfig(global_registration=False)
    room = _room_points()
    T_target_source = _yaw(4.0, (0.1, -0.05, 0.0))
    source_points = (room - T_target_source[:3, 3]) @ T_target_source[:3, :3]  # room seen from the moved source
    source, target = _clouds(room, source_points, config)
    verified = verify_loop(source, target, np.eye(4), config)
    assert verified is not None
    T, fitness, rmse_m, constraint = verified
    assert np.linalg.norm(T[:3, 3] - T_target_source[:3, 3]) < 0.02
    assert float(rotation_angle_deg((np.linalg.inv(T_target_source) @ T)[:3, :3])) < 0.5
    assert fitness > 0.8 and rmse_m < 0.02 and constraint > 0.05


@pytest.mark.parametrize("case", ["far_apart", "other_room", "empty", "one_wall"])
def test_verification_refuses_clouds_without_a_shared_well_constrained_surface(case: str) -> None:
    config = LoopClosureConfig()
    room = _room_points()
    if case == "far_apart":  # the same room, but the guess puts it 20 m away and no feature survives RANSAC
        source_points, guess = room + np.array([20.0, 0.0, 0.0]), np.eye(4)
    elif case == "other_room":  # random clutter against a box room
        source_points, guess = np.random.default_rng(1).uniform(0, 3, (8000, 3)), np.eye(4)
    elif case == "empty":
        source_points, guess = np.zeros((0, 3)), np.eye(4)
    else:  # one flat wall: any slide along it fits, so it pins nothing
        u, v = np.meshgrid(np.arange(0, 3, 0.03), np.arange(0, 2.4, 0.03))
        source_points = np.stack([u.ravel(), np.zeros(u.size), v.ravel()], 1)
        room, guess = source_points + np.array([0.3, 0.0, 0.0]), np.eye(4)
    source, target = _clouds(room, source_points, config)
    assert verify_loop(source, target, guess, config, max_correction_m=0.5) is None


# -- pose graph -----------------------------------------------------------------------------


def _square(drift_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """True and drifting node poses (8, 4, 4) around a 2 m square (a node every metre, 90 deg turns)."""
    true, odom = [np.eye(4)], [np.eye(4)]
    for k in range(1, 8):
        step = _yaw(90.0 if k % 2 == 0 else 0.0) @ _yaw(0.0, (1.0, 0.0, 0.0))
        true.append(true[-1] @ step)
        odom.append(odom[-1] @ _yaw(drift_deg) @ step)
    return np.array(true), np.array(odom)


def _odometry_edges(odom: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    return [(np.linalg.inv(odom[k]) @ odom[k + 1], 1000.0 * np.eye(6)) for k in range(len(odom) - 1)]


def test_a_true_loop_pulls_the_drift_back_and_a_false_one_is_pruned() -> None:
    true, odom = _square(1.0)
    start_error_m = np.linalg.norm(odom[7, :3, 3] - true[7, :3, 3])
    truth_loop = LoopEdge(7, 0, np.linalg.inv(true[0]) @ true[7], 1000.0 * np.eye(6), 0.8, 0.01, 0.2)
    optimised, kept = optimise_pose_graph(odom, _odometry_edges(odom), [truth_loop], LoopClosureConfig())
    assert len(kept) == 1
    assert np.linalg.norm(optimised[7, :3, 3] - true[7, :3, 3]) < 0.3 * start_error_m
    false_loop = LoopEdge(5, 1, _yaw(120.0, (2.0, -2.0, 0.0)), 1000.0 * np.eye(6), 0.5, 0.02, 0.1)
    optimised, kept = optimise_pose_graph(odom, _odometry_edges(odom), [false_loop], LoopClosureConfig())
    assert kept == []
    assert np.abs(optimised - odom).max() < 0.05  # the odometry stands


# -- rendered walk --------------------------------------------------------------------------


@dataclass
class Walk:
    """A spin of 360 deg, a walk out, a turn round, the walk back and a turn round again."""

    rgb: list[np.ndarray]
    depth_m: list[np.ndarray]
    K: np.ndarray
    T_world_cam: np.ndarray  # (N, 4, 4)


@pytest.fixture(scope="module")
def walk() -> Walk:
    from aerrnav.datasets.env import Action
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    scene = generate_house(0, HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120, max_steps=10_000))
    start = scene.stairs[0].bottom_entry_xyz  # walkable; a blocked step just leaves the pose as it was
    yaw = 0.0
    observations = [sim.reset(Episode("loop", scene.name, start, yaw, "chair", (), 0.0, 0.0))]
    plan = [Action.TURN_LEFT] * 12 + [Action.MOVE_FORWARD] * 4 + [Action.TURN_LEFT] * 6 + \
        [Action.MOVE_FORWARD] * 4 + [Action.TURN_LEFT] * 6
    observations += [sim.step(action) for action in plan]
    return Walk([o.rgb for o in observations], [o.depth_m for o in observations], observations[0].K,
                np.stack([o.T_world_cam for o in observations]))


WALK_CONFIG = LoopClosureConfig(fragment_frames=3, min_gap_nodes=3, candidate_radius_m=2.0)


def _drifting(T_true: np.ndarray, yaw_deg_per_frame: float, slide_m_per_frame: float) -> np.ndarray:
    """Odometry with a heading bias and a sideways slide each frame, as frame-to-frame odometry drifts."""
    odom = [T_true[0]]
    for k in range(1, len(T_true)):
        delta = np.linalg.inv(T_true[k - 1]) @ T_true[k]
        bias = np.eye(4)
        a = math.radians(yaw_deg_per_frame)  # about the camera's up axis (-y)
        bias[[0, 0, 2, 2], [0, 2, 0, 2]] = [math.cos(a), -math.sin(a), math.sin(a), math.cos(a)]
        bias[0, 3] = slide_m_per_frame
        odom.append(odom[-1] @ delta @ bias)
    return np.array(odom)


def _close_loops(walk: Walk, odom: np.ndarray, config: LoopClosureConfig) -> tuple[np.ndarray, LoopClosure]:
    loops = LoopClosure(config)
    for depth_m, T in zip(walk.depth_m, odom, strict=True):
        loops.add_frame(depth_m, walk.K, T)
    return loops.finish(), loops


def test_the_walk_returns_to_its_start(walk: Walk) -> None:
    end_to_start = np.linalg.inv(walk.T_world_cam[0]) @ walk.T_world_cam[-1]
    assert np.linalg.norm(end_to_start[:3, 3]) < 0.05
    assert float(rotation_angle_deg(end_to_start[:3, :3])) < 1.0


def test_loop_closure_takes_out_injected_drift(walk: Walk) -> None:
    odom = _drifting(walk.T_world_cam, 0.4, 0.01)
    corrected, loops = _close_loops(walk, odom, WALK_CONFIG)
    before = absolute_trajectory_error(odom, walk.T_world_cam, align=False)["rmse_m"]  # both start at the truth
    after = absolute_trajectory_error(corrected, walk.T_world_cam, align=False)["rmse_m"]
    heading_before = float(rotation_angle_deg((np.linalg.inv(walk.T_world_cam[-1]) @ odom[-1])[:3, :3]))
    heading_after = float(rotation_angle_deg((np.linalg.inv(walk.T_world_cam[-1]) @ corrected[-1])[:3, :3]))
    log.info("%d frames, %d nodes: %d loops (%d kept); ATE %.3f -> %.3f m, final heading error %.1f -> %.1f deg",
             len(odom), len(loops.T_world_node), loops.loops_found, loops.loops_kept, before, after, heading_before,
             heading_after)
    assert loops.loops_kept >= 1
    assert after < 0.75 * before  # what is left: drift inside the 3-frame fragments
    assert heading_after < 0.1 * heading_before


def test_loop_closure_never_spoils_exact_odometry(walk: Walk) -> None:
    corrected, _ = _close_loops(walk, walk.T_world_cam, WALK_CONFIG)
    assert absolute_trajectory_error(corrected, walk.T_world_cam)["rmse_m"] < 0.02


def test_rgbd_odometry_with_loop_closure_is_no_worse(walk: Walk) -> None:
    from aerrnav.mapping3d.pose_tracking import LoopClosingTracker, make_tracker

    plain = make_tracker("rgbd", walk.T_world_cam[0])
    tracker = make_tracker("rgbd", walk.T_world_cam[0], WALK_CONFIG)
    assert isinstance(tracker, LoopClosingTracker)
    odom = []
    for rgb, depth_m in zip(walk.rgb, walk.depth_m, strict=True):
        odom.append(plain.register(rgb, depth_m, walk.K))
        tracker.register(rgb, depth_m, walk.K)
    corrected = tracker.finish()
    before = absolute_trajectory_error(np.array(odom), walk.T_world_cam)["rmse_m"]
    after = absolute_trajectory_error(corrected, walk.T_world_cam)["rmse_m"]
    log.info("rgbd odometry ATE %.3f m, with loop closure %.3f m (%d loops, %d kept)", before, after,
             tracker.loops.loops_found, tracker.loops.loops_kept)
    assert after <= before + 0.01


def test_map_sequence_fuses_the_optimised_poses(walk: Walk, tmp_path: Path) -> None:
    from aerrnav.datasets.sequences import SequenceWriter
    from aerrnav.mapping3d.batch_map import map_sequence
    from aerrnav.mapping3d.mapper import MapperConfig
    from aerrnav.mapping3d.trajectory import read_tum_trajectory

    height_px, width_px = walk.depth_m[0].shape
    with SequenceWriter(tmp_path / "walk", walk.K, width_px, height_px) as writer:
        for i, (rgb, depth_m, T) in enumerate(zip(walk.rgb, walk.depth_m, walk.T_world_cam, strict=True)):
            writer.write(0.1 * i, rgb, depth_m, T)
    run = map_sequence(tmp_path / "walk", tmp_path / "map", MapperConfig(camera_height_m=None), odometry="rgbd",
                       loop_closure=WALK_CONFIG)
    assert run.loop_closure and run.loops_found is not None and run.loops_found >= 1
    assert run.ate_rmse_m is not None and run.ate_rmse_m < 0.1
    _, T_map = read_tum_trajectory(tmp_path / "map" / "trajectory.txt")
    assert len(T_map) == len(walk.rgb)


def test_cli_offers_loop_closure_and_depth_noise() -> None:
    from aerrnav.agent.cli import app
    from typer.testing import CliRunner

    runner = CliRunner()
    assert "--loop-closure" in runner.invoke(app, ["map", "--help"], terminal_width=200).output
    assert "--depth-noise" in runner.invoke(app, ["record", "--help"], terminal_width=200).output


def test_a_walls_far_face_does_not_match_its_near_face() -> None:
    """A 0.1 m wall seen from both rooms: the alignment slid by its thickness puts one face on the other,
    which counts only while the normals are not compared (`LoopClosureConfig.normal_min_dot`)."""
    from aerrnav.mapping3d.loop_closure import fragment_cloud, score_alignment

    v, w = np.meshgrid(np.arange(-1.5, 1.5, 0.03), np.arange(-1.0, 1.4, 0.03))
    face = np.stack([np.zeros(v.size), v.ravel(), w.ravel()], 1)  # the plane x = 0 (world m)
    target_camera, source_camera = np.array([-1.0, 0.0, 0.0]), np.array([1.1, 0.0, 0.0])
    target = fragment_cloud(face - target_camera, 0.035)  # the face x = 0, seen from x < 0
    source = fragment_cloud(face + np.array([0.1, 0.0, 0.0]) - source_camera, 0.06)  # the face x = 0.1, from x > 0.1
    true_T, slid_T = _yaw(0.0, (2.1, 0.0, 0.0)), _yaw(0.0, (2.0, 0.0, 0.0))
    assert score_alignment(source, target, slid_T, 0.04)[0] > 0.9  # every source point lies on the other face
    assert score_alignment(source, target, slid_T, 0.04, normal_min_dot=0.5)[0] == 0.0
    assert score_alignment(source, target, true_T, 0.04, normal_min_dot=0.5)[0] == 0.0  # 0.1 m apart: nothing shared


def test_odometry_edges_trust_the_level_cameras_tilt() -> None:
    """`LoopClosureConfig.level_information`: rotation information about the world's horizontal axes
    only (a level camera looking along world x: its y axis points down, so world up is -y)."""
    from aerrnav.mapping3d.loop_closure import odometry_edge_information

    config = LoopClosureConfig(level_information=1000.0, information_floor=1.0)
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]  # camera z along world x
    info = odometry_edge_information(np.zeros((6, 6)), T_world_cam, config)
    up_cam = np.array([0.0, -1.0, 0.0])
    assert up_cam @ info[:3, :3] @ up_cam == pytest.approx(1.0)  # yaw: the floor only
    for axis in (np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0])):  # pitch and roll
        assert axis @ info[:3, :3] @ axis == pytest.approx(1001.0)
    assert np.allclose(info[3:, 3:], np.eye(3)) and np.allclose(info[:3, 3:], 0.0)
    assert np.allclose(odometry_edge_information(np.zeros((6, 6)), T_world_cam,
                                                 config.model_copy(update={"level_information": 0.0})), np.eye(6))
