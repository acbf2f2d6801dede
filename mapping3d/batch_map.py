"""Mapping a recorded RGB-D sequence (TUM layout, or the simulator's recordings) end to end."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from aerrnav.mapping3d.mapper import Mapper, MapperConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class MappingRun:
    """Summary of `map_sequence`: frames read, used and skipped, what was found, the trajectory error."""

    frames: int
    frames_used: int
    floors: int
    stairs: int
    doors: int
    odometry: bool
    ate_rmse_m: float | None
    out_dir: Path


def map_sequence(sequence_dir: str | Path, out_dir: str | Path, config: MapperConfig | None = None,
                 odometry: bool = False, initial_camera_height_m: float = 0.88, show_progress: bool = False,
                 limit: int | None = None) -> MappingRun:
    """Map a sequence and export the products (see `mapping3d.export`).

    Poses come from the sequence's ground truth; with `odometry=True`, or when a frame has
    none, from kiss-icp depth odometry (started level, `initial_camera_height_m` above z = 0,
    since the map's floors need a z-up world). The ATE against the ground truth is reported
    when both exist.
    """
    from aerrnav.datasets.sequences import RgbdSequence
    from aerrnav.mapping3d.export import export_map
    from aerrnav.mapping3d.frames import T_world_cam_from_pose
    from aerrnav.mapping3d.trajectory import absolute_trajectory_error
    from tqdm import tqdm

    sequence = RgbdSequence.open(sequence_dir)
    mapper = Mapper(config)
    tracker = None
    estimated, truth, stamps = [], [], []
    n = len(sequence) if limit is None else min(limit, len(sequence))
    frames = (sequence.frame(k) for k in range(n))
    for frame in tqdm(frames, total=n, disable=not show_progress, desc="mapping", unit="frame"):
        T = frame.T_world_cam
        if odometry or T is None:
            if tracker is None:
                from aerrnav.mapping3d.odometry import DepthOdometry

                start = T if T is not None else T_world_cam_from_pose(np.zeros(3), 0.0, 0.0, initial_camera_height_m)
                tracker = DepthOdometry(initial_T_world_cam=start)
            if frame.T_world_cam is not None:
                truth.append(frame.T_world_cam)
            T = tracker.register(frame.depth_m, frame.K, None)
            estimated.append(T)
        mapper.step(frame.depth_m, frame.K, T, frame.rgb)
        stamps.append(frame.timestamp_s)
    ate = None
    if estimated and len(truth) == len(estimated):
        ate = absolute_trajectory_error(np.array(estimated), np.array(truth))["rmse_m"]
    export_map(mapper, out_dir, np.array(stamps))
    run = MappingRun(n, mapper.frames_seen - mapper.frames_skipped, len(mapper.floors), len(mapper.stairs),
                     sum(len(layers.doors) for layers in mapper.map or []), tracker is not None, ate, Path(out_dir))
    log.info("mapped %d frames (%d used): %d floors, %d stairs, %d doors%s", run.frames, run.frames_used, run.floors,
             run.stairs, run.doors, f", odometry ATE {ate:.3f} m" if ate is not None else "")
    return run
