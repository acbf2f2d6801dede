"""What limits loop closure (issue 19): every loop edge against the truth, on a recorded survey.

    .venv/bin/python benchmarks/loop_edges.py --seed 3 --floors 3 --frames 2000
    .venv/bin/python benchmarks/loop_edges.py --sequence SEQ --trajectory TRAJ --config '{"normal_min_dot": null}'

Replays `LoopClosure` (mapping3d/loop_closure.py) over a survey that carries true poses, fed with
an odometry trajectory (TUM; default: tracked here with `rgbd`), with the loop-closure config
given as JSON over the defaults. It reports the odometry's ATE (the reference measured in the
same run), the ATE after loop closure and its ratio to the reference, the loop edges found and
kept, how many are off by more than 5 cm from the true relative pose of their anchors, and the
ATE of the same pose graph with every loop edge replaced by its true relative pose (an oracle:
what the graph could give with perfect edges). Mapping is not done here (benchmarks/odometry.py
maps). The last printed line is one JSON object with the figures.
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


def replay(sequence: Path, T_odom: FloatArray, overrides: dict[str, object]) -> dict[str, object]:
    """Loop closure over the frames with `T_odom`; its figures against the sequence's true poses."""
    from aerrnav.datasets.sequences import RgbdSequence
    from aerrnav.mapping3d.loop_closure import LoopClosure, LoopClosureConfig, LoopEdge, relative_pose
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error

    frames = RgbdSequence.open(sequence)
    n = min(len(frames), len(T_odom))
    closer = LoopClosure(LoopClosureConfig.model_validate(overrides))
    T_true = []
    t0 = time.process_time()
    for k in range(n):
        frame = frames.frame(k)
        if frame.T_world_cam is None:
            raise ValueError(f"{sequence}: frame {k} has no true pose")
        T_true.append(frame.T_world_cam)
        closer.add_frame(frame.depth_m, frame.K, T_odom[k])
    corrected = closer.finish()
    loops_kept = closer.loops_kept  # the oracle's optimisation below sets its own count
    cpu_ms = 1000.0 * (time.process_time() - t0) / max(n, 1)
    truth = np.stack(T_true)
    first = closer.first_frames

    def true_edge(edge: LoopEdge) -> FloatArray:
        return relative_pose(truth[first[edge.target]], truth[first[edge.source]])

    off_m = [float(np.linalg.norm((np.linalg.inv(true_edge(e)) @ e.T_target_source)[:3, 3])) for e in closer.loops]
    closer.loops = [LoopEdge(e.source, e.target, true_edge(e), e.information, e.fitness, e.rmse_m, e.constraint)
                    for e in closer.loops]
    oracle = closer.finish() if closer.loops else corrected
    odometry_ate = absolute_trajectory_error(T_odom[:n], truth)["rmse_m"]
    loops_ate = absolute_trajectory_error(corrected, truth)["rmse_m"]
    return {"frames": n, "odometry_ate_m": odometry_ate, "loops_ate_m": loops_ate,
            "ate_ratio_to_odometry": loops_ate / odometry_ate if odometry_ate > 0 else None,
            "loops_found": closer.loops_found, "loops_kept": loops_kept,
            "edges_off_over_5cm": int(sum(m > 0.05 for m in off_m)),
            "edge_error_median_m": float(np.median(off_m)) if off_m else None,
            "oracle_edges_ate_m": absolute_trajectory_error(oracle, truth)["rmse_m"],
            "loop_closure_cpu_ms_per_frame": cpu_ms, "config": overrides}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=3, help="House and survey seed (when recording).")
    parser.add_argument("--floors", type=int, default=3, help="Floors of the generated house (when recording).")
    parser.add_argument("--frames", type=int, default=2000, help="Survey steps recorded (when recording).")
    parser.add_argument("--laps", type=int, default=1, help="Survey laps (when recording).")
    parser.add_argument("--sequence", type=Path, default=None, help="A recorded sequence with true poses.")
    parser.add_argument("--trajectory", type=Path, default=None, help="Odometry poses (TUM); default: tracked here.")
    parser.add_argument("--config", default="{}", help="LoopClosureConfig fields as JSON over the defaults.")
    parser.add_argument("--out", type=Path, default=Path("out/bench/odometry"), help="Where recordings go.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from aerrnav.mapping3d.trajectory import read_tum_trajectory
    from odometry import record, sequence_name  # benchmarks/odometry.py, beside this script
    from odometry_drift import track  # benchmarks/odometry_drift.py

    name = sequence_name(args.seed, args.floors, args.frames, 320, 240, False, args.laps)
    sequence = args.sequence or record(args.out / "sequences" / name, args.seed, args.floors, args.frames, 320, 240,
                                       False, args.laps)
    T_odom = read_tum_trajectory(args.trajectory)[1] if args.trajectory else track(sequence, "rgbd", None)["T_est"]
    row = replay(sequence, T_odom, json.loads(args.config))
    print(f"odometry ATE {row['odometry_ate_m']:.3f} m; with loops {row['loops_ate_m']:.3f} m "
          f"({row['ate_ratio_to_odometry']:.2f}x); loops found {row['loops_found']}, kept {row['loops_kept']}, "
          f"{row['edges_off_over_5cm']} off by > 5 cm; true loop edges would give {row['oracle_edges_ate_m']:.3f} m")
    print(json.dumps({"sequence": str(sequence), **row}))


if __name__ == "__main__":
    main()
