"""The bird's-eye-view grid: world (x, y) metres ⇄ cell indices (i, j), in one place.

Cells are square, `cell_m` on a side; cell (i, j) covers x in [ox + i·cell, ox + (i+1)·cell)
and y in [oy + j·cell, oy + (j+1)·cell). Layers are numpy arrays indexed `[i, j]`: the
first axis runs along world +x, the second along world +y. Pictures flip this to the
usual image view (up = +y) with `image_from_layer`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class GridFrame:
    """Origin (world xy of cell (0, 0)'s corner, m), cell size (m) and shape (n_i, n_j)."""

    origin_xy_m: tuple[float, float]
    cell_m: float
    shape: tuple[int, int]

    @staticmethod
    def centred(center_xy_m: tuple[float, float] | NDArray[np.float64], extent_m: float, cell_m: float) -> GridFrame:
        """A square grid of side `extent_m` centred on a world point."""
        n = int(np.ceil(extent_m / cell_m))
        origin = (float(center_xy_m[0]) - 0.5 * n * cell_m, float(center_xy_m[1]) - 0.5 * n * cell_m)
        return GridFrame(origin, cell_m, (n, n))

    def ij_from_xy(self, xy_m: NDArray[np.float64]) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.bool_]]:
        """Cell indices (i, j) of (N, 2) world points and whether each lies on the grid."""
        xy = np.asarray(xy_m, float).reshape(-1, 2)
        i = np.floor((xy[:, 0] - self.origin_xy_m[0]) / self.cell_m).astype(np.int64)
        j = np.floor((xy[:, 1] - self.origin_xy_m[1]) / self.cell_m).astype(np.int64)
        inside = (i >= 0) & (j >= 0) & (i < self.shape[0]) & (j < self.shape[1])
        return i, j, inside

    def xy_from_ij(self, i: NDArray[np.float64] | float, j: NDArray[np.float64] | float) -> NDArray[np.float64]:
        """World xy (m) of cell centres; (N, 2) for arrays, (2,) for scalars."""
        x = self.origin_xy_m[0] + (np.asarray(i, float) + 0.5) * self.cell_m
        y = self.origin_xy_m[1] + (np.asarray(j, float) + 0.5) * self.cell_m
        return np.stack([x, y], axis=-1)

    def contains_xy(self, xy_m: NDArray[np.float64]) -> NDArray[np.bool_]:
        return self.ij_from_xy(xy_m)[2]

    def resampled(self, cell_m: float) -> GridFrame:
        """The same area on another cell size."""
        n_i = int(np.ceil(self.shape[0] * self.cell_m / cell_m))
        n_j = int(np.ceil(self.shape[1] * self.cell_m / cell_m))
        return GridFrame(self.origin_xy_m, cell_m, (n_i, n_j))


def image_from_layer(layer: NDArray) -> NDArray:
    """A layer [i, j] as an image [row, col] with +y up and +x to the right."""
    return np.ascontiguousarray(np.flipud(np.swapaxes(layer, 0, 1)))


def accumulate_cells(layer: NDArray, i: NDArray[np.int64], j: NDArray[np.int64]) -> None:
    """layer[i, j] += number of occurrences of each (i, j), for in-grid indices.

    A bincount over the bounding box of the indices: O(points + box), much cheaper than
    `np.add.at` on the whole layer.
    """
    if i.size == 0:
        return
    i0, j0 = int(i.min()), int(j.min())
    ni, nj = int(i.max()) - i0 + 1, int(j.max()) - j0 + 1
    counts = np.bincount((i - i0) * nj + (j - j0), minlength=ni * nj).reshape(ni, nj)
    layer[i0 : i0 + ni, j0 : j0 + nj] += counts.astype(layer.dtype)
