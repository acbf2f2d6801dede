"""Stairs the detector saw but the geometry has not confirmed yet: where to go and look.

mapping3d finds a flight from its treads, which a level camera sees only from near its foot
or its head. A flight glimpsed through a stair bay's door, side on and mostly above the
camera, is no staircase to the geometry, but the detector reports "stairs" there. Each
such detection's pixels are back-projected (world m) and kept per floor on a coarse grid,
apart for points above the floor (a flight going up) and below it (going down), with the
highest stair point seen in each cell. A flight's side face reaches the floor below it
everywhere, so the lowest point says nothing; the highest one is the tread there. The
flight's end on this floor (the foot of one going up, the head of one going down) is
therefore the cell whose highest point is nearest the floor's level: the agent goes
there once the floor budget is spent (`reminisce_plan.reminisce_plan`) and looks, level at a
foot, tilted down at a head (a level camera sees the floor only from 1.4 m out, and the
treads below a head not at all), so that the geometric detector sees the treads from the
place it needs.

A railing fences a flight going down (the treads below its head are seen only through the
railing's gap): its points up to `railing_max_height_m` above the floor are kept too, per
floor and cell, so that the agent can explore beside it once the floor budget is spent
(`StairSearch.railing_cells`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from aerrnav.mapping3d.points import backproject_depth, width_scaled_stride
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class StairSightingConfig(BaseModel):
    """Which stair pixels count and how they are kept."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_rise_m: float = Field(default=0.05, ge=0, description="Points this far above or below the floor or more "
                              "count (m): not the floor in front of the first tread.")
    max_rise_m: float = Field(default=3.5, gt=0, description="Points this far above or below the floor or less count "
                              "(m): one storey (mapping3d's max_storey_m).")
    cell_m: float = Field(default=0.25, gt=0, description="Grid cell the points are kept on (m).")
    max_depth_m: float = Field(default=5.0, gt=0, description="Stair pixels farther than this are ignored (m).")
    stride_px: int = Field(default=2, ge=1, description="Pixel stride of the back-projection.")
    stride_reference_width_px: int | None = Field(
        default=320, ge=1,
        description="The stride grows with the image: stride_px · max(1, round(width / this)), so the point "
                    "counts a sighting needs mean the same at any camera width (None: stride_px at any width).",
    )
    min_cell_points: int = Field(default=3, ge=1, description="Points a cell needs to be a sighting.")
    min_cell_detections: int = Field(
        default=2, ge=1,
        description="Detections (one per mask, so one per frame a flight is seen in) that must have put points in a "
                    "cell before it is a sighting or a railing cell: addresses a hallucinated stairs or railing box, "
                    "seen once, sending the agent across its floor to look.",
    )
    visited_radius_m: float = Field(default=1.5, gt=0, description="Sightings this close to a visited one are done (m).")
    max_visits: int = Field(default=2, ge=0, description="Sightings visited per floor at most (each costs a walk and a look).")
    railing_max_height_m: float = Field(
        default=1.3, gt=0,
        description="Railing points this high above the floor or less count (m): a guard rail stands 0.9–1.1 m "
                    "high on the floor whose flight goes down; the railing of the floor above is a storey up.",
    )


_OFFSET = 1 << 20  # cells added to (i, j) so that the packed keys stay non-negative


@dataclass(frozen=True)
class Sighting:
    """Where to look for a flight: the cell's centre (world xy, m) and whether it goes down."""

    xy_m: tuple[float, float]
    going_down: bool


@dataclass
class StairSightings:
    """Per floor: (i, j, direction) -> [point count, highest stair point relative to the floor (m), detections],
    with (i, j) the grid cell of `cell_m` and direction +1 for points above the floor, −1 below it."""

    config: StairSightingConfig = field(default_factory=StairSightingConfig)
    cells: dict[int, dict[tuple[int, int, int], list[float]]] = field(default_factory=dict)
    visited: dict[int, list[tuple[float, float]]] = field(default_factory=dict)
    railings: dict[int, dict[tuple[int, int], list[int]]] = field(default_factory=dict)  # floor -> (i, j) -> [points, detections]
    _last_frame: tuple[Any, ...] | None = field(default=None, repr=False)  # (depth, K, T, points, valid) of the last frame

    def _points(self, depth_m: NDArray[np.float32], K: NDArray[np.float64],
                T_world_cam: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """The frame's back-projected points (world m) and their validity, computed once for the
        stairs and the railing detections of one frame (the same arrays)."""
        last = self._last_frame
        if (last is not None and last[0] is depth_m and np.array_equal(last[1], K)
                and np.array_equal(last[2], T_world_cam)):  # a depth buffer refilled in place has a new pose
            return last[3], last[4]
        points, valid = backproject_depth(depth_m, K, T_world_cam, self.stride_px(depth_m.shape[1]), self.config.max_depth_m)
        self._last_frame = (depth_m, K.copy(), T_world_cam.copy(), points, valid)
        return points, valid

    def stride_px(self, width_px: int) -> int:
        """The back-projection stride (px) for images `width_px` wide."""
        return width_scaled_stride(self.config.stride_px, self.config.stride_reference_width_px, width_px)

    def add_railing(self, mask: NDArray[np.bool_], depth_m: NDArray[np.float32], K: NDArray[np.float64],
                    T_world_cam: NDArray[np.float64], floor_id: int, floor_z_m: float) -> int:
        """Keep the points of one railing detection's (H, W) mask standing on this floor (heights
        `min_rise_m` to `railing_max_height_m`); returns how many counted."""
        c = self.config
        points, valid = self._points(depth_m, K, T_world_cam)
        stride = self.stride_px(depth_m.shape[1])
        pts = points[valid & mask[::stride, ::stride]]
        rise = pts[:, 2] - floor_z_m
        pts = pts[(rise >= c.min_rise_m) & (rise <= c.railing_max_height_m)]
        if len(pts) == 0:
            return 0
        cells, counts = np.unique(np.floor(pts[:, :2] / c.cell_m).astype(np.int64), axis=0, return_counts=True)
        grid = self.railings.setdefault(floor_id, {})
        for (i, j), n in zip(cells.tolist(), counts.tolist(), strict=True):
            cell = grid.setdefault((i, j), [0, 0])
            cell[0] += n
            cell[1] += 1
        return len(pts)

    def _counts(self, n_points: Any, n_detections: Any) -> Any:
        """Whether a cell (or, elementwise, arrays of cells) holds enough points from enough detections to count."""
        return (n_points >= self.config.min_cell_points) & (n_detections >= self.config.min_cell_detections)

    def railing_xy(self, floor_id: int, avoid_xy_m: list[tuple[float, float]] | None = None,
                   avoid_radius_m: float = 2.5) -> NDArray[np.float64]:
        """(N, 2) centres (world xy, m) of the railing cells of a floor that count (`_counts`), leaving
        out those within `avoid_radius_m` of `avoid_xy_m` (a mapped flight's railing)."""
        c = self.config
        grid = self.railings.get(floor_id, {})
        ij = np.array([k for k, (n, d) in grid.items() if self._counts(n, d)], float).reshape(-1, 2)
        xy = (ij + 0.5) * c.cell_m
        done = np.array(list(avoid_xy_m or []), float).reshape(-1, 2)
        if len(xy) and len(done):
            near = np.hypot(xy[:, None, 0] - done[None, :, 0], xy[:, None, 1] - done[None, :, 1]).min(axis=1)
            xy = xy[near > avoid_radius_m]
        return xy

    def add(self, mask: NDArray[np.bool_], depth_m: NDArray[np.float32], K: NDArray[np.float64],
            T_world_cam: NDArray[np.float64], floor_id: int, floor_z_m: float) -> int:
        """Keep the stair points of one detection's (H, W) mask; returns how many counted."""
        c = self.config
        points, valid = self._points(depth_m, K, T_world_cam)
        stride = self.stride_px(depth_m.shape[1])
        pts = points[valid & mask[::stride, ::stride]]
        rise = pts[:, 2] - floor_z_m
        keep = (np.abs(rise) >= c.min_rise_m) & (np.abs(rise) <= c.max_rise_m)
        pts, rise = pts[keep], rise[keep]
        if rise.size == 0:
            return 0
        # Bin on the grid with numpy (a detection holds thousands of points, its cells a few dozen):
        # one int64 key per point, (i, j) offset by 2^20 cells (262 km at 0.25 m) and the direction bit.
        ij = np.floor(pts[:, :2] / c.cell_m).astype(np.int64) + _OFFSET
        keys, inverse = np.unique((ij[:, 0] << 22 | ij[:, 1]) << 1 | (rise > 0), return_inverse=True)
        inverse = inverse.ravel()
        counts = np.bincount(inverse, minlength=len(keys))
        top = np.full(len(keys), -np.inf)
        np.maximum.at(top, inverse, rise)
        cells_i, cells_j = (keys >> 23) - _OFFSET, ((keys >> 1) & ((1 << 22) - 1)) - _OFFSET
        directions = np.where(keys & 1, 1, -1)
        grid = self.cells.setdefault(floor_id, {})
        for i, j, direction, n, z in zip(cells_i.tolist(), cells_j.tolist(), directions.tolist(), counts.tolist(),
                                         top.tolist(), strict=True):
            cell = grid.setdefault((i, j, direction), [0, z, 0])
            cell[0] += n
            cell[1] = max(cell[1], z)
            cell[2] += 1
        return int(rise.size)

    def cells_xy(self, floor_id: int) -> NDArray[np.float64]:
        """(N, 2) centres (world xy, m) of a floor's sighting cells that count (`_counts`), visited or not."""
        c = self.config
        grid = self.cells.get(floor_id, {})
        ij = np.array([k[:2] for k, (n, _, d) in grid.items() if self._counts(n, d)], float).reshape(-1, 2)
        return (ij + 0.5) * c.cell_m

    def mark_visited(self, floor_id: int, xy_m: tuple[float, float]) -> None:
        self.visited.setdefault(floor_id, []).append((float(xy_m[0]), float(xy_m[1])))

    def goal(self, floor_id: int, avoid_xy_m: list[tuple[float, float]] | None = None) -> Sighting | None:
        """The cell whose highest stair point is nearest the floor's level (a foot or a head), not near a
        visited sighting or `avoid_xy_m`, at most `max_visits` a floor; None if none."""
        c = self.config
        if len(self.visited.get(floor_id, [])) >= c.max_visits:
            return None
        done = np.array(self.visited.get(floor_id, []) + list(avoid_xy_m or []), float).reshape(-1, 2)
        grid = self.cells.get(floor_id, {})
        if not grid:
            return None
        key = np.array(list(grid.keys()), float).reshape(-1, 3)
        n, top, detections = np.array(list(grid.values()), float).reshape(-1, 3).T
        xy = (key[:, :2] + 0.5) * c.cell_m
        ok = self._counts(n, detections)
        if done.size:
            near = np.hypot(xy[:, None, 0] - done[None, :, 0], xy[:, None, 1] - done[None, :, 1]).min(axis=1)
            ok &= near >= c.visited_radius_m
        if not ok.any():
            return None
        k = int(np.flatnonzero(ok)[np.argmin(np.abs(top[ok]))])  # ties: the cell seen first
        return Sighting((float(xy[k, 0]), float(xy[k, 1])), bool(key[k, 2] < 0))


__all__ = ["Sighting", "StairSightingConfig", "StairSightings"]
