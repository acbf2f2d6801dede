"""Floor segmentation from geometry: levels from the area of up-facing surfaces per height.

A floor level is a height where a large area of horizontal surface was seen. Furniture
tops, stair treads and landings are smaller and lie within a storey of a larger level, so
levels are taken greedily by area with a minimum separation (non-maximum suppression).
Floors get stable ids in order of discovery (the first floor seen is 0); `by_height`
sorts them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy.ndimage import uniform_filter1d


class FloorConfig(BaseModel):
    """How floor levels are found."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_floor_area_m2: float = Field(default=2.5, gt=0, description="Horizontal area a level needs (m²).")
    min_separation_m: float = Field(
        default=2.0, gt=0, description="Closest two floor levels may be (m); storeys are 2.6–3.2 m."
    )
    peak_window_bins: int = Field(default=3, ge=1, description="Height bins summed around a peak.")
    same_floor_m: float = Field(default=0.4, gt=0, description="A level this close to a known floor is that floor (m).")
    point_margin_m: float = Field(
        default=0.3, ge=0, description="A point belongs to floor i from level_i − margin up to level_i+1 − margin (m)."
    )
    pose_tolerance_m: float = Field(
        default=0.12, gt=0, description="Foot height this close to a level puts the agent on that floor (m)."
    )


@dataclass
class FloorLevel:
    """A floor: stable id, walking-surface height (m, world z) and supporting area (m²)."""

    floor_id: int
    z_m: float
    area_m2: float


def find_levels(area_m2: NDArray[np.float64], z_of_peak: NDArray[np.float64], bin_m: float,
                config: FloorConfig) -> list[tuple[float, float]]:
    """(z_m, area_m2) of floor levels from an area-per-height-bin histogram, highest area first.

    `z_of_peak[k]` is the refined height of a level centred on bin k.
    """
    window = uniform_filter1d(area_m2, config.peak_window_bins, mode="constant") * config.peak_window_bins
    order = np.argsort(-window, kind="stable")
    levels: list[tuple[float, float]] = []
    for k in order:
        if window[k] < config.min_floor_area_m2:
            break
        z = float(z_of_peak[k])
        if all(abs(z - z_other) >= config.min_separation_m for z_other, _ in levels):
            levels.append((z, float(window[k])))
    return levels


def levels_from_surfaces(area_m2: NDArray[np.float64], z_sum_m: NDArray[np.float64], z_points: NDArray[np.float64],
                         z_of_bin_m: NDArray[np.float64], bin_m: float, config: FloorConfig) -> list[tuple[float, float]]:
    """Floor levels from a surface grid's per-bin area, height sums and point counts.

    Each candidate level's height is the mean height of the points in its peak window.
    """
    w = config.peak_window_bins
    z_sum = uniform_filter1d(z_sum_m, w, mode="constant")
    n = uniform_filter1d(z_points, w, mode="constant")
    z_peak = np.where(n > 0, z_sum / np.maximum(n, 1e-12), z_of_bin_m)
    return find_levels(area_m2, z_peak, bin_m, config)


class FloorRegistry:
    """The floors found so far, with stable ids; re-estimated as the map grows."""

    def __init__(self, config: FloorConfig | None = None) -> None:
        self.config = config or FloorConfig()
        self.floors: list[FloorLevel] = []

    def update(self, levels: list[tuple[float, float]]) -> list[FloorLevel]:
        """Match levels to known floors (refining their heights); returns the floors that are new. A
        level within `min_separation_m` of a known floor but not that floor is none: a bed or a table
        top seen before the floor around it (a floor seeded at the agent's feet has no area yet)."""
        new: list[FloorLevel] = []
        for z, area in levels:
            known = [f for f in self.floors if abs(f.z_m - z) <= self.config.same_floor_m]
            if known:
                floor = min(known, key=lambda f: abs(f.z_m - z))
                floor.z_m, floor.area_m2 = z, area
            elif any(abs(f.z_m - z) < self.config.min_separation_m for f in self.floors):
                continue
            else:
                floor = FloorLevel(len(self.floors), z, area)
                self.floors.append(floor)
                new.append(floor)
        return new

    def by_height(self) -> list[FloorLevel]:
        return sorted(self.floors, key=lambda f: f.z_m)

    def get(self, floor_id: int) -> FloorLevel:
        return self.floors[floor_id]

    def floor_of_points(self, z_m: NDArray[np.float64]) -> NDArray[np.int64]:
        """Floor id of each point height (−1 below the lowest floor's band or when none is known)."""
        z = np.asarray(z_m, float)
        out = np.full(z.shape, -1, np.int64)
        for floor in self.by_height():  # later (higher) floors overwrite
            out[z >= floor.z_m - self.config.point_margin_m] = floor.floor_id
        return out

    def floor_of_pose(self, foot_z_m: float, previous_floor_id: int | None) -> int | None:
        """The floor the agent stands on: the level near its foot height; otherwise (on stairs) the last one."""
        near = [f for f in self.floors if abs(f.z_m - foot_z_m) <= self.config.pose_tolerance_m]
        if near:
            return min(near, key=lambda f: abs(f.z_m - foot_z_m)).floor_id
        return previous_floor_id

    def neighbours(self, floor_id: int) -> tuple[FloorLevel | None, FloorLevel | None]:
        """The floors just below and just above a floor (None where unknown)."""
        ordered = self.by_height()
        k = [f.floor_id for f in ordered].index(floor_id)
        return (ordered[k - 1] if k > 0 else None), (ordered[k + 1] if k + 1 < len(ordered) else None)
