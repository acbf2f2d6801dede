"""Odometry without a motion prior (issue 19): the coarse motion search, and the trackers of
mapping3d/pose_tracking.py on walks rendered by the embedded simulator that climb a staircase
and turn in place by 30 deg a frame, given only the images."""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from aerrnav.mapping3d.motion_search import (
    MotionSearchConfig,
    candidate_motions,
    projective_agreement,
    sample_points,
    search_motion,
    shrink_rgbd,
)
from aerrnav.mapping3d.pose_tracking import make_tracker
from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_pose_error, rotation_angle_deg

log = logging.getLogger(__name__)


# -- pure functions -------------------------------------------------------------------------


@pytest.mark.parametrize(("yaw_deg", "forward_m", "axis_cam"), [
    (0.0, 0.25, (0.0, 0.0, 1.0)),
    (90.0, 1.0, (-1.0, 0.0, 0.0)),  # turned left: looks along the old -x (left)
    (-90.0, 1.0, (1.0, 0.0, 0.0)),
    (180.0, 0.5, (0.0, 0.0, -1.0)),
])
def test_candidate_motion_turns_then_moves_along_the_new_axis(
        yaw_deg: float, forward_m: float, axis_cam: tuple[float, float, float]) -> None:
    T = candidate_motions(np.array([yaw_deg]), np.array([forward_m]))[0]
    assert np.allclose(T[:3, 2], axis_cam, atol=1e-12)
    assert np.allclose(T[:3, 3], forward_m * np.array(axis_cam), atol=1e-12)
    assert np.allclose(T[:3, 1], [0.0, 1.0, 0.0])  # the up axis is kept
    assert rotation_angle_deg(T[:3, :3]) == pytest.approx(abs(yaw_deg))


def test_candidate_grid_order_and_size() -> None:
    T = candidate_motions(np.array([-30.0, 0.0, 30.0]), np.array([0.0, 0.1]))
    assert T.shape == (6, 4, 4)
    assert np.allclose(T[3], [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0.1], [0, 0, 0, 1]])


def test_shrunk_intrinsics_keep_the_pixel_centres() -> None:
    K = np.array([[200.0, 0.0, 159.5], [0.0, 200.0, 119.5], [0.0, 0.0, 1.0]])
    depth, colour, K_small = shrink_rgbd(np.zeros((240, 320, 3), np.uint8), np.ones((240, 320)), K, 4)
    assert depth.shape == (60, 80) and colour.shape == (60, 80, 3)
    # Small pixel (r, c) is big pixel (4r + 2, 4c + 2): the same ray.
    assert (4 * 10 + 2 - K[0, 2]) / K[0, 0] == pytest.approx((10 - K_small[0, 2]) / K_small[0, 0])


def test_agreement_is_one_for_the_true_motion_on_a_wall() -> None:
    K = np.array([[50.0, 0.0, 19.5], [0.0, 50.0, 14.5], [0.0, 0.0, 1.0]])
    depth = np.full((30, 40), 2.0, np.float32)
    colour = np.zeros((30, 40, 3), np.float32)
    colour[:, 20:] = 1.0  # an edge: half white
    points, colours = sample_points(depth, colour, K, 1000)
    moved = candidate_motions(np.array([0.0]), np.array([0.0, 0.5]))
    scores = projective_agreement(moved, points, colours, depth, colour, K, MotionSearchConfig())
    assert scores[0] == pytest.approx(1.0)
    assert scores[1] < 0.2  # half a metre nearer the wall: depths disagree


def test_empty_frame_scores_zero() -> None:
    K = np.eye(3)
    scores = projective_agreement(candidate_motions(np.zeros(1), np.zeros(1)), np.zeros((0, 3)),
                                  np.zeros((0, 3), np.float32), np.ones((4, 4), np.float32),
                                  np.zeros((4, 4, 3), np.float32), K, MotionSearchConfig())
    assert scores.tolist() == [0.0]


# -- rendered walks -------------------------------------------------------------------------


@dataclass
class Walk:
    """Images and true camera poses of a walk up a staircase, then 12 turns of 30 deg on top."""

    rgb: list[np.ndarray]
    depth_m: list[np.ndarray]
    K: np.ndarray
    T_world_cam: np.ndarray  # (N, 4, 4)
    turns_from: int  # index of the first frame of the turns


def _climb_actions(sim: object, start: np.ndarray, yaw_rad: float, goal: np.ndarray) -> list[object]:
    from aerrnav.datasets.action_search import plan_actions

    body = sim.config.body  # type: ignore[attr-defined]
    plan = plan_actions(sim.navgraph, body, tuple(start), yaw_rad,  # type: ignore[attr-defined]
                        lambda p: float(np.linalg.norm(np.subtract(p, goal)[:2])) / body.forward_step_m,
                        lambda p: float(np.linalg.norm(np.subtract(p, goal))) < 0.3,
                        1.5, 200_000, 0.1)
    assert plan is not None, "no path up the stairs"
    return list(plan[0])


@pytest.fixture(scope="module")
def walk() -> Walk:
    from aerrnav.datasets.env import Action
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    scene = generate_house(0, HouseConfig(n_floors=(2, 2), floor_area_m2=(60.0, 80.0)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120, max_steps=10_000))
    stair = scene.stairs[0]
    bottom, top = np.array(stair.bottom_entry_xyz), np.array(stair.top_entry_xyz)
    rect = stair.footprint_rects_xy[0]
    towards = np.array([(rect[0] + rect[2]) / 2.0, (rect[1] + rect[3]) / 2.0]) - bottom[:2]
    yaw_rad = math.atan2(towards[1], towards[0])
    observations = [sim.reset(Episode("climb", scene.name, tuple(bottom), yaw_rad, "chair", (), 0.0, 0.0))]
    for action in _climb_actions(sim, bottom, yaw_rad, top):
        observations.append(sim.step(action))  # type: ignore[arg-type]
    turns_from = len(observations)
    observations += [sim.step(Action.TURN_LEFT) for _ in range(12)]
    T_true = np.stack([o.T_world_cam for o in observations])  # no odometry noise configured: true poses
    return Walk([o.rgb for o in observations], [o.depth_m for o in observations], observations[0].K, T_true,
                turns_from)


def test_the_walk_climbs_and_turns(walk: Walk) -> None:
    rise_m = walk.T_world_cam[-1, 2, 3] - walk.T_world_cam[0, 2, 3]
    assert rise_m > 2.0  # a storey
    turns = np.linalg.inv(walk.T_world_cam[walk.turns_from - 1:-1]) @ walk.T_world_cam[walk.turns_from:]
    assert np.allclose(rotation_angle_deg(turns[:, :3, :3]), 30.0)
    assert np.allclose(turns[:, :3, 3], 0.0, atol=1e-9)  # pure rotations


def test_search_finds_a_30_degree_turn(walk: Walk) -> None:
    i = walk.turns_from
    T_true = np.linalg.inv(walk.T_world_cam[i - 1]) @ walk.T_world_cam[i]
    guess, score = search_motion(walk.rgb[i - 1], walk.depth_m[i - 1], walk.rgb[i], walk.depth_m[i], walk.K,
                                 MotionSearchConfig())
    assert float(rotation_angle_deg((np.linalg.inv(T_true) @ guess)[:3, :3])) <= 3.75 + 1e-6  # half a grid step
    assert score > 0.3  # about 60 % of the view overlaps; the grid step costs some


def _track(method: str, walk: Walk) -> np.ndarray:
    tracker = make_tracker(method, walk.T_world_cam[0])  # type: ignore[arg-type]
    return np.stack([tracker.register(rgb, depth, walk.K) for rgb, depth in zip(walk.rgb, walk.depth_m, strict=True)])


def test_rgbd_odometry_without_prior_climbs_and_turns(walk: Walk) -> None:
    T_est = _track("rgbd", walk)
    ate = absolute_trajectory_error(T_est, walk.T_world_cam, align=False)
    rpe = relative_pose_error(T_est, walk.T_world_cam)
    rise_error_m = abs((T_est[-1, 2, 3] - T_est[0, 2, 3]) - (walk.T_world_cam[-1, 2, 3] - walk.T_world_cam[0, 2, 3]))
    heading_error_deg = float(rotation_angle_deg((np.linalg.inv(walk.T_world_cam[-1]) @ T_est[-1])[:3, :3]))
    log.info("%d frames: ATE %.3f m (max %.3f), RPE %.4f m / %.3f deg, rise error %.3f m, final heading error "
             "%.2f deg", len(T_est), ate["rmse_m"], ate["max_m"], rpe["trans_rmse_m"], rpe["rot_rmse_deg"],
             rise_error_m, heading_error_deg)
    assert ate["rmse_m"] < 0.15
    assert rise_error_m < 0.15
    assert heading_error_deg < 3.0


@pytest.mark.parametrize(("refined_x_m", "alternative_x_m", "kept_x_m"), [
    (0.3, 0.0, 0.0),  # the solve slid along the wall: the colour edge says no
    (0.0, 0.3, 0.0),  # the solve is right, the alternative is not
    (0.0, 0.0, 0.0),
])
def test_translation_check_keeps_what_the_images_support(refined_x_m: float, alternative_x_m: float,
                                                         kept_x_m: float) -> None:
    from aerrnav.mapping3d.rgbd_odometry import most_supported, translation_variants

    K = np.array([[100.0, 0.0, 39.5], [0.0, 100.0, 29.5], [0.0, 0.0, 1.0]])
    depth = np.full((60, 80), 2.0, np.float32)  # a wall 2 m ahead: sliding along it changes no depth
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[:, 40:] = 255
    refined = candidate_motions(np.zeros(1), np.zeros(1))[0]
    refined[0, 3] = refined_x_m
    alternative = np.eye(4)
    alternative[0, 3] = alternative_x_m
    variants = translation_variants(refined, (alternative,))
    assert np.allclose(variants[:, :3, :3], refined[:3, :3]) and variants[1, 0, 3] == refined_x_m
    kept = most_supported(variants, (rgb, depth), (rgb, depth), K, MotionSearchConfig(), 1, 10_000)
    assert kept[0, 3] == pytest.approx(kept_x_m)


def test_distinct_hypotheses_differ_in_turn_and_score_near_the_best() -> None:
    from aerrnav.mapping3d.motion_search import distinct_hypotheses

    ranked = candidate_motions(np.array([0.0, 5.0, 30.0, 60.0]), np.zeros(1))
    scores = np.array([0.9, 0.85, 0.7, 0.5])
    kept = distinct_hypotheses(ranked, scores, 3, 15.0, 0.7)
    assert np.allclose(kept, ranked[[0, 2]])  # 5 deg is too close to 0 deg; 0.5 < 0.7 * 0.9
    assert len(distinct_hypotheses(ranked, scores, 1, 15.0, 0.0)) == 1


def test_map_sequence_with_rgbd_odometry_reports_its_errors(walk: Walk, tmp_path: Path) -> None:
    from aerrnav.datasets.sequences import SequenceWriter
    from aerrnav.mapping3d.batch_map import map_sequence
    from aerrnav.mapping3d.mapper import MapperConfig

    height_px, width_px = walk.depth_m[0].shape
    with SequenceWriter(tmp_path / "walk", walk.K, width_px, height_px) as writer:
        for i, (rgb, depth_m, T) in enumerate(zip(walk.rgb, walk.depth_m, walk.T_world_cam, strict=True)):
            writer.write(0.1 * i, rgb, depth_m, T)
    run = map_sequence(tmp_path / "walk", tmp_path / "map", MapperConfig(camera_height_m=None), odometry="rgbd")
    assert run.odometry == "rgbd" and run.frames == len(walk.rgb)
    assert run.ate_rmse_m is not None and run.ate_rmse_m < 0.15
    assert run.rpe_rot_rmse_deg is not None and run.rpe_rot_rmse_deg < 1.0
    assert run.odometry_s_per_frame is not None and run.odometry_s_per_frame > 0


def test_map_cli_rejects_an_unknown_odometry_method(tmp_path: Path) -> None:
    from aerrnav.agent.cli import app
    from typer.testing import CliRunner

    result = CliRunner().invoke(app, ["map", str(tmp_path), "--odometry", "orb_slam"])
    assert result.exit_code != 0
    assert "rgbd, model, kiss_icp" in result.output


@pytest.mark.parametrize(("photometric_check", "max_error_deg"), [(True, 2.0), (False, None)])
def test_a_turn_beside_walls_nearer_than_the_sensors_range(photometric_check: bool, max_error_deg: float | None) -> None:
    # A 30 deg turn in place where most of both views is a wall nearer than the sensor's minimum
    # range (no depth): the true turn carries the pixels with depth out of the previous view,
    # and a turn laying one bare wall onto another wins among them. The colours of every pixel
    # tell (photometric_check); without them the turn is taken about 90 deg wrong.
    from aerrnav.datasets.env import Pose
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
    from aerrnav.mapping3d.rgbd_odometry import RgbdOdometry, RgbdOdometryConfig

    sim = EmbeddedSim(generate_house(11, HouseConfig(n_floors=(3, 3))), SimConfig(width_px=320, height_px=240))
    views = [sim.render_pose(Pose((3.583, 5.5745, 0.0), yaw_rad)) for yaw_rad in (math.radians(120), math.radians(150))]
    assert all(0.2 < (o.depth_m > 0).mean() < 0.6 for o in views)  # half or more of each view has no depth
    odometry = RgbdOdometry(RgbdOdometryConfig(photometric_check=photometric_check), views[0].T_world_cam)
    T_est = [odometry.register(o.rgb, o.depth_m, o.K) for o in views][-1]
    error_deg = float(rotation_angle_deg((np.linalg.inv(views[1].T_world_cam) @ T_est)[:3, :3]))
    if max_error_deg is not None:
        assert error_deg < max_error_deg
    else:
        assert error_deg > 45.0  # the failure the check addresses, on this view


@pytest.mark.parametrize(("blank_max_valid", "max_error_deg"), [(0.02, 2.0), (0.0, None)])
def test_a_turn_after_a_frame_with_no_depth(blank_max_valid: float, max_error_deg: float | None) -> None:
    # Two steps towards a wall, the second ending nearer than the sensor's minimum range (a frame
    # with no depth and one colour), then a 30 deg turn: nothing in the blank frame tells the
    # turn, so it is registered onto the last frame with depth (blank_max_valid); without, the
    # turn is taken for another step.
    from aerrnav.datasets.env import Pose
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
    from aerrnav.mapping3d.rgbd_odometry import RgbdOdometry, RgbdOdometryConfig

    sim = EmbeddedSim(generate_house(13, HouseConfig(n_floors=(3, 3))), SimConfig(width_px=320, height_px=240))
    poses = [((2.0614, 4.501, 3.1189), math.pi), ((1.8114, 4.501, 3.1189), math.pi),
             ((1.5614, 4.501, 3.1189), math.pi), ((1.5614, 4.501, 3.1189), math.pi + math.radians(30.0))]
    views = [sim.render_pose(Pose(xyz, yaw_rad)) for xyz, yaw_rad in poses]
    assert (views[2].depth_m > 0).mean() < 0.02 < (views[3].depth_m > 0).mean()
    odometry = RgbdOdometry(RgbdOdometryConfig(blank_max_valid=blank_max_valid), views[0].T_world_cam)
    T_est = [odometry.register(o.rgb, o.depth_m, o.K) for o in views]
    turn_est, turn_true = (np.linalg.inv(T[2]) @ T[3] for T in (T_est, [o.T_world_cam for o in views]))
    error_deg = float(rotation_angle_deg((np.linalg.inv(turn_true) @ turn_est)[:3, :3]))
    if max_error_deg is not None:
        assert error_deg < max_error_deg
    else:
        assert error_deg > 20.0  # the failure the setting addresses, on this view
