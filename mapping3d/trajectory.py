"""Camera trajectories: TUM files, timestamp association and trajectory errors (ATE, RPE).

A trajectory is `timestamps_s` (N,) seconds and `T_world_cam` (N, 4, 4) camera-to-world
transforms (frames.py: world z-up metres, camera OpenCV). The TUM file format (one pose a
line, `timestamp tx ty tz qx qy qz qw`, '#' comments) stores the same transform: the
camera's position and its orientation as a unit quaternion in scalar-last order.

Everything below the two file functions is pure array-in/array-out.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

TUM_HEADER = "# timestamp tx ty tz qx qy qz qw"


class TrajectoryFileError(ValueError):
    """A trajectory file that cannot be parsed; the message names the file and the line (1-based)."""


# -- files ----------------------------------------------------------------------------------


def parse_tum_line(text: str, source: str, line_no: int) -> tuple[float, FloatArray] | None:
    """One TUM line as (timestamp_s, T_world_cam 4x4), or None for a blank or comment line.

    `source` and the 1-based `line_no` only go into the TrajectoryFileError message.
    """
    stripped = text.strip()
    if not stripped or stripped.startswith("#"):
        return None
    fields = stripped.split()
    if len(fields) != 8:
        raise TrajectoryFileError(
            f"{source}:{line_no}: expected 8 numbers 'timestamp tx ty tz qx qy qz qw', got {len(fields)}: {stripped!r}"
        )
    try:
        values = np.array([float(f) for f in fields])
    except ValueError as err:
        raise TrajectoryFileError(f"{source}:{line_no}: not a number in {stripped!r}") from err
    if not np.all(np.isfinite(values)):
        raise TrajectoryFileError(f"{source}:{line_no}: non-finite value in {stripped!r}")
    quat_xyzw = values[4:8]
    norm = float(np.linalg.norm(quat_xyzw))
    if not norm > 1e-9:
        raise TrajectoryFileError(f"{source}:{line_no}: zero quaternion in {stripped!r}")
    T_world_cam = np.eye(4)
    T_world_cam[:3, :3] = Rotation.from_quat(quat_xyzw / norm).as_matrix()
    T_world_cam[:3, 3] = values[1:4]
    return float(values[0]), T_world_cam


def read_tum_trajectory(path: str | Path) -> tuple[FloatArray, FloatArray]:
    """Read a TUM trajectory file: (timestamps_s (N,), T_world_cam (N, 4, 4)).

    Quaternions are normalised. Raises FileNotFoundError for a missing file and
    TrajectoryFileError (naming the file and the 1-based line) for a malformed line or a file
    that is not text.
    """
    path = Path(path)
    timestamps_s: list[float] = []
    poses: list[FloatArray] = []
    with path.open(encoding="utf-8") as stream:
        try:
            for line_no, text in enumerate(stream, start=1):
                parsed = parse_tum_line(text, str(path), line_no)
                if parsed is not None:
                    timestamps_s.append(parsed[0])
                    poses.append(parsed[1])
        except UnicodeDecodeError as err:
            raise TrajectoryFileError(f"{path}: not UTF-8 text: {err}") from err
    T_world_cam = np.stack(poses) if poses else np.zeros((0, 4, 4))
    return np.array(timestamps_s, dtype=float), T_world_cam


def format_tum_line(timestamp_s: float, T_world_cam: FloatArray) -> str:
    """One TUM line (no newline). Floats are written in their shortest exact form, so reading
    the line back gives the same timestamp and translation bit for bit; the quaternion is
    canonical (qw >= 0)."""
    T = _check_poses(np.asarray(T_world_cam, dtype=float)[None], "T_world_cam")[0]
    quat_xyzw = Rotation.from_matrix(T[:3, :3]).as_quat(canonical=True)
    values = [float(timestamp_s), *map(float, T[:3, 3]), *map(float, quat_xyzw)]
    return " ".join(repr(v) for v in values)


def write_tum_trajectory(path: str | Path, timestamps_s: FloatArray, T_world_cam: FloatArray) -> None:
    """Write a TUM trajectory file (a header comment, then one pose a line)."""
    timestamps_s = np.asarray(timestamps_s, dtype=float).reshape(-1)
    T_world_cam = _check_poses(np.asarray(T_world_cam, dtype=float), "T_world_cam")
    if len(timestamps_s) != len(T_world_cam):
        raise ValueError(f"{len(timestamps_s)} timestamps for {len(T_world_cam)} poses")
    lines = [TUM_HEADER] + [format_tum_line(t, T) for t, T in zip(timestamps_s, T_world_cam, strict=True)]
    Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


# -- association ----------------------------------------------------------------------------


def associate(timestamps_a: FloatArray, timestamps_b: FloatArray, max_difference_s: float = 0.02) -> IntArray:
    """Match two timestamp lists: (M, 2) index pairs (i_a, i_b), sorted by i_a.

    As the TUM benchmark's associate.py: every pair closer than `max_difference_s` (s,
    strictly) is a candidate; candidates are taken closest first, and each index is used at
    most once. Ties go to the lower index of a, then of b.
    """
    a = np.asarray(timestamps_a, dtype=float).reshape(-1)
    b = np.asarray(timestamps_b, dtype=float).reshape(-1)
    if max_difference_s < 0:
        raise ValueError(f"max_difference_s must be >= 0, got {max_difference_s}")
    order_b = np.argsort(b, kind="stable")
    b_sorted = b[order_b]
    lo = np.searchsorted(b_sorted, a - max_difference_s, side="left")
    hi = np.searchsorted(b_sorted, a + max_difference_s, side="right")
    counts = hi - lo
    ia = np.repeat(np.arange(len(a)), counts)
    offsets = np.arange(int(counts.sum())) - np.repeat(np.cumsum(counts) - counts, counts)
    ib = order_b[np.repeat(lo, counts) + offsets]
    difference = np.abs(a[ia] - b[ib])
    keep = difference < max_difference_s
    ia, ib, difference = ia[keep], ib[keep], difference[keep]
    used_a = np.zeros(len(a), dtype=bool)
    used_b = np.zeros(len(b), dtype=bool)
    pairs: list[tuple[int, int]] = []
    for k in np.lexsort((ib, ia, difference)):
        i, j = int(ia[k]), int(ib[k])
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            pairs.append((i, j))
    pairs.sort()
    return np.array(pairs, dtype=np.int64).reshape(-1, 2)


# -- errors ---------------------------------------------------------------------------------


def rigid_alignment(points_src: FloatArray, points_dst: FloatArray) -> FloatArray:
    """T_dst_src (4x4): the rotation and translation (no scale) that best map `points_src`
    onto `points_dst`, both (N, 3), in the least-squares sense (Kabsch / Umeyama without
    scale). Degenerate configurations (N < 3, collinear points) give one of the minimisers.
    """
    src = np.asarray(points_src, dtype=float).reshape(-1, 3)
    dst = np.asarray(points_dst, dtype=float).reshape(-1, 3)
    if len(src) != len(dst) or len(src) == 0:
        raise ValueError(f"need equally many points, at least one: got {len(src)} and {len(dst)}")
    mean_src, mean_dst = src.mean(axis=0), dst.mean(axis=0)
    covariance = (dst - mean_dst).T @ (src - mean_src) / len(src)
    U, _, Vt = np.linalg.svd(covariance)
    reflection = np.diag([1.0, 1.0, np.sign(np.linalg.det(U) * np.linalg.det(Vt)) or 1.0])
    R = U @ reflection @ Vt
    T_dst_src = np.eye(4)
    T_dst_src[:3, :3] = R
    T_dst_src[:3, 3] = mean_dst - R @ mean_src
    return T_dst_src


def absolute_trajectory_error(T_est: FloatArray, T_gt: FloatArray, align: bool = True) -> dict[str, float]:
    """Absolute trajectory error of camera positions (m): rmse_m, mean_m, median_m, max_m.

    `T_est` and `T_gt` are (N, 4, 4) camera-to-world poses of the same N instants (use
    `associate` first). With `align`, the estimate is first moved by the rigid transform
    (rotation + translation, no scale) that best fits its positions to the ground truth's,
    as the TUM benchmark's evaluate_ate does; without, positions are compared as they are.
    """
    T_est = _check_poses(np.asarray(T_est, dtype=float), "T_est")
    T_gt = _check_poses(np.asarray(T_gt, dtype=float), "T_gt")
    if len(T_est) != len(T_gt) or len(T_est) == 0:
        raise ValueError(f"need equally many poses, at least one: got {len(T_est)} and {len(T_gt)}")
    xyz_est, xyz_gt = T_est[:, :3, 3], T_gt[:, :3, 3]
    if align:
        T_gt_est = rigid_alignment(xyz_est, xyz_gt)
        xyz_est = xyz_est @ T_gt_est[:3, :3].T + T_gt_est[:3, 3]
    error_m = np.linalg.norm(xyz_est - xyz_gt, axis=1)
    return {
        "rmse_m": float(np.sqrt(np.mean(error_m**2))),
        "mean_m": float(np.mean(error_m)),
        "median_m": float(np.median(error_m)),
        "max_m": float(np.max(error_m)),
    }


def relative_motions(T_world_cam: FloatArray, delta: int = 1) -> FloatArray:
    """(N - delta, 4, 4) motions T_cam_i_cam_{i+delta} between poses `delta` apart."""
    T = _check_poses(np.asarray(T_world_cam, dtype=float), "T_world_cam")
    return np.linalg.inv(T[:-delta]) @ T[delta:]


def rotation_angle_deg(R: FloatArray) -> FloatArray:
    """Rotation angle (deg, in [0, 180]) of one (3, 3) or many (N, 3, 3) rotation matrices."""
    return np.degrees(Rotation.from_matrix(np.asarray(R, dtype=float)).magnitude())


def relative_pose_error(T_est: FloatArray, T_gt: FloatArray, delta: int = 1) -> dict[str, float]:
    """Relative pose error over pose pairs `delta` frames apart: trans_rmse_m (m), rot_rmse_deg (deg).

    For each i the error is E_i = (T_gt_i^-1 T_gt_{i+delta})^-1 (T_est_i^-1 T_est_{i+delta});
    its translation norm and rotation angle are averaged as root mean squares. It does not
    depend on the world frame of either trajectory, so no alignment is needed.
    """
    T_est = _check_poses(np.asarray(T_est, dtype=float), "T_est")
    T_gt = _check_poses(np.asarray(T_gt, dtype=float), "T_gt")
    if len(T_est) != len(T_gt):
        raise ValueError(f"need equally many poses: got {len(T_est)} and {len(T_gt)}")
    if delta < 1 or len(T_est) <= delta:
        raise ValueError(f"need delta >= 1 and more than delta poses: delta {delta}, {len(T_est)} poses")
    error = np.linalg.inv(relative_motions(T_gt, delta)) @ relative_motions(T_est, delta)
    trans_m = np.linalg.norm(error[:, :3, 3], axis=1)
    rot_deg = rotation_angle_deg(error[:, :3, :3])
    return {
        "trans_rmse_m": float(np.sqrt(np.mean(trans_m**2))),
        "rot_rmse_deg": float(np.sqrt(np.mean(rot_deg**2))),
    }


def _check_poses(T: FloatArray, name: str) -> FloatArray:
    """`T` as (N, 4, 4) rigid transforms, or ValueError."""
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"{name} must be (N, 4, 4), got shape {T.shape}")
    if not np.all(np.isfinite(T)):
        raise ValueError(f"{name} has non-finite entries")
    R = T[:, :3, :3]
    if len(T) and (
        not np.allclose(T[:, 3], [0.0, 0.0, 0.0, 1.0], atol=1e-9)
        or not np.allclose(R @ np.swapaxes(R, 1, 2), np.eye(3), atol=1e-6)
        or not np.all(np.linalg.det(R) > 0)
    ):
        raise ValueError(f"{name} are not all rigid transforms (rotation + translation)")
    return T


__all__ = [
    "TUM_HEADER",
    "TrajectoryFileError",
    "absolute_trajectory_error",
    "associate",
    "format_tum_line",
    "parse_tum_line",
    "read_tum_trajectory",
    "relative_motions",
    "relative_pose_error",
    "rigid_alignment",
    "rotation_angle_deg",
    "write_tum_trajectory",
]
