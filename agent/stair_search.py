"""What the agent knows of the ways off its floor: mapped stairs, stair sightings, railings, holes.

Reads the mapper's staircases, the stair sightings and the floor ledger; decides nothing on
its own (the modes do). Positions are world xy (m).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import cv2
import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.stair_sightings import Sighting, StairSightings
from aerrnav.agent.step_context import StepContext
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.mapping3d.stairs import StairDetection
from numpy.typing import NDArray


class StairSearch:
    """The stairs to try from a floor, and the cues of stairs not mapped yet."""

    def __init__(self, config: AerrConfig, mapper: Mapper, ledger: FloorLedger, sightings: StairSightings) -> None:
        self.config, self.mapper, self.ledger, self.sightings = config, mapper, ledger, sightings

    def stairs_to_try(self, ctx: StepContext, finish_left_floors: bool = False) -> list[StairDetection]:
        """Stairs leaving this floor toward a floor not explored yet (or unknown), nearest entry first.

        A floor left on the floor budget counts only with `finish_left_floors` (this floor is
        exhausted): the agent goes back to finish it, and never shuttles between two floors on
        their budgets."""
        floor, ledger = ctx.floor_id, self.ledger
        if floor is None:
            return []
        skip = ledger.explored if finish_left_floors else ledger.explored | ledger.left_early
        out = []
        for stair in self.mapper.stairs_from(floor):
            other = stair.upper_floor_id if stair.lower_floor_id == floor else stair.lower_floor_id
            if other in skip or ledger.stairs_failed_near(stair.center_xy_m):
                continue
            out.append(stair)
        return sorted(out, key=lambda st: math.dist(ctx.xy, st.entry_from(floor)[:2]))

    def stair_at(self, floor_id: int | None, xy: tuple[float, float]) -> StairDetection | None:
        """The mapped staircase of the floor whose centre lies within 1.5 m of `xy`, if any."""
        if floor_id is None:
            return None
        near = [st for st in self.mapper.stairs_from(floor_id) if math.dist(st.center_xy_m, xy) < 1.5]
        return near[0] if near else None

    def known_flight_xy(self, floor_id: int) -> list[tuple[float, float]]:
        """Points of this floor's mapped flights (treads, corners, centre) and of failed stairs."""
        known: list[tuple[float, float]] = list(self.ledger.failed_stairs)
        for st in self.mapper.stairs_from(floor_id):
            known += [(float(p[0]), float(p[1])) for p in st.footprint_xy_m]
            known.append((float(st.center_xy_m[0]), float(st.center_xy_m[1])))
            if st.treads_xyz_m is not None:
                known += [(float(p[0]), float(p[1])) for p in st.treads_xyz_m[:, :2]]
        return known

    def sightings_on(self) -> bool:
        return self.config.use_reminiscing and self.config.reminisce.stair_sightings

    def stair_sighting(self, floor_id: int | None) -> Sighting | None:
        """Where stairs were detected on this floor but no staircase is mapped or was tried."""
        if not self.sightings_on() or floor_id is None:
            return None
        return self.sightings.goal(floor_id, self.known_flight_xy(floor_id))

    def sighting_frontier(self, ctx: StepContext, frontiers_xy: Callable[[], NDArray[np.float64]],
                          visited_xy: list[tuple[float, float]]) -> tuple[float, float] | None:
        """The frontier nearest the agent on the edge of a stairwell: unknown cells joined to a stair
        sighting of this floor within `sighting_frontier_radius_m` of it; not within 1 m of a visited
        one. `frontiers_xy` gives the floor's frontiers (N, 2), asked for only when the floor has
        sightings. None if none (`ReminisceConfig.sighting_frontiers`)."""
        c, layers = self.config.reminisce, ctx.layers
        if not (self.sightings_on() and c.sighting_frontiers) or ctx.floor_id is None or layers is None:
            return None
        cells = self.sightings.cells_xy(ctx.floor_id)
        if not len(cells):
            return None
        xy = np.asarray(frontiers_xy(), float).reshape(-1, 2)
        if not len(xy):
            return None
        well = stairwell_mask(layers, cells, c.sighting_frontier_radius_m)
        i, j, inside = layers.frame.ij_from_xy(xy)
        shape = layers.frame.shape
        ok = inside & well[np.clip(i, 0, shape[0] - 1), np.clip(j, 0, shape[1] - 1)]
        ok &= np.array([all(math.dist(p, v) > 1.0 for v in visited_xy) for p in xy.tolist()], bool)
        if not ok.any():
            return None
        k = int(np.flatnonzero(ok)[np.argmin(np.hypot(*(xy[ok] - ctx.xy).T))])
        return float(xy[k, 0]), float(xy[k, 1])

    def railing_cells(self, ctx: StepContext) -> NDArray[np.float64] | None:
        """Railing cells (N, 2) to explore beside (`ExploreConfig.railing_focus`): the floor budget is
        spent, no flight to another floor or stair sighting is known here, and a railing not of a
        mapped flight was seen. None when that does not hold, or after `railing_focus_max_choices`
        such choices on the floor."""
        c, floor, ledger = self.config.explore, ctx.floor_id, self.ledger
        if not (self.sightings_on() and c.railing_focus) or floor is None or c.floor_budget_steps <= 0:
            return None
        if (ledger.explore_steps.get(floor, 0) < c.floor_budget_steps or ledger.finished_or_left(floor)
                or ledger.railing_focus_choices.get(floor, 0) >= c.railing_focus_max_choices):
            return None
        if self.stairs_to_try(ctx):
            return None
        known = self.known_flight_xy(floor)
        if self.sightings.goal(floor, known) is not None:  # `stair_sighting`, its points computed once
            return None
        rails = self.sightings.railing_xy(floor, known)
        return rails if len(rails) else None

    def down_stairs_near(self, floor_id: int | None, xy: tuple[float, float], radius_m: float = 3.0) -> bool:
        """A staircase going down from this floor is known within `radius_m`: one mapped, or the one
        the agent came up by."""
        if floor_id is None:
            return False
        came_up = self.ledger.came_up_at.get(floor_id)
        if came_up is not None and math.dist(came_up, xy) <= radius_m:
            return True
        return any(st.direction_from(floor_id) == "down" and math.dist(st.center_xy_m, xy) <= radius_m
                   for st in self.mapper.stairs_from(floor_id))


def stairwell_mask(layers: FloorLayers, sighting_xy_m: NDArray[np.float64], radius_m: float,
                   reach_m: float = 3.0, edge_m: float = 0.3) -> NDArray[np.bool_]:
    """Cells (the layers' grid) on or within `edge_m` of a stairwell: the unknown cells (not explored, no
    obstacle) within `reach_m` of the (N, 2) stair sightings, 8-connected to one within `radius_m` of
    them. A flight seen side-on leaves its stairwell unknown; its foot is on that region's edge."""
    frame, shape = layers.frame, layers.frame.shape
    i, j, inside = frame.ij_from_xy(sighting_xy_m)
    mask = np.zeros(shape, bool)
    if not inside.any():
        return mask
    reach = round(reach_m / frame.cell_m)
    i0, i1 = max(0, int(i[inside].min()) - reach), min(shape[0], int(i[inside].max()) + reach + 1)
    j0, j1 = max(0, int(j[inside].min()) - reach), min(shape[1], int(j[inside].max()) + reach + 1)
    seeds = np.full((i1 - i0, j1 - j0), 255, np.uint8)
    seeds[i[inside] - i0, j[inside] - j0] = 0
    dist_m = cv2.distanceTransform(seeds, cv2.DIST_L2, 5) * frame.cell_m
    window = (slice(i0, i1), slice(j0, j1))
    unknown = ~layers.explored[window] & (layers.obstacle_counts[window] < layers.config.min_obstacle_points)
    _, labels = cv2.connectedComponents((unknown & (dist_m <= reach_m)).astype(np.uint8), connectivity=8)
    touching = np.unique(labels[unknown & (dist_m <= radius_m)])
    well = np.isin(labels, touching[touching > 0])
    k = 2 * round(edge_m / frame.cell_m) + 1
    mask[window] = cv2.dilate(well.astype(np.uint8), np.ones((k, k), np.uint8)) > 0
    return mask


def on_stairs(ctx: StepContext) -> bool:
    """Whether the agent stands on a painted stair cell, or its feet are off its floor's height."""
    layers = ctx.layers
    if layers is None:
        return False
    i, j, inside = layers.frame.ij_from_xy(ctx.xy[None])
    off_floor = abs(ctx.foot_z_m - layers.z_m) > 0.1
    return bool(inside[0] and layers.stairs[i[0], j[0]]) or off_floor
