"""A coarse search for the camera's motion between two RGB-D frames, to start dense odometry from.

Dense RGB-D odometry (Gauss-Newton on a pyramid) converges only from a guess within a few
pixels at its coarsest level. A recording has no motion prior, and a guess of "no motion" or
"the last motion" is wrong at every start and end of a turn: a 30 deg pan moves the image by
~110 px at 320x240. The two motions a ground robot or a walking person's camera makes fastest
are panning (yaw about the camera's vertical axis) and stepping along the optical axis, so we
score a grid of those motions and start from the best:

    points_cur, colours_cur = sample_points(depth_cur_small, rgb_cur_small, K_small)
    candidates = candidate_motions(yaw grid, forward grid)            # T_prev_cur, (M, 4, 4)
    scores = projective_agreement(candidates, points_cur, ..., depth_prev_small, rgb_prev_small)
    T_prev_cur_guess = candidates[argmax(scores)]

A candidate's score is the fraction of the current frame's sampled points that, moved into
the previous camera and projected, land on a pixel of similar depth and colour. Frames: the
camera frame of frames.py (OpenCV: x right, y down, z forward); yaw turns about the camera's
-y axis (up), positive to the left; forward moves along +z. Everything here is pure.
"""

from __future__ import annotations

import numpy as np
from aerrnav.mapping3d.damped_icp import rotation_onto
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

FloatArray = NDArray[np.float64]


class MotionSearchConfig(BaseModel):
    """Grid and tolerances of the coarse motion search (defaults: indoor RGB-D at 320x240 and up)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    shrink_px: int = Field(
        default=4, ge=1, description="The current frame's points are sampled every n-th pixel for the search (px).")
    previous_shrink_px: int = Field(
        default=1, ge=1,
        description="They are scored against every n-th pixel of the previous frame (px). 1: full resolution. "
                    "On a shrunk previous frame 'no motion' scores above the true motion: only it carries "
                    "pixels exactly onto pixel centres, any other resamples the edges (a stair step one tread "
                    "on: 0.90 against 0.69 at 4 px).")
    max_yaw_deg: float = Field(default=45.0, ge=0, description="Yaw candidates span +- this (deg).")
    yaw_step_deg: float = Field(default=7.5, gt=0, description="Yaw grid step (deg).")
    max_pitch_deg: float = Field(
        default=0.0, ge=0,
        description="Tilts in place (looking up or down: about the camera's x axis, no translation) are "
                    "candidates too, +- this in steps of `yaw_step_deg` (deg; 0: none).")
    forward_m: tuple[float, ...] = Field(
        default=(-0.1, 0.0, 0.1, 0.2, 0.3), description="Candidate moves along the optical axis (m).")
    up_m: tuple[float, ...] = Field(
        default=(-0.16, 0.0, 0.16),
        description="Candidate moves along the camera's up axis, with each forward move (m): a stair step "
                    "up or down (a flight seen from one tread on looks as from the last: only a guess with the "
                    "rise escapes that alias).")
    max_points: int = Field(default=600, ge=10, description="Points of the current frame scored (count).")
    depth_tolerance_m: float = Field(default=0.02, ge=0, description="Depth agreement: fixed part (m).")
    depth_tolerance_per_m: float = Field(
        default=0.02, ge=0, description="Depth agreement: part growing with the depth (m per m).")
    colour_tolerance: float = Field(
        default=0.08, gt=0, description="Colour agreement: largest channel difference (fraction of full scale).")


def shrink_rgbd(rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], K: FloatArray,
                shrink_px: int) -> tuple[NDArray[np.float32], NDArray[np.float32], FloatArray]:
    """Every `shrink_px`-th pixel (from the centre of each block): depth (h, w) m, colour (h, w, 3)
    in [0, 1], and the matching K (pixel centres at integer coordinates, as frames.py)."""
    start = shrink_px // 2
    depth_small = np.ascontiguousarray(depth_m[start::shrink_px, start::shrink_px], dtype=np.float32)
    depth_small = np.where(np.isfinite(depth_small) & (depth_small > 0), depth_small, 0.0).astype(np.float32)
    colour_small = rgb[start::shrink_px, start::shrink_px].astype(np.float32) / 255.0
    K_small = np.array(K, dtype=float)
    K_small[:2, :2] /= shrink_px
    K_small[:2, 2] = (K_small[:2, 2] - start) / shrink_px
    return depth_small, colour_small, K_small


def sample_points(depth_m: NDArray[np.float32], colour: NDArray[np.float32], K: FloatArray,
                  max_points: int) -> tuple[FloatArray, NDArray[np.float32]]:
    """Up to `max_points` camera-frame points (N, 3) of the valid pixels, evenly spread over
    the image in row-major order, and their colours (N, 3)."""
    v, u = np.nonzero(depth_m > 0)
    if len(v) > max_points:
        keep = np.linspace(0, len(v) - 1, max_points).astype(np.int64)
        v, u = v[keep], u[keep]
    z = depth_m[v, u].astype(np.float64)
    points_cam = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    return points_cam, colour[v, u]


def candidate_motions(yaw_deg: NDArray[np.floating], forward_m: NDArray[np.floating],
                      up_m: NDArray[np.floating] | None = None) -> FloatArray:
    """(len(yaw) * len(forward) * len(up), 4, 4) motions T_prev_cur, yaw slowest: turn by each yaw
    (about the camera's up axis, positive left), then move by each forward distance along the
    turned optical axis and each up distance along the camera's up axis (-y)."""
    up = np.zeros(1) if up_m is None else np.asarray(up_m, dtype=float)
    yaw_g, forward_g, up_g = np.meshgrid(np.radians(np.asarray(yaw_deg, dtype=float)),
                                         np.asarray(forward_m, dtype=float), up, indexing="ij")
    yaw_rad, forward, up = yaw_g.ravel(), forward_g.ravel(), up_g.ravel()
    c, s = np.cos(yaw_rad), np.sin(yaw_rad)
    T = np.tile(np.eye(4), (len(yaw_rad), 1, 1))
    # Turning left about up (-y) by a: the new optical axis is (-sin a, 0, cos a) in the old frame.
    T[:, 0, 0], T[:, 0, 2], T[:, 2, 0], T[:, 2, 2] = c, -s, s, c
    T[:, :3, 3] = T[:, :3, 2] * forward[:, None]
    T[:, 1, 3] = -up
    return T


def levelled(T_prev_cur: FloatArray, up_cam: FloatArray) -> FloatArray:
    """Motions T_prev_cur (M, 4, 4) of a level camera made those of a camera whose up in the world
    is `up_cam` (the world's up in the camera frame, unit): turns about the world's up, moves
    level in the world. The motions are conjugated by the least rotation C taking the level
    camera's up (-y) onto `up_cam`: C T C^-1 (a camera tilted down a flight turns about the
    vertical, not about its own y axis)."""
    C = np.eye(4)  # level already, or upside down: the identity (a camera upside down is not levelled)
    C[:3, :3] = rotation_onto(np.array([0.0, -1.0, 0.0]), np.asarray(up_cam, dtype=float) / np.linalg.norm(up_cam))
    return np.asarray(C @ np.asarray(T_prev_cur, dtype=float) @ C.T, dtype=float)  # C.T: C's inverse (a rotation)


def tilt_motions(pitch_deg: NDArray[np.floating]) -> FloatArray:
    """(len(pitch), 4, 4) motions T_prev_cur tilting in place by each pitch (deg, about the
    camera's x axis; positive: the optical axis tilts towards +y, down in the image)."""
    a = np.radians(np.asarray(pitch_deg, dtype=float))
    T = np.tile(np.eye(4), (len(a), 1, 1))
    T[:, 1, 1], T[:, 1, 2], T[:, 2, 1], T[:, 2, 2] = np.cos(a), np.sin(a), -np.sin(a), np.cos(a)
    return T


def projected(T_prev_cur: FloatArray, points_cur: FloatArray, K: FloatArray, shape: tuple[int, ...],
              translated: NDArray[np.bool_] | None = None) -> tuple[NDArray[np.float32], NDArray[np.int64],
                                                                    NDArray[np.bool_]]:
    """`points_cur` (N, 3) moved by each candidate T_prev_cur (M, 4, 4) into the previous camera
    and projected with K onto an image of `shape` (height, width): their depths z (M, N), flat
    pixel indices (M, N; 0 where outside) and whether they land in front, inside (M, N). With
    `translated` (N,), only those points move with the translation (the others are directions)."""
    KR = (K @ T_prev_cur[:, :3, :3]).astype(np.float32)  # (M, 3, 3); K's last row is (0, 0, 1): row 2 is z
    # float32: pixel positions to ~1e-4 px at 320 px, and half the memory traffic of the (M, 3, N) products
    offsets = (T_prev_cur[:, :3, 3] @ K.T).astype(np.float32)[:, :, None]
    if translated is not None:
        offsets = offsets * translated[None, None, :]
    pixels = np.matmul(KR, points_cur.T.astype(np.float32)) + offsets
    z = pixels[:, 2]
    in_front = z > 1e-3
    z_safe = np.where(in_front, z, 1.0)
    u = np.rint(pixels[:, 0] / z_safe).astype(np.int64)
    v = np.rint(pixels[:, 1] / z_safe).astype(np.int64)
    height, width = shape[0], shape[1]
    inside = in_front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    return z, np.where(inside, v * width + u, 0), inside


def projective_agreement(T_prev_cur: FloatArray, points_cur: FloatArray, colours_cur: NDArray[np.float32],
                         depth_prev_m: NDArray[np.float32], colour_prev: NDArray[np.float32], K: FloatArray,
                         config: MotionSearchConfig, of_overlap: bool = False, min_overlap: float = 0.2) -> FloatArray:
    """(M,) fraction of `points_cur` that each candidate T_prev_cur (M, 4, 4) carries onto a pixel
    of the previous frame with matching depth and colour (config tolerances).

    With `of_overlap`, the fraction of those carried inside the previous image instead (a pixel
    without depth there disagrees), and 0 where fewer than `min_overlap` of them land inside.
    Why: counted over all points, a motion that brings more of the view into the previous
    image scores higher wherever the surfaces it brings in are featureless, so a 30 deg turn in
    place scores higher with a slide of 0.1-0.6 m than without (0.60 against 0.57 of all points;
    0.996 against 0.997 of those inside)."""
    if len(points_cur) == 0:
        return np.zeros(len(T_prev_cur))
    z, flat, inside = projected(T_prev_cur, points_cur, K, depth_prev_m.shape)
    depth_there = depth_prev_m.ravel()[flat]
    depth_ok = inside & (depth_there > 0) & (
        np.abs(depth_there - z) < config.depth_tolerance_m + config.depth_tolerance_per_m * z)
    m, n = np.nonzero(depth_ok)  # colour is compared only where the depth agrees (most candidates: few)
    colour_ok = np.abs(colour_prev.reshape(-1, 3)[flat[m, n]] - colours_cur[n]).max(axis=-1) < config.colour_tolerance
    agree = np.bincount(m[colour_ok], minlength=len(T_prev_cur))
    if not of_overlap:
        return np.asarray(agree / points_cur.shape[0], dtype=float)
    overlap = inside.sum(axis=1)
    return np.where(overlap >= min_overlap * points_cur.shape[0], agree / np.maximum(overlap, 1), 0.0)


def sample_pixels(depth_m: NDArray[np.floating], rgb: NDArray[np.uint8], K: FloatArray,
                  step_px: int) -> tuple[FloatArray, NDArray[np.bool_], NDArray[np.float32]]:
    """Every `step_px`-th pixel of a frame (from the centre of each block), depth or not: its
    camera-frame point (N, 3; the ray at z = 1 where the pixel has no depth), whether it has
    depth (N,), and its colour (N, 3) in [0, 1]."""
    start = step_px // 2
    v, u = np.mgrid[start:depth_m.shape[0]:step_px, start:depth_m.shape[1]:step_px]
    v, u = v.ravel(), u.ravel()
    z = np.asarray(depth_m, dtype=np.float64)[v, u]
    has_depth = np.isfinite(z) & (z > 0)
    rays = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones(len(u))], axis=1)
    points_cam = rays * np.where(has_depth, z, 1.0)[:, None]
    return points_cam, has_depth, rgb[v, u].astype(np.float32) / 255.0


def photometric_agreement(T_prev_cur: FloatArray, points_cur: FloatArray, has_depth: NDArray[np.bool_],
                          colours_cur: NDArray[np.float32], colour_prev: NDArray[np.float32], K: FloatArray,
                          colour_tolerance: float, min_overlap: float = 0.2) -> FloatArray:
    """(M,) fraction of the current frame's sampled pixels (`sample_pixels`) that each candidate
    T_prev_cur (M, 4, 4) carries onto a previous pixel of matching colour, among those it carries
    inside the previous image (0 where fewer than `min_overlap` land inside). A pixel with depth
    moves as its point; one without (nearer or farther than the sensor's range) moves by the
    rotation alone, as a point at infinity.

    Why: `projective_agreement` reads only pixels with depth in both frames. Turning in place
    next to walls nearer than the sensor's minimum range, the true turn can carry the few pixels
    with depth out of the previous view, and a wrong turn that lays one bare wall onto another
    then wins; the colours of the pixels without depth still refute it."""
    if len(points_cur) == 0:
        return np.zeros(len(T_prev_cur))
    _, flat, inside = projected(T_prev_cur, points_cur, K, colour_prev.shape[:2], has_depth)
    difference = np.abs(colour_prev.reshape(-1, 3)[flat] - colours_cur[None])
    agree = inside & (difference[..., 0] < colour_tolerance) & (difference[..., 1] < colour_tolerance) & (
        difference[..., 2] < colour_tolerance)  # three compares: a max over the last axis is ~3x slower
    overlap = inside.sum(axis=1)
    return np.where(overlap >= min_overlap * len(points_cur), agree.sum(axis=1) / np.maximum(overlap, 1), 0.0)


def ranked_motions(rgb_prev: NDArray[np.uint8], depth_prev_m: NDArray[np.floating], rgb_cur: NDArray[np.uint8],
                   depth_cur_m: NDArray[np.floating], K: FloatArray, config: MotionSearchConfig,
                   extra_candidates: FloatArray | None = None,
                   extra_tie_score: float = 0.0, up_cam: FloatArray | None = None,
                   before: FloatArray | None = None) -> tuple[FloatArray, FloatArray]:
    """Every T_prev_cur of the grid (plus `extra_candidates`, (E, 4, 4), such as the last motion),
    best first, (M, 4, 4), and their scores (M,); all score 0 when the current frame has no depth.
    An extra candidate ranks ahead of grid motions that score less than `extra_tie_score` above it
    (fraction of points; the scores returned are unchanged): in a bare room whose walls look alike
    under many motions, a wrong one can score a few percent of the points above the true one.
    With `up_cam` (the world's up in the previous camera's frame) the grid's turns and moves are
    `levelled` (the tilts in place stay about the camera's x axis). With `before` (4x4: a motion
    already made since the previous frame) the grid's motions follow it: before @ T."""
    depth_prev, colour_prev, K_prev = shrink_rgbd(rgb_prev, depth_prev_m, K, config.previous_shrink_px)
    depth_cur, colour_cur, K_small = shrink_rgbd(rgb_cur, depth_cur_m, K, config.shrink_px)
    points_cur, colours_cur = sample_points(depth_cur, colour_cur, K_small, config.max_points)
    n_yaw = int(np.floor(config.max_yaw_deg / config.yaw_step_deg))
    yaw_deg = config.yaw_step_deg * np.arange(-n_yaw, n_yaw + 1)
    candidates = candidate_motions(yaw_deg, np.array(config.forward_m), np.array(config.up_m))
    if up_cam is not None:
        candidates = levelled(candidates, up_cam)
    n_pitch = int(np.floor(config.max_pitch_deg / config.yaw_step_deg))
    if n_pitch > 0:
        pitch_deg = config.yaw_step_deg * np.concatenate([np.arange(-n_pitch, 0), np.arange(1, n_pitch + 1)])
        candidates = np.concatenate([candidates, tilt_motions(pitch_deg)])
    if before is not None:
        candidates = np.asarray(before, dtype=float) @ candidates
    extras = np.zeros((0, 4, 4)) if extra_candidates is None else np.asarray(extra_candidates, dtype=float).reshape(-1, 4, 4)
    candidates = np.concatenate([extras, candidates])
    scores = projective_agreement(candidates, points_cur, colours_cur, depth_prev, colour_prev, K_prev, config)
    bonus = np.zeros(len(candidates))
    bonus[:len(extras)] = extra_tie_score  # the extras come first among the candidates
    order = np.argsort(-(scores + bonus), kind="stable")
    return candidates[order], scores[order]


def search_motion(rgb_prev: NDArray[np.uint8], depth_prev_m: NDArray[np.floating], rgb_cur: NDArray[np.uint8],
                  depth_cur_m: NDArray[np.floating], K: FloatArray, config: MotionSearchConfig,
                  extra_candidates: FloatArray | None = None) -> tuple[FloatArray, float]:
    """The best-scoring motion of `ranked_motions` and its score (the first extra candidate on ties)."""
    candidates, scores = ranked_motions(rgb_prev, depth_prev_m, rgb_cur, depth_cur_m, K, config, extra_candidates)
    return candidates[0], float(scores[0])


def distinct_hypotheses(ranked: FloatArray, scores: FloatArray, count: int, min_angle_deg: float,
                        min_score_ratio: float) -> FloatArray:
    """Up to `count` of the ranked motions, best first, each turned at least `min_angle_deg` from
    those kept before it and scored at least `min_score_ratio` of the best (K, 4, 4)."""
    kept = [0]
    for i in range(1, len(ranked)):
        if len(kept) >= count or scores[i] < min_score_ratio * scores[0]:
            break
        relative = np.einsum("kji,jl->kil", ranked[kept, :3, :3], ranked[i, :3, :3])
        angles_deg = np.degrees(np.arccos(np.clip((np.trace(relative, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)))
        if angles_deg.min() >= min_angle_deg:
            kept.append(i)
    return ranked[kept]


def distinct_translations(ranked: FloatArray, scores: FloatArray, count: int, min_distance_m: float,
                          min_score_ratio: float) -> FloatArray:
    """Up to `count` of the ranked motions, best first, each moved at least `min_distance_m` from
    those kept before it (whatever their turn) and scored at least `min_score_ratio` of the best
    (K, 4, 4). Why: a flight of stairs seen one tread on looks as from the last, and a corridor
    one step on as from where it was, so "no motion" and the true step both score high; the turn
    hypotheses alone would not offer the step to the check."""
    kept = [0]
    for i in range(1, len(ranked)):
        if len(kept) >= count or scores[i] < min_score_ratio * scores[0]:
            break
        if np.linalg.norm(ranked[kept, :3, 3] - ranked[i, :3, 3], axis=1).min() >= min_distance_m:
            kept.append(i)
    return ranked[kept]


__all__ = [
    "MotionSearchConfig",
    "candidate_motions",
    "distinct_hypotheses",
    "distinct_translations",
    "levelled",
    "photometric_agreement",
    "projected",
    "projective_agreement",
    "ranked_motions",
    "sample_pixels",
    "sample_points",
    "search_motion",
    "shrink_rgbd",
    "tilt_motions",
]
