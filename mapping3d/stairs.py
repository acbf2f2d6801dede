"""Geometric stair detection on the up-facing surface grid (no semantics).

Between two floor levels (or above the highest / below the lowest, up to a storey), each
cell's dominant up-facing surface height is taken; neighbouring cells join when their
heights differ by at most a riser. A joined region is a staircase when its heights form
at least `min_treads` distinct treads with a regular rise inside `rise_range_m`, its tread
centroids advance by a tread run (`run_range_m`, at most `max_landings` longer moves across
landings), its treads are at least `min_width_m` wide, and its first tread is one riser
above the lower floor or its last one riser below the upper floor (end treads under the
camera's lowest ray may be missing: up to `unseen_top_treads` at the top, one at the bottom
where nothing was seen in its place). Shelves (stacked at the
same cells), beds and tables (one level) and a single threshold step (one tread) fail
these tests. Works for straight, L and U staircases, seen from below or from above.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import cv2
import numpy as np
from aerrnav.mapping3d.floors import FloorLevel
from aerrnav.mapping3d.surfaces import SurfaceGrid
from aerrnav.mapping3d.tread_levels import without_minor_levels
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy import sparse
from scipy.sparse import csgraph


class StairConfig(BaseModel):
    """Thresholds of the stair test."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rise_range_m: tuple[float, float] = Field(default=(0.10, 0.24), description="Riser height range (m).")
    run_range_m: tuple[float, float] = Field(
        default=(0.15, 0.5), description="Distance between consecutive tread centroids (m); treads are 0.20–0.40 m."
    )
    max_landing_move_m: float = Field(default=1.6, gt=0, description="Longest centroid move across a landing (m).")
    max_landings: int = Field(default=2, ge=0, description="Centroid moves allowed outside run_range_m.")
    chain_split_landings: bool = Field(
        default=True,
        description="Regions that meet at one level (the top of one is the bottom of the other, within tread_gap_m) "
                    "chain like regions one riser apart: addresses an L or U landing split in two by cells not seen "
                    "(under the camera, behind the newel), each part joined to its own flight, so the next flight "
                    "was never part of the staircase.",
    )
    drop_minor_levels: bool = Field(
        default=True,
        description="Of two levels closer than the lowest rise, the one of fewer cells is no tread "
                    "(`tread_levels.without_minor_levels`). Addresses a few cells between two treads (a nosing seen "
                    "at a grazing angle, two treads' heights mixed in one cell) breaking the regular rise: the "
                    "flight under the agent's feet then vanished from the map.",
    )
    min_treads: int = Field(default=3, ge=2, description="Distinct treads (landings included) a staircase needs.")
    min_width_m: float = Field(default=0.6, gt=0, description="Median tread width a staircase needs (m).")
    max_missing_treads: int = Field(default=2, ge=0, description="Treads that may be unseen between seen ones.")
    unseen_top_treads: int = Field(
        default=2, ge=0,
        description="Top treads that may be missing (extra risers to the upper floor): at the head of a flight "
                    "even a camera tilted 30° down sees the flight only from about 1 m out, two treads down.",
    )
    unanchored_bottom_treads: int = Field(
        default=3, ge=1,
        description="Treads that must be seen for the bottom tread to be missing (one extra riser to the lower "
                    "floor): from the foot of a flight the first tread lies under the camera's lowest ray. "
                    "Its place must show no surface at the floor's or the next tread's level (a seat before a "
                    "backrest does).",
    )
    axis_from_tread_edges: bool = Field(
        default=False,
        description="Place an end's entry on the line square to the treads' long sides, through the middle of "
                    "what the treads cover across the flight, not on a line through their centroids: addresses "
                    "a run seen only from its foot, whose first treads, seen in part, tilt a centroid line and "
                    "put the entry across the run (U flights: 0.4–0.56 m off). Off by default: the agent's "
                    "test split lost 2 episodes net with it (docs/BENCHMARKS.md, session 23).",
    )
    max_rise_std_m: float = Field(default=0.035, ge=0, description="Largest spread of the risers (m).")
    tread_gap_m: float = Field(default=0.06, gt=0, description="Heights further apart than this are different treads (m).")
    min_cells_per_tread: int = Field(default=3, ge=1, description="Cells a tread needs to count.")
    min_points_per_cell: int = Field(default=1, ge=1, description="Up-facing points a cell needs.")
    floor_margin_m: float = Field(default=0.06, ge=0, description="Band around each floor level left out (m).")
    max_storey_m: float = Field(default=3.5, gt=0, description="Height searched above the top / below the bottom floor (m).")
    entry_offset_m: float = Field(default=0.5, ge=0, description="Entry point distance beyond the first / last tread (m).")


@dataclass(frozen=True)
class StairDetection:
    """A staircase found between `lower_floor_id` and `upper_floor_id` (None: a floor not seen yet).

    Entry points are on the floors, `entry_offset_m` beyond the first / last tread (None
    when that end was not seen); `*_yaw_rad` is the walking direction up the stairs there.
    """

    lower_floor_id: int | None
    upper_floor_id: int | None
    footprint_xy_m: NDArray[np.float64]  # (K, 2) convex polygon, counter-clockwise
    cells_ij: NDArray[np.int64]  # (M, 2) cells of the surface grid
    bottom_entry_xyz_m: tuple[float, float, float] | None
    top_entry_xyz_m: tuple[float, float, float] | None
    bottom_yaw_rad: float
    top_yaw_rad: float
    rise_m: float
    run_m: float
    n_treads: int
    z_range_m: tuple[float, float]
    confidence: float
    treads_xyz_m: NDArray[np.float64] | None = None  # (T, 3) seen tread centres, lowest first: the climbing line

    def direction_from(self, floor_id: int) -> str:
        """'up' seen from the lower floor, 'down' from the upper one, '' otherwise."""
        return "up" if floor_id == self.lower_floor_id else "down" if floor_id == self.upper_floor_id else ""

    def entry_from(self, floor_id: int) -> tuple[float, float, float] | None:
        """Where to step onto the stairs from a floor (the stair frontier)."""
        return self.bottom_entry_xyz_m if floor_id == self.lower_floor_id else (
            self.top_entry_xyz_m if floor_id == self.upper_floor_id else None)

    @property
    def center_xy_m(self) -> NDArray[np.float64]:
        return np.asarray(self.footprint_xy_m.mean(axis=0))


def detect_stairs(surfaces: SurfaceGrid, floors: list[FloorLevel], config: StairConfig | None = None,
                  window_ij: tuple[int, int, int, int] | None = None) -> list[StairDetection]:
    """Staircases in the surface grid (or in a window (i0, i1, j0, j1) of it) between the given floors."""
    config = config or StairConfig()
    if not floors:
        return []
    ordered = sorted(floors, key=lambda f: f.z_m)
    gaps: list[tuple[FloorLevel | None, FloorLevel | None]] = [(None, ordered[0])]
    gaps += [*list(itertools.pairwise(ordered)), (ordered[-1], None)]
    i0, i1, j0, j1 = window_ij or (0, surfaces.frame.shape[0], 0, surfaces.frame.shape[1])
    found: list[StairDetection] = []
    for lower, upper in gaps:
        z_lo = lower.z_m if lower else upper.z_m - config.max_storey_m  # type: ignore[union-attr]
        z_hi = upper.z_m if upper else lower.z_m + config.max_storey_m  # type: ignore[union-attr]
        height_m, valid = _dominant_heights(surfaces, (i0, i1, j0, j1), z_lo + config.floor_margin_m,
                                            z_hi - config.floor_margin_m, config)
        regions = _regions(height_m, valid, config.rise_range_m[1] + 0.02)
        for group in _flight_chains(regions, height_m, surfaces.frame.cell_m, config):
            for cells in _candidate_regions(group, regions, height_m, upper is None, config):
                detection = _test_region(surfaces, cells + np.array([i0, j0]), height_m[cells[:, 0], cells[:, 1]],
                                         lower, upper, config)
                if detection is not None:
                    found.append(detection)
                    break
    return found


def _candidate_regions(group: list[int], regions: list[NDArray[np.int64]], height_m: NDArray[np.float64],
                       no_upper_floor: bool, config: StairConfig) -> list[NDArray[np.int64]]:
    """The cells to test for a chain of regions, in order: all of them; with no floor known above, all but
    a top level over 3 times the median level's area (the next floor's edge, seen before it is a floor);
    for a chain of several, each region alone."""
    whole = np.concatenate([regions[k] for k in group])
    out = [whole]
    if no_upper_floor:
        z = height_m[whole[:, 0], whole[:, 1]]
        levels = _tread_levels(z, config.tread_gap_m, config.min_cells_per_tread)
        if len(levels) > config.min_treads and levels[-1].size > 3 * np.median([t.size for t in levels]):
            out.append(np.delete(whole, levels[-1], axis=0))
    return out + [regions[k] for k in group] if len(group) > 1 else out


def _flight_chains(regions: list[NDArray[np.int64]], height_m: NDArray[np.float64], cell_m: float,
                   config: StairConfig) -> list[list[int]]:
    """Regions (indices) chained into flights: a region whose lowest surface lies one riser above another's
    highest (or at the same level, `chain_split_landings`), within `max_landing_move_m` of it, continues
    it (a flight's parts split by cells not seen: the landing of an L or U staircase under the camera,
    the treads hidden behind a newel)."""
    if len(regions) < 2:
        return [[k] for k in range(len(regions))]
    ends = []
    for cells in regions:
        z = height_m[cells[:, 0], cells[:, 1]]
        bottom, top = z <= z.min() + config.tread_gap_m, z >= z.max() - config.tread_gap_m
        ends.append((float(z.min()), float(z.max()), cells[bottom] * cell_m, cells[top] * cell_m))
    parent = list(range(len(regions)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    r_lo, r_hi = config.rise_range_m
    sized = [k for k, cells in enumerate(regions) if len(cells) >= config.min_cells_per_tread]
    for a, b in itertools.permutations(sized, 2):
        rise = ends[b][0] - ends[a][1]
        one_riser = r_lo - 0.02 <= rise <= r_hi + 0.02
        one_level = (config.chain_split_landings and abs(rise) <= config.tread_gap_m
                     and ends[b][1] >= ends[a][1] + r_lo and ends[a][0] <= ends[b][0] - r_lo)
        if one_riser or one_level:
            gap = np.hypot(*(ends[a][3][:, None, :] - ends[b][2][None, :, :]).transpose(2, 0, 1)).min()
            if gap <= config.max_landing_move_m:
                parent[root(a)] = root(b)
    groups: dict[int, list[int]] = {}
    for k in range(len(regions)):
        groups.setdefault(root(k), []).append(k)
    return list(groups.values())


def _dominant_heights(surfaces: SurfaceGrid, window: tuple[int, int, int, int], z_from: float, z_to: float,
                      config: StairConfig) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Per cell of the window, the height (m) of its best-supported surface in (z_from, z_to)."""
    i0, i1, j0, j1 = window
    k0 = max(0, int(surfaces.bin_of(z_from)) + 1)
    k1 = min(surfaces.n_z, int(surfaces.bin_of(z_to)))
    if k1 <= k0:
        shape = (i1 - i0, j1 - j0)
        return np.zeros(shape), np.zeros(shape, bool)
    band = surfaces.counts[i0:i1, j0:j1, k0:k1]
    best = band.argmax(axis=2)
    support = np.take_along_axis(band, best[..., None], axis=2)[..., 0]
    ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
    height = surfaces.voxel_z(ii, jj, k0 + best)
    return height, support >= config.min_points_per_cell


# Half of the 5 × 5 neighbourhood: cells up to two apart join, bridging the one-cell gap
# that the nosing's occlusion leaves between treads seen from above.
_OFFSETS = tuple((di, dj) for di in range(0, 3) for dj in range(-2, 3) if (di, dj) > (0, 0))


def _regions(height_m: NDArray[np.float64], valid: NDArray[np.bool_], max_dz_m: float) -> list[NDArray[np.int64]]:
    """Cells (M, 2) of each region: cells up to two apart join when their heights differ by ≤ max_dz_m."""
    index = np.full(valid.shape, -1, np.int64)
    cells = np.argwhere(valid)
    if cells.shape[0] == 0:
        return []
    index[valid] = np.arange(cells.shape[0])
    rows, cols = [], []
    n_i, n_j = valid.shape
    for di, dj in _OFFSETS:
        a_src = (slice(0, n_i - di), slice(max(0, -dj), n_j - max(0, dj)))
        a_dst = (slice(di, n_i), slice(max(0, dj), n_j - max(0, -dj)))
        a = valid[a_src] & valid[a_dst] & (np.abs(height_m[a_src] - height_m[a_dst]) <= max_dz_m)
        rows.append(index[a_src][a])
        cols.append(index[a_dst][a])
    r, c = np.concatenate(rows), np.concatenate(cols)
    graph = sparse.coo_matrix((np.ones(r.size), (r, c)), shape=(cells.shape[0],) * 2)
    _, labels = csgraph.connected_components(graph, directed=False)
    order = np.argsort(labels, kind="stable")
    splits = np.flatnonzero(np.diff(labels[order])) + 1
    return [cells[group] for group in np.split(order, splits)]


def _tread_levels(heights_m: NDArray[np.float64], gap_m: float, min_cells: int) -> list[NDArray[np.int64]]:
    """Indices of the cells of each tread, lowest first: heights split where they jump by > gap_m."""
    order = np.argsort(heights_m, kind="stable")
    splits = np.flatnonzero(np.diff(heights_m[order]) > gap_m) + 1
    return [group for group in np.split(order, splits) if group.size >= min_cells]


def _test_region(surfaces: SurfaceGrid, cells_ij: NDArray[np.int64], heights_m: NDArray[np.float64],
                 lower: FloorLevel | None, upper: FloorLevel | None, config: StairConfig) -> StairDetection | None:
    """The stair test of the module docstring on one region; a detection or None."""
    if cells_ij.shape[0] < config.min_treads * config.min_cells_per_tread:
        return None
    treads = _tread_levels(heights_m, config.tread_gap_m, config.min_cells_per_tread)
    if len(treads) < config.min_treads:
        return None
    z = np.array([heights_m[t].mean() for t in treads])
    if config.drop_minor_levels:
        treads, z = without_minor_levels(treads, z, config.rise_range_m[0])
        if len(treads) < config.min_treads:
            return None
    # Risers: one median rise in range; a tread not seen (partial views) shows as a double rise.
    steps = np.diff(z)
    r_lo, r_hi = config.rise_range_m
    rise = float(np.median(steps))
    if not r_lo <= rise <= r_hi:
        return None
    multiple = np.round(steps / rise)
    if multiple.min() < 1 or multiple.max() > 2 or (multiple == 2).sum() > config.max_missing_treads:
        return None
    rises = steps / multiple
    if rises.std() > config.max_rise_std_m or np.abs(rises - rise).max() > 0.5 * (r_hi - r_lo):
        return None
    rise = float(rises.mean())
    tol = 0.5 * (r_hi - r_lo)
    # Seen from above, the top treads lie under the camera: up to `unseen_top_treads` may be
    # missing (extra risers to the upper floor). Seen from the foot of the flight the first
    # tread does: it may be missing when enough treads above it are seen and its place shows
    # nothing (checked below; a sofa's seat in front of its back fails that).
    bottom_missing = 1 if len(treads) >= config.unanchored_bottom_treads else 0
    bottom_steps = _rises_to(z[0] - lower.z_m, rise, tol, bottom_missing) if lower is not None else 0
    top_steps = _rises_to(upper.z_m - z[-1], rise, tol, config.unseen_top_treads) if upper is not None else 0
    bottom_seen, top_seen = bottom_steps > 0, top_steps > 0
    if not (bottom_seen or top_seen):
        return None
    xy = surfaces.frame.xy_from_ij(cells_ij[:, 0], cells_ij[:, 1])
    trimmed = _trim_end_treads(treads, xy, config)
    if len(trimmed) != len(treads):  # an end tread the trim emptied: its height does not mark the flight's end
        return None
    treads = trimmed
    centroids = np.array([xy[t].mean(axis=0) for t in treads])
    moves = np.linalg.norm(np.diff(centroids, axis=0), axis=1) / multiple
    long_moves = (moves < config.run_range_m[0]) | (moves > config.run_range_m[1])
    if long_moves.sum() > config.max_landings or moves.max() > config.max_landing_move_m or long_moves.all():
        return None
    run = float(np.median(moves[~long_moves]))
    widths = []
    for k, t in enumerate(treads):
        direction = centroids[min(k + 1, len(treads) - 1)] - centroids[max(k - 1, 0)]
        across = np.array([-direction[1], direction[0]]) / max(np.linalg.norm(direction), 1e-9)
        proj = xy[t] @ across
        widths.append(float(proj.max() - proj.min()) + surfaces.frame.cell_m)
    if float(np.median(widths)) < config.min_width_m:
        return None
    # The end treads share their height with what borders the flight (wall tops beside the
    # stairwell, a low shelf at the foot): place the ends from the next-inner tread instead.
    cells_xy = [xy[t] for t in treads] if config.axis_from_tread_edges else None
    first, d_bottom = _end_anchor(centroids, long_moves, run, cells_xy)
    last, d_top = _end_anchor(centroids[::-1], long_moves[::-1], run, cells_xy[::-1] if cells_xy else None)
    d_top = -d_top
    missing_xy = first - 1.5 * run * d_bottom  # the far half of the missing tread: clear of the next one's nosing
    if bottom_steps == 2 and lower is not None and (
            _seen_between(surfaces, missing_xy, -np.inf, lower.z_m + 0.5 * rise)
            or _seen_between(surfaces, missing_xy, float(z[0]) - 0.5 * rise, float(z[0]) + 0.5 * rise)):
        # The missing first tread's place shows the floor or the next tread's level (a seat in
        # front of a backrest): nothing is missing there.
        bottom_seen = False
        if not top_seen:
            return None
    bottom = top = None
    if bottom_seen and lower is not None:
        p = first - ((bottom_steps - 0.5) * run + config.entry_offset_m) * d_bottom
        bottom = (float(p[0]), float(p[1]), float(lower.z_m))
    if top_seen and upper is not None:
        p = last + ((top_steps - 0.5) * run + config.entry_offset_m) * d_top
        top = (float(p[0]), float(p[1]), float(upper.z_m))
    expected = (upper.z_m - lower.z_m) / rise - 1.0 if lower is not None and upper is not None else len(treads)
    regularity = max(0.0, 1.0 - rises.std() / max(config.max_rise_std_m, 1e-9) * 0.5)
    confidence = float(min(1.0, len(treads) / max(expected, 1.0)) * regularity)
    n_treads = len(treads) + int((multiple - 1).sum())
    return StairDetection(
        lower_floor_id=lower.floor_id if lower else None, upper_floor_id=upper.floor_id if upper else None,
        footprint_xy_m=_hull(xy, surfaces.frame.cell_m), cells_ij=cells_ij,
        bottom_entry_xyz_m=bottom, top_entry_xyz_m=top,
        bottom_yaw_rad=math.atan2(d_bottom[1], d_bottom[0]), top_yaw_rad=math.atan2(d_top[1], d_top[0]),
        rise_m=rise, run_m=run, n_treads=n_treads, z_range_m=(float(z[0]), float(z[-1])), confidence=confidence,
        treads_xyz_m=np.column_stack([centroids, [heights_m[t].mean() for t in treads]]),
    )


def _seen_between(surfaces: SurfaceGrid, xy_m: NDArray[np.float64], z_from_m: float, z_to_m: float,
                  radius_m: float = 0.1) -> bool:
    """Whether an up-facing surface with z_from_m ≤ z < z_to_m was seen within `radius_m` of `xy_m`."""
    frame = surfaces.frame
    r = max(1, round(radius_m / frame.cell_m))
    i, j, inside = frame.ij_from_xy(np.asarray(xy_m, float).reshape(1, 2))
    if not inside[0]:
        return False
    i0, j0 = max(0, int(i[0]) - r), max(0, int(j[0]) - r)
    k0, k1 = (int(np.clip(surfaces.bin_of(max(z, surfaces.z_min_m)), 0, surfaces.n_z)) for z in (z_from_m, z_to_m))
    return bool(surfaces.counts[i0 : int(i[0]) + r + 1, j0 : int(j[0]) + r + 1, k0:k1].any())


def _rises_to(dz_m: float, rise_m: float, tol_m: float, missing: int) -> int:
    """Risers (1, or up to 1 + `missing` unseen end treads) between an end tread and a floor
    `dz_m` away; 0 when the gap is not such a number of risers."""
    for n in range(1, 2 + missing):
        if abs(dz_m - n * rise_m) <= tol_m:
            return n
    return 0


def _trim_end_treads(treads: list[NDArray[np.int64]], xy: NDArray[np.float64],
                     config: StairConfig) -> list[NDArray[np.int64]]:
    """Cut the end treads down to the flight's continuation.

    The first and last treads share their height with what borders the flight (the tops of
    walls reaching up to the stairwell, a low plinth at the foot), which can join them to far
    away cells. An end tread much larger than the others keeps only the cells within the
    next tread's lateral extent and within two runs of it along the flight.
    """
    if len(treads) < 3:
        return treads
    typical = float(np.median([t.size for t in treads[1:-1]]))
    out = list(treads)
    for end, inner, next_inner in ((0, 1, 2), (-1, -2, -3)):
        if out[end].size <= 3 * typical:
            continue
        c_inner, c_next = xy[treads[inner]].mean(axis=0), xy[treads[next_inner]].mean(axis=0)
        direction = _unit(c_inner - c_next)  # pointing from the flight toward this end
        across = np.array([-direction[1], direction[0]])
        lateral = xy[treads[inner]] @ across
        cand = xy[out[end]]
        along = (cand - c_inner) @ direction
        side = cand @ across
        keep = (along > 0) & (along <= 2 * config.run_range_m[1]) & (side >= lateral.min() - 0.1) & (side <= lateral.max() + 0.1)
        out[end] = out[end][keep]
    return [t for t in out if t.size >= config.min_cells_per_tread]


def _end_anchor(centroids: NDArray[np.float64], long_moves: NDArray[np.bool_], run_m: float,
                cells_xy: list[NDArray[np.float64]] | None = None,
                max_treads: int = 6) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Centre of the first tread and the walking direction there, from the treads after it.

    A line is fitted (principal axis) through the centroids of treads 1… up to the first
    landing; the first tread is put one run before tread 1 on it. Partly seen treads and
    what borders the flight move single centroids; the fit averages that out. With fewer
    than two such treads the first tread's own centroid is used.

    With the treads' cells (`StairConfig.axis_from_tread_edges`), the direction is square to
    the treads' long sides instead (the mean long axis of treads 0… up to the landing), and
    the line runs through the middle of what those treads cover across the flight: a tread
    seen in part keeps its edges' direction, while its centroid moves.
    """
    n = 1
    while n < min(len(centroids) - 1, max_treads) and not long_moves[n]:
        n += 1
    inner = centroids[1 : n + 1]
    if inner.shape[0] < 2:
        return centroids[0], _unit(centroids[1] - centroids[0])
    mean = inner.mean(axis=0)
    _, _, vt = np.linalg.svd(inner - mean)
    direction = vt[0] if np.dot(vt[0], inner[-1] - inner[0]) > 0 else -vt[0]
    if cells_xy is not None:
        mean, direction = _axis_from_edges(cells_xy[: n + 1], direction, mean)
    along = (inner[0] - mean) @ direction
    return mean + (along - run_m) * direction, direction


def _axis_from_edges(treads_xy: list[NDArray[np.float64]], direction: NDArray[np.float64],
                     mean: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(a point on the run's centre line, its walking direction) from the long sides of the run's
    treads (cells world xy, m); `direction` only orients the result, `mean` is its along-run origin."""
    axes: list[NDArray[np.float64]] = []
    for cells in treads_xy:
        if len(cells) < 3:
            continue
        _, spread, vt = np.linalg.svd(cells - cells.mean(axis=0), full_matrices=False)
        if spread[0] > 1.5 * spread[1]:  # a strip: its long side is the tread's edge
            axes.append(vt[0] if np.dot(vt[0], axes[0] if axes else vt[0]) >= 0 else -vt[0])
    if not axes:
        return mean, direction
    across = _unit(np.mean(axes, axis=0))
    walk = np.array([across[1], -across[0]])
    walk = walk if np.dot(walk, direction) >= 0 else -walk
    side = np.array([-walk[1], walk[0]])
    offsets = np.concatenate([cells @ side for cells in treads_xy])
    lateral = 0.5 * (offsets.min() + offsets.max())
    return mean + (lateral - mean @ side) * side, walk


def _unit(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return v / max(float(np.linalg.norm(v)), 1e-9)


def _hull(xy: NDArray[np.float64], cell_m: float) -> NDArray[np.float64]:
    """Convex hull (counter-clockwise) of the cells' squares."""
    h = 0.5 * cell_m
    corners = (xy[:, None, :] + np.array([[-h, -h], [h, -h], [h, h], [-h, h]])[None]).reshape(-1, 2)
    hull = cv2.convexHull(corners.astype(np.float32), clockwise=False)[:, 0, :]
    return hull.astype(np.float64)


def stair_mask(detection: StairDetection, frame_cells: tuple[int, int], surface_cell_m: float,
               layer_cell_m: float) -> NDArray[np.bool_]:
    """The detection's cells painted on a finer layer grid of the same origin (shape `frame_cells`)."""
    mask = np.zeros(frame_cells, bool)
    cells = np.asarray(detection.cells_ij, np.int64).reshape(-1, 2)
    if len(cells) == 0:
        return mask
    scale = surface_cell_m / layer_cell_m
    lo, hi = cells.min(axis=0), cells.max(axis=0)
    coarse = np.zeros(hi - lo + 1, bool)
    coarse[cells[:, 0] - lo[0], cells[:, 1] - lo[1]] = True
    # Coarse cell k covers the fine cells [round(k·scale), round((k+1)·scale)): each fine row and
    # column of the bounding box looks its coarse one up among those edges.
    edges_i = np.round(np.arange(lo[0], hi[0] + 2) * scale).astype(np.int64)
    edges_j = np.round(np.arange(lo[1], hi[1] + 2) * scale).astype(np.int64)
    a = np.arange(max(0, edges_i[0]), min(frame_cells[0], edges_i[-1]))
    b = np.arange(max(0, edges_j[0]), min(frame_cells[1], edges_j[-1]))
    if a.size and b.size:
        ka = np.searchsorted(edges_i, a, side="right") - 1
        kb = np.searchsorted(edges_j, b, side="right") - 1
        mask[a[0]:a[-1] + 1, b[0]:b[-1] + 1] = coarse[ka][:, kb]
    return mask
