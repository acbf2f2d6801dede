"""The mapping step: one RGB-D frame in, the TSDF, floors, stairs, doors and BEV layers updated.

    check frame → fuse into the TSDF → back-project → up-facing surfaces → floor levels
    → the agent's floor → per-floor point bands → view-cone sweep → stairs → doors

Every call is O(frame): the surface grid, the layers and the TSDF are updated only where
the frame's points fall, and stairs are searched in a window around them.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field

import numpy as np
from aerrnav.mapping3d.doors import DoorConfig, DoorDetection, detect_doors, merge_doors
from aerrnav.mapping3d.flights import FlightConfig, join_flights
from aerrnav.mapping3d.floors import FloorConfig, FloorLevel, FloorRegistry, levels_from_surfaces
from aerrnav.mapping3d.frame_check import check_frame
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorMap, LayerConfig, hfov_rad_from_K
from aerrnav.mapping3d.points import (
    backproject_depth,
    floor_crossings_xy,
    up_facing_mask,
    width_scaled_stride,
)
from aerrnav.mapping3d.stairs import StairConfig, StairDetection, detect_stairs, stair_mask
from aerrnav.mapping3d.surfaces import SurfaceGrid
from aerrnav.mapping3d.tsdf import TsdfConfig, TsdfFusion
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator

log = logging.getLogger(__name__)


class MapperConfig(BaseModel):
    """Everything the mapping step needs; each part documents its own fields."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    tsdf: TsdfConfig = Field(default_factory=TsdfConfig)
    floors: FloorConfig = Field(default_factory=FloorConfig)
    stairs: StairConfig = Field(default_factory=StairConfig)
    flights: FlightConfig = Field(
        default_factory=FlightConfig,
        description="Joining the parts of one flight when a run's map is finished (Mapper.join_flights, called by "
                    "the offline mapping; the per-frame step never joins).",
    )
    doors: DoorConfig = Field(default_factory=DoorConfig)
    layers: LayerConfig = Field(default_factory=LayerConfig)
    fuse_tsdf: bool = Field(default=True, description="Keep the TSDF (off: layers only, for planning-only runs).")
    stride_px: int = Field(default=3, ge=1, description="Pixel stride of the back-projection for surfaces and layers.")
    stride_reference_width_px: int | None = Field(
        default=None, ge=1,
        description="With a width (px), the stride grows with the image: stride_px · max(1, round(width / this)), "
                    "so a wider camera gives the map as many points, not more (None: stride_px at any width).",
    )
    min_depth_m: float = Field(default=0.1, ge=0, description="Depth below this is invalid (m).")
    max_depth_m: float = Field(default=5.0, gt=0, description="Depth beyond this is not used (m).")
    min_valid_px: int = Field(default=200, ge=1, description="Valid depth pixels a frame needs; fewer: skipped.")
    max_slope_deg: float = Field(default=20.0, gt=0, lt=90, description="Steepest surface counted as up-facing (deg).")
    surface_cell_m: float = Field(default=0.10, gt=0, description="Cell of the up-facing surface grid (m).")
    surface_bin_m: float = Field(default=0.05, gt=0, description="Height bin of the surface grid (m).")
    height_range_m: tuple[float, float] = Field(
        default=(-7.0, 10.0), description="Heights mapped, relative to the first camera's floor (m)."
    )
    camera_height_m: float | None = Field(
        default=0.88, description="Camera above the feet (m) to place the agent on a floor; None: handheld."
    )
    stairs_every_n_frames: int = Field(default=2, ge=1, description="Stair search period (frames).")
    stairs_window_margin_m: float = Field(default=3.0, ge=0, description="Stair search window around the frame (m).")
    doors_every_n_frames: int = Field(default=5, ge=1, description="Door search period (frames).")

    @model_validator(mode="after")
    def _ranges_are_ordered(self) -> MapperConfig:
        if self.min_depth_m >= self.max_depth_m:
            raise ValueError(f"min_depth_m {self.min_depth_m} must be below max_depth_m {self.max_depth_m}")
        if self.height_range_m[0] >= self.height_range_m[1]:
            raise ValueError(f"height_range_m: expected (low, high) with low < high, got {self.height_range_m}")
        return self


@dataclass
class MapUpdate:
    """What one mapping step found; `timings_ms` per stage."""

    frame_index: int
    used: bool
    floor_id: int | None
    new_floor_ids: list[int] = field(default_factory=list)
    new_stairs: list[StairDetection] = field(default_factory=list)
    new_doors: list[DoorDetection] = field(default_factory=list)
    timings_ms: dict[str, float] = field(default_factory=dict)


class Mapper:
    """Builds the 3D map and the per-floor layers of one run (a sequence or an episode)."""

    def __init__(self, config: MapperConfig | None = None) -> None:
        self.config = config or MapperConfig()
        self.tsdf = TsdfFusion(self.config.tsdf) if self.config.fuse_tsdf else None
        self.floor_registry = FloorRegistry(self.config.floors)
        self.stairs: list[StairDetection] = []
        self.surfaces: SurfaceGrid | None = None
        self.map: FloorMap | None = None
        self.frames_seen = 0
        self.frames_skipped = 0
        self.nonfinite_pixels = 0
        self.floor_id: int | None = None
        self.trajectory_T_world_cam: list[NDArray[np.float64]] = []

    # -- the step -------------------------------------------------------------------------
    def step(self, depth_m: NDArray, K: NDArray, T_world_cam: NDArray, rgb: NDArray | None = None) -> MapUpdate:
        c = self.config
        clock = _Clock()
        index = self.frames_seen
        self.frames_seen += 1
        frame = check_frame(depth_m, rgb, K, T_world_cam, c.min_depth_m, c.max_depth_m, c.min_valid_px)
        self.nonfinite_pixels += frame.n_nonfinite
        T = np.asarray(T_world_cam, float)
        if self.map is None:
            self._create_grids(T)
        assert self.map is not None and self.surfaces is not None
        self.trajectory_T_world_cam.append(T)
        if not frame.usable:
            self.frames_skipped += 1
            log.debug("frame %d: %d valid depth pixels (< %d), skipped", index, frame.n_valid, c.min_valid_px)
            return MapUpdate(index, False, self.floor_id)
        if self.tsdf is not None:
            self.tsdf.integrate(frame.depth_m, np.asarray(K, float), T, rgb)
        clock.lap("fusion")
        stride = self.stride_px(frame.depth_m.shape[1])
        points, valid = backproject_depth(frame.depth_m, np.asarray(K, float), T, stride, c.max_depth_m)
        up = up_facing_mask(points, valid, float(T[2, 3]), c.max_slope_deg)
        touched = self.surfaces.add(points[up])
        seeded: list[FloorLevel] = []  # the feet's floor first: a bed top seen before the floor around it is no floor
        if not self.floor_registry.floors and c.camera_height_m is not None:
            seeded = self._seed_floor(float(T[2, 3]) - c.camera_height_m)
        new_floors = seeded + self._update_floors()
        self.floor_id = self._floor_of_camera(T)
        clock.lap("floors")
        observed = points[valid]
        if observed.shape[0]:
            z_lo, z_hi = float(observed[:, 2].min()), float(observed[:, 2].max())
            for layers in self.map:
                if layers.z_m + layers.height_range_m[0] <= z_hi and layers.z_m + layers.height_range_m[1] >= z_lo:
                    layers.add_points(observed)
        if self.floor_id is not None:
            forward = T[:3, 2]
            yaw = math.atan2(forward[1], forward[0])
            layers = self.map[self.floor_id]
            unknown_depth = frame.depth_m.copy()  # 0 = no return; NaN/inf input stays unknown
            unknown_depth[frame.nonfinite] = np.nan
            crossings, no_return = floor_crossings_xy(unknown_depth, np.asarray(K, float), T, stride, layers.z_m,
                                                      c.max_depth_m, c.layers.drop_depth_m,
                                                      need_return_below=c.layers.drop_needs_return_below)
            layers.add_drop_crossings(T[:2, 3], crossings, no_return)
            layers.sweep_view(T[:2, 3], yaw, hfov_rad_from_K(np.asarray(K, float), frame.depth_m.shape[1]))
        clock.lap("layers")
        new_stairs: list[StairDetection] = []
        if new_floors:
            new_stairs = self._update_stairs(None)
        elif touched is not None and index % c.stairs_every_n_frames == 0:
            new_stairs = self._update_stairs(touched)
        clock.lap("stairs")
        new_doors: list[DoorDetection] = []
        if self.floor_id is not None and index % c.doors_every_n_frames == 0:
            new_doors = self._update_doors(self.floor_id)
        clock.lap("doors")
        return MapUpdate(index, True, self.floor_id, [f.floor_id for f in new_floors], new_stairs, new_doors,
                         clock.laps)

    def stride_px(self, width_px: int) -> int:
        """The back-projection stride (px) for images `width_px` wide."""
        return width_scaled_stride(self.config.stride_px, self.config.stride_reference_width_px, width_px)

    # -- parts ----------------------------------------------------------------------------
    def _create_grids(self, T_world_cam: NDArray[np.float64]) -> None:
        c = self.config
        centre = T_world_cam[:2, 3]
        layer_frame = GridFrame.centred(centre, c.layers.extent_m, c.layers.cell_m)
        surface_frame = layer_frame.resampled(c.surface_cell_m)
        base = float(T_world_cam[2, 3]) - (c.camera_height_m or 0.0)
        self.surfaces = SurfaceGrid(surface_frame, base + c.height_range_m[0], base + c.height_range_m[1], c.surface_bin_m)
        self.map = FloorMap(layer_frame, c.layers, c.doors)

    def _update_floors(self) -> list[FloorLevel]:
        assert self.surfaces is not None and self.map is not None
        s = self.surfaces
        levels = levels_from_surfaces(s.area_m2, s.z_sum_m, s.z_points, s.z_of_bin(np.arange(s.n_z)), s.z_bin_m,
                                      self.config.floors)
        new = self.floor_registry.update(levels)
        for floor in self.floor_registry.floors:
            if floor.floor_id in self.map:
                self.map[floor.floor_id].z_m = floor.z_m
            else:
                self.map.add_floor(floor.floor_id, floor.z_m)
        for floor in new:
            log.info("new floor %d at z = %.2f m (%.1f m² seen)", floor.floor_id, floor.z_m, floor.area_m2)
        return new

    def _seed_floor(self, foot_z_m: float) -> list[FloorLevel]:
        """An agent with a known camera height stands on a floor: its first one, before any is seen."""
        assert self.map is not None
        new = self.floor_registry.update([(foot_z_m, 0.0)])
        for floor in new:
            self.map.add_floor(floor.floor_id, floor.z_m)
            log.info("floor %d seeded at the agent's feet, z = %.2f m", floor.floor_id, floor.z_m)
        return new

    def _floor_of_camera(self, T_world_cam: NDArray[np.float64]) -> int | None:
        z = float(T_world_cam[2, 3])
        if self.config.camera_height_m is not None:
            return self.floor_registry.floor_of_pose(z - self.config.camera_height_m, self.floor_id)
        ids = self.floor_registry.floor_of_points(np.array([z - 0.3]))
        return int(ids[0]) if ids[0] >= 0 else self.floor_id

    def _update_stairs(self, touched_ij: tuple[int, int, int, int] | None) -> list[StairDetection]:
        """Search a window around the touched cells (None: everywhere); keep the registry current."""
        assert self.surfaces is not None and self.map is not None
        shape = self.surfaces.frame.shape
        if touched_ij is None:
            window = (0, shape[0], 0, shape[1])
        else:
            m = round(self.config.stairs_window_margin_m / self.surfaces.frame.cell_m)
            window = (max(0, touched_ij[0] - m), min(shape[0], touched_ij[1] + m),
                      max(0, touched_ij[2] - m), min(shape[1], touched_ij[3] + m))
        found = detect_stairs(self.surfaces, self.floor_registry.floors, self.config.stairs, window)
        kept, new = _merge_stairs(self.stairs, found, window)
        repaint = bool(new) or _footprints(kept) != _footprints(self.stairs)  # refined ones too
        self.stairs = kept
        if repaint:
            self._paint_stairs()
        return new

    def _paint_stairs(self) -> None:
        assert self.surfaces is not None and self.map is not None
        for layers in self.map:
            layers.clear_stairs()
        for stair in self.stairs:
            mask = stair_mask(stair, self.map.frame.shape, self.surfaces.frame.cell_m, self.map.frame.cell_m)
            for floor_id in (stair.lower_floor_id, stair.upper_floor_id):
                if floor_id is not None and floor_id in self.map:
                    self.map[floor_id].paint_stairs(mask)

    def _update_doors(self, floor_id: int) -> list[DoorDetection]:
        assert self.map is not None
        layers = self.map[floor_id]
        found = detect_doors(layers.wall_counts, layers.lintel_counts, layers.explored, layers.frame, floor_id,
                             self.config.doors)
        before = len(layers.doors)
        layers.doors = merge_doors(layers.doors, found)
        return layers.doors[before:] if len(layers.doors) > before else []

    def join_flights(self) -> int:
        """Join the partial detections of each flight (mapping3d/flights.py), on a finished map; returns how
        many detections the joins removed. The per-frame step does not call this."""
        if self.surfaces is None or len(self.stairs) < 2:
            return 0
        before = len(self.stairs)
        self.stairs = join_flights(self.stairs, self.floors, self.surfaces.frame.cell_m, self.config.flights)
        if len(self.stairs) < before:
            self._paint_stairs()
            log.info("stairs: %d partial detections joined into %d", before, len(self.stairs))
        return before - len(self.stairs)

    # -- products -------------------------------------------------------------------------
    def stairs_from(self, floor_id: int) -> list[StairDetection]:
        """Staircases leaving a floor, with an entry point on it (the stair frontiers)."""
        return [s for s in self.stairs if s.entry_from(floor_id) is not None]

    @property
    def floors(self) -> list[FloorLevel]:
        return self.floor_registry.by_height()


def _merge_stairs(existing: list[StairDetection], found: list[StairDetection],
                  window: tuple[int, int, int, int]) -> tuple[list[StairDetection], list[StairDetection]]:
    """The registry after a windowed search: found ones replace those they overlap, unless one reaching
    out of the window has more treads (the window cut the flight); old ones lying wholly inside the
    window and not found again are dropped. Returns (all, new)."""
    i0, i1, j0, j1 = window
    keys_found = [_cell_keys(s) for s in found]
    kept: list[StairDetection] = []
    superseded: set[int] = set()
    for old in existing:
        keys = _cell_keys(old)
        overlapping = [k for k, f in enumerate(keys_found) if np.intersect1d(keys, f, assume_unique=True).size]
        inside = ((old.cells_ij[:, 0] >= i0) & (old.cells_ij[:, 0] < i1)
                  & (old.cells_ij[:, 1] >= j0) & (old.cells_ij[:, 1] < j1)).all()
        if overlapping and not inside and all(old.n_treads > found[k].n_treads for k in overlapping):
            kept.append(old)
            superseded.update(overlapping)
            continue
        if overlapping or inside:
            continue
        kept.append(old)
    found = [f for k, f in enumerate(found) if k not in superseded]
    new = [f for f in found if not any(
        np.intersect1d(_cell_keys(f), _cell_keys(o), assume_unique=True).size for o in existing)]
    return kept + found, new


def _footprints(stairs: list[StairDetection]) -> list[bytes]:
    return sorted(_cell_keys(s).tobytes() for s in stairs)


def _cell_keys(stair: StairDetection) -> NDArray[np.int64]:
    return np.unique(stair.cells_ij[:, 0] * 1_000_003 + stair.cells_ij[:, 1])


class _Clock:
    def __init__(self) -> None:
        self.t = time.perf_counter()
        self.laps: dict[str, float] = {}

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = 1000.0 * (now - self.t)
        self.t = now
