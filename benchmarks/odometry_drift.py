"""Where pose-free odometry's drift comes from (issue 19): per-frame errors against the truth.

    nice -n 19 .venv/bin/python benchmarks/odometry_drift.py --seed 3 --floors 2 --frames 600
    nice -n 19 .venv/bin/python benchmarks/odometry_drift.py --sequence SEQ --reference none --out out/bench/drift/s3

Tracks a recorded survey that carries true poses (recorded as benchmarks/odometry.py does,
unless --sequence names one) with one method of mapping3d/pose_tracking.py, given only the
images, and reports for every frame the error of
its estimated motion T_prev_cur against the true one (translation m, rotation deg) and how
much of the ATE that one frame is responsible for: the ATE with that frame's motion replaced
by the true one, less the ATE as tracked ("fixing frame k would save x m"). Frames are then
grouped by what the true motion was (turn, forward step, stair step, no motion), by how much
valid depth they had, and by whether Open3D's dense solve failed; the worst frames are listed.
A frame's error stays in every later pose, so a few frames can carry most of the ATE.

The reference (`--reference`, tracked in the same run on the same frames): `rgbd` with the
drift mechanisms of issue 19 off (`mechanisms_off()`: the check at half resolution among all
points, no translation hypotheses, no re-refinement, the last motion as the tie-break, the
guess kept where Open3D's solve is singular, no solve anchored at the prior, no tilts or
prior among the search's candidates, Open3D's dense solver from 2 turn hypotheses: main's
pipeline before issue 19's drift work, up to the faster scoring); ATE and CPU time are
reported as ratios to it.

The last printed line is one JSON object with the per-class sums; `--out` also keeps the
estimated and true poses and the per-frame figures (drift.npz) so the analysis can be rerun
with `--replay` without tracking again.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]

MOTION_CLASSES = ("turn", "forward", "stair", "still")


def motion_class(T_prev_cur_true: FloatArray, T_world_prev_true: FloatArray) -> str:
    """What the true motion of one frame was: 'turn' (> 10 deg), 'stair' (the camera rose or fell
    more than 5 cm in the world), 'forward' (moved more than 5 cm), else 'still' (a blocked step)."""
    from aerrnav.mapping3d.trajectory import rotation_angle_deg

    rise_m = abs(float((T_world_prev_true[:3, :3] @ T_prev_cur_true[:3, 3])[2]))
    if float(rotation_angle_deg(T_prev_cur_true[:3, :3])) > 10.0:
        return "turn"
    if rise_m > 0.05:
        return "stair"
    if float(np.linalg.norm(T_prev_cur_true[:3, 3])) > 0.05:
        return "forward"
    return "still"


def motion_errors(T_est: FloatArray, T_true: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per frame k >= 1: translation (m) and rotation (deg) of the error inv(true motion) @ estimated
    motion, (N - 1,) each."""
    from aerrnav.mapping3d.trajectory import relative_motions, rotation_angle_deg

    error = np.linalg.inv(relative_motions(T_true)) @ relative_motions(T_est)
    return np.linalg.norm(error[:, :3, 3], axis=1), np.asarray(rotation_angle_deg(error[:, :3, :3]), dtype=float)


def compose(T_start: FloatArray, motions: FloatArray) -> FloatArray:
    """(len(motions) + 1, 4, 4): T_start, then each motion T_prev_cur applied in turn."""
    poses = [np.asarray(T_start, dtype=float)]
    for T in motions:
        poses.append(poses[-1] @ T)
    return np.stack(poses)


def ate_savings(T_est: FloatArray, T_true: FloatArray) -> FloatArray:
    """(N - 1,): per frame k >= 1, the ATE RMSE (SE(3)-aligned) as tracked less the ATE with frame
    k's estimated motion replaced by the true one (m; positive: that frame's error costs ATE)."""
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_motions

    base = absolute_trajectory_error(T_est, T_true)["rmse_m"]
    motions_est, motions_true = relative_motions(T_est), relative_motions(T_true)
    savings = np.zeros(len(motions_est))
    for k in range(len(motions_est)):
        fixed = motions_est.copy()
        fixed[k] = motions_true[k]
        savings[k] = base - absolute_trajectory_error(compose(T_est[0], fixed), T_true)["rmse_m"]
    return savings


def ate_fixing_worst(T_est: FloatArray, T_true: FloatArray, order: NDArray[np.int64],
                     counts: tuple[int, ...]) -> dict[int, float]:
    """ATE RMSE with the motions of the first n frames of `order` (indices of motions) replaced by
    the true ones, for each n of `counts`."""
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_motions

    motions_est, motions_true = relative_motions(T_est), relative_motions(T_true)
    out = {}
    for n in counts:
        fixed = motions_est.copy()
        fixed[order[:n]] = motions_true[order[:n]]
        out[n] = float(absolute_trajectory_error(compose(T_est[0], fixed), T_true)["rmse_m"])
    return out


def mechanisms_off() -> object:
    """The reference `rgbd` config: issue 19's drift mechanisms off (module docstring)."""
    from aerrnav.mapping3d.motion_search import MotionSearchConfig
    from aerrnav.mapping3d.rgbd_odometry import RgbdOdometryConfig

    return RgbdOdometryConfig(search=MotionSearchConfig(previous_shrink_px=4), check_shrink_px=2, check_points=20000,
                              check_of_overlap=False, translations=0, rerefine=False,
                              motion_prior="constant_velocity", prior_tie_score=0.0, fallback="guess",
                              anchor_to_prior=False, prior_level=False, prior_candidates=False,
                              dense_solver="open3d", hypotheses=2, depth_filter_px=0, search_tie_score=0.0,
                              prior_ground=False)


def make(method: str, T_world_cam: FloatArray, rgbd_overrides: dict[str, object] | None = None) -> object:
    """A tracker of `method` (pose_tracking.ODOMETRY_METHODS, or 'mechanisms_off') starting at
    `T_world_cam`; `rgbd_overrides`: fields of RgbdOdometryConfig set for method 'rgbd'."""
    from aerrnav.mapping3d.pose_tracking import make_tracker
    from aerrnav.mapping3d.rgbd_odometry import RgbdOdometry, RgbdOdometryConfig

    if method == "mechanisms_off":
        return RgbdOdometry(mechanisms_off(), T_world_cam)  # type: ignore[arg-type]
    if method == "rgbd" and rgbd_overrides:
        return RgbdOdometry(RgbdOdometryConfig(**rgbd_overrides), T_world_cam)  # type: ignore[arg-type]
    return make_tracker(method, T_world_cam)  # type: ignore[arg-type]


def track(sequence_dir: Path, method: str, limit: int | None,
          rgbd_overrides: dict[str, object] | None = None) -> dict[str, FloatArray]:
    """Track the sequence from its first true pose; poses, truth, valid-depth fraction, failed flag, CPU s."""
    from aerrnav.datasets.sequences import RgbdSequence

    sequence = RgbdSequence.open(sequence_dir)
    n = len(sequence) if limit is None else min(limit, len(sequence))
    tracker = None
    T_est, T_true, valid, failed, cpu_s = [], [], [], [], []
    for k in range(n):
        frame = sequence.frame(k)
        if frame.T_world_cam is None:
            raise ValueError(f"{sequence_dir}: frame {k} has no true pose")
        if tracker is None:
            tracker = make(method, frame.T_world_cam, rgbd_overrides)
        failed_before = getattr(tracker, "failed_frames", 0)
        cpu0 = time.process_time()
        T_est.append(tracker.register(frame.rgb, frame.depth_m, frame.K))  # type: ignore[attr-defined]
        cpu_s.append(time.process_time() - cpu0)
        failed.append(getattr(tracker, "failed_frames", 0) > failed_before)
        T_true.append(frame.T_world_cam)
        valid.append(float(np.mean(frame.depth_m > 0)))
    return {"T_est": np.stack(T_est), "T_true": np.stack(T_true), "valid": np.array(valid),
            "failed": np.array(failed), "cpu_s": np.array(cpu_s)}


def report(data: dict[str, FloatArray], worst: int) -> dict[str, object]:
    """Print the per-class and worst-frame tables; the summary."""
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_motions

    T_est, T_true = data["T_est"], data["T_true"]
    ate = absolute_trajectory_error(T_est, T_true)["rmse_m"]
    trans_m, rot_deg = motion_errors(T_est, T_true)
    savings = ate_savings(T_est, T_true)
    motions_true = relative_motions(T_true)
    classes = np.array([motion_class(motions_true[k], T_true[k]) for k in range(len(motions_true))])
    low_depth = data["valid"][1:] < 0.3
    failed = data["failed"][1:].astype(bool)
    print(f"{len(T_est)} frames: ATE {ate:.3f} m; CPU {1000 * data['cpu_s'][1:].mean():.1f} ms a frame")
    print(f"{'class':>14} {'frames':>6} {'trans err sum m':>16} {'rot err sum deg':>16} {'ATE saved if fixed m':>21} "
          f"{'ATE with class true m':>22}")
    summary: dict[str, object] = {"ate_rmse_m": ate, "cpu_ms_per_frame": 1000 * float(data["cpu_s"][1:].mean()),
                                  "classes": {}}
    groups = [(name, classes == name) for name in MOTION_CLASSES]
    groups += [("valid<30%", low_depth), ("solve failed", failed), ("err > 5 cm", trans_m > 0.05),
               ("err > 1 deg", rot_deg > 1.0), ("err > 5 cm|1 deg", (trans_m > 0.05) | (rot_deg > 1.0))]
    for name, mask in groups:
        row = {"frames": int(mask.sum()), "trans_err_sum_m": float(trans_m[mask].sum()),
               "rot_err_sum_deg": float(rot_deg[mask].sum()), "ate_saved_sum_m": float(savings[mask].sum()),
               "ate_with_class_true_m": ate_fixing_worst(T_est, T_true, np.flatnonzero(mask), (int(mask.sum()),))[
                   int(mask.sum())]}
        summary["classes"][name] = row  # type: ignore[index]
        print(f"{name:>14} {row['frames']:>6} {row['trans_err_sum_m']:>16.3f} {row['rot_err_sum_deg']:>16.2f} "
              f"{row['ate_saved_sum_m']:>21.3f} {row['ate_with_class_true_m']:>22.3f}")
    order = np.argsort(-savings)
    counts = tuple(n for n in (1, 3, 5, 10, 20, 40) if n <= len(order))
    fixed = ate_fixing_worst(T_est, T_true, order, counts)
    summary["ate_fixing_worst"] = fixed
    print("ATE with the worst n frames' motions made true: "
          + ", ".join(f"n={n}: {value:.3f} m" for n, value in fixed.items()))
    print(f"{'frame':>6} {'class':>8} {'valid':>6} {'failed':>6} {'err m':>7} {'err deg':>8} {'saves m':>8}")
    for k in order[:worst]:
        print(f"{k + 1:>6} {classes[k]:>8} {data['valid'][k + 1]:>6.2f} {bool(failed[k])!s:>6} {trans_m[k]:>7.3f} "
              f"{rot_deg[k]:>8.2f} {savings[k]:>8.3f}")
    summary["worst_frames"] = [int(k + 1) for k in order[:worst]]
    return summary


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=3, help="House and survey seed.")
    parser.add_argument("--floors", type=int, default=2, help="Floors of the generated house.")
    parser.add_argument("--frames", type=int, default=600, help="Survey steps recorded and frames tracked.")
    parser.add_argument("--depth-noise", action="store_true", help="Record with the Kinect-like depth noise on.")
    parser.add_argument("--sequence", type=Path, default=None, help="Use this recorded sequence instead.")
    parser.add_argument("--method", default="rgbd", help="Odometry method (pose_tracking.ODOMETRY_METHODS).")
    parser.add_argument("--rgbd-config", default="{}",
                        help="JSON object of RgbdOdometryConfig fields for --method rgbd (an ablation).")
    parser.add_argument("--reference", default="mechanisms_off",
                        help="Method tracked on the same frames for the ratios ('none': skip).")
    parser.add_argument("--worst", type=int, default=25, help="Worst frames listed.")
    parser.add_argument("--out", type=Path, default=Path("out/bench/drift"), help="Folder for drift.npz.")
    parser.add_argument("--replay", action="store_true", help="Analyse --out's drift.npz instead of tracking.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    import open3d as o3d
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    if args.replay:
        with np.load(args.out / "drift.npz") as stored:
            data = {key: stored[key] for key in stored.files}
    else:
        sequence = args.sequence
        if sequence is None:
            from odometry import record  # benchmarks/odometry.py, beside this script

            name = f"house{args.seed}_{args.floors}f_{args.frames}_320x240" + ("_noisy" if args.depth_noise else "")
            sequence = record(Path("out/bench/odometry/sequences") / name, args.seed, args.floors, args.frames,
                              320, 240, args.depth_noise)
        data = track(sequence, args.method, args.frames + 1, json.loads(args.rgbd_config))
        args.out.mkdir(parents=True, exist_ok=True)
        np.savez(args.out / "drift.npz", **data)  # type: ignore[arg-type]
    summary = report(data, args.worst)
    summary.update({"sequence": str(args.sequence or sequence) if not args.replay else None,
                    "seed": args.seed, "floors": args.floors, "frames": args.frames, "method": args.method,
                    "rgbd_config": json.loads(args.rgbd_config)})
    if args.reference != "none" and not args.replay:
        ref = track(sequence, args.reference, args.frames + 1)
        ref_ate = float(absolute_trajectory_error(ref["T_est"], ref["T_true"])["rmse_m"])
        ref_ms = 1000.0 * float(ref["cpu_s"][1:].mean())
        summary.update({"reference": args.reference, "reference_ate_rmse_m": ref_ate,
                        "reference_cpu_ms_per_frame": ref_ms,
                        "ate_ratio_to_reference": summary["ate_rmse_m"] / ref_ate,  # type: ignore[operator]
                        "cpu_ratio_to_reference": summary["cpu_ms_per_frame"] / ref_ms})  # type: ignore[operator]
        print(f"reference {args.reference}: ATE {ref_ate:.3f} m, CPU {ref_ms:.1f} ms a frame; ratios "
              f"{summary['ate_ratio_to_reference']:.2f} (ATE), {summary['cpu_ratio_to_reference']:.2f} (CPU)")
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
