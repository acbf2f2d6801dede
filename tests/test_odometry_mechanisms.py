"""The pieces issue 19's drift analysis (benchmarks/odometry_drift.py) added to pose-free RGB-D
odometry: translation-distinct hypotheses, scoring among the overlap, and the unicycle tie-break."""

from __future__ import annotations

import numpy as np
import pytest
from aerrnav.mapping3d.motion_search import (
    MotionSearchConfig,
    distinct_translations,
    projective_agreement,
    sample_points,
    tilt_motions,
)
from aerrnav.mapping3d.rgbd_odometry import (
    most_supported,
    prior_search_candidates,
    turn_about,
    unicycle_prior,
)
from scipy.spatial.transform import Rotation

from tests.planes import ROOM, K, motion, plane_depth


def test_distinct_translations_keep_apart_moves_of_any_turn() -> None:
    ranked = np.stack([motion((0, 0, 0)), motion((0, 0, 0.05), 5.0), motion((0, -0.16, 0.2)),
                       motion((0, 0, 0.3)), motion((0, 0, 0.6))])
    scores = np.array([0.9, 0.88, 0.7, 0.65, 0.5])
    kept = distinct_translations(ranked, scores, 4, 0.1, 0.7)
    assert np.allclose(kept, ranked[[0, 2, 3]])  # 5 cm is too near the first; 0.5 < 0.7 * 0.9
    assert len(distinct_translations(ranked, scores, 2, 0.1, 0.0)) == 2


def test_overlap_scoring_ignores_points_carried_out_of_view() -> None:
    depth = np.full((60, 80), 2.0, np.float32)
    colour = np.zeros((60, 80, 3), np.float32)
    points, colours = sample_points(depth, colour, K, 10_000)
    half_out = motion((0.8, 0.0, 0.0))  # 0.8 m right at 2 m: about half the view leaves the image
    all_out = motion((5.0, 0.0, 0.0))
    config = MotionSearchConfig()
    of_all = projective_agreement(np.stack([half_out, all_out]), points, colours, depth, colour, K, config)
    of_overlap = projective_agreement(np.stack([half_out, all_out]), points, colours, depth, colour, K, config,
                                      of_overlap=True)
    assert 0.4 < of_all[0] < 0.7 and of_overlap[0] == pytest.approx(1.0)
    assert of_all[1] == 0.0 and of_overlap[1] == 0.0  # nothing inside: no score, not 0 / 0


def test_overlap_scoring_prefers_no_slide_on_a_turn_in_a_featureless_room() -> None:
    # A turn in place in a grey room: a slide that brings more of the room into the previous
    # view scores higher among all points, not among the points in view.
    T0 = np.eye(4)
    T1 = T0 @ motion((0.0, 0.0, 0.0), 30.0)
    depth_prev, depth_cur = plane_depth(ROOM, T0), plane_depth(ROOM, T1)
    grey = np.full((60, 80, 3), 0.5, np.float32)
    points, colours = sample_points(depth_cur, grey, K, 10_000)
    candidates = np.stack([motion((0, 0, 0), 30.0), motion((0.3, 0.0, 0.15), 30.0)])
    config = MotionSearchConfig()
    of_overlap = projective_agreement(candidates, points, colours, depth_prev, grey, K, config, of_overlap=True)
    assert of_overlap[0] > of_overlap[1]


@pytest.mark.parametrize(("yaw_deg", "last_t", "prior_t"), [
    (30.0, (0.0, 0.0, 0.25), (0.0, 0.0, 0.0)),  # turning: in place
    (2.0, (0.0, 0.0, 0.25), (0.0, 0.0, 0.25)),  # straight on: as the last straight motion
    (0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
])
def test_unicycle_prior(yaw_deg: float, last_t: tuple[float, float, float],
                        prior_t: tuple[float, float, float]) -> None:
    T = motion((0.1, 0.0, 0.1), yaw_deg)
    prior = unicycle_prior(T, motion(last_t), 10.0)
    assert np.allclose(prior[:3, :3], T[:3, :3]) and np.allclose(prior[:3, 3], prior_t)


def test_level_unicycle_prior_drops_the_rise() -> None:
    # The last straight motion was a stair step (0.18 m up: camera y is down); level in the
    # world, the prior keeps only its forward part. Pitched 20 deg down, the world's up in the
    # camera frame is no longer -y, and the forward part is what is level in the world.
    step = motion((0.0, -0.18, 0.25))
    prior = unicycle_prior(motion((0.0, 0.0, 0.0), 1.0), step, 10.0, up_prev=np.array([0.0, -1.0, 0.0]))
    assert np.allclose(prior[:3, 3], (0.0, 0.0, 0.25))
    pitch = np.radians(20.0)
    up = np.array([0.0, -np.cos(pitch), -np.sin(pitch)])
    tilted = unicycle_prior(np.eye(4), motion((0.0, 0.0, 0.25)), 10.0, up_prev=up)
    assert float(tilted[:3, 3] @ up) == pytest.approx(0.0, abs=1e-12)
    assert np.linalg.norm(tilted[:3, 3]) == pytest.approx(0.25 * np.cos(pitch))
    assert np.allclose(unicycle_prior(motion((0.1, 0.0, 0.0), 30.0), step, 10.0, up_prev=up)[:3, 3], 0.0)
    level = unicycle_prior(_tilted(2.0), step, 10.0, up_prev=np.array([0.0, -1.0, 0.0]))
    assert np.allclose(level[:3, :3], np.eye(3))  # a 2 deg tilt with no turn: level, no rotation


def _tilted(pitch_deg: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians([pitch_deg, 0.0, 0.0])).as_matrix()
    return T


@pytest.mark.parametrize(("rotvec_deg", "axis", "turn_deg"), [
    ((0.0, 30.0, 0.0), (0.0, -1.0, 0.0), -30.0),  # a pure turn about the axis is kept
    ((1.3, -30.0, -1.3), (0.0, -1.0, 0.0), 30.0),  # a tilt on top of it is dropped
    ((5.0, 0.0, 0.0), (0.0, -1.0, 0.0), 0.0),  # a pure tilt: no turn
])
def test_turn_about_keeps_only_the_turn_about_the_axis(rotvec_deg: tuple[float, float, float],
                                                       axis: tuple[float, float, float], turn_deg: float) -> None:
    R = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    kept = Rotation.from_matrix(turn_about(R, np.array(axis))).as_rotvec(degrees=True)
    assert np.allclose(kept, turn_deg * np.array(axis), atol=0.05)


def test_most_supported_breaks_ties_towards_the_prior() -> None:
    depth = np.full((60, 80), 2.0, np.float32)  # a wall: slides along it tie
    rgb = np.zeros((60, 80, 3), np.uint8)
    candidates = np.stack([motion((0.2, 0.0, 0.0)), motion((0.0, 0.0, 0.0))])
    frame = (rgb, depth)
    first = most_supported(candidates, frame, frame, K, MotionSearchConfig(), 1, 5000, of_overlap=True)
    assert first[0, 3] == pytest.approx(0.2)  # all in view agree: a tie, and no prior: the first
    kept = most_supported(candidates, frame, frame, K, MotionSearchConfig(), 1, 5000, prior=np.eye(4),
                          tie_score=0.01, of_overlap=True)
    assert kept[0, 3] == pytest.approx(0.0)


def test_prior_search_candidates_raise_and_lower_the_prior() -> None:
    prior = motion((0.0, 0.0, 0.25))
    candidates = prior_search_candidates(prior, (-0.16, 0.0, 0.16))
    assert len(candidates) == 3 and np.allclose(candidates[0], prior)
    assert np.allclose(candidates[1:, :3, 3], [(0.0, 0.16, 0.25), (0.0, -0.16, 0.25)])  # up is -y


def test_tilt_motions_look_down_for_positive_pitch() -> None:
    T = tilt_motions(np.array([30.0, -30.0]))
    assert np.allclose(T[0, :3, 2], (0.0, 0.5, np.sqrt(3) / 2))  # the optical axis tilts towards +y
    assert np.allclose(T[1] @ T[0], np.eye(4)) and np.allclose(T[:, :3, 3], 0.0)


def test_level_prior_keeps_a_tilt_in_place() -> None:
    # Looking down 30 deg (with a little roll): the prior keeps the tilt about the camera's x
    # axis, drops the roll and any translation (a turn in place).
    R = Rotation.from_rotvec(np.radians([30.0, 0.0, 1.0])).as_matrix()
    T = np.eye(4)
    T[:3, :3] = R
    prior = unicycle_prior(T, motion((0.0, 0.0, 0.25)), 10.0, up_prev=np.array([0.0, -1.0, 0.0]))
    kept = Rotation.from_matrix(prior[:3, :3]).as_rotvec(degrees=True)
    assert np.allclose(kept, (30.0, 0.0, 0.0), atol=0.05) and np.allclose(prior[:3, 3], 0.0)


def test_turn_about_and_angle_agree_with_scipy_swing_twist() -> None:
    """The numpy swing-twist (`turn_about`) and angle (`angle_deg`) against scipy's quaternions."""
    from aerrnav.mapping3d.rgbd_odometry import angle_deg, turn_about

    rng = np.random.default_rng(4)
    for R in Rotation.random(200, random_state=5).as_matrix():
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        x, y, z, w = Rotation.from_matrix(R).as_quat()
        along = float(np.dot((x, y, z), axis))
        twist = Rotation.from_quat([*(along * axis), w]).as_matrix()  # from_quat normalises
        assert np.allclose(turn_about(R, axis), twist, atol=1e-6)
        assert abs(angle_deg(R) - np.degrees(Rotation.from_matrix(R).magnitude())) < 1e-6
    assert np.allclose(turn_about(np.eye(3), np.array([0.0, 1.0, 0.0])), np.eye(3))


def test_the_search_gives_near_ties_to_the_extra_candidates() -> None:
    """The same view twice: no motion scores best, a small turn (an extra candidate, off the grid)
    a little less (0.3 deg: half a pixel; 0.91 of the points against 1). With `extra_tie_score` covering the gap the extra ranks first; a 30 deg turn,
    clearly worse, does not."""
    from aerrnav.mapping3d.motion_search import MotionSearchConfig, ranked_motions

    depth = plane_depth(ROOM, np.eye(4))
    grey = np.full((*depth.shape, 3), 128, dtype=np.uint8)
    config = MotionSearchConfig(shrink_px=1, max_points=400)
    small_turn, big_turn = motion((0.0, 0.0, 0.0), 0.3), motion((0.0, 0.0, 0.0), 30.0)
    for extra, tie, first in ((small_turn, 0.0, False), (small_turn, 0.15, True), (big_turn, 0.15, False)):
        ranked, scores = ranked_motions(grey, depth, grey, depth, K, config, extra[None], extra_tie_score=tie)
        assert np.allclose(ranked[0], extra) == first, (tie, scores[:3])
        assert (scores[0] < scores.max()) == first  # the extra keeps its true score, not the bonus


def test_photometric_agreement_moves_pixels_without_depth_by_the_turn_alone() -> None:
    from aerrnav.mapping3d.motion_search import photometric_agreement, sample_pixels

    # Vertical colour bands fixed to directions (at infinity): a turn in place moves them, a
    # slide does not; pixels with no depth are scored all the same.
    def bands(yaw_deg: float) -> np.ndarray:
        u = np.arange(80)
        azimuth_deg = np.degrees(np.arctan((u - K[0, 2]) / K[0, 0])) - yaw_deg  # turning left moves the view left
        rgb = np.zeros((60, 80, 3), np.uint8)
        rgb[:, :, 0] = np.where((np.floor(azimuth_deg / 4.0) % 2) == 0, 255, 0)[None, :]
        return rgb

    depth_none = np.zeros((60, 80), np.float32)
    points, has_depth, colours = sample_pixels(depth_none, bands(10.0), K, 2)
    assert not has_depth.any() and np.allclose(points[:, 2], 1.0)
    candidates = np.stack([motion((0, 0, 0), 10.0), motion((0.5, 0.0, 0.3), 10.0), motion((0, 0, 0), 0.0),
                           motion((0, 0, 0), 6.0)])
    scores = photometric_agreement(candidates, points, has_depth, colours, bands(0.0).astype(np.float32) / 255.0, K,
                                   0.08)
    assert scores[0] > 0.95 and scores[1] == pytest.approx(scores[0])  # a slide moves no point at infinity
    assert scores[2] < 0.8 and scores[3] < 0.8
    # With depth, the slide moves the pixels and no longer agrees.
    points, has_depth, colours = sample_pixels(np.full((60, 80), 2.0, np.float32), bands(10.0), K, 2)
    assert has_depth.all()
    moved = photometric_agreement(candidates[:2], points, has_depth, colours, bands(0.0).astype(np.float32) / 255.0,
                                  K, 0.08)
    assert moved[1] < moved[0] - 0.2


def test_typical_stride_keeps_the_direction_and_the_rise() -> None:
    from aerrnav.mapping3d.rgbd_odometry import level_length_m, typical_stride

    up = np.array([0.0, -1.0, 0.0])  # a level camera: up is -y
    short = motion((0.0, 0.0, 0.1))  # a step the depth left free, taken short
    assert np.allclose(typical_stride(short, 0.25, up)[:3, 3], [0.0, 0.0, 0.25])
    flight_step = motion((0.0, -0.17, 0.25))  # up a tread: the rise is not stride
    assert level_length_m(flight_step[:3, 3], up) == pytest.approx(0.25)
    assert np.allclose(typical_stride(flight_step, 0.2, up)[:3, 3], [0.0, -0.17, 0.2])
    assert np.allclose(typical_stride(np.eye(4), 0.25, up), np.eye(4))  # no direction to move on in



def test_levelled_motions_turn_about_the_worlds_up_of_a_tilted_camera() -> None:
    from aerrnav.mapping3d.motion_search import levelled

    T_world_cam = _tilted(30.0)  # looking down 30 deg (the camera-like world of tests/planes: up is -y)
    up_cam = T_world_cam[:3, :3].T @ np.array([0.0, -1.0, 0.0])
    turn_and_step = motion((0.0, 0.0, 0.25), 0.0) @ motion((0.0, 0.0, 0.0), 30.0)
    T = levelled(turn_and_step[None], up_cam)[0]
    axis = Rotation.from_matrix(T[:3, :3]).as_rotvec()
    assert np.allclose(np.abs(axis @ up_cam), np.radians(30.0))  # about the world's up
    moved_world = T_world_cam[:3, :3] @ T[:3, 3]
    assert abs(moved_world[1]) < 1e-9 and np.linalg.norm(moved_world) == pytest.approx(0.25)  # level
    assert np.allclose(levelled(turn_and_step[None], np.array([0.0, -1.0, 0.0]))[0], turn_and_step)
