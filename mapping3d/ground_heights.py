"""The ground a walking camera stands on: heights of the up-facing surfaces seen so far.

A ground robot's camera stays at one height above the surface under it, on a floor as on a
flight's treads. Where a frame's depth cannot fix the rise (a wall ahead, no floor or tread in
view), the surface under the new position, seen from earlier poses, still can:

    ground.add_frame(points_world, normals_world, camera_xyz)   # up-facing points below the camera
    z = ground.height_at(xy) + ground.camera_height_m()          # where the camera should be

Heights live on a horizontal grid of `cell_m` cells (world frame, z up, m); a cell holds the
median height of its points in the last frame that saw it, so it follows the poses as they
are now. The camera's height above the ground is the median, over the frames so far, of the
camera's height above the cell under it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float64]


class GroundHeights:
    """Up-facing surface heights (world z, m) on a grid of `cell_m` (m) cells.

    A point counts when its normal is within acos(`normal_min_up`) of the world's up and it lies
    at least `min_below_m` below the camera (ceilings and the undersides of things do not);
    the camera's height above the ground is known once `min_samples` frames stood on a seen cell."""

    def __init__(self, cell_m: float = 0.1, normal_min_up: float = 0.9, min_below_m: float = 0.3,
                 min_samples: int = 10) -> None:
        self.cell_m, self.normal_min_up, self.min_below_m, self.min_samples = cell_m, normal_min_up, min_below_m, min_samples
        self.cells: dict[int, float] = {}  # cell key (`_keys`) -> height (world z, m)
        self.camera_heights_m: list[float] = []

    def _keys(self, xy: FloatArray) -> NDArray[np.int64]:
        """One int64 key per (N, 2) world xy (m): the cell's column and row in 32 bits each."""
        cells = np.floor(np.asarray(xy, dtype=float).reshape(-1, 2) / self.cell_m).astype(np.int64)
        return (cells[:, 0] << 32) + (cells[:, 1] & 0xFFFFFFFF)

    def height_at(self, xy: FloatArray) -> float | None:
        """The surface height under world `xy` (m), or None where none was seen."""
        return self.cells.get(int(self._keys(np.asarray(xy, dtype=float)[:2])[0]))

    def camera_height_m(self) -> float | None:
        """The camera's height above the ground under it (median, m), or None before `min_samples`."""
        if len(self.camera_heights_m) < self.min_samples:
            return None
        return float(np.median(self.camera_heights_m))

    def add_frame(self, points_world: FloatArray, normals_world: FloatArray, camera_xyz: FloatArray) -> None:
        """File one frame's points (N, 3, world m) with their unit normals (N, 3; any sign), the
        camera at `camera_xyz` (world m); then sample the camera's height above the cell under it."""
        camera = np.asarray(camera_xyz, dtype=float)
        under = self.height_at(camera[:2])  # before this frame: the ground was seen from elsewhere
        if under is not None:
            self.camera_heights_m.append(float(camera[2] - under))
        p, n = np.asarray(points_world, dtype=float), np.asarray(normals_world, dtype=float)
        keep = (np.abs(n[:, 2]) >= self.normal_min_up) & (p[:, 2] <= camera[2] - self.min_below_m)
        if not keep.any():
            return
        p = p[keep]
        keys = self._keys(p[:, :2])
        order = np.lexsort((p[:, 2], keys))  # by cell, then by height
        keys, z = keys[order], p[order, 2]
        starts = np.flatnonzero(np.r_[True, keys[1:] != keys[:-1]])
        middles = (starts + np.r_[starts[1:], len(z)] - 1) // 2  # each cell's median point
        self.cells.update(zip(keys[starts].tolist(), z[middles].tolist(), strict=True))


def rise_to_ground_m(ground: GroundHeights, camera_xyz: FloatArray, max_rise_m: float) -> float:
    """The rise (world z, m) that puts a camera at `camera_xyz` (world m) at its height above the
    ground seen under it; 0 where that ground or the height is not known yet, or where the rise
    would exceed `max_rise_m` (m: no step is that high, so the cell holds something else)."""
    xyz = np.asarray(camera_xyz, dtype=float)
    under, height = ground.height_at(xyz[:2]), ground.camera_height_m()
    if under is None or height is None:
        return 0.0
    rise = float(under + height - xyz[2])
    return rise if abs(rise) <= max_rise_m else 0.0


__all__ = ["GroundHeights", "rise_to_ground_m"]
