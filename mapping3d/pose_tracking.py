"""Pose trackers for recordings without poses: one interface over the three odometry methods.

    tracker = make_tracker("rgbd", initial_T_world_cam)
    T_world_cam = tracker.register(rgb, depth_m, K)     # per frame, in order

Methods (`OdometryMethod`; figures in docs/BENCHMARKS.md, "Odometry (issue 19)"):

- `rgbd`: frame-to-frame RGB-D odometry from a coarse motion search, solved by damped
  point-to-plane anchored at a ground-robot motion prior where the depth leaves a direction
  free (rgbd_odometry.py, motion_search.py, damped_icp.py; Open3D's tensor RGB-D odometry
  is its other dense solver).
- `model`: frame-to-model tracking against a TSDF built as it goes (model_tracking.py).
- `kiss_icp`: KISS-ICP point-to-map ICP (odometry.py) configured for a narrow-FOV depth
  camera; the coarse motion search gives it the seed a motion prior would, and its gate is
  then relative to that seed.

Any of them can be wrapped in a `LoopClosingTracker` (`make_tracker(..., loop_closure=...)`):
revisits found by registering fragments of frames, and an Open3D pose graph (loop_closure.py).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, Protocol

import numpy as np
from aerrnav.mapping3d.motion_search import MotionSearchConfig, search_motion
from aerrnav.mapping3d.odometry import DepthOdometry, OdometryConfig
from numpy.typing import NDArray

if TYPE_CHECKING:
    from aerrnav.mapping3d.loop_closure import LoopClosureConfig

FloatArray = NDArray[np.float64]

OdometryMethod = Literal["rgbd", "model", "kiss_icp"]
ODOMETRY_METHODS: tuple[OdometryMethod, ...] = ("rgbd", "model", "kiss_icp")
DEFAULT_ODOMETRY: OdometryMethod = "rgbd"

# KISS-ICP for a 79 deg, 0.5-5 m depth camera: a finer map than odometry.py's defaults (4 vs
# 5 cm voxels), the range the camera sees, a smaller first threshold, and a gate around the
# search's seed (which is within a grid step of the true motion where the search is right).
NARROW_FOV_KISS = OdometryConfig(voxel_size_m=0.04, max_range_m=5.5, min_range_m=0.3, depth_stride_px=2,
                                 initial_threshold_m=0.3, gate_max_translation_m=0.2, gate_max_rotation_deg=8.0)


class PoseTracker(Protocol):
    """Registers RGB-D frames in order and returns each one's camera-to-world pose."""

    def register(self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], K: FloatArray) -> FloatArray: ...


class SeededKissIcp:
    """KISS-ICP (`DepthOdometry`) seeded per frame by the coarse motion search, as a `PoseTracker`."""

    def __init__(self, config: OdometryConfig = NARROW_FOV_KISS, initial_T_world_cam: FloatArray | None = None,
                 search: MotionSearchConfig | None = None) -> None:
        self.odometry = DepthOdometry(config, initial_T_world_cam)
        self.search = search or MotionSearchConfig()
        self._previous: tuple[NDArray[np.uint8], NDArray[np.floating]] | None = None

    def register(self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], K: FloatArray) -> FloatArray:
        seed = None
        if self._previous is not None:
            last = np.asarray(self.odometry.kiss.last_delta, dtype=float)
            seed, _ = search_motion(self._previous[0], self._previous[1], rgb, depth_m, np.asarray(K, dtype=float),
                                    self.search, last[None])
        self._previous = (rgb, depth_m)
        return self.odometry.register(depth_m, K, seed)


class LoopClosingTracker:
    """A `PoseTracker` whose odometry is corrected by loop closure (loop_closure.py).

    `register` returns each frame's pose as corrected so far; `finish` returns every frame's
    pose after the last optimisation, which is what a map should be built from."""

    def __init__(self, odometry: PoseTracker, config: LoopClosureConfig | None = None) -> None:
        from aerrnav.mapping3d.loop_closure import LoopClosure

        self.odometry = odometry
        self.loops = LoopClosure(config)

    def register(self, rgb: NDArray[np.uint8], depth_m: NDArray[np.floating], K: FloatArray) -> FloatArray:
        return self.loops.add_frame(depth_m, K, self.odometry.register(rgb, depth_m, K))

    def finish(self) -> FloatArray:
        """(N, 4, 4) every registered frame's pose after the final pose-graph optimisation."""
        return self.loops.finish()


def make_tracker(method: OdometryMethod, initial_T_world_cam: FloatArray | None = None,
                 loop_closure: LoopClosureConfig | None = None) -> PoseTracker:
    """The tracker of `method` with its default config, starting at `initial_T_world_cam`, wrapped
    in a `LoopClosingTracker` when `loop_closure` is given."""
    tracker = _odometry_tracker(method, initial_T_world_cam)
    return tracker if loop_closure is None else LoopClosingTracker(tracker, loop_closure)


def _odometry_tracker(method: OdometryMethod, initial_T_world_cam: FloatArray | None) -> PoseTracker:
    """The tracker of `method` with its default config, starting at `initial_T_world_cam`."""
    if method == "rgbd":
        from aerrnav.mapping3d.rgbd_odometry import RgbdOdometry

        return RgbdOdometry(initial_T_world_cam=initial_T_world_cam)
    if method == "model":
        from aerrnav.mapping3d.model_tracking import ModelTracker

        return ModelTracker(initial_T_world_cam=initial_T_world_cam)
    if method == "kiss_icp":
        return SeededKissIcp(initial_T_world_cam=initial_T_world_cam)
    raise ValueError(f"unknown odometry method {method!r}; choose one of {', '.join(ODOMETRY_METHODS)}")


__all__ = [
    "DEFAULT_ODOMETRY",
    "NARROW_FOV_KISS",
    "ODOMETRY_METHODS",
    "LoopClosingTracker",
    "OdometryMethod",
    "PoseTracker",
    "SeededKissIcp",
    "make_tracker",
]
