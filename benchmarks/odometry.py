"""Benchmark of odometry without poses (issue 19): the three methods of mapping3d/pose_tracking.py
on one recorded whole-house survey, against the ground-truth-pose map of the same sequence.

    nice -n 15 .venv/bin/python benchmarks/odometry.py --seed 3 --floors 2 --frames 600
    nice -n 15 .venv/bin/python benchmarks/odometry.py --frames 300 --methods rgbd,rgbd+loops

Records (or, with --sequence, reads) a survey of a generated house at 320x240 (as
`aerr-nav record`; with --depth-noise, through the simulator's Kinect-like depth model), maps it once with the recorded poses and once per method with none (as
`aerr-nav map --odometry METHOD`; `METHOD+loops` as `... --loop-closure`), and reports per method: ATE RMSE (SE(3)-aligned, no
scale), RPE over one frame (translation, rotation), odometry time per frame (wall and CPU
time of all threads) and frames per second, floors and stairs found against the ground-truth map, and ratios to kiss-icp
measured in the same run. The last printed line is one JSON object with the figures.
"""

from __future__ import annotations

import argparse
import json
import logging
import time
from pathlib import Path

METHODS = ("rgbd", "model", "kiss_icp")


def record(path: Path, seed: int, floors: int, frames: int, width_px: int, height_px: int,
           depth_noise: bool, laps: int = 1) -> Path:
    """The survey sequence at `path`, recorded unless it is there already."""
    from aerrnav.agent.record import record_sequence
    from aerrnav.datasets.depth_noise import DepthNoise
    from aerrnav.datasets.houses import HouseConfig, generate_house
    from aerrnav.datasets.simulator import SimConfig
    from aerrnav.datasets.survey import SurveyConfig

    if (path / "depth.txt").is_file():
        return path
    scene = generate_house(seed, HouseConfig(n_floors=(floors, floors)))
    sim = SimConfig(width_px=width_px, height_px=height_px, depth_noise=DepthNoise(enabled=depth_noise))
    record_sequence(scene, path, sim, SurveyConfig(max_steps=frames, seed=seed, laps=laps), seed)
    return path


def sequence_name(seed: int, floors: int, frames: int, width_px: int, height_px: int, depth_noise: bool,
                  laps: int = 1) -> str:
    """The folder name a survey of these settings is recorded under (below `--out`/sequences)."""
    return (f"house{seed}_{floors}f_{frames}_{width_px}x{height_px}" + ("_noisy" if depth_noise else "")
            + (f"_laps{laps}" if laps > 1 else ""))


def map_once(sequence: Path, out: Path, method: str | None, frames: int) -> dict[str, object]:
    """Map the sequence with the recorded poses (method None) or with `method` (`NAME+loops`:
    with loop closure, as `aerr-nav map --odometry NAME --loop-closure`); the figures."""
    from aerrnav.mapping3d.batch_map import map_sequence
    from aerrnav.mapping3d.loop_closure import LoopClosureConfig
    from aerrnav.mapping3d.mapper import MapperConfig

    config = MapperConfig() if method is None else MapperConfig(camera_height_m=None)  # as `aerr-nav map`
    odometry, _, suffix = (method or "").partition("+")
    loops = LoopClosureConfig() if suffix == "loops" else None
    t0 = time.perf_counter()
    run = map_sequence(sequence, out, config, odometry=odometry or None, limit=frames,
                       loop_closure=loops)
    wall_s = time.perf_counter() - t0
    per_frame = run.odometry_s_per_frame
    return {"method": method or "ground_truth", "frames": run.frames, "floors": run.floors, "stairs": run.stairs,
            "loops_found": run.loops_found, "loops_kept": run.loops_kept,
            "ate_rmse_m": run.ate_rmse_m, "rpe_trans_rmse_m": run.rpe_trans_rmse_m,
            "rpe_rot_rmse_deg": run.rpe_rot_rmse_deg, "odometry_ms_per_frame": per_frame and 1000.0 * per_frame,
            "odometry_fps": per_frame and 1.0 / per_frame,
            "odometry_cpu_ms_per_frame": run.odometry_cpu_s_per_frame and 1000.0 * run.odometry_cpu_s_per_frame,
            "map_wall_s": wall_s}


def _line(row: dict[str, object], truth: dict[str, object]) -> str:
    if row["ate_rmse_m"] is None:
        return f"{row['method']:>12}: {row['floors']} floors, {row['stairs']} stairs, map {row['map_wall_s']:.1f} s"
    return (f"{row['method']:>12}: ATE {row['ate_rmse_m']:.3f} m, RPE {row['rpe_trans_rmse_m']:.4f} m / "
            f"{row['rpe_rot_rmse_deg']:.3f} deg, {row['odometry_ms_per_frame']:.1f} ms/frame "
            f"({row['odometry_fps']:.1f} fps; CPU {row['odometry_cpu_ms_per_frame']:.1f} ms), {row['floors']} floors / {row['stairs']} stairs "
            f"(truth {truth['floors']} / {truth['stairs']}), map {row['map_wall_s']:.1f} s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int, default=3, help="House and survey seed.")
    parser.add_argument("--floors", type=int, default=2, help="Floors of the generated house.")
    parser.add_argument("--frames", type=int, default=600, help="Survey steps recorded and frames mapped.")
    parser.add_argument("--width", type=int, default=320, help="Image width (px).")
    parser.add_argument("--height", type=int, default=240, help="Image height (px).")
    parser.add_argument("--depth-noise", action="store_true", help="Record with the Kinect-like depth noise on.")
    parser.add_argument("--laps", type=int, default=1,
                        help="Survey laps (every second one backwards) until --frames: a survey as long as asked.")
    parser.add_argument("--sequence", type=Path, default=None, help="Use this recorded sequence instead.")
    parser.add_argument("--methods", default=",".join(METHODS),
                        help="Comma-separated odometry methods; NAME+loops adds loop closure (e.g. rgbd+loops).")
    parser.add_argument("--out", type=Path, default=Path("out/bench/odometry"), help="Output folder.")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    import open3d as o3d

    o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
    name = sequence_name(args.seed, args.floors, args.frames, args.width, args.height, args.depth_noise, args.laps)
    sequence = args.sequence or record(args.out / "sequences" / name, args.seed, args.floors, args.frames,
                                       args.width, args.height, args.depth_noise, args.laps)
    truth = map_once(sequence, args.out / name / "ground_truth", None, args.frames + 1)
    print(_line(truth, truth), flush=True)
    rows = []
    for method in args.methods.split(","):
        rows.append(map_once(sequence, args.out / name / method, method, args.frames + 1))
        print(_line(rows[-1], truth), flush=True)
    reference = next((r for r in rows if r["method"] == "kiss_icp"), None)
    for row in rows:
        row["floors_match"] = row["floors"] == truth["floors"]
        row["stairs_match"] = row["stairs"] == truth["stairs"]
        if reference is not None and row is not reference:
            row["fps_ratio_to_kiss_icp"] = row["odometry_fps"] / reference["odometry_fps"]  # type: ignore[operator]
            row["ate_ratio_to_kiss_icp"] = row["ate_rmse_m"] / reference["ate_rmse_m"]  # type: ignore[operator]
            print(f"{row['method']:>12}: {row['fps_ratio_to_kiss_icp']:.2f}x kiss-icp's fps, "
                  f"{row['ate_ratio_to_kiss_icp']:.2f}x its ATE")
    print(json.dumps({"sequence": str(sequence), "seed": args.seed, "floors": args.floors, "frames": args.frames,
                      "depth_noise": args.depth_noise, "laps": args.laps, "ground_truth": truth, "methods": rows}))


if __name__ == "__main__":
    main()
