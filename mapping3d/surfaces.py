"""Up-facing surface voxels: where walkable-looking tops (floors, treads, furniture) were seen.

A dense count grid over (i, j, k): a coarse `GridFrame` in xy and height bins of `z_bin_m`
from `z_min_m`, with the sum of each voxel's point offsets inside its bin (in 1/16 of a bin)
so a surface's height is known to a few millimetres even when it lies on a bin edge.
Adding a frame costs O(points of the frame). An area histogram over height
(m² of cells with a surface in each bin) is kept incrementally for floor segmentation, with
the sum of point heights per bin so levels are found to better than a bin.
"""

from __future__ import annotations

import logging

import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from numpy.typing import NDArray

log = logging.getLogger(__name__)


class SurfaceGrid:
    """Counts of up-facing points per voxel (uint8, saturating) and the area-per-height histogram."""

    def __init__(self, frame: GridFrame, z_min_m: float, z_max_m: float, z_bin_m: float) -> None:
        self.frame = frame
        self.z_min_m = z_min_m
        self.z_bin_m = z_bin_m
        self.n_z = int(np.ceil((z_max_m - z_min_m) / z_bin_m))
        self.counts = np.zeros((*frame.shape, self.n_z), np.uint8)
        self.offset_sums = np.zeros((*frame.shape, self.n_z), np.uint16)  # Σ offset in bin, 1/16 bin units
        self.area_m2 = np.zeros(self.n_z)  # area of cells holding a surface, per height bin
        self.z_sum_m = np.zeros(self.n_z)  # sum of point heights per bin
        self.z_points = np.zeros(self.n_z)
        self.dropped_points = 0

    def bin_of(self, z_m: NDArray[np.float64] | float) -> NDArray[np.int64]:
        return np.floor((np.asarray(z_m, float) - self.z_min_m) / self.z_bin_m).astype(np.int64)

    def z_of_bin(self, k: NDArray[np.int64] | float) -> NDArray[np.float64]:
        return self.z_min_m + (np.asarray(k, float) + 0.5) * self.z_bin_m

    def add(self, points_world: NDArray[np.float64]) -> tuple[int, int, int, int] | None:
        """Add (N, 3) up-facing points; returns the touched cell box (i0, i1, j0, j1), or None."""
        if points_world.shape[0] == 0:
            return None
        i, j, inside = self.frame.ij_from_xy(points_world[:, :2])
        k = self.bin_of(points_world[:, 2])
        inside &= (k >= 0) & (k < self.n_z)
        self.dropped_points += int((~inside).sum())
        if not inside.any():
            return None
        i, j, k, z = i[inside], j[inside], k[inside], points_world[inside, 2]
        self.z_sum_m += np.bincount(k, weights=z, minlength=self.n_z)
        self.z_points += np.bincount(k, minlength=self.n_z)
        # Count per voxel over the points' bounding box (O(points + box), no global add.at).
        i0, j0, k0 = int(i.min()), int(j.min()), int(k.min())
        box = (int(i.max()) - i0 + 1, int(j.max()) - j0 + 1, int(k.max()) - k0 + 1)
        flat = np.ravel_multi_index((i - i0, j - j0, k - k0), box)
        size = box[0] * box[1] * box[2]
        n = np.bincount(flat, minlength=size).reshape(box)
        offset = np.clip(np.floor((z - self.z_min_m) / self.z_bin_m * 16.0) - k * 16, 0, 15)
        offset_sum = np.bincount(flat, weights=offset, minlength=size).reshape(box)
        window = self.counts[i0 : i0 + box[0], j0 : j0 + box[1], k0 : k0 + box[2]]
        offsets = self.offset_sums[i0 : i0 + box[0], j0 : j0 + box[1], k0 : k0 + box[2]]
        fresh = (window == 0) & (n > 0)
        self.area_m2[k0 : k0 + box[2]] += fresh.sum(axis=(0, 1)) * self.frame.cell_m**2
        # Counts saturate at 255; offsets are added for the points that still fit.
        room = 255 - window.astype(np.int64)
        taken = np.minimum(room, n)
        offsets += np.round(offset_sum * np.where(n > 0, taken / np.maximum(n, 1), 0.0)).astype(np.uint16)
        window += taken.astype(np.uint8)
        return int(i.min()), int(i.max()) + 1, int(j.min()), int(j.max()) + 1

    def voxel_z(self, i: NDArray[np.int64], j: NDArray[np.int64], k: NDArray[np.int64]) -> NDArray[np.float64]:
        """Mean height (m) of the points in voxels (i, j, k) (bin centre where empty)."""
        n = self.counts[i, j, k].astype(np.float64)
        mean_offset = np.where(n > 0, (self.offset_sums[i, j, k] / np.maximum(n, 1.0) + 0.5) / 16.0, 0.5)
        return self.z_min_m + (np.asarray(k, float) + mean_offset) * self.z_bin_m

    def mean_z_in_bins(self, k0: int, k1: int) -> float:
        """Mean height (m) of the points in bins [k0, k1)."""
        k0, k1 = max(0, k0), min(self.n_z, k1)
        n = self.z_points[k0:k1].sum()
        return float(self.z_sum_m[k0:k1].sum() / n) if n > 0 else float(self.z_of_bin((k0 + k1 - 1) / 2))

    @property
    def nbytes(self) -> int:
        return int(self.counts.nbytes + self.offset_sums.nbytes)
