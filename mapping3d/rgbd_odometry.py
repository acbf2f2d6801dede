"""Frame-to-frame RGB-D odometry started by a coarse motion search (dense solve: damped
point-to-plane, damped_icp.py, or Open3D's tensor RGB-D odometry).

Per frame (`RgbdOdometry.register`):

    depth = bilateral_inverse_depth(depth)                              # with `depth_filter_px` (on)
    ranked = ranked_motions(previous frame, this frame)                # coarse search (or constant velocity / identity)
    guesses = distinct_hypotheses(ranked) + the best distinct step      # `hypotheses` turns, `step_hypotheses` steps
    guesses += the best turn by every pixel's colour, where it refutes the first  # `photometric_check`
    refined = [dense_solve(cur -> prev, from g) for g in guesses]       # damped_align (4 px, 2 px) or Open3D's
    steps = distinct_translations(ranked) + (last motion, robot prior)           # distinct moves
    variants = translation_variants(refined, guesses + steps)    # less those the colours refute, with that guess
    T_prev_cur = most_supported(variants, prior)                        # no unsupported slide
    T_prev_cur = most_supported(dense_solve(from T_prev_cur), T_prev_cur)  # with `rerefine` (off)
    T_prev_cur = damped_point_to_plane(from T_prev_cur, anchored at the prior)  # free directions: the prior's
    T_world_cam = T_world_prev @ T_prev_cur
    T_world_cam = levelled by the floor in view (floor_gravity.py)  # `floor_gravity`

The check (`most_supported`) scores every candidate by how many of the current frame's points
land on a pixel of the previous frame with matching depth and colour, at the previous frame's
full resolution: on a shrunk previous frame "no motion" is favoured, because only it maps
pixels exactly onto pixel centres while any other motion resamples the edges. Candidates
within `prior_tie_score` of the best are tied, and the tie goes to the one nearest the robot
motion prior (`motion_prior`). The last step (`anchor_to_prior`) settles what neither the check
nor the depth can: a damped point-to-plane solve from the kept motion, anchored at the prior
(the kept rotation, the prior's translation, level in the world with `prior_level`, at the median of the recent
strides with `prior_stride_frames`), so a
translation the depth leaves free (along a corridor, along a wall filling the view, up a
wall) ends at the prior's and one it fixes comes from the depth. With `prior_ground` the prior
rises where the ground seen under the new position (from earlier frames, ground_heights.py) is
higher or lower, so a flight's step facing a wall climbs. Each frame's depth is first
bilateral-filtered on inverse depth (`depth_filter_px`, depth_filter.py): a sensor's noise
and disparity steps would otherwise turn the normals the damped solves read.

Frames. Open3D's odometry works in the camera frame of frames.py (OpenCV: x right, y down,
z forward) and returns `source_to_target`, the transform taking source-camera points into the
target camera; with source = current and target = previous frame that is T_prev_cur, the
current camera's pose in the previous camera's frame. Depth goes in as float32 metres
(depth_scale 1), colour as float32 in [0, 1].

Where Open3D's solver (dense_solver 'open3d') meets a singular system (a frame seeing one
plane, or nothing) the frame is counted in `failed_frames` and solved by damped point-to-plane
from the guess instead (damped_icp.py), which takes from the depth what it fixes and keeps
the rest of the guess. The damped solver never fails that way: its damping is what keeps the
free directions put.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal

import numpy as np
from aerrnav.mapping3d.damped_icp import DepthLevels, anchor_step, damped_align, so3_exp, so3_log
from aerrnav.mapping3d.depth_filter import bilateral_inverse_depth
from aerrnav.mapping3d.floor_gravity import floor_up_cam, levelled_rotation
from aerrnav.mapping3d.ground_heights import GroundHeights, rise_to_ground_m
from aerrnav.mapping3d.motion_search import (
    MotionSearchConfig,
    distinct_hypotheses,
    distinct_translations,
    photometric_agreement,
    projective_agreement,
    ranked_motions,
    sample_pixels,
    sample_points,
    shrink_rgbd,
)
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

if TYPE_CHECKING:  # open3d is heavy: imported where it is used
    import open3d as o3d
    import open3d.core as o3c

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)

DenseMethod = Literal["point_to_plane", "hybrid", "intensity"]
DenseSolver = Literal["open3d", "damped"]
InitialMotion = Literal["search", "constant_velocity", "identity"]
MotionPrior = Literal["unicycle", "constant_velocity"]


class RgbdOdometryConfig(BaseModel):
    """Settings of `RgbdOdometry` (defaults: rendered or RealSense-like indoor RGB-D, depth up to 5 m)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    dense_solver: DenseSolver = Field(
        default="damped",
        description="The dense solve from each guess: damped point-to-plane on the depth (damped_icp.py, "
                    "`damped_schedule`), or Open3D's multi-scale RGB-D odometry (`method`, `iterations`). "
                    "docs/BENCHMARKS.md (issue 19) compares them.")
    damped_schedule: tuple[tuple[int, float, int], ...] = Field(
        default=((4, 0.25, 8), (2, 0.07, 8)),
        description="The damped solver's levels, coarse first: (every n-th pixel (px), pairs farther apart "
                    "along the normal are outliers (m), iterations (count)).")
    damped_tolerance: float = Field(
        default=1e-3, gt=0, description="The damped solves stop once a step moves no twist component more than "
                                        "this (m, rad).")
    normal_step_px: int = Field(
        default=1, ge=1,
        description="The damped solves' normals come from neighbours this many pixels apart at each level (px; "
                    "wider averages depth noise out).")
    central_normals: bool = Field(
        default=True,
        description="The damped solves' normals come from central differences, not from the differences to the "
                    "neighbours right and below (damped_icp.normals_from_depth). It addresses a bias of the one-sided "
                    "normals, which belong half a pixel off and exist on one side of each edge only: every forward "
                    "step was turned a few thousandths of a degree the same way (1-2 degrees over 300 steps).")
    method: DenseMethod = Field(
        default="point_to_plane",
        description="Open3D loss: point_to_plane (depth only), hybrid (depth + intensity), intensity.")
    initial_motion: InitialMotion = Field(
        default="search",
        description="Where the dense solver starts: the coarse motion search (motion_search.py, the last "
                    "motion among its candidates), the last motion, or no motion.")
    search: MotionSearchConfig = Field(
        default_factory=lambda: MotionSearchConfig(max_pitch_deg=45.0, max_points=400),
        description="Coarse motion search (with tilts in place: a recording may look up and down; 400 points "
                    "scored, as accurate as 600 on the surveys of docs/BENCHMARKS.md, issue 19).")
    max_depth_m: float = Field(default=5.0, gt=0, description="Depth beyond this is ignored (m).")
    depth_filter_px: int = Field(
        default=7, ge=0,
        description="Diameter of the bilateral filter run on each frame's inverse depth before everything else "
                    "(depth_filter.py; px, 0: off). It addresses sensor depth noise and disparity quantisation, "
                    "which turn the normals point-to-plane reads.")
    depth_filter_sigma_inverse_per_m: float = Field(
        default=0.02, gt=0, description="The filter's range sigma on inverse depth (1/m).")
    depth_filter_sigma_space_px: float = Field(default=3.0, gt=0, description="The filter's spatial sigma (px).")
    iterations: tuple[int, int, int] = Field(
        default=(10, 5, 3), description="Gauss-Newton iterations per pyramid level, finest first (count).")
    depth_outlier_m: float = Field(
        default=0.07, gt=0, description="Correspondences farther apart in depth are outliers (m).")
    depth_huber_m: float = Field(default=0.05, gt=0, description="Huber width of the depth residual (m).")
    intensity_huber: float = Field(default=0.1, gt=0, description="Huber width of the intensity residual ([0, 1]).")
    search_tie_score: float = Field(
        default=0.05, ge=0,
        description="The last motion and the prior's candidates rank ahead of search motions scoring less than this "
                    "above them (fraction of points; motion_search.ranked_motions). It addresses bare rooms whose "
                    "walls look alike under many motions, where a wrong turn can outscore the true one by a few "
                    "percent of the points.")
    check_shrink_px: int | None = Field(
        default=1, ge=1,
        description="Check of the refined motions on every n-th pixel of the previous frame (None: off, the "
                    "first guess's is kept): the dense solve's translation is kept only where the images agree "
                    "better with it than with the search's, the last motion's or the prior's (px). 1: full "
                    "resolution, where 'no motion' has no resampling advantage at edges.")
    check_points: int = Field(default=2500, ge=10, description="Points of the current frame the check scores (count).")
    check_of_overlap: bool = Field(
        default=True, description="The check scores the fraction of points agreeing among those a motion carries "
                                  "inside the previous image, not among all (motion_search.projective_agreement).")
    translations: int = Field(
        default=4, ge=0, description="Search motions with distinct translations offered to the check as well, "
                                     "with the refined turn (count; 0: off).")
    step_hypotheses: int = Field(
        default=1, ge=0, description="Of those, the best ones at least `translation_min_distance_m` from every "
                                     "turn guess are refined too, as guesses of their own (count).")
    translation_min_distance_m: float = Field(
        default=0.1, ge=0, description="Those translations are at least this far apart (m).")
    translation_min_score: float = Field(
        default=0.7, ge=0, le=1, description="... and score at least this fraction of the search's best.")
    rerefine: bool = Field(
        default=False, description="Where the check keeps a motion the dense solve did not end at (another "
                                  "translation), solve again from it and keep that unless the images disagree more.")
    motion_prior: MotionPrior = Field(
        default="unicycle",
        description="Tie-break among motions the check scores alike (no prior of magnitude beyond that): "
                    "'unicycle', a ground robot that turns in place or moves on as on its last straight motion; "
                    "'constant_velocity', the last motion's translation.")
    prior_tie_score: float = Field(
        default=0.002, ge=0, description="Check scores within this of the best are a tie (fraction of points).")
    fallback: Literal["damped", "guess"] = Field(
        default="damped",
        description="Where Open3D's solve is singular (one plane in view): damped point-to-plane from the guess "
                    "(damped_icp.py: what the depth fixes from it, the rest from the guess), or the guess.")
    fallback_shrink_px: int = Field(default=2, ge=1, description="The fallback works on every n-th pixel (px).")
    fallback_damping: float = Field(
        default=1e-3, ge=0, description="The fallback's damping towards the guess (per inlier, unitless).")
    anchor_to_prior: bool = Field(
        default=True,
        description="After the check, damped point-to-plane (damped_icp.py) from the kept motion, damped towards "
                    "the motion prior's (its rotation, the prior's translation): a translation the depth leaves "
                    "free ends at the prior's, one it fixes comes from the depth.")
    anchor_residuals: bool = Field(
        default=True,
        description="The anchored solve re-solves the depth residuals (damped_icp.damped_point_to_plane), or "
                    "(False) takes one step by the point-to-plane information alone (damped_icp.anchor_step): "
                    "depth noise then only makes the geometry look less constraining, it cannot move the pose "
                    "(seed-3 2-floor survey: 0.157 m clean against 0.114 m re-solving).")
    anchor_damping: float = Field(
        default=5e-3, ge=0,
        description="That solve's damping towards the prior (per inlier, unitless). It addresses directions the "
                    "depth pins only weakly (along a corridor whose end is out of range: information per pair about "
                    "1e-3), where a weak, biased pull would otherwise take the step short; from 0.02 it overrides "
                    "what the depth shows on flights (docs/BENCHMARKS.md, issue 19, session 27).")
    prior_level: bool = Field(
        default=True, description="The unicycle prior moves level in the world (its rise dropped; the world's "
                                   "up from the pose so far): a rise is taken only where the depth shows it.")
    prior_ground: bool = Field(
        default=True,
        description="The level prior rises or falls to keep the camera at its height above the ground seen under "
                    "its new position from earlier frames (ground_heights.py). It addresses steps onto or along a "
                    "flight whose rise the view does not show (a wall ahead, no tread or floor in sight).")
    ground_max_rise_m: float = Field(
        default=0.25, gt=0,
        description="A rise to the ground beyond this is not taken (m): no stair step is higher, and a cell "
                    "that also holds a floor seen through a stairwell is not the ground.")
    prior_candidates: bool = Field(
        default=True,
        description="The search also scores the motion prior's straight motion, and it raised and lowered by each "
                    "of the search's `up_m` (`prior_search_candidates`): a flight's step after a level one, at "
                    "the robot's own stride rather than the grid's.")
    prior_stride_frames: int = Field(
        default=9, ge=0,
        description="Unicycle prior: it moves on by the median length of the last this many straight motions, in "
                    "the last one's direction (count; 0: by the last one's length). It addresses corridors whose end "
                    "is out of range: the depth leaves the step free there, and a prior that is the last estimate "
                    "shrinks a little with every step taken short.")
    turn_min_deg: float = Field(
        default=10.0, ge=0, description="Unicycle prior: a motion turning more than this is a turn in place (deg).")
    hypotheses: int = Field(
        default=1, ge=1, description="Search guesses refined, each turned from the others (count); the one the "
                                     "images agree with best is kept.")
    hypothesis_min_turn_deg: float = Field(
        default=15.0, ge=0, description="A further guess is turned at least this from those before it (deg).")
    hypothesis_min_score: float = Field(
        default=0.7, ge=0, le=1, description="A further guess scores at least this fraction of the best's.")
    blank_max_valid: float = Field(
        default=0.02, ge=0, le=1,
        description="A frame with less valid depth than this (fraction of pixels) is registered but not registered "
                    "onto: the next frame registers onto the last frame with more, through the motion estimated "
                    "since (0: off). It addresses a turn or step after a frame facing a bare wall nearer than the "
                    "sensor's range, where nothing in that frame tells the motion.")
    blank_max_turn_deg: float = Field(
        default=15.0, ge=0,
        description="... unless the motion estimated for the blank frame turned more than this (deg): the next frame "
                    "would then overlap the last seen too little, and is registered onto the blank one.")
    level_search_min_tilt_deg: float = Field(
        default=5.0, ge=0,
        description="The search is levelled (`level_search`) only where the camera is tilted more than this from level "
                    "(deg): a degree of tilt in the estimated pose must not turn a level camera's grid.")
    level_search: bool = Field(
        default=True,
        description="The search's turns are about the world's up and its moves level in the world, as the pose so "
                    "far has the camera (motion_search.levelled), not about and along the camera's own axes. It "
                    "addresses turns in place with the camera tilted (looking down a flight), which the camera's "
                    "own yaw grid offers only as a turn and a roll together.")
    photometric_check: bool = Field(
        default=True,
        description="Where the search's best turn in place by the colours of every pixel, with or without depth "
                    "(motion_search.photometric_agreement), beats the first guess's by more than `photometric_margin` "
                    "and turns from the guesses, it is refined as a further guess and the check drops candidates "
                    "whose colours agree more than that margin less than the best candidate's. It addresses turns in place beside walls nearer than the sensor's minimum "
                    "range, where the pixels with depth cannot tell the true turn from one laying a bare wall onto "
                    "another.")
    photometric_margin: float = Field(
        default=0.15, ge=0, le=1,
        description="Candidates whose colour agreement is this much below the best's are dropped (fraction of the "
                    "pixels in view; the true motion scored within 0.12 of the search's best on every frame of the "
                    "surveys of docs/BENCHMARKS.md, issue 19, session 27).")
    photometric_step_px: int = Field(default=6, ge=1, description="The colour check reads every n-th pixel (px).")
    floor_gravity: bool = Field(
        default=True,
        description="After each frame the pose's tilt is turned towards the world's up measured as the normal of a "
                    "plane fitted to the level surfaces seen below the camera (floor_gravity.py; floors, treads, table "
                    "tops). It "
                    "addresses tilt taken wrong by a tenth of a degree, which no later frame corrects and which "
                    "makes every later step the depth measures rise or fall in the estimated world.")
    floor_gravity_gain: float = Field(
        default=0.5, gt=0, le=1, description="The part of the measured tilt error removed at each frame (fraction).")
    floor_gravity_max_deg: float = Field(
        default=5.0, gt=0, description="Surfaces whose normal is within this of the estimated up count as level (deg).")


def tensor(array: NDArray[np.generic]) -> o3c.Tensor:
    """An Open3D tensor on the CPU holding a contiguous copy-free view of `array`."""
    import open3d.core as o3c

    return o3c.Tensor.from_numpy(np.ascontiguousarray(array))


def rgbd_image(rgb: NDArray[np.uint8], depth_m: NDArray[np.floating]) -> o3d.t.geometry.RGBDImage:
    """An Open3D tensor RGBD image: colour float32 in [0, 1], depth float32 m with 0 for invalid."""
    import open3d as o3d

    depth = np.asarray(depth_m, dtype=np.float32)
    depth = np.ascontiguousarray(np.where(np.isfinite(depth) & (depth > 0), depth, 0.0), dtype=np.float32)
    colour = np.ascontiguousarray(np.asarray(rgb, dtype=np.float32) / 255.0)
    return o3d.t.geometry.RGBDImage(o3d.t.geometry.Image(tensor(colour)), o3d.t.geometry.Image(tensor(depth)))


def initial_motions(kind: InitialMotion, previous: tuple[NDArray[np.uint8], NDArray[np.floating]],
                    current: tuple[NDArray[np.uint8], NDArray[np.floating]], K: FloatArray,
                    T_prev_cur_last: FloatArray, search: MotionSearchConfig, hypotheses: int = 1,
                    min_turn_deg: float = 15.0, min_score: float = 0.7) -> FloatArray:
    """The guesses T_prev_cur (K, 4, 4) the dense solver starts from, best first; `previous`,
    `current` are (rgb, depth_m). The search gives up to `hypotheses` guesses, turned at least
    `min_turn_deg` from each other and scored at least `min_score` of the best's."""
    if kind == "identity":
        return np.eye(4)[None]
    if kind == "constant_velocity":
        return np.array(T_prev_cur_last, dtype=float)[None]
    ranked, scores = ranked_motions(previous[0], previous[1], current[0], current[1], K, search,
                                    T_prev_cur_last[None])
    return distinct_hypotheses(ranked, scores, hypotheses, min_turn_deg, min_score)


def initial_pose(initial_T_world_cam: FloatArray | None) -> FloatArray:
    """A tracker's start pose: a 4x4 copy of `initial_T_world_cam`, the identity for None."""
    T0 = np.eye(4) if initial_T_world_cam is None else np.array(initial_T_world_cam, dtype=float)
    if T0.shape != (4, 4):
        raise ValueError(f"initial_T_world_cam must be 4x4, got shape {T0.shape}")
    return T0


def most_supported(candidates: FloatArray, previous: tuple[NDArray[np.uint8], NDArray[np.floating]],
                   current: tuple[NDArray[np.uint8], NDArray[np.floating]], K: FloatArray,
                   search: MotionSearchConfig, shrink_px: int, max_points: int,
                   prior: FloatArray | None = None, tie_score: float = 0.0, of_overlap: bool = False) -> FloatArray:
    """The candidate motion T_prev_cur (M, 4, 4) with which the images agree best
    (motion_search.projective_agreement with the `search` tolerances: up to `max_points` points
    of the current frame's pixels against the previous frame's every `shrink_px`-th pixel).
    Candidates within `tie_score` of the best tie; the tie goes to the one whose translation is
    nearest `prior`'s (a 4x4 motion), or without a prior to the first. `of_overlap`: scored
    among the points each carries inside the previous image (projective_agreement)."""
    depth_prev, colour_prev, K_small = shrink_rgbd(previous[0], previous[1], K, shrink_px)
    depth_cur, colour_cur, K_cur = shrink_rgbd(current[0], current[1], K, 1)
    points_cur, colours_cur = sample_points(depth_cur, colour_cur, K_cur, max_points)
    scores = projective_agreement(candidates, points_cur, colours_cur, depth_prev, colour_prev, K_small, search,
                                  of_overlap)
    tied = np.flatnonzero(scores >= scores.max() - tie_score)
    if prior is not None and len(tied) > 1:
        tied = tied[np.argsort(np.linalg.norm(candidates[tied, :3, 3] - prior[:3, 3], axis=1), kind="stable")]
    return np.asarray(candidates[int(tied[0])], dtype=float)


def unicycle_prior(T_prev_cur: FloatArray, T_last_straight: FloatArray, turn_min_deg: float,
                   up_prev: FloatArray | None = None) -> FloatArray:
    """The motion a ground robot that turns in place and otherwise moves on as on its last straight
    motion `T_last_straight` would make with `T_prev_cur`'s rotation: no translation when that
    turns more than `turn_min_deg`, else the last straight motion's translation (4x4). With
    `up_prev` (the world's up in the previous camera's frame, unit), the motion is made level:
    the translation's part along `up_prev` is dropped and the rotation is only its turn about
    `up_prev`, or, turning in place by more of a tilt, only its tilt about the camera's x axis
    (`turn_about`; a rise, a roll, a small tilt or a tilt during a turn is taken only where
    the depth shows it)."""
    prior = np.array(T_prev_cur, dtype=float)
    turning = angle_deg(prior[:3, :3]) > turn_min_deg
    t = np.zeros(3) if turning else np.array(T_last_straight, dtype=float)[:3, 3]
    if up_prev is not None:
        up = np.asarray(up_prev, dtype=float)
        t = t - float(t @ up) * up
        # A turn about the world's up or, turning in place by more of a tilt about the camera's x
        # axis (looking up or down), that tilt: either way no roll, and no mix of the two.
        turn, tilt = turn_about(prior[:3, :3], up), turn_about(prior[:3, :3], np.array([1.0, 0.0, 0.0]))
        tilting = turning and angle_deg(tilt) > angle_deg(turn)
        prior[:3, :3] = tilt if tilting else turn
    prior[:3, 3] = t
    return prior


def prior_search_candidates(T_prior: FloatArray, up_m: tuple[float, ...]) -> FloatArray:
    """(1 + nonzero up_m, 4, 4): `T_prior`, then it moved by each nonzero `up_m` along the
    camera's up axis (-y, as motion_search.candidate_motions)."""
    candidates = np.repeat(np.asarray(T_prior, dtype=float)[None], 1 + sum(1 for u in up_m if u != 0), axis=0)
    for i, u in enumerate(u for u in up_m if u != 0):
        candidates[i + 1, 1, 3] -= u
    return candidates


def turn_about(R: FloatArray, axis: FloatArray) -> FloatArray:
    """The rotation about the unit `axis` nearest `R` (3x3): the twist of R's swing-twist
    decomposition (the quaternion's vector part projected onto the axis), in numpy (scipy's
    Rotation costs ~0.1 ms a call, paid several times a frame)."""
    rotvec = so3_log(np.asarray(R, dtype=float))
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    axis = np.asarray(axis, dtype=float)
    along = np.sin(angle / 2.0) * float(rotvec @ axis) / angle  # the quaternion's vector part along `axis`
    w = np.cos(angle / 2.0)  # >= 0: so3_log's angle is at most pi
    if np.hypot(w, along) < 1e-12:  # a half turn about an axis perpendicular to `axis`: no turn about it
        return np.eye(3)
    return so3_exp(axis * (2.0 * np.arctan2(along, w)))


def angle_deg(R: FloatArray) -> float:
    """Rotation angle (deg, in [0, 180]) of one 3x3 rotation (trajectory.rotation_angle_deg, without scipy)."""
    return float(np.degrees(np.linalg.norm(so3_log(np.asarray(R, dtype=float)))))


def level_length_m(t: FloatArray, up: FloatArray) -> float:
    """Length (m) of the translation `t`'s part perpendicular to the unit vector `up` (same frame)."""
    t = np.asarray(t, dtype=float)
    return float(np.linalg.norm(t - float(t @ up) * np.asarray(up, dtype=float)))


def typical_stride(T_straight: FloatArray, stride_m: float, up: FloatArray) -> FloatArray:
    """`T_straight` (4x4) with the level part of its translation (perpendicular to the unit `up`,
    the world's up in its camera frame) made `stride_m` long and its rise kept; unchanged where
    it has no level part to scale. Level: a flight's steps are no longer strides than the floor's."""
    straight = np.array(T_straight, dtype=float)
    t = straight[:3, 3]
    rise = float(t @ up) * np.asarray(up, dtype=float)
    length_m = level_length_m(t, up)
    if length_m > 1e-3:
        straight[:3, 3] = rise + (t - rise) * stride_m / length_m
    return straight


def translation_variants(T_prev_cur: FloatArray, alternatives: tuple[FloatArray, ...]) -> FloatArray:
    """(len(alternatives) + 1, 4, 4): `T_prev_cur`'s rotation with each alternative's translation,
    then with its own.

    Why: a view of a wall and the floor, or of a corridor whose end is out of range, leaves a
    translation the depth residual does not see; the dense solver then slides along it
    (0.2-0.5 m on 30 deg turns in place). The images' agreement, colour included, does not
    rise for such a slide, so with `most_supported` a tie goes to the search's translation or
    the last motion's."""
    variants = np.repeat(np.asarray(T_prev_cur, dtype=float)[None], len(alternatives) + 1, axis=0)
    for i, alternative in enumerate(alternatives):
        variants[i, :3, 3] = alternative[:3, 3]
    return variants


_Frame = tuple[NDArray[np.uint8], NDArray[np.floating], "o3d.t.geometry.RGBDImage | None", DepthLevels]  # rgb, depth, image, levels


class RgbdOdometry:
    """Frame-to-frame dense RGB-D odometry in the world frame (module docstring).

    Counters: `frames` (registered calls), `failed_frames` (with dense_solver 'open3d': Open3D
    found no solution and the fallback solved it). `T_world_cam` is the latest pose. The
    world's up is +z of `initial_T_world_cam`'s world (the level prior and the levelled search
    read it): start a ground robot's camera level in it (batch_map does), not at the identity.
    """

    def __init__(self, config: RgbdOdometryConfig | None = None, initial_T_world_cam: FloatArray | None = None) -> None:
        self.config = config or RgbdOdometryConfig()
        self.T_world_cam = initial_pose(initial_T_world_cam)
        self.T_prev_cur_last = np.eye(4)
        self.T_last_straight = np.eye(4)  # the last motion that did not turn (unicycle prior)
        self.frames = 0
        self.failed_frames = 0
        self._previous: _Frame | None = None  # the frame the next registers onto (the last not blank)
        self._since_reference = np.eye(4)  # T_ref_prev: the motion since that frame (identity: it is the last)
        self.ground = GroundHeights() if self.config.prior_ground else None
        self._strides_m: deque[float] = deque(maxlen=max(self.config.prior_stride_frames, 1))  # straight motions' lengths

    def register(self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], K: FloatArray) -> FloatArray:
        """Register one frame (rgb (H, W, 3) uint8, depth_m (H, W) m, K 3x3); returns its T_world_cam.
        The first frame keeps `initial_T_world_cam`."""
        self.frames += 1
        K = np.asarray(K, dtype=float)
        c = self.config
        if c.depth_filter_px > 0:
            depth_m = bilateral_inverse_depth(depth_m, c.depth_filter_px, c.depth_filter_sigma_inverse_per_m,
                                              c.depth_filter_sigma_space_px)
        image = rgbd_image(rgb, depth_m) if c.dense_solver == "open3d" else None  # only Open3D's solve reads it
        levels = DepthLevels(depth_m, K, c.check_points, c.normal_step_px, c.central_normals)
        if self._previous is not None:
            rgb_prev, depth_prev, image_prev, levels_prev = self._previous
            before = self._since_reference  # T_ref_prev: identity unless the previous frame was blank
            last = before @ self.T_prev_cur_last

            def prior_of(T_ref_cur: FloatArray) -> FloatArray:
                return before @ self._prior(np.linalg.inv(before) @ T_ref_cur)
            previous, current = (rgb_prev, depth_prev), (rgb, depth_m)
            steps: tuple[FloatArray, ...] = ()
            raw = np.zeros((0, 4, 4))  # guesses offered to the check unrefined as well
            photometric = None
            up_ref = (self.T_world_cam @ np.linalg.inv(before))[2, :3]  # the world's up in the reference camera
            if c.initial_motion == "search":
                extras = last[None]
                if c.prior_candidates:
                    extras = np.concatenate([extras, before @ prior_search_candidates(self._prior(np.eye(4)), c.search.up_m)])
                ranked, scores = ranked_motions(rgb_prev, depth_prev, rgb, depth_m, K, c.search, extras,
                                                c.search_tie_score, up_ref if self._levelling(up_ref) else None, before)
                guesses = distinct_hypotheses(ranked, scores, c.hypotheses, c.hypothesis_min_turn_deg,
                                              c.hypothesis_min_score)
                if c.photometric_check:
                    photometric = self._photometric_scorer(rgb_prev, rgb, depth_m, K)
                    turns = ranked[np.abs(ranked[:, :3, 3]).max(axis=1) == 0]  # in place: the colours tell turns apart
                    agreement = photometric(np.concatenate([guesses[:1], turns]))
                    best = turns[int(np.argmax(agreement[1:]))] if len(turns) else guesses[0]
                    refuted = agreement.max() - agreement[0] > c.photometric_margin
                    turned = np.array([angle_deg(G[:3, :3].T @ best[:3, :3]) for G in guesses])
                    if refuted and turned.min() >= c.hypothesis_min_turn_deg:
                        guesses, raw = np.concatenate([guesses, best[None]]), best[None]
                if c.translations > 0:
                    steps = tuple(distinct_translations(ranked, scores, c.translations, c.translation_min_distance_m,
                                                        c.translation_min_score))
                    apart = [T for T in steps if np.linalg.norm(guesses[:, :3, 3] - T[:3, 3], axis=1).min()
                             >= c.translation_min_distance_m]
                    guesses = np.concatenate([guesses, np.array(apart[:c.step_hypotheses]).reshape(-1, 4, 4)])
            else:
                guesses = initial_motions(c.initial_motion, previous, current, K, last, c.search)
            refined = [self._refine(image, image_prev, K, guess, levels, levels_prev) for guess in guesses]
            if c.check_shrink_px is None:
                T_prev_cur = refined[0]
            else:
                prior = prior_of(refined[0])
                variants = np.concatenate([translation_variants(T, (last, prior_of(T), guess, *steps))
                                           for T, guess in zip(refined, guesses, strict=True)] + [raw])
                if photometric is not None and len(raw):
                    agreement = photometric(variants)
                    variants = variants[agreement >= agreement.max() - c.photometric_margin]
                T_prev_cur = most_supported(variants, previous, current, K, c.search, c.check_shrink_px,
                                            c.check_points, prior, c.prior_tie_score, c.check_of_overlap)
                moved_off = min(float(np.abs(T_prev_cur - T).max()) for T in refined) > 1e-6
                if c.rerefine and moved_off:
                    again = self._refine(image, image_prev, K, T_prev_cur, levels, levels_prev)
                    T_prev_cur = most_supported(np.stack([again, T_prev_cur]), previous, current, K, c.search,
                                                c.check_shrink_px, c.check_points, of_overlap=c.check_of_overlap)
            if c.anchor_to_prior and c.anchor_residuals:
                T_prev_cur = damped_align(levels, levels_prev, T_prev_cur, self._one_level, c.anchor_damping,
                                          prior_of(T_prev_cur), c.damped_tolerance)
            elif c.anchor_to_prior:
                T_prev_cur = anchor_step(levels.points(c.fallback_shrink_px), levels_prev.target(c.fallback_shrink_px),
                                         T_prev_cur, prior_of(T_prev_cur), c.anchor_damping, c.depth_outlier_m)
            T_prev_cur = np.linalg.inv(before) @ T_prev_cur  # the pipeline above estimated T_ref_cur
            if angle_deg(T_prev_cur[:3, :3]) <= c.turn_min_deg:
                self.T_last_straight = T_prev_cur
                self._strides_m.append(level_length_m(T_prev_cur[:3, 3], self.T_world_cam[2, :3]))
            self.T_world_cam = self.T_world_cam @ T_prev_cur
            self.T_prev_cur_last = T_prev_cur
        if c.floor_gravity:
            self._level_by_floor(levels)
        if self.ground is not None:
            self._file_ground(self.ground, levels)
        skip = angle_deg(self.T_prev_cur_last[:3, :3]) <= c.blank_max_turn_deg  # else too little overlap is left
        if self._previous is not None and float(np.mean(depth_m > 0)) < c.blank_max_valid and skip:
            self._since_reference = self._since_reference @ self.T_prev_cur_last  # the next registers onto the last seen
        else:
            self._previous, self._since_reference = (rgb, depth_m, image, levels), np.eye(4)
        return self.T_world_cam

    def _level_by_floor(self, levels: DepthLevels) -> None:
        """Turn the pose's tilt towards the up of the level surfaces this frame sees (`floor_gravity`)."""
        c = self.config
        up_cam = floor_up_cam(levels.target(c.fallback_shrink_px), self.T_world_cam[2, :3], c.floor_gravity_max_deg)
        if up_cam is not None:
            self.T_world_cam = self.T_world_cam.copy()
            self.T_world_cam[:3, :3] = levelled_rotation(self.T_world_cam[:3, :3], up_cam, c.floor_gravity_gain)

    def _levelling(self, up_cam: FloatArray) -> bool:
        """Whether the search is levelled for a camera whose world up is `up_cam` (camera frame)."""
        tilt_deg = float(np.degrees(np.arccos(np.clip(-float(up_cam[1]), -1.0, 1.0))))
        return self.config.level_search and tilt_deg > self.config.level_search_min_tilt_deg

    def _typical_straight(self) -> FloatArray:
        """The last straight motion at the median stride of the last `prior_stride_frames`
        (`typical_stride`; unchanged with the setting 0)."""
        if self.config.prior_stride_frames == 0 or not self._strides_m:
            return self.T_last_straight
        return typical_stride(self.T_last_straight, float(np.median(self._strides_m)), self.T_world_cam[2, :3])

    def _photometric_scorer(self, rgb_prev: NDArray[np.uint8], rgb: NDArray[np.uint8], depth_m: NDArray[np.floating],
                            K: FloatArray) -> Callable[[FloatArray], FloatArray]:
        """Candidates T_prev_cur (M, 4, 4) -> their colour agreement over every
        `photometric_step_px`-th pixel of this frame (motion_search.photometric_agreement)."""
        c = self.config
        points_cur, has_depth, colours_cur = sample_pixels(depth_m, rgb, K, c.photometric_step_px)
        colour_prev = rgb_prev.astype(np.float32) / 255.0
        return lambda candidates: photometric_agreement(candidates, points_cur, has_depth, colours_cur, colour_prev, K,
                                                        c.search.colour_tolerance)

    def _file_ground(self, ground: GroundHeights, levels: DepthLevels) -> None:
        """The frame's surfaces into `ground`, at the pose just estimated; its plane target at
        `fallback_shrink_px` is the one the next frame's anchored solve aligns onto."""
        target = levels.target(self.config.fallback_shrink_px)
        valid = target.normals.any(axis=-1)
        R, t = self.T_world_cam[:3, :3], self.T_world_cam[:3, 3]
        ground.add_frame(target.points[valid] @ R.T + t, target.normals[valid] @ R.T, t)

    @property
    def _one_level(self) -> tuple[tuple[int, float, int], ...]:
        """The fallback's and the anchored solve's schedule: one level at `fallback_shrink_px`."""
        return ((self.config.fallback_shrink_px, self.config.depth_outlier_m, 15),)

    def _prior(self, T_prev_cur: FloatArray) -> FloatArray:
        """The motion prior's motion with `T_prev_cur`'s rotation (config `motion_prior`)."""
        if self.config.motion_prior == "constant_velocity":
            prior = np.array(T_prev_cur, dtype=float)
            prior[:3, 3] = self.T_prev_cur_last[:3, 3]
            return prior
        up_prev = self.T_world_cam[2, :3] if self.config.prior_level else None  # R_world_cam^T (0, 0, 1)
        prior = unicycle_prior(T_prev_cur, self._typical_straight(), self.config.turn_min_deg, up_prev)
        if self.ground is not None and up_prev is not None:
            camera_xyz = (self.T_world_cam @ prior)[:3, 3]
            prior[:3, 3] += rise_to_ground_m(self.ground, camera_xyz, self.config.ground_max_rise_m) * up_prev
        return prior


    def _refine(self, image: o3d.t.geometry.RGBDImage | None, image_prev: o3d.t.geometry.RGBDImage | None,
                K: FloatArray, guess: FloatArray, levels: DepthLevels, levels_prev: DepthLevels) -> FloatArray:
        """The dense solve of the current frame onto the previous from `guess`: T_prev_cur. Open3D's
        multi-scale odometry of `image` onto `image_prev` (where it finds the system singular, the
        damped point-to-plane fallback (`fallback`) on the depth levels, or the guess), or with
        `dense_solver` 'damped' damped point-to-plane on the levels of `damped_schedule` (the images
        are None then)."""
        c = self.config
        if c.dense_solver == "damped":
            return damped_align(levels, levels_prev, guess, c.damped_schedule, c.fallback_damping,
                                tolerance=c.damped_tolerance)
        from open3d.t.pipelines import odometry

        assert image is not None and image_prev is not None, "dense_solver 'open3d' registers Open3D images"
        methods = {"point_to_plane": odometry.Method.PointToPlane, "hybrid": odometry.Method.Hybrid,
                   "intensity": odometry.Method.Intensity}
        criteria = [odometry.OdometryConvergenceCriteria(n) for n in c.iterations]
        params = odometry.OdometryLossParams(c.depth_outlier_m, c.depth_huber_m, c.intensity_huber)
        try:
            result = odometry.rgbd_odometry_multi_scale(
                image, image_prev, tensor(K), tensor(guess), 1.0, c.max_depth_m, criteria,
                methods[c.method], params)
        except RuntimeError as error:  # Open3D: "Singular 6x6 linear system detected, tracking failed."
            self.failed_frames += 1
            log.info("frame %d: dense odometry failed (%s); %s", self.frames,
                     str(error).strip().splitlines()[-1][:120],
                     "damped point-to-plane instead" if c.fallback == "damped" else "keeping the initial motion")
            if c.fallback == "guess":
                return guess
            return damped_align(levels, levels_prev, guess, self._one_level, c.fallback_damping,
                                tolerance=c.damped_tolerance)
        return np.asarray(result.transformation.numpy(), dtype=float)


__all__ = [
    "DenseMethod",
    "DenseSolver",
    "InitialMotion",
    "MotionPrior",
    "RgbdOdometry",
    "RgbdOdometryConfig",
    "angle_deg",
    "initial_motions",
    "initial_pose",
    "level_length_m",
    "most_supported",
    "prior_search_candidates",
    "rgbd_image",
    "tensor",
    "translation_variants",
    "turn_about",
    "typical_stride",
    "unicycle_prior",
]
