"""Depth odometry: KISS-ICP on back-projected depth frames, seeded and gated by a motion prior.

Per frame (`DepthOdometry.register`):

    points_cam = points_cam_from_depth(depth_m, K, stride, range)   # back-projection
    T_odom_cam_guess = T_odom_cam_prev @ T_prev_cur_prior           # constant-velocity seed
    T_odom_cam_icp = kiss-icp point-to-map ICP from the guess
    accepted = within_gate(T_prev_cur_prior, T_prev_cur_icp)        # sanity gate
    kiss-icp map, threshold and velocity updated with the accepted pose
    T_world_cam = initial_T_world_cam @ T_odom_cam

Frames. KISS-ICP imposes no axis convention: it registers the 3D points it is given in
"the sensor frame" and returns poses T_odom_sensor, where "odom" is the sensor frame of the
first registered frame (its pose starts at identity). We hand it camera-frame points
(OpenCV: x right, y down, z forward, metres), so its sensor frame *is* our camera frame,
its poses are T_cam0_cam, and its velocity `last_delta` is T_prev_cur in the previous
camera frame — the same frame our motion prior is expressed in. No axis permutation is
needed; the world pose is `initial_T_world_cam @ T_cam0_cam`. The range crop (ours, done
as KISS-ICP's preprocessor does it) uses the Euclidean distance of a point from the camera
centre, not its planar depth. KISS-ICP's deskewing is off: a depth image is one instant.

Why the prior matters: KISS-ICP 1.3's own guess is constant velocity, which is wrong at
every change between MOVE_FORWARD and a turn; on rendered indoor depth (large planes, 30 deg
turns between frames) ICP from that guess barely moves: unseeded 30 deg turns came out at
0-3 deg. Seeding its velocity with the commanded motion fixes that. The gate then rejects
the rare estimate that slides far from the prior (degenerate geometry such as a wall filling
the view); the map, the threshold and the velocity are then updated with the prior's pose.
We run KISS-ICP's steps (`voxelize`, `registration`, `local_map`, `adaptive_threshold`)
ourselves rather than `KissICP.register_frame`, because that call adds the frame to the map
before a gate could look at the estimate.
"""

from __future__ import annotations

import logging
from typing import TYPE_CHECKING

import numpy as np
from aerrnav.mapping3d.trajectory import rotation_angle_deg
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

if TYPE_CHECKING:  # kiss-icp is the optional `odometry` extra: imported where it is used
    from kiss_icp.config import KISSConfig
    from kiss_icp.kiss_icp import KissICP

FloatArray = NDArray[np.float64]

log = logging.getLogger(__name__)


class OdometryConfig(BaseModel):
    """Settings of `DepthOdometry` (defaults: indoor RGB-D, 640x480, depth up to ~5 m)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    voxel_size_m: float = Field(
        default=0.05, gt=0,
        description="KISS-ICP local-map voxel size (m); each scan is down-sampled at 0.5x and 1.5x of it.")
    max_range_m: float = Field(
        default=6.0, gt=0,
        description="Points farther than this from the camera centre are dropped; also KISS-ICP's local-map "
                    "radius and the lever arm of its adaptive threshold (m).")
    min_range_m: float = Field(default=0.1, ge=0, description="Points nearer the camera centre are dropped (m).")
    depth_stride_px: int = Field(
        default=2, ge=1, description="Back-project every n-th pixel along rows and columns (px).")
    min_valid_points: int = Field(
        default=200, ge=1,
        description="A frame with fewer valid points is not registered; its pose is the prior's (points).")
    max_points_per_voxel: int = Field(
        default=20, ge=1, description="KISS-ICP local-map points kept per voxel (points).")
    initial_threshold_m: float = Field(
        default=0.5, gt=0,
        description="KISS-ICP adaptive correspondence threshold before any motion error was seen (m); its "
                    "default, 2 m, is for LiDAR.")
    min_motion_m: float = Field(
        default=0.01, ge=0,
        description="KISS-ICP adaptive threshold: deviations from the guess below this are not counted (m).")
    max_icp_iterations: int = Field(default=100, ge=1, description="KISS-ICP iterations per frame (count).")
    convergence_m: float = Field(
        default=1e-4, gt=0, description="KISS-ICP stops iterating when its update is below this (m, rad).")
    gate_max_translation_m: float = Field(
        default=0.15, gt=0,
        description="Sanity gate: reject an estimate whose frame-to-frame motion differs from the motion "
                    "prior by more than this translation (m per frame).")
    gate_max_rotation_deg: float = Field(
        default=10.0, gt=0,
        description="Sanity gate: reject an estimate whose frame-to-frame motion differs from the motion "
                    "prior by more than this rotation (deg per frame).")

    @model_validator(mode="after")
    def _range_is_an_interval(self) -> OdometryConfig:
        if self.min_range_m >= self.max_range_m:
            raise ValueError(f"min_range_m {self.min_range_m} must be below max_range_m {self.max_range_m}")
        return self


def points_cam_from_depth(
    depth_m: NDArray[np.floating], K: FloatArray, stride_px: int = 1,
    min_range_m: float = 0.0, max_range_m: float = np.inf,
) -> FloatArray:
    """(N, 3) camera-frame points (m) of the valid pixels of a planar depth image.

    `depth_m` (H, W) is the z of each pixel's point (frames.py camera frame); 0, negative,
    NaN and inf are invalid. Every `stride_px`-th row and column is used. Points whose
    Euclidean range from the camera centre is outside [min_range_m, max_range_m] are dropped.
    """
    depth = np.asarray(depth_m)
    if depth.ndim != 2:
        raise ValueError(f"depth_m must be (H, W), got shape {depth.shape}")
    if stride_px < 1:
        raise ValueError(f"stride_px must be >= 1, got {stride_px}")
    v, u = np.mgrid[0:depth.shape[0]:stride_px, 0:depth.shape[1]:stride_px]
    z = depth[v, u].astype(np.float64)
    valid = np.isfinite(z) & (z > 0)
    u, v, z = u[valid].astype(np.float64), v[valid].astype(np.float64), z[valid]
    x = (u - K[0, 2]) / K[0, 0] * z
    y = (v - K[1, 2]) / K[1, 1] * z
    points_cam = np.stack([x, y, z], axis=1)
    range_m = np.linalg.norm(points_cam, axis=1)
    return points_cam[(range_m >= min_range_m) & (range_m <= max_range_m)]


def motion_deviation(T_prev_cur_prior: FloatArray, T_prev_cur_est: FloatArray) -> tuple[float, float]:
    """How far an estimated frame-to-frame motion is from the prior: (translation m, rotation deg)
    of T_prior^-1 T_est, i.e. the estimate's pose seen from the prior's."""
    D = np.linalg.inv(T_prev_cur_prior) @ T_prev_cur_est
    return float(np.linalg.norm(D[:3, 3])), float(rotation_angle_deg(D[:3, :3]))


def within_gate(T_prev_cur_prior: FloatArray, T_prev_cur_est: FloatArray, config: OdometryConfig) -> bool:
    """True when the estimate is within the config's translation and rotation gate of the prior."""
    translation_m, rotation_deg = motion_deviation(T_prev_cur_prior, T_prev_cur_est)
    return translation_m <= config.gate_max_translation_m and rotation_deg <= config.gate_max_rotation_deg


def kiss_config_from(config: OdometryConfig) -> KISSConfig:
    """The `kiss_icp.config.KISSConfig` for our config.

    Every section is passed explicitly: KISSConfig is a pydantic-settings object that
    would otherwise read `KISS_ICP_*` environment variables. Deskewing is off: a depth
    image is one instant, not a spinning LiDAR sweep.
    """
    from kiss_icp.config import KISSConfig
    from kiss_icp.config.config import AdaptiveThresholdConfig, DataConfig, MappingConfig, RegistrationConfig

    return KISSConfig(
        out_dir="results",
        data=DataConfig(max_range=config.max_range_m, min_range=config.min_range_m, deskew=False),
        registration=RegistrationConfig(max_num_iterations=config.max_icp_iterations,
                                        convergence_criterion=config.convergence_m, max_num_threads=0),
        mapping=MappingConfig(voxel_size=config.voxel_size_m, max_points_per_voxel=config.max_points_per_voxel),
        adaptive_threshold=AdaptiveThresholdConfig(initial_threshold=config.initial_threshold_m,
                                                   min_motion_th=config.min_motion_m),
    )


class DepthOdometry:
    """Frame-to-map depth odometry in the world frame (see the module docstring for frames).

    Public counters: `frames` (registered calls), `rejected_frames` (estimates the gate
    replaced by the prior), `empty_frames` (frames with too few valid depth points, whose
    pose is the prior-propagated one). `T_world_cam` is the latest pose.
    """

    def __init__(self, config: OdometryConfig | None = None, initial_T_world_cam: FloatArray | None = None) -> None:
        from kiss_icp.kiss_icp import KissICP

        self.config = config or OdometryConfig()
        T0 = np.eye(4) if initial_T_world_cam is None else np.array(initial_T_world_cam, dtype=float)
        if T0.shape != (4, 4):
            raise ValueError(f"initial_T_world_cam must be 4x4, got shape {T0.shape}")
        self.initial_T_world_cam = T0
        self.kiss: KissICP = KissICP(kiss_config_from(self.config))
        self.frames = 0
        self.rejected_frames = 0
        self.empty_frames = 0

    @property
    def T_world_cam(self) -> FloatArray:
        """Latest camera-to-world pose (4x4); `initial_T_world_cam` before the first frame."""
        return self.initial_T_world_cam @ self.kiss.last_pose

    def register(self, depth_m: NDArray[np.floating], K: FloatArray,
                 motion_prior_T_prev_cur: FloatArray | None = None) -> FloatArray:
        """Register one depth frame; returns its T_world_cam (4x4).

        depth_m: (H, W) planar depth (m), 0 / NaN / inf invalid; K: 3x3 intrinsics;
        motion_prior_T_prev_cur: the camera's motion since the previous frame, as the pose
        of the current camera in the previous camera's frame (4x4, m) — e.g. the commanded
        action. With a prior, ICP starts from it and the gate compares the estimate with
        it. Without one, KISS-ICP's constant-velocity guess seeds ICP and nothing is gated.
        The first frame defines the map; its pose is `initial_T_world_cam` moved by the prior.
        """
        self.frames += 1
        has_prior = motion_prior_T_prev_cur is not None
        T_prev_cur_prior = np.array(motion_prior_T_prev_cur if has_prior else self.kiss.last_delta, dtype=float)
        if T_prev_cur_prior.shape != (4, 4):
            raise ValueError(f"motion_prior_T_prev_cur must be 4x4, got shape {T_prev_cur_prior.shape}")
        T_odom_prev = np.array(self.kiss.last_pose, dtype=float)
        T_odom_cam_guess = T_odom_prev @ T_prev_cur_prior

        points_cam = points_cam_from_depth(depth_m, np.asarray(K, dtype=float), self.config.depth_stride_px,
                                           self.config.min_range_m, self.config.max_range_m)
        if len(points_cam) < self.config.min_valid_points:
            self.empty_frames += 1
            log.info("frame %d: %d valid depth points (< %d); pose from the motion prior",
                     self.frames, len(points_cam), self.config.min_valid_points)
            self._commit(None, T_odom_prev, T_odom_cam_guess, T_odom_cam_guess)
            return self.T_world_cam
        source, frame_down = self.kiss.voxelize(points_cam)
        T_odom_cam = self._align(source, T_odom_cam_guess)
        if has_prior and not self._accept(T_prev_cur_prior, np.linalg.inv(T_odom_prev) @ T_odom_cam):
            T_odom_cam = T_odom_cam_guess
        self._commit(frame_down, T_odom_prev, T_odom_cam_guess, T_odom_cam)
        return self.T_world_cam

    def _align(self, source_cam: FloatArray, T_odom_cam_guess: FloatArray) -> FloatArray:
        """KISS-ICP point-to-map ICP of the down-sampled points from the guess (the guess
        itself while the map is empty, i.e. on the first frame)."""
        kiss = self.kiss
        if kiss.local_map.empty():
            return T_odom_cam_guess
        sigma = kiss.adaptive_threshold.get_threshold()
        return np.asarray(kiss.registration.align_points_to_map(
            points=source_cam, voxel_map=kiss.local_map, initial_guess=T_odom_cam_guess,
            max_correspondance_distance=3.0 * sigma, kernel=sigma), dtype=float)

    def _accept(self, T_prev_cur_prior: FloatArray, T_prev_cur_est: FloatArray) -> bool:
        """The sanity gate; a rejection is counted and logged as a warning."""
        if within_gate(T_prev_cur_prior, T_prev_cur_est, self.config):
            return True
        self.rejected_frames += 1
        translation_m, rotation_deg = motion_deviation(T_prev_cur_prior, T_prev_cur_est)
        log.warning("frame %d: odometry estimate is %.3f m / %.1f deg from the motion prior "
                    "(gate %.3f m / %.1f deg); using the prior (%d rejected so far)",
                    self.frames, translation_m, rotation_deg, self.config.gate_max_translation_m,
                    self.config.gate_max_rotation_deg, self.rejected_frames)
        return False

    def _commit(self, frame_down: FloatArray | None, T_odom_prev: FloatArray, T_odom_cam_guess: FloatArray,
                T_odom_cam: FloatArray) -> None:
        """KISS-ICP's update step (as `KissICP.register_frame`) with the accepted pose: the
        adaptive threshold learns the deviation from the guess, the frame's points go into
        the local map, and the velocity becomes the accepted motion."""
        kiss = self.kiss
        if frame_down is not None:
            kiss.adaptive_threshold.update_model_deviation(np.linalg.inv(T_odom_cam_guess) @ T_odom_cam)
            kiss.local_map.update(frame_down, T_odom_cam)
        kiss.last_delta = np.linalg.inv(T_odom_prev) @ T_odom_cam
        kiss.last_pose = T_odom_cam


__all__ = [
    "DepthOdometry",
    "OdometryConfig",
    "kiss_config_from",
    "motion_deviation",
    "points_cam_from_depth",
    "within_gate",
]
