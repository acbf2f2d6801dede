"""Point-to-plane alignment of two depth frames that stays put where the geometry says nothing.

Open3D's dense odometry gives up ("singular 6x6 system") when a frame sees one plane, or a
few parallel ones: a wall filling the view at the top of a flight, a corridor's walls. Such
a view still fixes part of the motion (a wall seen head on fixes the distance to it and the
turn away from it) and leaves the rest free. Here the Gauss-Newton step is damped towards an
anchor (the start unless another is given), so the free part ends at the anchor (the coarse
search's guess, or the motion prior's) and the fixed part comes from the depth:

    normals_prev = normals_from_depth(depth_prev, K)                  # cross product of neighbours
    for each iteration:
        q = T @ points_cur;  pixel of q in prev -> point p, normal n     # projective association
        r = n . (q - p);  J = [n, q x n]                                 # point to plane
        (J^T J + lambda N I) dxi = -J^T r - lambda N xi                  # xi: log(T inv(T_anchor))
        T = exp(dxi) @ T

Frames: the camera frame of frames.py (OpenCV); T is T_prev_cur. Everything here is pure.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class PlaneTarget:
    """A depth frame made ready to align onto: every pixel's camera-frame point and unit normal
    (H, W, 3 each, 0 where invalid; normals_from_depth) and the intrinsics K they are at."""

    points: FloatArray
    normals: FloatArray
    K: FloatArray


def plane_target(depth_m: NDArray[np.floating], K: FloatArray, normal_step_px: int = 1,
                 central_normals: bool = True) -> PlaneTarget:
    """The `PlaneTarget` of a depth frame (m) with intrinsics K (normals over `normal_step_px`,
    central or one-sided differences: normals_from_depth)."""
    return PlaneTarget(points_from_depth(depth_m, K),
                       normals_from_depth(depth_m, K, step_px=normal_step_px, central=central_normals),
                       np.asarray(K, dtype=float))


@dataclass
class DepthLevels:
    """One depth frame at every `shrink_px`-th pixel, computed on first use and kept: up to
    `max_points` of its points to align (as the current frame) and its `PlaneTarget` (as the
    previous frame), so a frame registered against the next one is prepared once."""

    depth_m: NDArray[np.floating]
    K: FloatArray
    max_points: int
    normal_step_px: int = 1
    central_normals: bool = True
    _points: dict[int, FloatArray] = field(default_factory=dict, repr=False)
    _targets: dict[int, PlaneTarget] = field(default_factory=dict, repr=False)

    def _shrunk(self, shrink_px: int) -> tuple[NDArray[np.floating], FloatArray]:
        start = shrink_px // 2
        K_small = np.array(self.K, dtype=float)
        K_small[:2, :2] /= shrink_px
        K_small[:2, 2] = (K_small[:2, 2] - start) / shrink_px
        return np.asarray(self.depth_m)[start::shrink_px, start::shrink_px], K_small

    def points(self, shrink_px: int) -> FloatArray:
        """(N, 3) camera-frame points of up to `max_points` valid pixels, evenly spread (row-major)."""
        if shrink_px not in self._points:
            depth, K_small = self._shrunk(shrink_px)
            points = points_from_depth(depth, K_small)[np.isfinite(depth) & (depth > 0)]
            if len(points) > self.max_points:
                points = points[np.linspace(0, len(points) - 1, self.max_points).astype(np.int64)]
            self._points[shrink_px] = points
        return self._points[shrink_px]

    def target(self, shrink_px: int) -> PlaneTarget:
        """The frame's `PlaneTarget` at every `shrink_px`-th pixel."""
        if shrink_px not in self._targets:
            self._targets[shrink_px] = plane_target(*self._shrunk(shrink_px), self.normal_step_px,
                                                        self.central_normals)
        return self._targets[shrink_px]


def points_from_depth(depth_m: NDArray[np.floating], K: FloatArray) -> FloatArray:
    """(H, W, 3) camera-frame points of every pixel (0 where the depth is invalid)."""
    height, width = depth_m.shape
    v, u = np.mgrid[0:height, 0:width]
    z = np.where(np.isfinite(depth_m) & (depth_m > 0), depth_m, 0.0).astype(float)
    return np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)


def normals_from_depth(depth_m: NDArray[np.floating], K: FloatArray, max_jump_m: float = 0.05,
                       max_jump_per_m: float = 0.15, step_px: int = 1, central: bool = True) -> FloatArray:
    """(H, W, 3) unit normals facing the camera, from the cross product of the differences
    between the neighbours `step_px` to the left and right and those above and below (`central`),
    or (False) between the pixel and its neighbours to the right and below; zero where a
    neighbour is invalid or differs from the pixel in depth by more than (`max_jump_m` +
    `max_jump_per_m` x depth) x `step_px` (an edge; a floor seen at a grazing angle steps by about
    a tenth of its depth from row to row). A wider step averages depth noise out of the normals
    (a Kinect-like sensor's noise of a few mm at 2 m turns a 1 px difference's normal by tens of
    degrees). One-sided differences give the normal of the patch half a pixel to the lower
    right, and keep normals only on one side of each edge: point-to-plane then turns a forward
    step by a few thousandths of a degree, always the same way."""
    s = int(step_px)
    points = points_from_depth(depth_m, K)
    z = points[..., 2]
    height, width = z.shape
    a = s if central else 0  # the first row and column with a normal
    rows, cols = slice(a, height - s), slice(a, width - s)
    base = points[rows, cols]
    right, below = points[a:height - s, a + s:], points[a + s:, a:width - s]
    left = points[a:height - s, :width - s - a] if central else base
    above = points[:height - s - a, a:width - s] if central else base
    dx, dy = right - left, below - above
    cross = np.cross(dx, dy)
    norm = np.linalg.norm(cross, axis=-1)
    zc = base[..., 2]
    jump = (max_jump_m + max_jump_per_m * zc) * s
    ok = (zc > 0) & (norm > 1e-12)
    for neighbour in ((right, below, left, above) if central else (right, below)):
        ok &= (neighbour[..., 2] > 0) & (np.abs(neighbour[..., 2] - zc) < jump)
    n = np.where(ok[..., None], cross / np.maximum(norm, 1e-12)[..., None], 0.0)
    facing = np.einsum("hwc,hwc->hw", n, base) > 0  # towards the camera: n . p < 0
    normals = np.zeros_like(points)
    normals[rows, cols] = np.where(facing[..., None], -n, n)
    return normals


def so3_exp(rotvec: FloatArray) -> FloatArray:
    """3x3 rotation of a rotation vector (rad), by Rodrigues' formula (scipy's Rotation costs
    ~0.1 ms a call, which the solver's inner loop would pay twice an iteration)."""
    angle = float(np.linalg.norm(rotvec))
    if angle < 1e-12:
        return np.eye(3)
    k = np.asarray(rotvec, dtype=float) / angle
    Kx = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + np.sin(angle) * Kx + (1.0 - np.cos(angle)) * (Kx @ Kx)


def so3_log(R: FloatArray) -> FloatArray:
    """The rotation vector (rad) of a 3x3 rotation, the inverse of `so3_exp` for angles below pi."""
    cos_angle = float(np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0))
    angle = float(np.arccos(cos_angle))
    axis_sin = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / 2.0  # sin(angle) * axis
    if angle < 1e-6:
        return axis_sin
    if np.pi - angle < 1e-6:  # a half turn: the axis from the symmetric part
        from scipy.spatial.transform import Rotation

        return np.asarray(Rotation.from_matrix(R).as_rotvec(), dtype=float)
    return axis_sin * (angle / np.sin(angle))


def rotation_onto(a: FloatArray, b: FloatArray, share: float = 1.0) -> FloatArray:
    """3x3: `share` (0-1) of the smallest rotation taking the unit vector `a` onto the unit vector
    `b` (about their cross product); the identity where they are parallel."""
    axis = np.cross(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    sin_angle = float(np.linalg.norm(axis))
    if sin_angle < 1e-12:
        return np.eye(3)
    angle = float(np.arctan2(sin_angle, float(np.asarray(a, dtype=float) @ np.asarray(b, dtype=float))))
    return so3_exp(axis / sin_angle * angle * share)


def se3_exp(xi: FloatArray) -> FloatArray:
    """4x4 transform of the twist xi = (translation (3), rotation vector (3)) (first-order
    translation coupling: the steps here are small)."""
    T = np.eye(4)
    T[:3, :3] = so3_exp(xi[3:])
    T[:3, 3] = xi[:3]
    return T


def se3_log_approx(T: FloatArray) -> FloatArray:
    """The twist (translation (3), rotation vector (3)) of `T`, with the first-order translation
    coupling of `se3_exp` (its inverse)."""
    return np.concatenate([np.asarray(T[:3, 3], dtype=float), so3_log(np.asarray(T[:3, :3], dtype=float))])


def plane_pairs(points_cur: FloatArray, target: PlaneTarget, T: FloatArray,
                outlier_m: float) -> tuple[FloatArray, FloatArray, FloatArray, NDArray[np.bool_]]:
    """Projective pairs of `points_cur` (N, 3) moved by `T` into the `target`'s camera: the moved
    points q (N, 3), the target normals n at their pixels (N, 3), the point-to-plane residuals
    n . (q - p) (N,), and which pairs count (inside the image, a normal there, residual within
    `outlier_m`)."""
    height, width = target.points.shape[:2]
    normals, K = target.normals.reshape(-1, 3), target.K
    q = points_cur @ T[:3, :3].T + T[:3, 3]
    z = q[:, 2]
    in_front = z > 1e-3
    z_safe = np.where(in_front, z, 1.0)
    u = np.rint(q[:, 0] / z_safe * K[0, 0] + K[0, 2]).astype(np.int64)
    v = np.rint(q[:, 1] / z_safe * K[1, 1] + K[1, 2]).astype(np.int64)
    inside = in_front & (u >= 0) & (u < width) & (v >= 0) & (v < height)
    flat = np.where(inside, v * width + u, 0)
    n = normals[flat]
    residual = (n * (q - target.points.reshape(-1, 3)[flat])).sum(axis=1)
    use = inside & (np.abs(n).sum(axis=1) > 0) & (np.abs(residual) < outlier_m)
    return q, n, residual, use


def plane_jacobian(q: FloatArray, n: FloatArray) -> FloatArray:
    """(N, 6) point-to-plane Jacobian rows [n, q x n] of a left-multiplied twist (translation, rotation)."""
    q_cross_n = np.stack([q[:, 1] * n[:, 2] - q[:, 2] * n[:, 1],
                          q[:, 2] * n[:, 0] - q[:, 0] * n[:, 2],
                          q[:, 0] * n[:, 1] - q[:, 1] * n[:, 0]], axis=1)
    return np.concatenate([n, q_cross_n], axis=1)


def damped_point_to_plane(points_cur: FloatArray, target: PlaneTarget, T_start: FloatArray,
                          damping: float = 1e-3, iterations: int = 15, outlier_m: float = 0.1,
                          T_anchor: FloatArray | None = None, tolerance: float = 1e-6) -> tuple[FloatArray, int]:
    """T_prev_cur aligning `points_cur` (N, 3, current camera) onto the previous frame `target` by
    point-to-plane Gauss-Newton from `T_start`, each step damped by `damping` x (inliers) towards
    `T_anchor` (default `T_start`: a motion the depth leaves free ends at the anchor); and the last
    step's inlier count. Pairs farther than `outlier_m` along the normal are not used; the
    iterations stop once a step moves no twist component more than `tolerance` (m, rad)."""
    T = np.array(T_start, dtype=float)
    anchor_inv = np.linalg.inv(T if T_anchor is None else np.asarray(T_anchor, dtype=float))
    inliers = 0
    for _ in range(iterations):
        q, n, residual, use = plane_pairs(points_cur, target, T, outlier_m)
        inliers = int(np.count_nonzero(use))
        if inliers < 6:
            break
        J = plane_jacobian(q[use], n[use])
        lam = damping * inliers
        H = J.T @ J + lam * np.eye(6)
        xi_from_anchor = se3_log_approx(T @ anchor_inv)  # left-multiplied, as the steps
        g = J.T @ residual[use] + lam * xi_from_anchor
        step = -np.asarray(np.linalg.solve(H, g), dtype=np.float64)
        T = se3_exp(step) @ T
        if np.abs(step).max() < tolerance:
            break
    return T, inliers


def anchor_step(points_cur: FloatArray, target: PlaneTarget, T: FloatArray, T_anchor: FloatArray,
                damping: float = 1e-3, outlier_m: float = 0.1) -> FloatArray:
    """`T` (T_prev_cur, a solve's optimum) moved towards `T_anchor` along what the point-to-plane
    geometry at `T` leaves free: one damped step x = lambda (H + lambda I)^-1 d, with H the
    point-to-plane information of the pairs at `T` (as damped_point_to_plane's), lambda =
    `damping` x pairs, d the twist from `T` to the anchor. No residual enters, so depth noise
    cannot move `T` (only make the geometry look less free); where H pins a direction, `T`
    stays; where it leaves one free, `T` goes to the anchor's."""
    q, n, _, use = plane_pairs(points_cur, target, T, outlier_m)
    inliers = int(np.count_nonzero(use))
    if inliers < 6:
        return np.asarray(T_anchor, dtype=float).copy()  # nothing pins anything
    J = plane_jacobian(q[use], n[use])
    lam = damping * inliers
    d = se3_log_approx(np.asarray(T_anchor, dtype=float) @ np.linalg.inv(T))  # left-multiplied, as the steps
    x = np.asarray(np.linalg.solve(J.T @ J + lam * np.eye(6), lam * d), dtype=np.float64)
    return np.asarray(se3_exp(x) @ T, dtype=np.float64)


def damped_align(current: DepthLevels, previous: DepthLevels, T_start: FloatArray,
                 schedule: tuple[tuple[int, float, int], ...], damping: float,
                 T_anchor: FloatArray | None = None, tolerance: float = 1e-6) -> FloatArray:
    """T_prev_cur by `damped_point_to_plane` of `current` onto `previous` from `T_start`, level
    by level of `schedule` ((shrink px, outlier distance m, iterations), coarse first), each
    level starting where the one before ended; damped towards `T_anchor`, or each level's start;
    each level stops at `tolerance` (m, rad)."""
    T = np.asarray(T_start, dtype=float)
    for shrink_px, outlier_m, iterations in schedule:
        T, _ = damped_point_to_plane(current.points(shrink_px), previous.target(shrink_px), T, damping, iterations,
                                     outlier_m, T_anchor, tolerance)
    return T


__all__ = [
    "DepthLevels",
    "PlaneTarget",
    "anchor_step",
    "damped_align",
    "damped_point_to_plane",
    "normals_from_depth",
    "plane_jacobian",
    "plane_pairs",
    "plane_target",
    "points_from_depth",
    "rotation_onto",
    "se3_exp",
    "se3_log_approx",
    "so3_exp",
    "so3_log",
]
