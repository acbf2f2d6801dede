"""Edge-preserving smoothing of a depth frame before it is registered (rgbd_odometry.py, `depth_filter_px`).

A structured-light sensor's depth is noisy along the ray and quantised in disparity, in steps
of about c z^2 (datasets/depth_noise.py); point-to-plane registration reads normals from
neighbouring pixels, which that noise turns by tens of degrees. KinectFusion (Newcombe et al.
2011) bilateral-filters the raw depth before computing its vertex and normal maps; here the
filter runs on inverse depth (1/m), where the quantisation steps and a Kinect's noise are
about uniform, so one range sigma fits every distance, and an invalid pixel (0) is far from
every valid one and does not bleed into them:

    w = 1 / depth_m (0 where invalid)
    w = cv2.bilateralFilter(w, diameter_px, sigma_inverse_per_m, sigma_space_px)
    depth_m = 1 / w where the input was valid, else 0

The image's border is padded by odd reflection, which continues a ramp (a floor's inverse depth
is linear in the row); pixels within the filter's radius of an invalid one keep their depth.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def bilateral_inverse_depth(depth_m: NDArray[np.floating], diameter_px: int, sigma_inverse_per_m: float,
                            sigma_space_px: float) -> NDArray[np.float32]:
    """`depth_m` (H, W; m, 0 or NaN invalid) bilateral-filtered on inverse depth (module docstring):
    neighbours within `diameter_px` weighted by their distance (Gaussian of `sigma_space_px`) and by
    their inverse depth's difference (Gaussian of `sigma_inverse_per_m`, 1/m). Invalid pixels stay 0,
    and valid ones within `diameter_px` // 2 of an invalid one keep their depth."""
    import cv2

    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.ndim != 2:
        raise ValueError(f"depth_m: expected an (H, W) image, got shape {depth.shape}")
    valid = np.isfinite(depth) & (depth > 0)
    inverse = np.where(valid, 1.0 / np.where(valid, depth, 1.0), 0.0).astype(np.float32)
    radius = int(diameter_px) // 2
    # Odd reflection continues a ramp (a floor's inverse depth is linear in the row) past the border;
    # OpenCV's even reflection would fold it, and the filter would bend the nearest floor down.
    padded = np.pad(inverse, radius, mode="reflect", reflect_type="odd") if radius > 0 else inverse
    smooth = cv2.bilateralFilter(padded, int(diameter_px), float(sigma_inverse_per_m), float(sigma_space_px))
    smooth = smooth[radius:radius + depth.shape[0], radius:radius + depth.shape[1]]
    # Beside an invalid pixel (a hole, the sensor's range) the window is one-sided: a ramp's mean
    # there is pulled towards the valid side, so those pixels keep their own depth.
    kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
    interior = cv2.erode(valid.astype(np.uint8), kernel).astype(bool) if radius > 0 else valid
    ok = interior & (smooth > 0)
    return np.where(ok, 1.0 / np.where(ok, smooth, 1.0), np.where(valid, depth, 0.0)).astype(np.float32)


__all__ = ["bilateral_inverse_depth"]
