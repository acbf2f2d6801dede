"""Door / opening detection from geometry alone, on one floor's bird's-eye-view count layers.

A door is an opening in a wall with a lintel above it: on the grid of a floor whose walking
surface is at height h, its cells hold points in the lintel band (z − h in `lintel_band_m`,
the lintel's underside and faces) but none in the wall band (z − h in `wall_band_m`, body
height), and along the wall's direction the strip of such cells is flanked on both sides by
wall cells (the jambs). Beams, shelves and table tops over open floor have no flanking walls
or are too thick; a wall that simply ends has nothing above the gap.

    lintel cells  = lintel band occupied ∧ wall band empty (hollow walls closed) ∧ explored
    components    = 8-connected components of lintel cells, gaps of a cell bridged
                    (cv2.connectedComponents)
    strips        = per component: principal axis (second moments) = wall direction; rows
                    across it much thinner than the fullest trimmed as clutter; axis refitted;
                    thin enough (`max_lintel_thickness_m`)
    jambs         = walking the strip's line outwards from its centroid, the first wall cell
                    inside the strip on each side; the strip's cells must reach to within
                    `flank_search_m` of both, and wall must continue beyond them
                    (`min_flank_support`)
    passage       = beside the strip, on both sides, body height is clear (a stair tread between
                    the flight's side walls, or a shelf in an alcove, is flanked but blocked)
    door          = jamb-to-jamb width in `width_range_m`; confidence = fill (share of the
                    span covered by lintel cells) × mean flank support.

All steps after the labelling are vectorised over the components (no per-component loop), so
a call on a 600 × 600 grid takes a few milliseconds.

`merge_doors` folds the detections of a new call into those kept so far (same door seen
again → confidence-weighted average, confidence up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, model_validator


class DoorConfig(BaseModel):
    """Thresholds of the door detector (lengths in metres, counts in points per cell)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    width_range_m: tuple[float, float] = Field(
        default=(0.6, 1.6), description="Accepted clear opening width, jamb to jamb (m)."
    )
    wall_band_m: tuple[float, float] = Field(
        default=(0.3, 1.8),
        description="Height band above the walking surface that must be empty in an opening (m); the mapper "
        "bins `wall_counts` with it.",
    )
    lintel_band_m: tuple[float, float] = Field(
        default=(1.95, 2.35),
        description="Height band above the walking surface where a lintel is seen (m); the mapper bins "
        "`lintel_counts` with it.",
    )
    min_lintel_count: int = Field(
        default=1, ge=1, description="Lintel-band points for a lintel cell (points)."
    )
    max_opening_wall_count: int = Field(
        default=0, ge=0, description="Most wall-band points in a cell that is empty at body height (points)."
    )
    min_wall_count: int = Field(
        default=2, ge=1, description="Wall-band points for a wall (jamb) cell (points)."
    )
    wall_gap_closed_m: float = Field(
        default=0.1,
        ge=0,
        description="Gaps in the body-height occupancy up to this wide are closed: the hollow middle of a "
        "wall seen only at its faces (m).",
    )
    min_component_cells: int = Field(
        default=3, ge=1, description="Smaller lintel components are ignored (cells)."
    )
    bridge_gap_m: float = Field(
        default=0.05,
        ge=0,
        description="Lintel cells this far apart still form one component (sparse points) (m).",
    )
    core_row_fraction: float = Field(
        default=0.25,
        ge=0,
        le=1,
        description="Rows across a strip (one cell wide) holding less than this fraction of the fullest "
        "row's cells are trimmed as clutter beside the lintel (fraction).",
    )
    max_lintel_thickness_m: float = Field(
        default=0.35, gt=0, description="Largest extent of a lintel strip across the wall (m)."
    )
    flank_search_m: float = Field(
        default=0.3, gt=0, description="Largest gap along the wall between a strip's end and its jamb (m)."
    )
    flank_depth_m: float = Field(
        default=0.15, gt=0, description="Length of wall checked beyond each jamb for the flank support (m)."
    )
    min_flank_support: float = Field(
        default=0.3,
        ge=0,
        le=1,
        description="Least share of `flank_depth_m` beyond each jamb with wall (fraction).",
    )
    passage_depth_m: float = Field(
        default=0.2,
        gt=0,
        description="How far beside the strip, on both sides, body height must be clear (m).",
    )
    max_passage_blocked: float = Field(
        default=0.3,
        ge=0,
        le=1,
        description="Most share of the opening's span blocked at body height beside the strip, per side "
        "(fraction): a doorway is walked through; a stair tread or a shelf on a wall is not.",
    )
    min_confidence: float = Field(
        default=0.5, ge=0, le=1, description="Detections below this confidence are dropped (0–1)."
    )

    @model_validator(mode="after")
    def _ordered_ranges(self) -> DoorConfig:
        for name in ("width_range_m", "wall_band_m", "lintel_band_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: expected low < high, got ({lo}, {hi})")
        if self.max_opening_wall_count >= self.min_wall_count:
            raise ValueError("max_opening_wall_count must be below min_wall_count")
        return self


@dataclass(frozen=True)
class DoorDetection:
    """A detected opening: centre (world xy, m), clear width jamb to jamb (m), the wall's normal yaw in
    [0, π) (rad; which way through is ambiguous), the floor, a confidence in [0, 1] and the number of
    lintel cells between the jambs."""

    center_xy_m: tuple[float, float]
    width_m: float
    normal_yaw_rad: float
    floor_id: int
    confidence: float
    n_cells: int


def body_height_occupied(
    wall_counts: NDArray[np.integer], cell_m: float, config: DoorConfig
) -> NDArray[np.bool_]:
    """Cells with something at body height, gaps up to `wall_gap_closed_m` closed (a wall returns points
    from its faces only, so a thick wall is hollow on the grid)."""
    occupied = (wall_counts > config.max_opening_wall_count).astype(np.uint8)
    radius = int(config.wall_gap_closed_m / (2.0 * cell_m) + 1e-9)
    if radius > 0:
        kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        occupied = np.asarray(
            cv2.morphologyEx(occupied, cv2.MORPH_CLOSE, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        )
    return occupied.astype(bool)


def lintel_cells(
    lintel_counts: NDArray[np.integer],
    occupied: NDArray[np.bool_],
    explored: NDArray[np.bool_],
    config: DoorConfig,
) -> NDArray[np.bool_]:
    """Cells with something in the lintel band, nothing at body height (`body_height_occupied`), and seen."""
    return (lintel_counts >= config.min_lintel_count) & ~occupied & explored.astype(bool, copy=False)


def detect_doors(
    wall_counts: NDArray[np.integer],
    lintel_counts: NDArray[np.integer],
    explored: NDArray[np.bool_],
    frame: GridFrame,
    floor_id: int,
    config: DoorConfig | None = None,
) -> list[DoorDetection]:
    """Openings with a lintel on one floor's (H, W) count layers, sorted by confidence (highest first).

    Every step after the labelling works on all components at once (no per-component loop)."""
    config = config or DoorConfig()
    shape = tuple(frame.shape)
    for name, layer in (
        ("wall_counts", wall_counts),
        ("lintel_counts", lintel_counts),
        ("explored", explored),
    ):
        if layer.shape != shape:
            raise ValueError(f"{name}: shape {layer.shape} does not match the grid {shape}")
    occupied = body_height_occupied(wall_counts, frame.cell_m, config)
    candidates = lintel_cells(lintel_counts, occupied, explored, config)
    labels, n_labels = _label_bridged(candidates, occupied, frame, config)
    if n_labels == 0:
        return []
    strips = _fit_strips(labels, n_labels, frame.cell_m, config)
    if strips is None:
        return []
    wall = wall_counts >= config.min_wall_count
    doors = _jambs_and_scores(strips, wall, occupied, frame.cell_m, config)
    if doors is None:
        return []
    k, t_left, t_right, confidence, n_cells = doors
    cell = frame.cell_m
    t_mid = 0.5 * (t_left + t_right)
    s_mid = 0.5 * (strips.s_lo[k] + strips.s_hi[k])
    ax, ay = strips.ax[k], strips.ay[k]
    center_xy = frame.xy_from_ij(
        strips.mi[k] + ax * t_mid - ay * s_mid, strips.mj[k] + ay * t_mid + ax * s_mid
    )
    normal_yaw = np.arctan2(ax, -ay) % np.pi
    detections = [
        DoorDetection(
            center_xy_m=(float(center_xy[m, 0]), float(center_xy[m, 1])),
            width_m=float((t_right[m] - t_left[m]) * cell),
            normal_yaw_rad=float(normal_yaw[m]),
            floor_id=int(floor_id),
            confidence=float(confidence[m]),
            n_cells=int(n_cells[m]),
        )
        for m in range(k.size)
    ]
    return sorted(detections, key=lambda d: -d.confidence)


def _label_bridged(
    candidates: NDArray[np.bool_],
    body_height_occupied: NDArray[np.bool_],
    frame: GridFrame,
    config: DoorConfig,
) -> tuple[NDArray[np.int32], int]:
    """8-connected labels (1 … n) of the candidate cells, grouping cells up to `bridge_gap_m` apart (never
    through cells occupied at body height); non-candidate cells get 0."""
    mask = candidates.astype(np.uint8)
    radius = round(config.bridge_gap_m / frame.cell_m)
    if radius > 0:
        kernel = np.ones((2 * radius + 1, 2 * radius + 1), np.uint8)
        mask = cv2.dilate(mask, kernel) & (~body_height_occupied).view(np.uint8)
    n_labels, labels_mat = cv2.connectedComponents(mask, connectivity=8, ltype=cv2.CV_32S)
    labels: NDArray[np.int32] = np.asarray(labels_mat, dtype=np.int32)
    if radius > 0:
        labels *= candidates
    return labels, int(n_labels) - 1


@dataclass(frozen=True)
class _Strips:
    """Lintel strips in cell units, one entry per strip: centroid (mi, mj), unit wall axis (ax, ay) at an
    angle in [0, π), extents along it (t) and across it (s, along the normal (−ay, ax)) relative to the
    centroid; and per core cell its strip index and t."""

    mi: NDArray[np.float64]
    mj: NDArray[np.float64]
    ax: NDArray[np.float64]
    ay: NDArray[np.float64]
    t_lo: NDArray[np.float64]
    t_hi: NDArray[np.float64]
    s_lo: NDArray[np.float64]
    s_hi: NDArray[np.float64]
    cell_strip: NDArray[np.int64]
    cell_t: NDArray[np.float64]

    @property
    def n(self) -> int:
        return int(self.mi.size)


def _moments(
    group: NDArray[np.int64], ci: NDArray[np.float64], cj: NDArray[np.float64], n_groups: int
) -> tuple[NDArray[np.float64], ...]:
    """Per group: count, centroid (i, j), major-axis angle in [0, π), major and minor variance (cells²)."""
    n = np.bincount(group, minlength=n_groups).astype(np.float64)
    safe = np.maximum(n, 1.0)
    mi, mj = np.bincount(group, ci, n_groups) / safe, np.bincount(group, cj, n_groups) / safe
    di, dj = ci - mi[group], cj - mj[group]
    cii = np.bincount(group, di * di, n_groups) / safe
    cij = np.bincount(group, di * dj, n_groups) / safe
    cjj = np.bincount(group, dj * dj, n_groups) / safe
    theta = (0.5 * np.arctan2(2.0 * cij, cii - cjj)) % np.pi
    half_diff = np.sqrt(((cii - cjj) / 2.0) ** 2 + cij**2)
    mean_var = (cii + cjj) / 2.0
    return n, mi, mj, theta, mean_var + half_diff, np.maximum(mean_var - half_diff, 0.0)


def _segment_starts(sorted_group: NDArray[np.int64], n_groups: int) -> NDArray[np.int64]:
    """Index of each group's first element in a sorted group array."""
    return np.searchsorted(sorted_group, np.arange(n_groups))


def _fit_strips(
    labels: NDArray[np.int32], n_labels: int, cell_m: float, config: DoorConfig
) -> _Strips | None:
    """Components → lintel strips: a lenient shape filter on second moments, clutter trimmed beside each
    strip (rows across it thinner than `core_row_fraction` of the fullest), the axis refitted on the core,
    then the strict thickness and length limits."""
    flat = np.flatnonzero(labels)
    lab = labels.ravel()[flat].astype(np.int64)
    order = np.argsort(lab, kind="stable")
    flat, lab = flat[order], lab[order]
    ci_all, cj_all = np.divmod(flat, labels.shape[1])
    ci_all, cj_all = ci_all.astype(np.float64), cj_all.astype(np.float64)

    # Lenient pre-filter; a uniformly filled w × l rectangle has variances w²/12 and l²/12.
    n, mi, mj, theta, var_major, var_minor = _moments(lab, ci_all, cj_all, n_labels + 1)
    keep = (
        (n >= config.min_component_cells)
        & (np.sqrt(12.0 * var_minor) * cell_m <= 1.5 * config.max_lintel_thickness_m)
        & (np.sqrt(12.0 * var_major) * cell_m <= 1.5 * config.width_range_m[1])
        & (np.sqrt(12.0 * var_major) * cell_m + 2.0 * config.flank_search_m >= config.width_range_m[0])
    )
    keep[0] = False
    n_strips = int(np.count_nonzero(keep))
    if n_strips == 0:
        return None
    index_of = np.cumsum(keep) - 1
    in_kept = keep[lab]
    group, old = index_of[lab[in_kept]], lab[in_kept]
    ci, cj = ci_all[in_kept], cj_all[in_kept]

    # Trim: histogram of offsets across the first-pass axis in cell-wide rows.
    s = -(ci - mi[old]) * np.sin(theta[old]) + (cj - mj[old]) * np.cos(theta[old])
    by_s = np.lexsort((s, group))
    starts = _segment_starts(group, n_strips)
    median_s = s[by_s][starts + (np.bincount(group, minlength=n_strips) - 1) // 2]
    n_rows = 2 * math.ceil(1.5 * config.max_lintel_thickness_m / cell_m) + 1
    rows = np.floor(s - median_s[group] + 0.5).astype(np.int64) + n_rows // 2
    rows_ok = (rows >= 0) & (rows < n_rows)
    rows = np.clip(rows, 0, n_rows - 1)
    counts = np.bincount(group[rows_ok] * n_rows + rows[rows_ok], minlength=n_strips * n_rows)
    counts = counts.reshape(n_strips, n_rows)
    mode = np.argmax(counts, axis=1)
    enough = counts >= np.maximum(1.0, config.core_row_fraction * counts.max(axis=1))[:, None]
    bridged = enough.copy()
    bridged[:, 1:-1] |= enough[:, :-2] & enough[:, 2:]  # one thin row inside (a hollow wall's middle)
    run = np.cumsum(~bridged, axis=1)
    core_rows = bridged & (run == run[np.arange(n_strips), mode][:, None])
    core = rows_ok & core_rows[group, rows]
    group, ci, cj = group[core], ci[core], cj[core]

    # Refit on the core and measure.
    n2, mi2, mj2, theta2, _, _ = _moments(group, ci, cj, n_strips)
    ax, ay = np.cos(theta2), np.sin(theta2)
    di, dj = ci - mi2[group], cj - mj2[group]
    t = di * ax[group] + dj * ay[group]
    s = -di * ay[group] + dj * ax[group]
    starts = _segment_starts(group, n_strips)
    t_lo, t_hi = np.minimum.reduceat(t, starts), np.maximum.reduceat(t, starts)
    s_lo, s_hi = np.minimum.reduceat(s, starts), np.maximum.reduceat(s, starts)
    footprint = np.abs(ax) + np.abs(ay)  # a cell's extent along (and across) the axis, cells
    ok = (
        (n2 >= config.min_component_cells)
        & ((s_hi - s_lo + footprint) * cell_m <= config.max_lintel_thickness_m)
        & (
            (t_hi - t_lo + footprint) * cell_m <= 1.5 * config.width_range_m[1]
        )  # outliers are cut at the jambs
    )
    if not ok.any():
        return None
    new_index = np.cumsum(ok) - 1
    cell_ok = ok[group]
    return _Strips(
        mi2[ok], mj2[ok], ax[ok], ay[ok], t_lo[ok], t_hi[ok], s_lo[ok], s_hi[ok],
        new_index[group[cell_ok]], t[cell_ok],
    )  # fmt: skip


def _sample(
    mask: NDArray[np.bool_],
    strips: _Strips,
    t: NDArray[np.float64],
    s: NDArray[np.float64],
    which: NDArray[np.int64] | slice = slice(None),
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """`mask` at the cells nearest to points (t, s) of strips `which` (arrays (K, …)), False off the grid,
    and those cells' own t."""
    extra = (slice(None),) + (None,) * (t.ndim - 1)
    mi, mj = strips.mi[which][extra], strips.mj[which][extra]
    ax, ay = strips.ax[which][extra], strips.ay[which][extra]
    ri = np.rint(mi + ax * t - ay * s).astype(np.int64)
    rj = np.rint(mj + ay * t + ax * s).astype(np.int64)
    inside = (ri >= 0) & (rj >= 0) & (ri < mask.shape[0]) & (rj < mask.shape[1])
    hit = mask[np.clip(ri, 0, mask.shape[0] - 1), np.clip(rj, 0, mask.shape[1] - 1)] & inside
    return hit, (ri - mi) * ax + (rj - mj) * ay


def _jambs_and_scores(
    strips: _Strips, wall: NDArray[np.bool_], occupied: NDArray[np.bool_], cell_m: float, config: DoorConfig
) -> (
    tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]
    | None
):
    """Jambs of every strip: walking its line outwards from the centroid, the first wall cell inside the
    strip on either side. The strips that make doors: (strip index, jamb t left, jamb t right, confidence,
    cells between the jambs), or None."""
    search, depth = config.flank_search_m / cell_m, config.flank_depth_m / cell_m
    n_across = 2 * math.ceil(config.max_lintel_thickness_m / cell_m) + 1
    across = strips.s_lo[:, None] + (strips.s_hi - strips.s_lo)[:, None] * np.linspace(0.0, 1.0, n_across)
    reach = float(np.maximum(-strips.t_lo, strips.t_hi).max()) + search + depth
    along = 0.25 + 0.5 * np.arange(math.ceil(2.0 * reach) + 2)  # half-cell steps outwards
    shape = (strips.n, along.size, n_across)
    n_flank_bins = max(1, round(depth))
    k_idx = np.broadcast_to(np.arange(strips.n)[:, None, None], shape)
    jamb_t, supports = [], []
    for sign in (-1.0, 1.0):
        hit, cell_t = _sample(
            wall,
            strips,
            np.broadcast_to(sign * along[None, :, None], shape),
            np.broadcast_to(across[:, None, :], shape),
        )
        out = sign * cell_t  # the hit cells' distance from the centroid, outwards (cells)
        d_jamb = np.where(hit, out, np.inf).min(axis=(1, 2))
        d_jamb = np.where(np.isfinite(d_jamb), d_jamb, np.nan)
        # Support: the share of cell-long bins beyond the jamb holding a wall cell somewhere across the
        # strip (walls are hollow on the grid: only their faces return points).
        bins = np.floor(out - d_jamb[:, None, None] + 1e-6)
        in_flank = hit & (bins >= 0) & (bins < n_flank_bins)
        flank_bins = np.zeros((strips.n, n_flank_bins), bool)
        flank_bins[k_idx[in_flank], bins[in_flank].astype(np.int64)] = True
        jamb_t.append(sign * d_jamb)
        supports.append(flank_bins.mean(axis=1))
    t_left, t_right = jamb_t
    width_m = (t_right - t_left) * cell_m  # NaN where a side has no wall: fails every test below
    ok = (
        (supports[0] >= config.min_flank_support) & (supports[1] >= config.min_flank_support)
        & (width_m >= config.width_range_m[0]) & (width_m <= config.width_range_m[1])
    )  # fmt: skip
    if not ok.any():
        return None
    k = np.flatnonzero(ok)
    t_left, t_right, supports = t_left[k], t_right[k], [supports[0][k], supports[1][k]]

    # A passage: beside the strip on both sides, between the jambs, body height is clear (not a stair
    # tread between the flight's side walls, nor a shelf along a wall).
    n_deep = max(1, math.ceil(config.passage_depth_m / cell_m))
    t_pass = t_left[:, None] + (t_right - t_left)[:, None] * np.linspace(0.2, 0.8, 9)  # (k, 9)
    blocked = []
    for s_side, sign in ((strips.s_lo[k], -1.0), (strips.s_hi[k], 1.0)):
        s_pass = s_side[:, None] + sign * (1.0 + np.arange(n_deep))  # (k, n_deep)
        shape = (k.size, n_deep, t_pass.shape[1])
        hit, _ = _sample(
            occupied, strips, np.broadcast_to(t_pass[:, None, :], shape),
            np.broadcast_to(s_pass[:, :, None], shape), k,
        )  # fmt: skip
        blocked.append(hit.any(axis=1).mean(axis=1))
    passage = (blocked[0] <= config.max_passage_blocked) & (blocked[1] <= config.max_passage_blocked)

    # The strip's cells between the jambs must reach to within `flank_search_m` of both.
    remap = np.full(strips.n, -1)
    remap[k] = np.arange(k.size)
    cell_strip = remap[strips.cell_strip]
    sel = cell_strip >= 0
    cell_strip, cell_t = cell_strip[sel], strips.cell_t[sel]
    inside = (cell_t > t_left[cell_strip]) & (cell_t < t_right[cell_strip])
    cell_strip, cell_t = cell_strip[inside], cell_t[inside]
    n_inside = np.bincount(cell_strip, minlength=k.size)
    inner_lo, inner_hi = np.full(k.size, np.inf), np.full(k.size, -np.inf)
    np.minimum.at(inner_lo, cell_strip, cell_t)
    np.maximum.at(inner_hi, cell_strip, cell_t)
    ok = (
        passage
        & (n_inside >= config.min_component_cells)
        & (inner_lo - t_left <= search) & (t_right - inner_hi <= search)
    )  # fmt: skip

    # Fill: the share of the jamb-to-jamb span (in cell-long bins) the strip's cells cover.
    n_bins = np.maximum(1, np.rint(t_right - t_left).astype(np.int64) - 1)
    bins = np.floor(cell_t - t_left[cell_strip] - 0.5).astype(np.int64)
    in_span = (bins >= 0) & (bins < n_bins[cell_strip])
    covered = np.zeros((k.size, int(n_bins.max())), bool)
    covered[cell_strip[in_span], bins[in_span]] = True
    fill = np.minimum(1.0, covered.sum(axis=1) / n_bins)
    confidence = fill * 0.5 * (supports[0] + supports[1])
    ok &= confidence >= config.min_confidence
    if not ok.any():
        return None
    return k[ok], t_left[ok], t_right[ok], confidence[ok], n_inside[ok]


def _axial_mean(yaws_rad: list[float], weights: list[float]) -> float:
    """Weighted mean of directions defined modulo π, in [0, π)."""
    c = sum(w * math.cos(2 * y) for y, w in zip(yaws_rad, weights, strict=True))
    s = sum(w * math.sin(2 * y) for y, w in zip(yaws_rad, weights, strict=True))
    return (0.5 * math.atan2(s, c)) % math.pi


def _axial_difference(a_rad: float, b_rad: float) -> float:
    """Smallest angle between two directions defined modulo π, in [0, π/2]."""
    d = abs(a_rad - b_rad) % math.pi
    return min(d, math.pi - d)


def merge_doors(
    existing: list[DoorDetection],
    new: list[DoorDetection],
    distance_m: float = 0.4,
    max_angle_rad: float = math.radians(30.0),
) -> list[DoorDetection]:
    """`existing` with `new` folded in: a new detection on the same floor within `distance_m` of a kept one
    (and with its normal within `max_angle_rad`) is averaged into it, weighted by confidence, and the
    confidence rises (1 − (1 − c₁)(1 − c₂)); others are appended. Inputs are not modified."""
    merged = list(existing)
    for det in new:
        best, best_d = None, distance_m
        for idx, kept in enumerate(merged):
            if kept.floor_id != det.floor_id:
                continue
            if _axial_difference(kept.normal_yaw_rad, det.normal_yaw_rad) > max_angle_rad:
                continue
            d = math.dist(kept.center_xy_m, det.center_xy_m)
            if d <= best_d:
                best, best_d = idx, d
        if best is None:
            merged.append(det)
            continue
        kept = merged[best]
        w_kept, w_new = max(kept.confidence, 1e-6), max(det.confidence, 1e-6)
        total = w_kept + w_new
        merged[best] = DoorDetection(
            center_xy_m=(
                (w_kept * kept.center_xy_m[0] + w_new * det.center_xy_m[0]) / total,
                (w_kept * kept.center_xy_m[1] + w_new * det.center_xy_m[1]) / total,
            ),
            width_m=(w_kept * kept.width_m + w_new * det.width_m) / total,
            normal_yaw_rad=_axial_mean([kept.normal_yaw_rad, det.normal_yaw_rad], [w_kept, w_new]),
            floor_id=kept.floor_id,
            confidence=1.0 - (1.0 - kept.confidence) * (1.0 - det.confidence),
            n_cells=max(kept.n_cells, det.n_cells),
        )
    return merged
