"""Pictures of the 3D map a person can read, with or without a display.

Two renderers return RGB uint8 arrays and need nothing but numpy and OpenCV:

- `render_point_cloud_png`: an oblique view of a world point cloud (z up, metres) from an
  orbit camera (orthographic or perspective) framing the cloud, with a z-buffer point
  splat, per-floor colours, highlighted staircases, a trajectory and a legend. Ceilings
  hide the rooms from above, so `ViewConfig` offers a per-floor cutaway, a global clip
  height and an exploded view that moves the floors apart (up or sideways) until they
  no longer overlap; `BUILDING_CUTAWAY` is the preset for buildings.
- `render_floor_layers_png`: one floor's bird's-eye-view layers (arrays indexed [i, j],
  i along +x, see `grid.py`) with stairs, doors, a trajectory, a 1 m scale bar and a legend.

`show_interactive` opens Open3D's viewer when a display exists; `view` picks the viewer or
a PNG. Camera frame of the renderer: OpenCV (x right, y down, z forward), as in `frames.py`.
"""

from __future__ import annotations

import logging
import math
import os
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import cv2
import numpy as np
from aerrnav.mapping3d.grid import GridFrame, image_from_layer
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, Field

log = logging.getLogger(__name__)

RGB = tuple[int, int, int]
StairBox = tuple[ArrayLike, float, float]  # (footprint polygon xy (K,2) m, z_min m, z_max m)
DoorMark = tuple[ArrayLike, float, float]  # (centre xy m, clear width m, wall normal yaw rad)

# Floor colours: Tableau-like hues without the orange and red kept for stairs and trajectory.
_FLOOR_RGB: tuple[RGB, ...] = (
    (31, 119, 180), (44, 160, 44), (148, 103, 189), (23, 190, 207),
    (140, 86, 75), (227, 119, 194), (188, 189, 34), (127, 127, 127),
)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
_LEGEND_PX = 30  # height of the legend strip at the bottom of both pictures
_MIN_RISE = 0.2  # an "up" exploded view needs floors to rise at least this much in the picture per metre


class NoDisplayError(RuntimeError):
    """An interactive window was asked for on a machine without a display."""


class ViewConfig(BaseModel):
    """How `render_point_cloud_png` and `show_interactive` draw a point cloud."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    width_px: int = Field(default=1280, gt=16, description="image width (px)")
    height_px: int = Field(default=960, gt=16, description="image height (px), legend strip included")
    point_size_px: int | None = Field(
        default=None, ge=1, le=15, description="side of the square each point covers (px); None = from the point spacing"
    )
    projection: Literal["orthographic", "perspective"] = Field(
        default="orthographic", description="orthographic oblique view or a perspective orbit camera"
    )
    fov_deg: float = Field(default=45.0, gt=1.0, lt=150.0, description="perspective camera's vertical field of view (deg)")
    elevation_deg: float = Field(default=50.0, ge=-89.0, le=90.0, description="camera above the horizon, seen from the target (deg)")
    azimuth_deg: float = Field(
        default=-60.0, description="direction from the target to the camera in the xy plane, CCW from +x (deg)"
    )
    margin_frac: float = Field(default=0.04, ge=0.0, lt=0.4, description="empty border around the framed content (fraction)")
    background_rgb: RGB = Field(default=(255, 255, 255), description="background colour")
    color_by_floor: bool = Field(default=True, description="colour points by floor index (palette) when one is given")
    floor_color_weight: float = Field(
        default=0.5, ge=0.0, le=1.0, description="floor colour's share when both floor index and point colours are given "
        "(1 = palette only)"
    )
    height_shading: float = Field(
        default=0.35, ge=0.0, le=1.0, description="darkening of the lowest points of each floor relative to its highest (0 = off)"
    )
    edge_shading: float = Field(
        default=1.0, ge=0.0, description="depth-edge darkening strength (eye-dome-like outlines; 0 = off)"
    )
    stairs_rgb: RGB = Field(default=(255, 140, 0), description="staircase highlight colour")
    stairs_mode: Literal["tint", "edges", "both"] = Field(
        default="both", description="tint points inside stair boxes, draw the boxes' edges, or both"
    )
    stairs_edge_px: int = Field(default=2, ge=1, description="width of stair box edges (px)")
    trajectory_rgb: RGB = Field(default=(220, 20, 20), description="trajectory colour")
    trajectory_width_px: int = Field(default=3, ge=1, description="trajectory line width (px)")
    clip_above_m: float | None = Field(default=None, description="drop points above this world height (m); None = keep")
    cutaway_above_floor_m: float | None = Field(
        default=None, gt=0.0, description="drop points higher than this above their own floor's walking surface (m); "
        "removes ceilings so rooms show; None = off"
    )
    keep_stairs_in_cutaway: bool = Field(default=True, description="points inside stair boxes survive the clip and cutaway")
    explode: Literal["none", "up", "side", "auto"] = Field(
        default="none", description="exploded view: floors moved apart up (world z) or sideways (camera right) "
        "until they no longer overlap in the picture; auto = whichever draws them larger"
    )
    explode_gap_m: float | None = Field(
        default=None, ge=0.0, description="empty space between exploded floors in the picture (m); None = 4% of the scene's size"
    )
    legend: bool = Field(default=True, description="draw the legend strip")


class LayerViewConfig(BaseModel):
    """How `render_floor_layers_png` draws one floor's bird's-eye-view layers."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    px_per_cell: int | None = Field(default=None, ge=1, description="pixels per grid cell; None = longest side near 800 px")
    unknown_rgb: RGB = Field(default=(160, 160, 160), description="cells never observed")
    explored_rgb: RGB = Field(default=(255, 255, 255), description="explored free cells")
    obstacle_rgb: RGB = Field(default=(0, 0, 0), description="obstacle cells")
    inflated_rgb: RGB = Field(default=(80, 80, 80), description="inflated-obstacle cells")
    stairs_rgb: RGB = Field(default=(255, 140, 0), description="stair cells and stair footprints")
    door_rgb: RGB = Field(default=(30, 90, 255), description="door segments")
    door_width_px: int = Field(default=4, ge=1, description="door segment thickness (px)")
    trajectory_rgb: RGB = Field(default=(220, 20, 20), description="trajectory colour")
    trajectory_width_px: int = Field(default=2, ge=1, description="trajectory line width (px)")
    legend: bool = Field(default=True, description="draw the legend strip")


# A preset for buildings: ceilings cut away 1.2 m above each floor, floors moved apart.
BUILDING_CUTAWAY = ViewConfig(cutaway_above_floor_m=1.2, explode="auto")


def palette_for_floors(n: int) -> NDArray[np.uint8]:
    """(n, 3) uint8 RGB colours, one per floor; the first 8 are fixed, then darker repeats."""
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    base = np.array(_FLOOR_RGB, dtype=float)
    rows = [base[k % len(base)] * (0.7 ** (k // len(base))) for k in range(n)]
    return np.array(rows, dtype=float).reshape(n, 3).round().astype(np.uint8)


def box_from_rect(rect_xyxy: Sequence[float], z_min_m: float, z_max_m: float) -> StairBox:
    """A stair box from an axis-aligned [xmin, ymin, xmax, ymax] footprint (m)."""
    x0, y0, x1, y1 = (float(v) for v in rect_xyxy)
    return np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), float(z_min_m), float(z_max_m)


# --------------------------------------------------------------------------- geometry helpers


def points_in_polygon(xy: NDArray[np.floating], polygon_xy: ArrayLike) -> NDArray[np.bool_]:
    """Whether each (N,2) point lies inside a simple polygon (K,2) (even-odd rule)."""
    poly = np.asarray(polygon_xy, float).reshape(-1, 2)
    xy = np.asarray(xy).reshape(-1, 2)
    inside = np.zeros(len(xy), bool)
    if len(poly) < 3 or len(xy) == 0:
        return inside
    (x_lo, y_lo), (x_hi, y_hi) = poly.min(0), poly.max(0)
    x_all, y_all = xy[:, 0], xy[:, 1]
    cand = np.flatnonzero((x_all >= x_lo) & (x_all <= x_hi) & (y_all >= y_lo) & (y_all <= y_hi))
    x, y = x_all[cand].astype(float), y_all[cand].astype(float)
    hit = np.zeros(len(cand), bool)
    for (xa, ya), (xb, yb) in zip(poly, np.roll(poly, -1, axis=0), strict=True):
        if ya == yb:
            continue
        crosses = (ya > y) != (yb > y)
        x_at = xa + (y - ya) * (xb - xa) / (yb - ya)
        hit ^= crosses & (x < x_at)
    inside[cand] = hit
    return inside


def _in_stair_boxes(points: NDArray[np.floating], boxes: Sequence[StairBox]) -> NDArray[np.bool_]:
    """Whether each (N,3) point lies inside any of the vertical prisms."""
    inside = np.zeros(len(points), bool)
    if not boxes:
        return inside
    polys = [np.asarray(b[0], float).reshape(-1, 2) for b in boxes]
    lo = np.array([*np.min([p.min(0) for p in polys], axis=0), min(float(b[1]) for b in boxes)])
    hi = np.array([*np.max([p.max(0) for p in polys], axis=0), max(float(b[2]) for b in boxes)])
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    cand = np.flatnonzero((x >= lo[0]) & (x <= hi[0]) & (y >= lo[1]) & (y <= hi[1]) & (z >= lo[2]) & (z <= hi[2]))
    sub = points[cand]
    for poly, (_, z_min, z_max) in zip(polys, boxes, strict=True):
        in_z = np.flatnonzero((sub[:, 2] >= z_min) & (sub[:, 2] <= z_max))
        inside[cand[in_z[points_in_polygon(sub[in_z, :2], poly)]]] = True
    return inside


def _box_edges(box: StairBox) -> NDArray[np.float64]:
    """(3K, 2, 3) segments of a vertical prism: bottom ring, top ring, vertical edges."""
    poly = np.asarray(box[0], float).reshape(-1, 2)
    nxt = np.roll(poly, -1, axis=0)
    lo, hi = np.full((len(poly), 1), float(box[1])), np.full((len(poly), 1), float(box[2]))
    bottom = np.stack([np.hstack([poly, lo]), np.hstack([nxt, lo])], axis=1)
    top = np.stack([np.hstack([poly, hi]), np.hstack([nxt, hi])], axis=1)
    vertical = np.stack([np.hstack([poly, lo]), np.hstack([poly, hi])], axis=1)
    return np.concatenate([bottom, top, vertical])


def estimate_floor_z(z_m: NDArray[np.floating], floor_index: NDArray[np.int64], n_floors: int) -> NDArray[np.float64]:
    """Walking-surface height of each floor (m): the fullest 5 cm height bin in its lowest 0.6 m.

    Floors without points get NaN.
    """
    out = np.full(n_floors, np.nan)
    for k in range(n_floors):
        zk = z_m[floor_index == k]
        if len(zk) == 0:
            continue
        lo = float(zk.min())
        low = zk[zk < lo + 0.6]
        counts = np.bincount(((low - lo) / 0.05).astype(np.int64))
        out[k] = lo + (int(np.argmax(counts)) + 0.5) * 0.05
    return out


def _level_of_z(z_m: NDArray[np.floating], floor_z_m: NDArray[np.float64]) -> NDArray[np.int64]:
    """Floor of world heights not tied to a point's floor index: the highest floor at most 0.3 m above."""
    ordered = np.nan_to_num(floor_z_m, nan=np.inf)
    level = np.searchsorted(ordered - 0.3, np.asarray(z_m, float), side="right") - 1
    return np.clip(level, 0, max(len(floor_z_m) - 1, 0))


def _bounds(points: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-column min and max of (N, D) points (column by column: faster than axis=0 on (N, 3))."""
    cols = range(points.shape[1])
    return np.array([points[:, c].min() for c in cols], float), np.array([points[:, c].max() for c in cols], float)


def _rotate(points: NDArray[np.floating], R: NDArray[np.float64], origin: NDArray[np.float64]) -> NDArray[np.float32]:
    """(points - origin) @ R as float32, column by column (much faster than a BLAS call on (N,3))."""
    p = [np.asarray(points[:, k], np.float32) - np.float32(origin[k]) for k in range(3)]
    out = np.empty((len(points), 3), np.float32)
    for c in range(3):
        out[:, c] = p[0] * np.float32(R[0, c]) + p[1] * np.float32(R[1, c]) + p[2] * np.float32(R[2, c])
    return out


# --------------------------------------------------------------------------- camera


def _camera_axes(config: ViewConfig) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """R_world_cam (columns: right, down, forward in the world) and the unit vector target -> camera."""
    az, el = math.radians(config.azimuth_deg), math.radians(config.elevation_deg)
    to_cam = np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az), math.sin(el)])
    forward = -to_cam
    # Straight down the up vector is degenerate: then the picture's up is the azimuth direction.
    up = np.array([0.0, 0.0, 1.0]) if abs(config.elevation_deg) < 89.0 else np.array([-math.cos(az), -math.sin(az), 0.0])
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward], axis=1), to_cam


class _Camera:
    """Orbit camera looking at `target` from (azimuth, elevation); `project` gives pixels and depth."""

    def __init__(self, config: ViewConfig, target: NDArray[np.float64], radius_m: float) -> None:
        self.R_world_cam, to_cam = _camera_axes(config)
        self.perspective = config.projection == "perspective"
        dist = radius_m / math.sin(math.radians(config.fov_deg) / 2.0) if self.perspective else 3.0 * radius_m
        self.dist_m = max(dist, 1e-3)
        self.center_world = target + to_cam * self.dist_m
        self.scale, self.u0, self.v0 = 1.0, 0.0, 0.0

    def cam_from_world(self, points_world: NDArray[np.floating]) -> NDArray[np.float32]:
        return _rotate(np.asarray(points_world).reshape(-1, 3), self.R_world_cam, self.center_world)

    def plane(self, p_cam: NDArray[np.floating]) -> NDArray[np.floating]:
        """Image-plane coordinates before scaling: x/z, y/z (perspective) or x, y (orthographic)."""
        if self.perspective:
            return p_cam[:, :2] / np.maximum(p_cam[:, 2:3], 1e-6)
        return p_cam[:, :2]

    def fit(self, plane_xy: NDArray[np.floating], width_px: int, height_px: int, margin_frac: float) -> None:
        """Scale and shift the image plane so that `plane_xy` fills the image inside the margin."""
        lo, hi = plane_xy.min(0).astype(float), plane_xy.max(0).astype(float)
        span = np.maximum(hi - lo, 1e-9)
        usable = np.array([width_px, height_px]) * (1.0 - 2.0 * margin_frac)
        self.scale = float(np.min(usable / span))
        mid = 0.5 * (lo + hi)
        self.u0 = (width_px - 1) / 2.0 - self.scale * mid[0]
        self.v0 = (height_px - 1) / 2.0 - self.scale * mid[1]

    @property
    def px_per_m(self) -> float:
        """Pixels per metre at the target (exact everywhere for the orthographic camera)."""
        return self.scale / self.dist_m if self.perspective else self.scale

    def project(self, points_world: NDArray[np.floating]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(N,2) pixel (u, v) and (N,) depth along the optical axis (m)."""
        p_cam = self.cam_from_world(points_world).astype(float)
        uv = self.plane(p_cam) * self.scale + np.array([self.u0, self.v0])
        return uv, p_cam[:, 2]


# --------------------------------------------------------------------------- point cloud picture


@dataclass
class _Prepared:
    """A cloud ready to draw: clipped, exploded (`points` as shown, `z_world` as measured) and indexed."""

    points: NDArray[np.float32]
    z_world: NDArray[np.float32]
    colors: NDArray[np.uint8] | None
    floors: NDArray[np.int64]
    n_floors: int
    in_stairs: NDArray[np.bool_]
    boxes: list[StairBox]
    trajectory: NDArray[np.float64] | None
    trajectory_level: NDArray[np.int64] | None  # floor of each trajectory point in an exploded view
    explode: str  # direction the floors were moved apart: "none", "up" or "side"
    use_floor_colors: bool


def _check_cloud(
    points_world: ArrayLike, colors: ArrayLike | None, floor_index: ArrayLike | None
) -> tuple[NDArray[np.float32], NDArray[np.uint8] | None, NDArray[np.int64] | None]:
    pts = np.asarray(points_world, dtype=np.float32)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise ValueError(f"points_world must be (N, 3), got {pts.shape}")
    if len(pts) == 0:
        raise ValueError("the point cloud is empty: nothing to draw")
    cols = None
    if colors is not None:
        cols = np.asarray(colors)
        if cols.shape != pts.shape:
            raise ValueError(f"colors must be (N, 3) like points_world {pts.shape}, got {cols.shape}")
        cols = (cols * 255.0 if cols.dtype.kind == "f" else cols).clip(0, 255).astype(np.uint8)
    floors = None
    if floor_index is not None:
        floors = np.asarray(floor_index).astype(np.int64).reshape(-1)
        if floors.shape != (len(pts),):
            raise ValueError(f"floor_index must be ({len(pts)},), got {floors.shape}")
        if np.any(floors < 0):
            raise ValueError("floor_index must be >= 0")
    finite = np.isfinite(pts[:, 0]) & np.isfinite(pts[:, 1]) & np.isfinite(pts[:, 2])
    if not np.all(finite):
        pts = pts[finite]
        cols = None if cols is None else cols[finite]
        floors = None if floors is None else floors[finite]
        if len(pts) == 0:
            raise ValueError("the point cloud has no finite points: nothing to draw")
    return pts, cols, floors


def _explode_offsets(
    points: NDArray[np.float32], floors: NDArray[np.int64], n_floors: int, config: ViewConfig
) -> tuple[NDArray[np.float64], str]:
    """(n_floors, 3) world offsets that move the floors apart until they do not overlap in the
    picture, and the direction used ("none", "up" or "side"; "auto" picks the larger picture)."""
    if config.explode == "none" or n_floors < 2:
        return np.zeros((n_floors, 3)), "none"
    R, _ = _camera_axes(config)
    right, down = R[:, 0], R[:, 1]
    lo_all, hi_all = _bounds(points)
    diag = float(np.linalg.norm(hi_all - lo_all))
    gap = config.explode_gap_m if config.explode_gap_m is not None else 0.04 * diag
    # Extents of each floor on the (orthographic) image plane: x along right, y along down.
    xy = _rotate(points, np.stack([right, down, right], axis=1), np.zeros(3))[:, :2]
    lo, hi = np.empty((n_floors, 2)), np.empty((n_floors, 2))
    for c in range(2):
        lo[:, c], hi[:, c] = _per_floor_min_max(xy[:, c], floors, n_floors)
    present = np.isfinite(lo[:, 0])

    def offsets_for(mode: str) -> NDArray[np.float64]:
        offsets = np.zeros((n_floors, 3))
        prev: int | None = None  # the last floor with points below floor k
        shift = 0.0  # its shift along right (side) or world z (up), metres
        for k in range(n_floors):
            if prev is not None:
                if not present[k]:
                    offsets[k] = offsets[prev]
                    continue
                if mode == "side":
                    shift = max(shift, hi[prev, 0] + shift - lo[k, 0] + gap)
                    offsets[k] = right * shift
                else:
                    rise = -down[2]  # upward picture motion per metre of lift
                    shift = max(shift, (hi[k, 1] - (lo[prev, 1] - shift * rise) + gap) / rise)
                    offsets[k] = np.array([0.0, 0.0, shift])
            if present[k]:
                prev = k
        return offsets

    def picture_scale(offsets: NDArray[np.float64]) -> float:
        moved = offsets[present] @ np.stack([right, down], axis=1)
        span = (hi[present] + moved).max(0) - (lo[present] + moved).min(0)
        return float(min(config.width_px / max(span[0], 1e-9), config.height_px / max(span[1], 1e-9)))

    # Lifting cannot move floors apart in a picture taken from (almost) straight above.
    modes = ("side", "up") if -down[2] >= _MIN_RISE else ("side",)
    if config.explode != "auto":
        if config.explode not in modes:
            log.info("exploded view: elevation %.0f deg is too steep to lift floors apart; moving them sideways",
                     config.elevation_deg)
            return offsets_for("side"), "side"
        return offsets_for(config.explode), config.explode
    candidates = {mode: offsets_for(mode) for mode in modes}
    best = max(candidates, key=lambda mode: picture_scale(candidates[mode]))
    return candidates[best], best


def _exploded_boxes(
    boxes: Sequence[StairBox], floor_z: NDArray[np.float64], offsets: NDArray[np.float64], mode: str
) -> list[StairBox]:
    """Stair prisms as shown: stretched between lifted floors (up) or cut per floor (side)."""
    shown: list[StairBox] = []
    for poly, z_min, z_max in boxes:
        poly = np.asarray(poly, float).reshape(-1, 2)
        lo_k, hi_k = _level_of_z(np.array([z_min, z_max]), floor_z) if len(floor_z) else (0, 0)
        if mode == "side":
            bounds = np.append(np.nan_to_num(floor_z, nan=np.inf), np.inf)
            for k in range(int(lo_k), int(hi_k) + 1):
                a, b = max(float(z_min), bounds[k]), min(float(z_max), bounds[k + 1])
                if b >= a:
                    shown.append((poly + offsets[k, :2], a + offsets[k, 2], b + offsets[k, 2]))
        else:
            shown.append((poly, float(z_min) + offsets[lo_k, 2], float(z_max) + offsets[hi_k, 2]))
    return shown


def _prepare_cloud(
    points_world: ArrayLike,
    colors: ArrayLike | None,
    floor_index: ArrayLike | None,
    stair_boxes: Sequence[StairBox],
    trajectory_xyz: ArrayLike | None,
    floor_z_m: Sequence[float] | None,
    config: ViewConfig,
) -> _Prepared:
    """Validate, clip / cut away, explode and index a cloud; shared by both viewers."""
    pts, cols, floors_given = _check_cloud(points_world, colors, floor_index)
    n_floors = int(floors_given.max()) + 1 if floors_given is not None else 1
    floors = floors_given if floors_given is not None else np.zeros(len(pts), np.int64)
    if floor_z_m is not None:
        floor_z = np.asarray(floor_z_m, float).reshape(-1)
        if len(floor_z) < n_floors:
            raise ValueError(f"floor_z_m has {len(floor_z)} heights for {n_floors} floors")
        n_floors = max(n_floors, len(floor_z)) if floors_given is not None else n_floors
    elif config.cutaway_above_floor_m is not None or config.explode != "none":
        floor_z = estimate_floor_z(pts[:, 2], floors, n_floors)
    else:
        floor_z = np.full(n_floors, np.nan)

    z = pts[:, 2]
    keep = np.ones(len(pts), bool)
    if config.clip_above_m is not None:
        keep &= z <= config.clip_above_m
    if config.cutaway_above_floor_m is not None:
        base = np.nan_to_num(floor_z, nan=-np.inf).astype(np.float32)
        keep &= z <= base[np.minimum(floors, len(base) - 1)] + np.float32(config.cutaway_above_floor_m)
    in_stairs = np.zeros(len(pts), bool)
    if stair_boxes and (config.stairs_mode != "edges" or (config.keep_stairs_in_cutaway and not np.all(keep))):
        in_stairs = _in_stair_boxes(pts, stair_boxes)
    if config.keep_stairs_in_cutaway:
        keep |= in_stairs
    if not np.any(keep):
        raise ValueError("every point was clipped away (clip_above_m / cutaway_above_floor_m)")
    if not np.all(keep):
        pts, floors, in_stairs = pts[keep], floors[keep], in_stairs[keep]
        cols = None if cols is None else cols[keep]

    offsets, mode = _explode_offsets(pts, floors, n_floors, config)
    shown = pts
    if np.any(offsets):
        shown = pts + offsets[floors].astype(np.float32)
    traj, traj_level = None, None
    if trajectory_xyz is not None:
        traj = np.asarray(trajectory_xyz, float).reshape(-1, 3)
        if mode != "none" and len(traj):
            traj_level = _level_of_z(traj[:, 2], floor_z)
            traj = traj + offsets[traj_level]
    return _Prepared(
        points=shown, z_world=pts[:, 2], colors=cols, floors=floors, n_floors=n_floors, in_stairs=in_stairs,
        boxes=_exploded_boxes(stair_boxes, floor_z, offsets, mode), trajectory=traj, trajectory_level=traj_level,
        explode=mode,
        use_floor_colors=floors_given is not None and config.color_by_floor,
    )


def _point_colors(prep: _Prepared, index: NDArray[np.int64], config: ViewConfig) -> NDArray[np.float32]:
    """(M,3) float RGB in [0, 255] of points `index`, before depth-edge shading."""
    floors, z = prep.floors[index], prep.z_world[index]
    if prep.use_floor_colors:
        rgb = palette_for_floors(prep.n_floors)[floors].astype(np.float32)
        if prep.colors is not None and config.floor_color_weight < 1.0:
            w = np.float32(config.floor_color_weight)
            rgb = w * rgb + (1.0 - w) * prep.colors[index].astype(np.float32)
    elif prep.colors is not None:
        rgb = prep.colors[index].astype(np.float32)
    else:
        rgb = np.full((len(index), 3), 150.0, np.float32)
    if config.stairs_mode in ("tint", "both"):
        rgb[prep.in_stairs[index]] = config.stairs_rgb
    if config.height_shading > 0.0:
        # Height within each floor (the whole cloud without floor indices), 0 = its lowest point.
        zmin, zmax = _per_floor_min_max(prep.z_world, prep.floors, prep.n_floors)
        span = np.maximum(zmax - zmin, 1e-6)[floors]
        t = np.clip((z - zmin[floors]) / span, 0.0, 1.0)
        rgb *= (1.0 - config.height_shading + config.height_shading * t)[:, None]
    return rgb


def _per_floor_min_max(
    values: NDArray[np.floating], floors: NDArray[np.int64], n_floors: int
) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """Smallest and largest value on each floor (inf / -inf on floors without points)."""
    values = np.asarray(values, np.float32)
    lo = np.full(n_floors, np.inf, np.float32)
    hi = np.full(n_floors, -np.inf, np.float32)
    np.minimum.at(lo, floors, values)  # 1-D, same dtype: numpy's fast path
    np.maximum.at(hi, floors, values)
    return lo, hi


def _auto_point_size(points: NDArray[np.float32], px_per_m: float) -> int:
    """Splat side (px) that closes the gaps between points: 2x their spacing on the surfaces.

    The spacing is sqrt(surface area / N), the area counted as occupied voxels x voxel face,
    on voxels coarse enough to hold several points each.
    """
    lo, hi = _bounds(points)
    ext = np.maximum(hi - lo, 1e-6)
    voxel = float(np.linalg.norm(ext)) / 200.0
    sample = points[:: max(1, len(points) // 1_000_000)]
    for _ in range(8):
        dims = np.ceil(ext / voxel).astype(np.int64) + 1
        if int(np.prod(dims)) > 30_000_000:
            voxel *= 2.0
            continue
        ijk = ((sample - lo.astype(np.float32)) / np.float32(voxel)).astype(np.int64)
        occupied = np.zeros(int(np.prod(dims)), bool)
        occupied[(ijk[:, 0] * dims[1] + ijk[:, 1]) * dims[2] + ijk[:, 2]] = True
        n_vox = int(occupied.sum())
        if len(sample) / n_vox >= 6.0:
            break
        voxel *= 1.5
    spacing_m = math.sqrt(n_vox * voxel * voxel / len(sample))
    return int(np.clip(round(2.0 * spacing_m * px_per_m), 1, 15))


def _min_filter_with_source(
    zimg: NDArray[np.float32], src: NDArray[np.int32], size: int
) -> tuple[NDArray[np.float32], NDArray[np.int32]]:
    """Square min filter of a depth image that also carries each minimum's source pixel.

    Separable and built from one-pixel shifts: the nearest point within the square wins,
    exactly as if each point were drawn as a size x size square into a z-buffer.
    """
    z, s = zimg.copy(), src.copy()
    before, after = (size - 1) // 2, size // 2
    for axis in (0, 1):
        for step, count in ((1, after), (-1, before)):
            for _ in range(count):
                # Each pass pulls the value `step` pixels before into the current pixel when nearer.
                if axis == 0:
                    dst = (slice(1, None), slice(None)) if step > 0 else (slice(None, -1), slice(None))
                    srcs = (slice(None, -1), slice(None)) if step > 0 else (slice(1, None), slice(None))
                else:
                    dst = (slice(None), slice(1, None)) if step > 0 else (slice(None), slice(None, -1))
                    srcs = (slice(None), slice(None, -1)) if step > 0 else (slice(None), slice(1, None))
                nearer = z[srcs] < z[dst]
                z_new, s_new = z[srcs][nearer], s[srcs][nearer]
                z[dst][nearer] = z_new
                s[dst][nearer] = s_new
    return z, s


def _rgb(values: ArrayLike) -> RGB:
    r, g, b = (int(c) for c in np.asarray(values).reshape(3))
    return r, g, b


def _draw_legend(image: NDArray[np.uint8], entries: Sequence[tuple[str, RGB | None]], background: RGB) -> None:
    """Labels, with a colour swatch unless None, in the bottom strip of `image` (in place), cut at the width."""
    h, w = image.shape[:2]
    top = h - _LEGEND_PX
    lum = 0.299 * background[0] + 0.587 * background[1] + 0.114 * background[2]
    strip = (235, 235, 235) if lum > 128 else (25, 25, 30)
    text = (20, 20, 20) if lum > 128 else (235, 235, 235)
    image[top:] = strip
    x = 10
    for label, rgb in entries:
        (tw, _), _ = cv2.getTextSize(label, _FONT, 0.5, 1)
        if x + (20 if rgb is not None else 0) + tw > w:
            break
        if rgb is not None:
            cv2.rectangle(image, (x, top + 8), (x + 14, top + 22), _rgb(rgb), -1)
            cv2.rectangle(image, (x, top + 8), (x + 14, top + 22), text, 1)
            x += 20
        cv2.putText(image, label, (x, top + 20), _FONT, 0.5, text, 1, cv2.LINE_AA)
        x += tw + 18


def render_point_cloud_png(
    points_world: ArrayLike,
    colors: ArrayLike | None = None,
    floor_index: ArrayLike | None = None,
    stair_boxes: Sequence[StairBox] = (),
    trajectory_xyz: ArrayLike | None = None,
    config: ViewConfig | None = None,
    floor_z_m: Sequence[float] | None = None,
) -> NDArray[np.uint8]:
    """An (H, W, 3) RGB uint8 oblique picture of a world point cloud; no display needed.

    `points_world` (N,3) m; `colors` (N,3) uint8 (or floats in [0, 1]); `floor_index` (N,)
    ints >= 0; `stair_boxes` vertical prisms (footprint polygon (K,2) m, z_min, z_max); the
    trajectory (T,3) m is drawn as a polyline with the same camera (a dot at its start, a
    ring at its end). `floor_z_m` (walking surface of each floor, m) serves the cutaway and
    the exploded view; it is estimated from the points when None. Raises ValueError for an
    empty cloud or one clipped away entirely.
    """
    config = config or ViewConfig()
    prep = _prepare_cloud(points_world, colors, floor_index, stair_boxes, trajectory_xyz, floor_z_m, config)
    W, H = config.width_px, config.height_px
    H_map = H - _LEGEND_PX if config.legend else H
    pts = prep.points
    draw_boxes = config.stairs_mode in ("edges", "both")
    traj = prep.trajectory if prep.trajectory is not None and len(prep.trajectory) else None

    # Camera framing everything drawn: points, stair boxes and the trajectory.
    extras = [b for b in ([_box_edges(b).reshape(-1, 3) for b in prep.boxes] if draw_boxes else [])]
    if traj is not None:
        extras.append(traj)
    extra_pts = np.vstack(extras) if extras else np.zeros((0, 3))
    lo, hi = _bounds(pts)
    if len(extra_pts):
        lo, hi = np.minimum(lo, extra_pts.min(0)), np.maximum(hi, extra_pts.max(0))
    cam = _Camera(config, 0.5 * (lo + hi), max(0.5 * float(np.linalg.norm(hi - lo)), 1e-3))
    p_cam = cam.cam_from_world(pts)
    plane_pts = cam.plane(p_cam)
    frame_pts: list[NDArray[np.floating]] = list(_bounds(plane_pts))
    if len(extra_pts):
        frame_pts.append(cam.plane(cam.cam_from_world(extra_pts)))
    cam.fit(np.vstack(frame_pts), W, H_map, config.margin_frac)

    # One-pixel z-buffer: the nearest point per pixel wins.
    u = np.rint(plane_pts[:, 0] * np.float32(cam.scale) + np.float32(cam.u0)).astype(np.int32)
    v = np.rint(plane_pts[:, 1] * np.float32(cam.scale) + np.float32(cam.v0)).astype(np.int32)
    depth = p_cam[:, 2]
    ok = np.flatnonzero((u >= 0) & (u < W) & (v >= 0) & (v < H_map) & (depth > 0))
    pix = v[ok] * W + u[ok]
    zbuf = np.full(H_map * W, np.inf, np.float32)
    np.minimum.at(zbuf, pix, depth[ok])
    won = depth[ok] <= zbuf[pix]
    owner = np.full(H_map * W, -1, np.int64)  # point drawn at each pixel
    owner[pix[won]] = ok[won]
    zimg = zbuf.reshape(H_map, W)

    # Square splats, sized from the point spacing unless given.
    size = config.point_size_px or _auto_point_size(pts, cam.px_per_m)
    src = np.arange(H_map * W, dtype=np.int32).reshape(H_map, W)
    if size > 1:
        zimg, src = _min_filter_with_source(zimg, src, size)
    filled = np.isfinite(zimg)
    point_at = owner[src[filled]]
    rgb = _point_colors(prep, point_at, config)

    if config.edge_shading > 0.0:
        # Outline depth edges (eye-dome-like): darken pixels lying behind their neighbours.
        scale_m = 0.01 * float(np.linalg.norm(hi - lo)) + 1e-6
        z_f = np.where(filled, zimg, np.float32(0.0))
        response = np.zeros((H_map, W), np.float32)
        r = max(1, size // 2)
        # Depth steps smaller than the splats' own jitter on a slanted surface are not edges.
        step_m = np.float32((r + size) / max(cam.px_per_m, 1e-9))
        for dy, dx in ((r, 0), (-r, 0), (0, r), (0, -r)):
            ys = slice(max(dy, 0), H_map + min(dy, 0))
            yn = slice(max(-dy, 0), H_map + min(-dy, 0))
            xs = slice(max(dx, 0), W + min(dx, 0))
            xn = slice(max(-dx, 0), W + min(-dx, 0))
            diff = z_f[ys, xs] - z_f[yn, xn]
            both = filled[ys, xs] & filled[yn, xn]
            response[ys, xs] += np.where(both & (diff > step_m), diff - step_m, 0.0)
        rgb *= np.exp(-config.edge_shading * response[filled] / np.float32(scale_m))[:, None]

    image = np.empty((H, W, 3), np.uint8)
    image[:] = config.background_rgb
    view = image[:H_map]  # drawing below stays out of the legend strip
    view[filled] = np.clip(rgb, 0, 255).astype(np.uint8)

    if draw_boxes:
        for box in prep.boxes:
            seg_uv, _ = cam.project(_box_edges(box).reshape(-1, 3))
            for a, b in zip(seg_uv[0::2], seg_uv[1::2], strict=True):
                cv2.line(view, _pt(a), _pt(b), config.stairs_rgb, config.stairs_edge_px, cv2.LINE_AA)
    if traj is not None:
        t_uv, _ = cam.project(traj)
        poly = np.rint(np.clip(t_uv, -1e5, 1e5)).astype(np.int32)
        # In an exploded view the trajectory breaks where it changes floor; a dashed line joins the pieces.
        level = prep.trajectory_level if prep.trajectory_level is not None else np.zeros(len(poly), np.int64)
        cuts = np.flatnonzero(np.diff(level)) + 1
        for piece in np.split(poly, cuts):
            cv2.polylines(view, [piece.reshape(-1, 1, 2)], False, config.trajectory_rgb,
                          config.trajectory_width_px, cv2.LINE_AA)
        for c in cuts:
            _dashed_line(view, poly[c - 1], poly[c], config.trajectory_rgb, max(1, config.trajectory_width_px - 1))
        cv2.circle(view, _pt(t_uv[0]), 3 + config.trajectory_width_px, config.trajectory_rgb, -1, cv2.LINE_AA)
        cv2.circle(view, _pt(t_uv[-1]), 3 + config.trajectory_width_px, config.trajectory_rgb, 2, cv2.LINE_AA)

    if prep.explode != "none" and prep.use_floor_colors:
        _label_floors(view, u[ok], v[ok], prep.floors[ok], prep.n_floors)

    if config.legend:
        entries: list[tuple[str, RGB | None]] = []
        if prep.use_floor_colors:
            pal = palette_for_floors(prep.n_floors)
            present = np.flatnonzero(np.bincount(prep.floors, minlength=prep.n_floors))
            entries += [(f"floor {k}", _rgb(pal[k])) for k in present]
        if stair_boxes:
            entries.append(("stairs", config.stairs_rgb))
        if traj is not None:
            entries.append(("trajectory", config.trajectory_rgb))
        note = f"{config.projection}, az {config.azimuth_deg:g} el {config.elevation_deg:g} deg"
        if config.cutaway_above_floor_m is not None:
            note += f", cut {config.cutaway_above_floor_m:g} m above floors"
        if prep.explode != "none":
            note += f", exploded {prep.explode}"
        entries.append((note, None))
        _draw_legend(image, entries, config.background_rgb)
    return image


def _label_floors(
    view: NDArray[np.uint8], u: NDArray[np.int32], v: NDArray[np.int32], floors: NDArray[np.int64], n_floors: int
) -> None:
    """'floor k' above the top-left corner of each floor's pixels, in its (darkened) palette colour."""
    u_min, _ = _per_floor_min_max(u.astype(np.float32), floors, n_floors)
    v_min, _ = _per_floor_min_max(v.astype(np.float32), floors, n_floors)
    palette = palette_for_floors(n_floors).astype(float) * 0.75
    h, w = view.shape[:2]
    for k in np.flatnonzero(np.isfinite(u_min)):
        x = int(np.clip(u_min[k], 4, w - 80))
        y = int(np.clip(v_min[k] - 8, 18, h - 4))
        cv2.putText(view, f"floor {k}", (x, y), _FONT, 0.6, tuple(int(c) for c in palette[k]), 2, cv2.LINE_AA)


def _dashed_line(image: NDArray[np.uint8], a: ArrayLike, b: ArrayLike, rgb: RGB, width_px: int, dash_px: int = 10) -> None:
    """A dashed segment from pixel a to pixel b (in place)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    n = max(1, int(np.linalg.norm(b - a) // dash_px))
    for k in range(0, n, 2):
        p, q = a + (b - a) * k / n, a + (b - a) * min(k + 1, n) / n
        cv2.line(image, _pt(p), _pt(q), rgb, width_px, cv2.LINE_AA)


def _pt(uv: NDArray[np.float64]) -> tuple[int, int]:
    return round(float(np.clip(uv[0], -1e5, 1e5))), round(float(np.clip(uv[1], -1e5, 1e5)))


# --------------------------------------------------------------------------- BEV layer picture


def render_floor_layers_png(
    layers: Mapping[str, ArrayLike],
    frame: GridFrame,
    stairs_xy: Sequence[ArrayLike] = (),
    doors: Sequence[DoorMark] = (),
    trajectory_xy: ArrayLike | None = None,
    config: LayerViewConfig | None = None,
    title: str | None = None,
) -> NDArray[np.uint8]:
    """One floor's BEV layers as an RGB uint8 picture (+y up, +x right), 1 m scale bar, legend.

    Layers named 'explored', 'obstacle', 'inflated', 'stairs' are bool arrays [i, j] of
    `frame.shape`; missing ones are skipped, others ignored. Unknown cells are grey, explored
    free white, inflated obstacles dark grey, obstacles black, stairs orange. `stairs_xy` are
    footprint polygons (K,2) m, `doors` (centre xy m, width m, wall normal yaw rad) drawn as
    segments along the wall, `trajectory_xy` (T,2) m.
    """
    config = config or LayerViewConfig()
    n_i, n_j = frame.shape
    masks: dict[str, NDArray[np.bool_]] = {}
    for name in ("explored", "inflated", "obstacle", "stairs"):
        if name in layers:
            layer = np.asarray(layers[name])
            if layer.shape != (n_i, n_j):
                raise ValueError(f"layer {name!r} has shape {layer.shape}, the grid is {frame.shape}")
            masks[name] = layer.astype(bool)
    s = config.px_per_cell or max(1, round(800 / max(n_i, n_j)))
    rgb_layer = np.empty((n_i, n_j, 3), np.uint8)
    rgb_layer[:] = config.unknown_rgb
    colours = dict(explored=config.explored_rgb, inflated=config.inflated_rgb, obstacle=config.obstacle_rgb,
                   stairs=config.stairs_rgb)
    for name, mask in masks.items():
        rgb_layer[mask] = colours[name]
    grid_img = image_from_layer(rgb_layer)
    grid_img = np.repeat(np.repeat(grid_img, s, axis=0), s, axis=1)

    title_px = 26 if title else 0
    legend_px = _LEGEND_PX if config.legend else 0
    h_map, w_map = grid_img.shape[:2]
    width = max(w_map, 520 if config.legend else 1)
    image = np.full((title_px + h_map + legend_px, width, 3), 255, np.uint8)
    image[title_px : title_px + h_map, :w_map] = grid_img
    view = image[title_px : title_px + h_map]

    px_per_m = s / frame.cell_m

    def to_px(xy: ArrayLike) -> NDArray[np.float64]:
        p = np.asarray(xy, float).reshape(-1, 2)
        col = (p[:, 0] - frame.origin_xy_m[0]) * px_per_m
        row = (n_j * frame.cell_m - (p[:, 1] - frame.origin_xy_m[1])) * px_per_m
        return np.stack([col, row], axis=1)

    shift = 4  # cv2 fixed-point bits for sub-pixel drawing
    fx = float(1 << shift)
    for poly in stairs_xy:
        q = np.rint(to_px(poly) * fx).astype(np.int32).reshape(-1, 1, 2)
        overlay = view.copy()
        cv2.fillPoly(overlay, [q], config.stairs_rgb, cv2.LINE_AA, shift)
        view[:] = cv2.addWeighted(overlay, 0.35, view, 0.65, 0.0)
        cv2.polylines(view, [q], True, config.stairs_rgb, 2, cv2.LINE_AA, shift)
    for center, width_m, yaw in doors:
        c = np.asarray(center, float).reshape(2)
        along = np.array([-math.sin(yaw), math.cos(yaw)])  # the wall, perpendicular to its normal
        ends = to_px(np.stack([c - 0.5 * width_m * along, c + 0.5 * width_m * along]))
        a, b = (tuple(int(v) for v in np.rint(e * fx)) for e in ends)
        cv2.line(view, a, b, config.door_rgb, config.door_width_px, cv2.LINE_AA, shift)
    if trajectory_xy is not None:
        t = np.asarray(trajectory_xy, float).reshape(-1, 2)
        if len(t):
            q = np.rint(to_px(t) * fx).astype(np.int32).reshape(-1, 1, 2)
            cv2.polylines(view, [q], False, config.trajectory_rgb, config.trajectory_width_px, cv2.LINE_AA, shift)
            cv2.circle(view, _pt(to_px(t[:1])[0]), 2 + config.trajectory_width_px, config.trajectory_rgb, -1)

    _draw_scale_bar(view, px_per_m)
    if title:
        cv2.putText(image, title, (8, 18), _FONT, 0.55, (20, 20, 20), 1, cv2.LINE_AA)
    if config.legend:
        names = [("unknown", config.unknown_rgb), ("free", config.explored_rgb),
                 ("obstacle", config.obstacle_rgb), ("inflated", config.inflated_rgb)]
        if "stairs" in masks or stairs_xy:
            names.append(("stairs", config.stairs_rgb))
        if doors:
            names.append(("door", config.door_rgb))
        if trajectory_xy is not None:
            names.append(("trajectory", config.trajectory_rgb))
        _draw_legend(image, names, (255, 255, 255))
    return image


def _draw_scale_bar(view: NDArray[np.uint8], px_per_m: float) -> None:
    """A 1 m bar with end ticks and a label on a white chip, bottom left (in place)."""
    h, w = view.shape[:2]
    bar = round(px_per_m)
    if bar < 4 or bar + 40 > w or h < 40:
        log.debug("scale bar skipped: 1 m = %.1f px on a %dx%d map", px_per_m, w, h)
        return
    x0, y0 = 10, h - 12
    cv2.rectangle(view, (x0 - 5, y0 - 24), (x0 + bar + 5, y0 + 7), (255, 255, 255), -1)
    cv2.rectangle(view, (x0 - 5, y0 - 24), (x0 + bar + 5, y0 + 7), (0, 0, 0), 1)
    cv2.line(view, (x0, y0), (x0 + bar, y0), (0, 0, 0), 2)
    cv2.line(view, (x0, y0 - 4), (x0, y0 + 4), (0, 0, 0), 2)
    cv2.line(view, (x0 + bar, y0 - 4), (x0 + bar, y0 + 4), (0, 0, 0), 2)
    cv2.putText(view, "1 m", (x0 + max(0, bar // 2 - 12), y0 - 9), _FONT, 0.45, (0, 0, 0), 1, cv2.LINE_AA)


# --------------------------------------------------------------------------- viewers and files


def has_display() -> bool:
    """Whether a window can open: on Linux `DISPLAY` or `WAYLAND_DISPLAY` must be set."""
    if sys.platform.startswith("linux"):
        return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    return True


def interactive_geometries(
    points_world: ArrayLike,
    colors: ArrayLike | None = None,
    floor_index: ArrayLike | None = None,
    stair_boxes: Sequence[StairBox] = (),
    trajectory_xyz: ArrayLike | None = None,
    config: ViewConfig | None = None,
    floor_z_m: Sequence[float] | None = None,
) -> list:
    """Open3D geometries of the view: the coloured cloud, stair boxes and trajectory as LineSets."""
    import open3d as o3d

    config = config or ViewConfig()
    prep = _prepare_cloud(points_world, colors, floor_index, stair_boxes, trajectory_xyz, floor_z_m, config)
    rgb = _point_colors(prep, np.arange(len(prep.points)), config)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(prep.points.astype(np.float64)))
    cloud.colors = o3d.utility.Vector3dVector(np.clip(rgb / 255.0, 0.0, 1.0))
    geometries: list[o3d.geometry.Geometry3D] = [cloud]

    def line_set(points: NDArray[np.float64], lines: NDArray[np.int64], rgb: RGB) -> o3d.geometry.LineSet:
        ls = o3d.geometry.LineSet(o3d.utility.Vector3dVector(points), o3d.utility.Vector2iVector(lines))
        ls.colors = o3d.utility.Vector3dVector(np.tile(np.array(rgb, float) / 255.0, (len(lines), 1)))
        return ls

    if config.stairs_mode in ("edges", "both"):
        for box in prep.boxes:
            segs = _box_edges(box).reshape(-1, 3)
            geometries.append(line_set(segs, np.arange(len(segs)).reshape(-1, 2), config.stairs_rgb))
    traj = prep.trajectory
    if traj is not None and len(traj) >= 2:
        lines = np.stack([np.arange(len(traj) - 1), np.arange(1, len(traj))], axis=1)
        geometries.append(line_set(traj, lines, config.trajectory_rgb))
    return geometries


def show_interactive(
    points_world: ArrayLike,
    colors: ArrayLike | None = None,
    floor_index: ArrayLike | None = None,
    stair_boxes: Sequence[StairBox] = (),
    trajectory_xyz: ArrayLike | None = None,
    config: ViewConfig | None = None,
    floor_z_m: Sequence[float] | None = None,
    window_name: str = "AERR-Nav map",
) -> None:
    """Open Open3D's viewer on the cloud (blocks until closed); NoDisplayError without a display."""
    if not has_display():
        raise NoDisplayError("no display (DISPLAY / WAYLAND_DISPLAY unset): render a PNG instead (out_png=...)")
    import open3d as o3d

    config = config or ViewConfig()
    geometries = interactive_geometries(
        points_world, colors, floor_index, stair_boxes, trajectory_xyz, config, floor_z_m
    )
    o3d.visualization.draw_geometries(
        geometries, window_name=window_name, width=config.width_px, height=config.height_px
    )


def write_png(path: str | Path, image_rgb: NDArray[np.uint8]) -> Path:
    """Write an RGB uint8 image as PNG (parent folders created); OSError when it cannot be written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        written = cv2.imwrite(str(path), cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2BGR))
    except cv2.error as err:  # OpenCV has no writer for the name's extension (or it has none)
        raise OSError(f"could not write {path}: no image format for this name (expected a .png path)") from err
    if not written:
        raise OSError(f"could not write {path}")
    log.info("wrote %s", path)
    return path


def view(
    points_world: ArrayLike,
    colors: ArrayLike | None = None,
    floor_index: ArrayLike | None = None,
    stair_boxes: Sequence[StairBox] = (),
    trajectory_xyz: ArrayLike | None = None,
    config: ViewConfig | None = None,
    floor_z_m: Sequence[float] | None = None,
    out_png: str | Path | None = None,
) -> Path | None:
    """Show the cloud: a PNG at `out_png` when given (returns its path), else the interactive viewer.

    Without a display and without `out_png` raises NoDisplayError.
    """
    if out_png is not None:
        image = render_point_cloud_png(points_world, colors, floor_index, stair_boxes, trajectory_xyz, config, floor_z_m)
        return write_png(out_png, image)
    show_interactive(points_world, colors, floor_index, stair_boxes, trajectory_xyz, config, floor_z_m)
    return None
