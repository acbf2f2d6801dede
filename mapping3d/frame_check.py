"""Checks on an incoming RGB-D frame before anything reaches Open3D.

A frame with the wrong shapes or a non-finite pose is an error (`FrameError`, naming the
field); NaN, inf and negative depth values are invalid pixels (set to 0, counted); a frame
with too few valid pixels is returned with `usable=False` so the caller can skip it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


class FrameError(ValueError):
    """An RGB-D frame that cannot be used: wrong shapes, dtypes or a non-finite pose."""


@dataclass(frozen=True)
class CheckedFrame:
    """Depth (H, W) float32 metres with invalid pixels set to 0, and what was found
    (`nonfinite`: the (H, W) mask of NaN/inf input pixels)."""

    depth_m: NDArray[np.float32]
    n_valid: int
    n_nonfinite: int
    usable: bool
    nonfinite: NDArray[np.bool_]


def check_frame(depth_m: NDArray, rgb: NDArray | None, K: NDArray, T_world_cam: NDArray,
                min_depth_m: float, max_depth_m: float, min_valid_px: int) -> CheckedFrame:
    """Validate shapes and pose; clean the depth. Depth beyond `max_depth_m` stays valid here."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or depth.shape[0] < 2 or depth.shape[1] < 2:
        raise FrameError(f"depth_m: expected an (H, W) image, got shape {depth.shape}")
    if not np.issubdtype(depth.dtype, np.number):
        raise FrameError(f"depth_m: expected numbers, got dtype {depth.dtype}")
    if rgb is not None:
        rgb_arr = np.asarray(rgb)
        if rgb_arr.shape != (*depth.shape, 3):
            raise FrameError(f"rgb: expected shape {(*depth.shape, 3)} to match depth_m, got {rgb_arr.shape}")
    K_arr = np.asarray(K, float)
    if K_arr.shape != (3, 3) or not np.isfinite(K_arr).all() or K_arr[0, 0] <= 0 or K_arr[1, 1] <= 0:
        raise FrameError(f"K: expected finite (3, 3) intrinsics with positive focal lengths, got {K_arr.tolist()}")
    T = np.asarray(T_world_cam, float)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FrameError(f"T_world_cam: expected a finite (4, 4) pose, got shape {T.shape}")
    depth32 = depth.astype(np.float32, copy=True)
    nonfinite = ~np.isfinite(depth32)
    depth32[nonfinite] = 0.0
    depth32[depth32 < min_depth_m] = 0.0
    n_valid = int(np.count_nonzero((depth32 > 0) & (depth32 <= max_depth_m)))
    return CheckedFrame(depth32, n_valid, int(nonfinite.sum()), n_valid >= min_valid_px, nonfinite)
