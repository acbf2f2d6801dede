"""Whole flights: partial stair detections of one staircase joined into one, on a finished map.

A staircase seen only from its foot and from its head, with its middle never in view, gives
two detections: the lower part with the bottom entry, the upper part with the top entry,
each with a few treads. Two detections `a` (lower) and `b` are parts of one flight when

- their floors agree (the same ids, or one end's floor not known to one of them);
- their rises agree within `rise_tolerance_m` and b's lowest tread lies a whole number of
  risers above a's lowest (within `level_tolerance_m`);
- either their tread levels overlap and their cells touch (within `touch_m`): the same treads
  seen twice; or b starts k ≥ 1 risers above a's top and b's first tread lies within the
  horizontal reach of the k risers between them, k runs (plus `run_slack`) and one landing
  (`landing_m`): the treads not seen fit in between, on a straight, L or U flight;
- an end that reaches its floor (an entry) stays an end: no part lies below a part with a
  bottom entry or above one with a top entry;
- the joined treads fit between the floors (at least a riser from each known one).

Pairs are joined closest first (overlapping parts before gaps, then by the gap's share of
its reach) until no pair is left. A joined detection keeps the bottom entry of its lowest
part and the top entry of its highest; its tread count is every level between its lowest
and highest treads, plus, at an end with an entry and a known floor, the end treads not
seen between the last seen one and that floor (the whole flight when both entries are
known). A detection that joins nothing is returned as it is.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from aerrnav.mapping3d.floors import FloorLevel
from aerrnav.mapping3d.stairs import StairDetection
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field
from scipy.spatial import ConvexHull, cKDTree


class FlightConfig(BaseModel):
    """When two stair detections are parts of one flight."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rise_tolerance_m: float = Field(default=0.02, ge=0, description="Largest difference of the parts' rises (m).")
    level_tolerance_m: float = Field(
        default=0.04, ge=0, description="Largest offset of one part's treads from the other's levels (m).")
    touch_m: float = Field(default=0.25, ge=0, description="Parts sharing tread levels join when their cells are "
                                                           "this close (m).")
    run_slack: float = Field(default=0.25, ge=0, description="Share added to the runs a gap of k risers may span.")
    landing_m: float = Field(default=1.6, ge=0, description="Distance a landing may add to a gap's reach (m); "
                                                            "StairConfig.max_landing_move_m.")


def join_flights(stairs: list[StairDetection], floors: list[FloorLevel], cell_m: float,
                 config: FlightConfig | None = None) -> list[StairDetection]:
    """The detections with the parts of each flight joined (see the module docstring); `cell_m` is the
    surface grid's cell (m), the unit of `cells_ij`."""
    config = config or FlightConfig()
    floor_z = {f.floor_id: f.z_m for f in floors}
    out = list(stairs)
    while True:
        best: tuple[float, int, int] | None = None
        for i, a in enumerate(out):
            for j, b in enumerate(out):
                if i == j or a.z_range_m[0] > b.z_range_m[0]:
                    continue
                cost = _join_cost(a, b, floor_z, cell_m, config)
                if cost is not None and (best is None or cost < best[0]):
                    best = (cost, i, j)
        if best is None:
            return out
        _, i, j = best
        joined = _joined(out[i], out[j], floor_z)
        out = [s for k, s in enumerate(out) if k not in (i, j)] + [joined]


def _join_cost(a: StairDetection, b: StairDetection, floor_z: dict[int, float], cell_m: float,
               config: FlightConfig) -> float | None:
    """How far b continues a (0: they overlap; up to 1: the gap's share of its reach); None: not one flight."""
    agree_lower, lower = _agreed(a.lower_floor_id, b.lower_floor_id)
    agree_upper, upper = _agreed(a.upper_floor_id, b.upper_floor_id)
    if not (agree_lower and agree_upper):
        return None
    if abs(a.rise_m - b.rise_m) > config.rise_tolerance_m:
        return None
    rise = _mean_rise(a, b)
    offset = (b.z_range_m[0] - a.z_range_m[0]) / rise
    if abs(offset - round(offset)) * rise > config.level_tolerance_m:
        return None
    z_lo, z_hi = a.z_range_m[0], max(a.z_range_m[1], b.z_range_m[1])
    tol = config.level_tolerance_m
    for part in (a, b):  # an end with an entry reaches its floor: nothing of the flight lies beyond it
        if part.bottom_entry_xyz_m is not None and part.z_range_m[0] > z_lo + tol:
            return None
        if part.top_entry_xyz_m is not None and part.z_range_m[1] < z_hi - tol:
            return None
    if lower is not None and lower in floor_z and z_lo - floor_z[lower] < rise - tol:
        return None
    if upper is not None and upper in floor_z and floor_z[upper] - z_hi < rise - tol:
        return None
    gap_risers = round((b.z_range_m[0] - a.z_range_m[1]) / rise)
    if gap_risers <= 0:  # shared levels: the same treads, seen twice
        distance, _ = cKDTree(a.cells_ij).query(b.cells_ij, k=1)
        return 0.0 if float(np.min(distance)) * cell_m <= config.touch_m + 1e-9 else None
    if a.treads_xyz_m is None or b.treads_xyz_m is None or len(a.treads_xyz_m) == 0 or len(b.treads_xyz_m) == 0:
        return None
    reach = gap_risers * max(a.run_m, b.run_m) * (1.0 + config.run_slack) + config.landing_m
    gap = float(np.linalg.norm(b.treads_xyz_m[0, :2] - a.treads_xyz_m[-1, :2]))
    return gap / reach if gap <= reach else None


def _agreed(x: int | None, y: int | None) -> tuple[bool, int | None]:
    """Whether two parts agree on a floor (the same id, or one does not know it), and that floor."""
    return x is None or y is None or x == y, y if x is None else x


def _seen(stair: StairDetection) -> int:
    return len(stair.treads_xyz_m) if stair.treads_xyz_m is not None else stair.n_treads


def _mean_rise(a: StairDetection, b: StairDetection) -> float:
    na, nb = _seen(a), _seen(b)
    return (a.rise_m * na + b.rise_m * nb) / max(na + nb, 1)


def _joined(a: StairDetection, b: StairDetection, floor_z: dict[int, float]) -> StairDetection:
    """One detection of the flight a and b are parts of (a's lowest tread lies lowest)."""
    _, lower = _agreed(a.lower_floor_id, b.lower_floor_id)
    _, upper = _agreed(a.upper_floor_id, b.upper_floor_id)
    rise = _mean_rise(a, b)
    run = (a.run_m * _seen(a) + b.run_m * _seen(b)) / max(_seen(a) + _seen(b), 1)
    treads = _joined_treads(a.treads_xyz_m, b.treads_xyz_m, a.z_range_m[0], rise)
    bottom = a if a.bottom_entry_xyz_m is not None or b.bottom_entry_xyz_m is None else b
    top = max((b, a), key=lambda s: (s.top_entry_xyz_m is not None, s.z_range_m[1]))
    z_range = (min(a.z_range_m[0], b.z_range_m[0]), max(a.z_range_m[1], b.z_range_m[1]))
    n_treads = round((z_range[1] - z_range[0]) / rise) + 1
    z_lo, z_hi = (floor_z.get(f) if f is not None else None for f in (lower, upper))
    if bottom.bottom_entry_xyz_m is not None and z_lo is not None:
        n_treads += max(0, round((z_range[0] - z_lo) / rise) - 1)  # end treads not seen
    if top.top_entry_xyz_m is not None and z_hi is not None:
        n_treads += max(0, round((z_hi - z_range[1]) / rise) - 1)
    cells = np.unique(np.vstack([a.cells_ij, b.cells_ij]), axis=0)
    corners = np.vstack([a.footprint_xy_m, b.footprint_xy_m])
    footprint = corners[ConvexHull(corners).vertices]  # counter-clockwise in 2-D
    regularity = min(_regularity(s, z_lo, z_hi) for s in (a, b))
    confidence = _coverage(len(treads) if treads is not None else n_treads, rise, z_lo, z_hi) * regularity
    return dataclasses.replace(
        a, lower_floor_id=lower, upper_floor_id=upper, footprint_xy_m=footprint, cells_ij=cells,
        bottom_entry_xyz_m=bottom.bottom_entry_xyz_m, bottom_yaw_rad=bottom.bottom_yaw_rad,
        top_entry_xyz_m=top.top_entry_xyz_m, top_yaw_rad=top.top_yaw_rad, rise_m=rise, run_m=run,
        n_treads=n_treads, z_range_m=z_range, confidence=confidence, treads_xyz_m=treads)


def _joined_treads(a: NDArray[np.float64] | None, b: NDArray[np.float64] | None, z0_m: float,
                   rise_m: float) -> NDArray[np.float64] | None:
    """Both parts' tread centres, lowest first; a tread both saw (one level) once, at the mean of the two."""
    parts = [t for t in (a, b) if t is not None and len(t)]
    if not parts:
        return None
    centres = np.vstack(parts)
    level = np.round((centres[:, 2] - z0_m) / rise_m).astype(np.int64)
    levels, inverse = np.unique(level, return_inverse=True)
    sums = np.zeros((levels.size, 3))
    np.add.at(sums, inverse, centres)
    return sums / np.bincount(inverse, minlength=levels.size)[:, None]


def _coverage(n_seen: int, rise_m: float, lower_z: float | None, upper_z: float | None) -> float:
    """Seen treads over those the floors ask for (`detect_stairs`' confidence before regularity)."""
    expected = (upper_z - lower_z) / rise_m - 1.0 if lower_z is not None and upper_z is not None else n_seen
    return min(1.0, n_seen / max(expected, 1.0))


def _regularity(stair: StairDetection, lower_z: float | None, upper_z: float | None) -> float:
    """A detection's confidence with its coverage taken out: how regular its risers were."""
    coverage = _coverage(_seen(stair), stair.rise_m, lower_z, upper_z)
    return min(1.0, stair.confidence / max(coverage, 1e-9))
