"""Mapping a recorded RGB-D sequence (TUM layout, or the simulator's recordings) end to end."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from aerrnav.mapping3d.mapper import Mapper, MapperConfig
from aerrnav.mapping3d.pose_tracking import (
    DEFAULT_ODOMETRY,
    LoopClosingTracker,
    OdometryMethod,
    PoseTracker,
    make_tracker,
)

if TYPE_CHECKING:
    from aerrnav.mapping3d.loop_closure import LoopClosureConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MappingRun:
    """Summary of `map_sequence`: frames read, used and skipped, what was found, the odometry
    method (None: ground-truth poses), its cost and its trajectory errors (ATE, RPE over one frame)."""

    frames: int
    frames_used: int
    floors: int
    stairs: int
    doors: int
    odometry: OdometryMethod | None
    ate_rmse_m: float | None
    out_dir: Path
    rpe_trans_rmse_m: float | None = None
    rpe_rot_rmse_deg: float | None = None
    odometry_s_per_frame: float | None = None
    odometry_cpu_s_per_frame: float | None = None  # CPU time (all threads): what a loaded machine inflates less
    loop_closure: bool = False
    loops_found: int | None = None  # verified loop edges (loop closure on)
    loops_kept: int | None = None  # of those, kept by the pose graph's line process
    stair_parts_joined: int = 0  # detections that Mapper.join_flights merged into others (whole flights)


def map_sequence(sequence_dir: str | Path, out_dir: str | Path, config: MapperConfig | None = None,
                 odometry: OdometryMethod | None = None, initial_camera_height_m: float = 0.88,
                 show_progress: bool = False, limit: int | None = None,
                 loop_closure: LoopClosureConfig | None = None) -> MappingRun:
    """Map a sequence and export the products (see `mapping3d.export`).

    Poses come from the sequence's ground truth; with `odometry` (a method of
    pose_tracking.py), or when a frame has none, from that odometry (`DEFAULT_ODOMETRY` for
    frames without poses), started level, `initial_camera_height_m` above z = 0, since the
    map's floors need a z-up world. ATE and RPE against the ground truth are reported when
    both exist.

    With `loop_closure` (and odometry in use) the sequence is read twice: once to track every
    frame and optimise the pose graph, once to fuse the frames at their optimised poses, so
    the map never holds a frame at a pose a later loop moved.
    """
    from aerrnav.datasets.sequences import RgbdSequence
    from aerrnav.mapping3d.export import export_map
    from aerrnav.mapping3d.frames import T_world_cam_from_pose
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error, relative_pose_error
    from tqdm import tqdm

    sequence = RgbdSequence.open(sequence_dir)
    mapper = Mapper(config)
    tracker: PoseTracker | None = None
    estimated, truth, stamps = [], [], []
    tracking_s = tracking_cpu_s = 0.0
    n = len(sequence) if limit is None else min(limit, len(sequence))
    two_pass = loop_closure is not None and (odometry is not None or sequence.frame(0).T_world_cam is None)
    frames = (sequence.frame(k) for k in range(n))
    for frame in tqdm(frames, total=n, disable=not show_progress, desc="tracking" if two_pass else "mapping",
                      unit="frame"):
        T = frame.T_world_cam
        if odometry is not None or T is None:
            if tracker is None:
                start = T if T is not None else T_world_cam_from_pose(np.zeros(3), 0.0, 0.0, initial_camera_height_m)
                tracker = make_tracker(odometry or DEFAULT_ODOMETRY, start, loop_closure)
            if frame.T_world_cam is not None:
                truth.append(frame.T_world_cam)
            t0, cpu0 = time.perf_counter(), time.process_time()
            T = tracker.register(frame.rgb, frame.depth_m, frame.K)
            tracking_s += time.perf_counter() - t0
            tracking_cpu_s += time.process_time() - cpu0
            estimated.append(T)
        if not two_pass:
            mapper.step(frame.depth_m, frame.K, T, frame.rgb)
        stamps.append(frame.timestamp_s)
    loops_found = loops_kept = None
    if isinstance(tracker, LoopClosingTracker):
        t0, cpu0 = time.perf_counter(), time.process_time()
        optimised = tracker.finish()
        tracking_s += time.perf_counter() - t0
        tracking_cpu_s += time.process_time() - cpu0
        estimated = list(optimised)
        loops_found, loops_kept = tracker.loops.loops_found, tracker.loops.loops_kept
        log.info("loop closure: %d loops verified, %d kept, %d optimisations", loops_found, loops_kept,
                 tracker.loops.optimisations)
    if two_pass:
        poses = iter(estimated)
        for k in tqdm(range(n), disable=not show_progress, desc="mapping", unit="frame"):
            frame = sequence.frame(k)
            mapper.step(frame.depth_m, frame.K, next(poses) if tracker is not None else frame.T_world_cam, frame.rgb)
    joined = mapper.join_flights()  # a flight seen from both ends, in parts: one staircase with both entries
    ate = rpe = None
    if estimated and len(truth) == len(estimated):
        ate = absolute_trajectory_error(np.array(estimated), np.array(truth))["rmse_m"]
        rpe = relative_pose_error(np.array(estimated), np.array(truth)) if len(truth) > 1 else None
    export_map(mapper, out_dir, np.array(stamps))
    method = (odometry or DEFAULT_ODOMETRY) if tracker is not None else None
    run = MappingRun(n, mapper.frames_seen - mapper.frames_skipped, len(mapper.floors), len(mapper.stairs),
                     sum(len(layers.doors) for layers in mapper.map or []), method, ate, Path(out_dir),
                     rpe["trans_rmse_m"] if rpe else None, rpe["rot_rmse_deg"] if rpe else None,
                     tracking_s / len(estimated) if estimated else None,
                     tracking_cpu_s / len(estimated) if estimated else None,
                     loops_found is not None, loops_found, loops_kept, joined)
    log.info("mapped %d frames (%d used): %d floors, %d stairs, %d doors%s", run.frames, run.frames_used, run.floors,
             run.stairs, run.doors, f", odometry ATE {ate:.3f} m" if ate is not None else "")
    return run
