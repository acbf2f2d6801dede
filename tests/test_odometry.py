"""Depth odometry with KISS-ICP, seeded and gated by a motion prior (mapping3d/odometry.py)."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from aerrnav.datasets.sequences import RgbdSequence, SequenceWriter
from aerrnav.mapping3d.odometry import (
    DepthOdometry,
    OdometryConfig,
    kiss_config_from,
    motion_deviation,
    points_cam_from_depth,
    within_gate,
)
from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_pose_error, rotation_angle_deg
from scipy.spatial.transform import Rotation

pytest.importorskip("kiss_icp")

log = logging.getLogger(__name__)

K_SMALL = np.array([[100.0, 0.0, 2.0], [0.0, 100.0, 1.0], [0.0, 0.0, 1.0]])


def _pose(xyz: tuple[float, float, float], rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = xyz
    return T


# The prior's error per frame: 5 cm to the camera's right and 3 deg of extra yaw (a turn
# about the camera's up axis, -y in the OpenCV camera frame). A constant bias, as a
# miscalibrated wheel odometry would give.
PRIOR_ERROR = _pose((0.05, 0.0, 0.0), (0.0, -3.0, 0.0))


# -- pure functions -------------------------------------------------------------------------


def test_back_projection_known_pixels() -> None:
    depth_m = np.zeros((3, 5), np.float32)
    depth_m[1, 2] = 2.0  # the principal point: straight ahead
    depth_m[1, 4] = 1.0  # two pixels right of it: x = 2 / 100 * z
    depth_m[2, 2] = 0.5  # one pixel below: y = +1 / 100 * z (y down)
    points_cam = points_cam_from_depth(depth_m, K_SMALL)
    assert np.allclose(points_cam, [[0.0, 0.0, 2.0], [0.02, 0.0, 1.0], [0.0, 0.005, 0.5]])


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf, -np.inf])
def test_back_projection_ignores_invalid_depth(bad: float) -> None:
    depth_m = np.full((3, 5), 1.0, np.float32)
    depth_m[0, 0] = bad
    points_cam = points_cam_from_depth(depth_m, K_SMALL)
    assert len(points_cam) == 14 and np.all(np.isfinite(points_cam))


@pytest.mark.parametrize(("stride_px", "n_points"), [(1, 15), (2, 6), (3, 2), (10, 1)])
def test_back_projection_stride(stride_px: int, n_points: int) -> None:
    assert len(points_cam_from_depth(np.ones((3, 5), np.float32), K_SMALL, stride_px)) == n_points


def test_back_projection_range_crop_is_euclidean() -> None:
    depth_m = np.ones((3, 5), np.float32)
    # Pixel (1, 2) lies on the axis (range 1 m); (0, 0) is off-axis: range > 1 m.
    points_cam = points_cam_from_depth(depth_m, K_SMALL, max_range_m=1.0)
    assert points_cam.tolist() == [[0.0, 0.0, 1.0]]


@pytest.mark.parametrize(
    ("T_est", "inside"),
    [
        (np.eye(4), True),
        (_pose((0.1, 0.0, 0.0)), True),
        (_pose((0.0, 0.1, 0.1)), True),
        (_pose((0.2, 0.0, 0.0)), False),
        (_pose((0.0, 0.0, 0.0), (0.0, 8.0, 0.0)), True),
        (_pose((0.0, 0.0, 0.0), (0.0, 12.0, 0.0)), False),
        (_pose((0.0, 0.0, 0.0), (11.0, 0.0, 0.0)), False),
    ],
)
def test_gate_is_relative_to_the_prior(T_est: np.ndarray, inside: bool) -> None:
    config = OdometryConfig(gate_max_translation_m=0.15, gate_max_rotation_deg=10.0)
    T_prior = _pose((0.0, 0.0, 0.25), (0.0, 30.0, 0.0))  # a commanded 30 deg turn plus a step
    assert within_gate(T_prior, T_prior @ T_est, config) is inside


def test_motion_deviation_hand_computed() -> None:
    translation_m, rotation_deg = motion_deviation(np.eye(4), _pose((0.3, 0.4, 0.0), (0.0, 0.0, 5.0)))
    assert translation_m == pytest.approx(0.5)
    assert rotation_deg == pytest.approx(5.0)


def test_config_is_frozen_and_strict() -> None:
    config = OdometryConfig()
    with pytest.raises(ValueError):
        OdometryConfig(voxel_size=0.1)
    with pytest.raises(ValueError):
        OdometryConfig(min_range_m=7.0, max_range_m=6.0)
    with pytest.raises(ValueError):
        config.voxel_size_m = 0.2
    assert all(field.description for field in OdometryConfig.model_fields.values())


def test_kiss_config_ignores_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("KISS_ICP_DATA", '{"max_range": 1.0, "min_range": 0.0, "deskew": true}')
    kiss = kiss_config_from(OdometryConfig(max_range_m=4.0))
    assert kiss.data.max_range == 4.0 and kiss.data.deskew is False
    assert kiss.mapping.voxel_size == OdometryConfig().voxel_size_m


# -- on rendered frames ---------------------------------------------------------------------


@dataclass
class Walk:
    """Depth frames and true camera poses of one short walk in the embedded simulator."""

    rgb: list[np.ndarray]
    depth_m: list[np.ndarray]
    K: np.ndarray
    T_world_cam: np.ndarray  # (N, 4, 4) true poses
    depth_m_turns: list[np.ndarray]  # 12 TURN_LEFTs in place from the walk's start
    T_world_cam_turns: np.ndarray


def _ground_floor_start(sim: object, scene: object) -> np.ndarray:
    """A walkable point of the ground storey away from walls (the navgraph also covers the roof)."""
    from scipy.spatial import cKDTree

    graph = sim.navgraph  # type: ignore[attr-defined]
    z0 = scene.floors[0].z_m  # type: ignore[attr-defined]
    ground = np.flatnonzero(np.abs(graph.node_xyz[:, 2] - z0) < 0.1)
    ground = ground[graph.component[ground] == np.bincount(graph.component[ground]).argmax()]
    xy = graph.node_xyz[ground, :2]
    neighbours = np.array([len(n) for n in cKDTree(xy).query_ball_point(xy, 1.0)])
    return graph.node_xyz[ground[np.argmax(neighbours)]]


@pytest.fixture(scope="module")
def walk() -> Walk:
    from aerrnav.datasets.env import Action
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    scene = generate_house(0, HouseConfig(n_floors=(1, 1), floor_area_m2=(60.0, 80.0)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120))
    episode = Episode("odometry", scene.name, tuple(_ground_floor_start(sim, scene)), 0.0, "chair", (), 0.0, 0.0)
    rng = np.random.default_rng(0)
    observations = [sim.reset(episode)]
    for _ in range(30):
        last = observations[-1]
        if last.collided or (last.depth_m > 0).mean() < 0.8:  # a wall right ahead: turn away
            action = Action.TURN_LEFT
        else:
            action = Action.MOVE_FORWARD if rng.random() < 0.6 else Action(int(rng.choice([2, 3])))
        observations.append(sim.step(action))
    turns = [sim.reset(episode)] + [sim.step(Action.TURN_LEFT) for _ in range(12)]
    return Walk([o.rgb for o in observations], [o.depth_m for o in observations], observations[0].K,
                np.stack([o.T_world_cam for o in observations]),
                [o.depth_m for o in turns], np.stack([o.T_world_cam for o in turns]))


def _run(depth_m: list[np.ndarray], K: np.ndarray, T_true: np.ndarray,
         config: OdometryConfig | None = None) -> tuple[np.ndarray, np.ndarray, DepthOdometry]:
    """Odometry and dead reckoning, both fed the perturbed true motion; (T_est, T_dead, odometry)."""
    odometry = DepthOdometry(config, initial_T_world_cam=T_true[0])
    T_est, T_dead = [odometry.register(depth_m[0], K)], [T_true[0]]
    for i in range(1, len(T_true)):
        prior = np.linalg.inv(T_true[i - 1]) @ T_true[i] @ PRIOR_ERROR
        T_dead.append(T_dead[-1] @ prior)
        T_est.append(odometry.register(depth_m[i], K, prior))
    return np.stack(T_est), np.stack(T_dead), odometry


def test_first_frame_is_the_initial_pose(walk: Walk) -> None:
    odometry = DepthOdometry(initial_T_world_cam=walk.T_world_cam[0])
    assert np.array_equal(odometry.register(walk.depth_m[0], walk.K), walk.T_world_cam[0])
    assert odometry.frames == 1 and odometry.rejected_frames == 0 and odometry.empty_frames == 0


def test_odometry_beats_perturbed_dead_reckoning(walk: Walk) -> None:
    T_est, T_dead, odometry = _run(walk.depth_m, walk.K, walk.T_world_cam)
    ate_est = absolute_trajectory_error(T_est, walk.T_world_cam, align=False)
    ate_dead = absolute_trajectory_error(T_dead, walk.T_world_cam, align=False)
    rpe_est = relative_pose_error(T_est, walk.T_world_cam)
    log.info("walk of %d frames: odometry ATE %.3f m (max %.3f), dead reckoning ATE %.3f m; RPE %.3f m / %.2f deg; "
             "%d rejected, %d empty", len(T_est), ate_est["rmse_m"], ate_est["max_m"], ate_dead["rmse_m"],
             rpe_est["trans_rmse_m"], rpe_est["rot_rmse_deg"], odometry.rejected_frames, odometry.empty_frames)
    assert ate_dead["rmse_m"] > 0.2  # the prior alone drifts
    assert ate_est["rmse_m"] < 0.5 * ate_dead["rmse_m"]
    assert rpe_est["rot_rmse_deg"] < 2.0  # the prior is 3 deg off every frame
    assert odometry.frames == len(T_est)


def test_recorded_walk_maps_through_the_sequence_reader(walk: Walk, tmp_path: Path) -> None:
    height_px, width_px = walk.depth_m[0].shape
    with SequenceWriter(tmp_path / "walk", walk.K, width_px, height_px) as writer:
        for i, (rgb, depth_m, T) in enumerate(zip(walk.rgb, walk.depth_m, walk.T_world_cam, strict=True)):
            writer.write(0.1 * i, rgb, depth_m, T)
    frames = list(RgbdSequence.open(tmp_path / "walk"))
    assert len(frames) == len(walk.depth_m)
    assert all(np.abs(f.depth_m - d).max() <= 0.5 / 5000 + 1e-6 for f, d in zip(frames, walk.depth_m, strict=True))
    T_true = np.stack([f.T_world_cam for f in frames if f.T_world_cam is not None])
    assert np.allclose(T_true, walk.T_world_cam, atol=1e-12)
    T_est, T_dead, _ = _run([f.depth_m for f in frames], frames[0].K, T_true)
    ate_est = absolute_trajectory_error(T_est, T_true, align=False)["rmse_m"]
    assert ate_est < 0.5 * absolute_trajectory_error(T_dead, T_true, align=False)["rmse_m"]


def test_turns_in_place_do_not_drift(walk: Walk) -> None:
    T_true = walk.T_world_cam_turns
    T_est, T_dead, _ = _run(walk.depth_m_turns, walk.K, T_true)
    yaw_error_est = float(rotation_angle_deg((np.linalg.inv(T_true[-1]) @ T_est[-1])[:3, :3]))
    yaw_error_dead = float(rotation_angle_deg((np.linalg.inv(T_true[-1]) @ T_dead[-1])[:3, :3]))
    log.info("12 turns of 30 deg: heading error %.2f deg (dead reckoning %.1f deg)", yaw_error_est, yaw_error_dead)
    assert yaw_error_dead == pytest.approx(36.0, abs=0.5)
    assert yaw_error_est < 0.25 * yaw_error_dead


def test_wild_estimate_is_gated(walk: Walk, monkeypatch: pytest.MonkeyPatch,
                                caplog: pytest.LogCaptureFixture) -> None:
    odometry = DepthOdometry(initial_T_world_cam=walk.T_world_cam[0])
    odometry.register(walk.depth_m[0], walk.K)
    prior = np.linalg.inv(walk.T_world_cam[0]) @ walk.T_world_cam[1]

    def wild(initial_guess: np.ndarray, **_: object) -> np.ndarray:
        return initial_guess @ _pose((1.0, 0.0, -0.5), (0.0, 40.0, 0.0))  # ICP "finds" 1.1 m and 40 deg more

    monkeypatch.setattr(odometry.kiss.registration, "align_points_to_map", wild)
    with caplog.at_level(logging.WARNING):
        T_world_cam = odometry.register(walk.depth_m[1], walk.K, prior)
    assert odometry.rejected_frames == 1
    assert "using the prior" in caplog.text
    assert np.allclose(T_world_cam, walk.T_world_cam[0] @ prior)
    assert np.allclose(odometry.kiss.last_delta, prior)  # the velocity is the accepted motion


def test_without_prior_nothing_is_gated(walk: Walk, monkeypatch: pytest.MonkeyPatch) -> None:
    odometry = DepthOdometry(initial_T_world_cam=walk.T_world_cam[0])
    odometry.register(walk.depth_m[0], walk.K)
    T_wild = _pose((1.0, 0.0, 0.0))
    monkeypatch.setattr(odometry.kiss.registration, "align_points_to_map", lambda **_: T_wild)
    T_world_cam = odometry.register(walk.depth_m[1], walk.K, None)
    assert odometry.rejected_frames == 0
    assert np.allclose(T_world_cam, walk.T_world_cam[0] @ T_wild)


def test_frame_without_depth_uses_the_prior(walk: Walk) -> None:
    odometry = DepthOdometry(initial_T_world_cam=walk.T_world_cam[0])
    odometry.register(walk.depth_m[0], walk.K)
    prior = _pose((0.0, 0.0, 0.25))
    blank = np.zeros_like(walk.depth_m[0])
    blank[0, 0] = np.nan
    T_world_cam = odometry.register(blank, walk.K, prior)
    assert odometry.empty_frames == 1 and odometry.rejected_frames == 0
    assert np.allclose(T_world_cam, walk.T_world_cam[0] @ prior)
    assert np.allclose(odometry.T_world_cam, T_world_cam)
