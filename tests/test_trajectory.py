"""TUM trajectory files, timestamp association, ATE and RPE (mapping3d/trajectory.py)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from aerrnav.mapping3d import trajectory as tr
from scipy.spatial.transform import Rotation


def _pose(xyz: tuple[float, float, float], rotvec_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(np.radians(rotvec_deg)).as_matrix()
    T[:3, 3] = xyz
    return T


def _random_trajectory(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([_pose(tuple(rng.normal(size=3) * 2.0), tuple(rng.normal(size=3) * 40.0)) for _ in range(n)])


# -- files ----------------------------------------------------------------------------------


def test_write_read_roundtrip(tmp_path: Path) -> None:
    T_world_cam = _random_trajectory(20)
    timestamps_s = 1305031102.175304 + 0.033 * np.arange(20)
    path = tmp_path / "traj.txt"
    tr.write_tum_trajectory(path, timestamps_s, T_world_cam)
    read_ts, read_T = tr.read_tum_trajectory(path)
    assert np.array_equal(read_ts, timestamps_s)  # shortest exact float form: bit for bit
    assert np.array_equal(read_T[:, :3, 3], T_world_cam[:, :3, 3])
    assert np.allclose(read_T, T_world_cam, atol=1e-12)


def test_read_known_line(tmp_path: Path) -> None:
    # 90 deg about +z: qz = qw = sqrt(1/2); quaternion given unnormalised (x2).
    s = math.sqrt(0.5) * 2.0
    path = tmp_path / "gt.txt"
    path.write_text(f"# ground truth\n\n1.5 1 2 3 0 0 {s} {s}\n  # trailing comment\n")
    timestamps_s, T = tr.read_tum_trajectory(path)
    assert timestamps_s.tolist() == [1.5]
    assert np.allclose(T[0], [[0, -1, 0, 1], [1, 0, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])


def test_read_empty_file(tmp_path: Path) -> None:
    path = tmp_path / "empty.txt"
    path.write_text("# nothing\n")
    timestamps_s, T = tr.read_tum_trajectory(path)
    assert timestamps_s.shape == (0,) and T.shape == (0, 4, 4)


@pytest.mark.parametrize(
    ("bad_line", "fragment"),
    [
        ("1.0 0 0 0 0 0 0", "expected 8 numbers"),
        ("1.0 0 0 0 0 0 0 1 9", "expected 8 numbers"),
        ("1.0 0 zero 0 0 0 0 1", "not a number"),
        ("1.0 0 0 nan 0 0 0 1", "non-finite"),
        ("1.0 0 0 0 0 0 0 0", "zero quaternion"),
    ],
)
def test_malformed_line_names_file_and_line(tmp_path: Path, bad_line: str, fragment: str) -> None:
    path = tmp_path / "bad.txt"
    path.write_text(f"# header\n0.0 0 0 0 0 0 0 1\n\n{bad_line}\n")
    with pytest.raises(tr.TrajectoryFileError, match=fragment) as info:
        tr.read_tum_trajectory(path)
    assert f"{path}:4:" in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_file_raises_file_not_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        tr.read_tum_trajectory(tmp_path / "nope.txt")


def test_write_rejects_mismatched_lengths_and_non_rigid(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="timestamps"):
        tr.write_tum_trajectory(tmp_path / "a.txt", np.zeros(2), _random_trajectory(3))
    scaled = _random_trajectory(1)
    scaled[0, :3, :3] *= 2.0
    with pytest.raises(ValueError, match="rigid"):
        tr.write_tum_trajectory(tmp_path / "b.txt", np.zeros(1), scaled)


# -- association ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("a", "b", "max_difference_s", "expected"),
    [
        ([0.0, 1.0, 2.0], [0.0, 1.0, 2.0], 0.02, [(0, 0), (1, 1), (2, 2)]),
        ([0.0, 1.0, 2.0], [1.005, 0.01, 5.0], 0.02, [(0, 1), (1, 0)]),  # unordered b, one unmatched
        ([0.0, 0.012], [0.01], 0.02, [(1, 0)]),  # each index once: the closer a wins
        ([0.0, 0.01, 0.02], [0.011, 0.019], 0.02, [(1, 0), (2, 1)]),  # closest pairs first
        ([0.0], [0.02], 0.02, []),  # strictly closer than the window, as TUM's associate.py
        ([0.0], [0.02], 0.03, [(0, 0)]),
        ([], [1.0], 0.02, []),
        ([0.5, 0.5], [0.5, 0.5], 0.02, [(0, 0), (1, 1)]),  # ties: lower indices first
    ],
)
def test_associate(a: list[float], b: list[float], max_difference_s: float, expected: list[tuple[int, int]]) -> None:
    pairs = tr.associate(np.array(a), np.array(b), max_difference_s)
    assert pairs.shape == (len(expected), 2)
    assert [tuple(p) for p in pairs.tolist()] == expected


def test_associate_matches_brute_force_greedy() -> None:
    rng = np.random.default_rng(3)
    a = np.sort(rng.uniform(0, 10, 300))
    b = rng.uniform(0, 10, 250)
    pairs = tr.associate(a, b, 0.02)
    candidates = sorted((abs(x - y), i, j) for i, x in enumerate(a) for j, y in enumerate(b) if abs(x - y) < 0.02)
    used_a, used_b, expected = set(), set(), []
    for _, i, j in candidates:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            expected.append((i, j))
    assert [tuple(p) for p in pairs.tolist()] == sorted(expected)


# -- ATE / RPE ------------------------------------------------------------------------------


def _straight_line(n: int = 5) -> np.ndarray:
    return np.stack([_pose((float(i), 0.0, 0.0)) for i in range(n)])


def test_ate_of_identical_trajectories_is_zero() -> None:
    T = _random_trajectory(10)
    assert tr.absolute_trajectory_error(T, T, align=False) == pytest.approx(
        {"rmse_m": 0.0, "mean_m": 0.0, "median_m": 0.0, "max_m": 0.0}, abs=1e-12)


@pytest.mark.parametrize(
    ("offset_xyz", "offset_rotvec_deg"),
    [((1.0, 0.0, 0.0), (0.0, 0.0, 0.0)), ((0.3, -2.0, 0.5), (0.0, 0.0, 30.0)), ((0.0, 0.0, 0.0), (20.0, -10.0, 45.0))],
)
def test_ate_rigid_offset_is_zero_after_alignment(offset_xyz: tuple[float, float, float],
                                                  offset_rotvec_deg: tuple[float, float, float]) -> None:
    T_gt = _random_trajectory(12, seed=1)
    T_offset = _pose(offset_xyz, offset_rotvec_deg)
    T_est = T_offset @ T_gt  # the same trajectory seen from another world frame
    assert tr.absolute_trajectory_error(T_est, T_gt, align=True)["rmse_m"] == pytest.approx(0.0, abs=1e-9)
    expected_m = np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    unaligned = tr.absolute_trajectory_error(T_est, T_gt, align=False)
    assert unaligned["rmse_m"] == pytest.approx(float(np.sqrt(np.mean(expected_m**2))))
    assert unaligned["max_m"] == pytest.approx(float(expected_m.max()))


def test_ate_pure_translation_offset_hand_computed() -> None:
    T_gt = _straight_line()
    T_est = _pose((0.0, 0.5, 0.0)) @ T_gt
    assert tr.absolute_trajectory_error(T_est, T_gt, align=False) == pytest.approx(
        {"rmse_m": 0.5, "mean_m": 0.5, "median_m": 0.5, "max_m": 0.5})


def test_ate_hand_computed_after_alignment() -> None:
    # Ground truth 0, 1, 2, 3, 4 m along x; the estimate is 0.1 m off in y at the ends only,
    # symmetric, so the best alignment shifts it by the mean (0.04 m) and does not rotate it.
    T_gt = _straight_line()
    T_est = T_gt.copy()
    T_est[[0, 4], 1, 3] = 0.1
    ate = tr.absolute_trajectory_error(T_est, T_gt, align=True)
    errors = np.array([0.06, 0.04, 0.04, 0.04, 0.06])
    assert ate["rmse_m"] == pytest.approx(float(np.sqrt(np.mean(errors**2))), abs=1e-9)
    assert ate["median_m"] == pytest.approx(0.04, abs=1e-9)
    assert ate["max_m"] == pytest.approx(0.06, abs=1e-9)


def test_ate_needs_matching_lengths() -> None:
    with pytest.raises(ValueError):
        tr.absolute_trajectory_error(_straight_line(3), _straight_line(4))


def test_rigid_alignment_recovers_transform() -> None:
    rng = np.random.default_rng(2)
    points_src = rng.normal(size=(50, 3))
    T_dst_src = _pose((1.0, -2.0, 0.5), (30.0, 10.0, -70.0))
    points_dst = points_src @ T_dst_src[:3, :3].T + T_dst_src[:3, 3]
    assert np.allclose(tr.rigid_alignment(points_src, points_dst), T_dst_src, atol=1e-9)


def test_rpe_identical_and_world_offset_is_zero() -> None:
    T_gt = _random_trajectory(8)
    T_est = _pose((3.0, 1.0, -1.0), (0.0, 0.0, 77.0)) @ T_gt  # RPE ignores the world frame
    assert tr.relative_pose_error(T_est, T_gt) == pytest.approx({"trans_rmse_m": 0.0, "rot_rmse_deg": 0.0}, abs=1e-9)


@pytest.mark.parametrize(
    ("step_error", "delta", "trans_m", "rot_deg"),
    [
        (_pose((0.1, 0.0, 0.0)), 1, 0.1, 0.0),  # every step 10 cm too long
        (_pose((0.0, 0.0, 0.0), (0.0, 0.0, 2.0)), 1, 0.0, 2.0),  # every step turns 2 deg too much
        (_pose((0.1, 0.0, 0.0)), 2, 0.2, 0.0),  # over two steps the error adds up
    ],
)
def test_rpe_constant_step_error(step_error: np.ndarray, delta: int, trans_m: float, rot_deg: float) -> None:
    # Ground truth: straight 1 m steps along x; the estimate composes each step with `step_error`.
    step_gt = _pose((1.0, 0.0, 0.0))
    T_gt, T_est = [np.eye(4)], [np.eye(4)]
    for _ in range(6):
        T_gt.append(T_gt[-1] @ step_gt)
        T_est.append(T_est[-1] @ step_gt @ step_error)
    rpe = tr.relative_pose_error(np.stack(T_est), np.stack(T_gt), delta=delta)
    assert rpe["trans_rmse_m"] == pytest.approx(trans_m, abs=1e-9)
    assert rpe["rot_rmse_deg"] == pytest.approx(rot_deg * delta, abs=1e-9)


def test_rpe_rejects_bad_delta() -> None:
    with pytest.raises(ValueError):
        tr.relative_pose_error(_straight_line(3), _straight_line(3), delta=3)
    with pytest.raises(ValueError):
        tr.relative_pose_error(_straight_line(3), _straight_line(3), delta=0)
