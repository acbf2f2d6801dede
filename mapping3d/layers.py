"""Per-floor bird's-eye-view layers and the floor-indexed map M = {⟨F_i, M_vis(i), M_val(i), M_key(i)⟩}.

Each floor keeps count layers of observed points binned by height above its walking
surface (obstacle band, the door bands), the explored area swept by the camera's view
cone, stair regions and doors. `visibility` (M_vis) combines them; `value`/`confidence`
(M_val) and `keypoints` (M_key) are containers that planning/ and agent/ fill. All layers
share one `GridFrame` and are indexed [i, j] (i along +x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np
from aerrnav.mapping3d.doors import DoorConfig, DoorDetection
from aerrnav.mapping3d.grid import GridFrame, accumulate_cells
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

UNKNOWN, FREE, OCCUPIED = 0, 1, 2  # values of the visibility layer M_vis


class LayerConfig(BaseModel):
    """Resolution, height bands and view-cone sweep of the per-floor layers."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    cell_m: float = Field(default=0.05, gt=0, description="Layer cell size (m); VLFM uses 20 px/m.")
    extent_m: float = Field(default=40.0, gt=0, description="Side of the square mapped area, centred on the first pose (m).")
    obstacle_band_m: tuple[float, float] = Field(
        default=(0.22, 0.95),
        description="Heights above the floor that block the agent (m): above its 0.2 m climb, up to its 0.88 m height.",
    )
    min_obstacle_points: int = Field(default=2, ge=1, description="Points a cell needs to be an obstacle.")
    inflation_radius_m: float = Field(default=0.18, ge=0, description="Obstacle inflation (m), the agent radius.")
    drop_depth_m: float = Field(
        default=0.12, gt=0,
        description="A point this far below the walking surface (m; floor noise is a few cm, a stair's first "
                    "tread 0.15–0.2 m down) was seen through a hole in the floor: a stairwell going down.",
    )
    min_drop_points: int = Field(default=3, ge=1, description="Rays through a cell that make it a drop (hole) cell.")
    drop_needs_return_below: bool = Field(
        default=True,
        description="A ray with no return counts as passing through a hole only when its image column returned "
                    "something below it: addresses objects nearer than the sensor's minimum range (no return "
                    "either) read as holes that wall the agent in.",
    )
    sweep_rays: int = Field(default=120, ge=8, description="Rays of the explored-area view-cone sweep.")
    sweep_range_m: float = Field(default=5.0, gt=0, description="Reach of the sweep (m), the depth sensor's range.")


@dataclass
class FloorLayers:
    """The layers of one floor (walking surface at `z_m`)."""

    floor_id: int
    z_m: float
    frame: GridFrame
    config: LayerConfig
    door_config: DoorConfig
    obstacle_counts: NDArray[np.int32] = field(init=False)
    wall_counts: NDArray[np.int32] = field(init=False)
    lintel_counts: NDArray[np.int32] = field(init=False)
    explored: NDArray[np.bool_] = field(init=False)
    stairs: NDArray[np.bool_] = field(init=False)
    drop_counts: NDArray[np.int32] = field(init=False)  # rays that passed down through the walking surface
    value: NDArray[np.float32] = field(init=False)  # M_val: semantic value (planning/)
    confidence: NDArray[np.float32] = field(init=False)  # M_val: its fusion confidence
    keypoints: list[Any] = field(default_factory=list)  # M_key (agent/)
    contact_counts: dict[tuple[int, int], int] = field(default_factory=dict)  # (i, j) -> points a contact added
    doors: list[DoorDetection] = field(default_factory=list)
    _inflated: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)
    _drops: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)
    _inflated_stairs: NDArray[np.bool_] | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        shape = self.frame.shape
        self.obstacle_counts = np.zeros(shape, np.int32)
        self.wall_counts = np.zeros(shape, np.int32)
        self.lintel_counts = np.zeros(shape, np.int32)
        self.explored = np.zeros(shape, bool)
        self.stairs = np.zeros(shape, bool)
        self.drop_counts = np.zeros(shape, np.int32)
        self.value = np.zeros(shape, np.float32)
        self.confidence = np.zeros(shape, np.float32)

    @property
    def height_range_m(self) -> tuple[float, float]:
        """Heights above the floor that any layer bins (m)."""
        return (min(self.config.obstacle_band_m[0], self.door_config.wall_band_m[0]),
                max(self.config.obstacle_band_m[1], self.door_config.lintel_band_m[1]))

    @property
    def obstacle(self) -> NDArray[np.bool_]:
        return self.obstacle_counts >= self.config.min_obstacle_points

    @property
    def drops(self) -> NDArray[np.bool_]:
        """Cells of a hole in the walking surface (seen-through rays), outside known stairs and obstacles
        (cached until the next update)."""
        if self._drops is None:
            self._drops = (self.drop_counts >= self.config.min_drop_points) & ~self.stairs & ~self.obstacle
        return self._drops

    def _changed(self) -> None:
        """Forget the derived layers after an update."""
        self._inflated = None
        self._drops = None
        self._inflated_stairs = None

    @property
    def blocked(self) -> NDArray[np.bool_]:
        """Cells the agent's body may not overlap: obstacles and holes (stairs excepted)."""
        return (self.obstacle | self.drops) & ~self.stairs

    @property
    def inflated(self) -> NDArray[np.bool_]:
        """Obstacles and holes dilated by the agent radius (cached until the next update)."""
        if self._inflated is None:
            self._inflated = self.inflate(self.obstacle | self.drops)
        return self._inflated

    @property
    def inflated_stairs(self) -> NDArray[np.bool_]:
        """Stair cells dilated by the agent radius, for paths that keep off a flight (cached until the
        next update)."""
        if self._inflated_stairs is None:
            self._inflated_stairs = self.inflate(self.stairs)
        return self._inflated_stairs

    def inflate(self, mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """`mask` dilated by a disc of the inflation radius (the agent's)."""
        r = max(1, round(self.config.inflation_radius_m / self.frame.cell_m))
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        return cv2.dilate(mask.astype(np.uint8), kernel).astype(bool)

    @property
    def visibility(self) -> NDArray[np.uint8]:
        """M_vis: UNKNOWN, FREE (explored, no obstacle) or OCCUPIED per cell."""
        vis = np.where(self.explored, FREE, UNKNOWN).astype(np.uint8)
        vis[self.obstacle] = OCCUPIED
        return vis

    @property
    def navigable(self) -> NDArray[np.bool_]:
        """Explored cells the agent's centre may occupy (stairs count: they are transitions)."""
        return (self.explored & ~self.inflated) | self.stairs

    def add_points(self, points_world: NDArray[np.float64]) -> None:
        """Bin (N, 3) observed points into the obstacle and door bands by height above the floor."""
        if points_world.shape[0] == 0:
            return
        height = points_world[:, 2] - self.z_m
        lo, hi = self.height_range_m
        keep = (height >= lo) & (height <= hi)
        if not keep.any():
            return
        i, j, inside = self.frame.ij_from_xy(points_world[keep, :2])
        height, i, j = height[keep][inside], i[inside], j[inside]
        for layer, (b0, b1) in ((self.obstacle_counts, self.config.obstacle_band_m),
                                (self.wall_counts, self.door_config.wall_band_m),
                                (self.lintel_counts, self.door_config.lintel_band_m)):
            sel = (height >= b0) & (height <= b1)
            accumulate_cells(layer, i[sel], j[sel])
        self._changed()

    def add_drop_crossings(self, camera_xy_m: NDArray[np.float64], crossings_xy_m: NDArray[np.float64],
                           no_return: NDArray[np.bool_]) -> None:
        """Count rays that went down through this floor's walking surface at these world xy
        (`points.floor_crossings_xy`): the cells of a hole, such as a stairwell seen from above.

        A ray with no return counts only when no obstacle cell lies between the camera and
        its crossing (else it may have hit something nearer than the sensor's minimum range).
        """
        xy = np.asarray(crossings_xy_m, float).reshape(-1, 2)
        if xy.shape[0] == 0:
            return
        keep = ~np.asarray(no_return, bool)
        if (~keep).any():
            # One segment test per crossed cell (many rays share a cell), sampled every half cell.
            ci, cj, _ = self.frame.ij_from_xy(xy[~keep])
            cells, back = np.unique(np.column_stack([ci, cj]), axis=0, return_inverse=True)
            ends = self.frame.xy_from_ij(cells[:, 0], cells[:, 1]).reshape(-1, 2)
            c = np.asarray(camera_xy_m, float).reshape(1, 2)
            longest = float(np.linalg.norm(ends - c, axis=1).max())
            t = np.linspace(0.0, 1.0, max(2, math.ceil(longest / (0.5 * self.frame.cell_m)) + 1))[None, :, None]
            samples = c[:, None, :] + t * (ends[:, None, :] - c[:, None, :])
            i, j, inside = self.frame.ij_from_xy(samples.reshape(-1, 2))
            hit = ~inside
            hit[inside] = self.obstacle[i[inside], j[inside]]
            keep[~keep] = ~hit.reshape(len(cells), -1).any(axis=1)[back.reshape(-1)]
        i, j, inside = self.frame.ij_from_xy(xy[keep])
        if inside.any():
            accumulate_cells(self.drop_counts, i[inside], j[inside])
            self._changed()

    def sweep_view(self, camera_xy_m: NDArray[np.float64], yaw_rad: float, hfov_rad: float) -> None:
        """Mark the view cone as explored: rays from the camera stop at the first obstacle cell."""
        c = self.config
        angles = yaw_rad + np.linspace(-0.5 * hfov_rad, 0.5 * hfov_rad, c.sweep_rays)
        ranges = np.arange(0.0, c.sweep_range_m, 0.5 * self.frame.cell_m)
        xy = camera_xy_m[None, None, :] + ranges[None, :, None] * np.stack([np.cos(angles), np.sin(angles)], -1)[:, None, :]
        i, j, inside = self.frame.ij_from_xy(xy.reshape(-1, 2))
        blocked = ~inside
        blocked[inside] = self.obstacle[i[inside], j[inside]]
        blocked = blocked.reshape(len(angles), len(ranges))
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(ranges) - 1)
        ends = xy[np.arange(len(angles)), first]
        polygon_xy = np.vstack([camera_xy_m[None], ends])
        pi, pj, _ = self.frame.ij_from_xy(polygon_xy)
        cone = np.zeros(self.frame.shape, np.uint8)
        cv2.fillPoly(cone, [np.stack([pj, pi], axis=1).astype(np.int32)], 1)  # cv2 points are (col, row)
        self.explored |= cone.astype(bool)

    def add_contact(self, xy_m: NDArray[np.float64]) -> None:
        """Mark the cell at a world point (m) as an obstacle: a body contact the depth did not
        show (a step blocked there: a low or thin object, a ledge, a jamb a few cm off)."""
        i, j, inside = self.frame.ij_from_xy(np.asarray(xy_m, float).reshape(1, 2))
        if inside[0]:
            cell = (int(i[0]), int(j[0]))
            added = max(0, self.config.min_obstacle_points - int(self.obstacle_counts[cell]))
            self.obstacle_counts[cell] += added
            self.contact_counts[cell] = self.contact_counts.get(cell, 0) + added
            self._changed()

    def clear_contacts(self) -> int:
        """Take back the points every contact added (depth points binned since stay); the number
        of contact cells cleared."""
        for cell, added in self.contact_counts.items():
            self.obstacle_counts[cell] = max(0, int(self.obstacle_counts[cell]) - added)
        n = len(self.contact_counts)
        self.contact_counts.clear()
        self._changed()
        return n

    def restore_contacts(self, contact_counts: dict[tuple[int, int], int]) -> None:
        """Put back contacts `clear_contacts` took (its `contact_counts` copied before)."""
        for cell, added in contact_counts.items():
            self.obstacle_counts[cell] += added
            self.contact_counts[cell] = self.contact_counts.get(cell, 0) + added
        self._changed()

    def clear_stairs(self) -> None:
        self.stairs[:] = False
        self._changed()

    def paint_stairs(self, mask: NDArray[np.bool_]) -> None:
        self.stairs |= mask
        self._changed()

    def to_arrays(self) -> dict[str, NDArray]:
        """The layers as named arrays (for npz export and pictures)."""
        return {"obstacle": self.obstacle, "inflated": self.inflated, "explored": self.explored,
                "stairs": self.stairs, "drops": self.drops, "visibility": self.visibility, "value": self.value,
                "confidence": self.confidence, "obstacle_counts": self.obstacle_counts}


@dataclass
class FloorMap:
    """M: the layers of every floor found so far, by floor id."""

    frame: GridFrame
    config: LayerConfig
    door_config: DoorConfig
    floors: dict[int, FloorLayers] = field(default_factory=dict)

    def add_floor(self, floor_id: int, z_m: float) -> FloorLayers:
        layers = FloorLayers(floor_id, z_m, self.frame, self.config, self.door_config)
        self.floors[floor_id] = layers
        return layers

    def __getitem__(self, floor_id: int) -> FloorLayers:
        return self.floors[floor_id]

    def __contains__(self, floor_id: object) -> bool:
        return floor_id in self.floors

    def __iter__(self):
        return iter(self.floors.values())

    @property
    def nbytes(self) -> int:
        per_floor = sum(a.nbytes for a in FloorLayers(0, 0.0, self.frame, self.config, self.door_config).to_arrays().values())
        return per_floor * len(self.floors)


def hfov_rad_from_K(K: NDArray[np.float64], width_px: int) -> float:
    return 2.0 * math.atan(0.5 * width_px / float(K[0, 0]))
