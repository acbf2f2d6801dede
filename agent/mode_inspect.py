"""INSPECT (beyond the paper): walk to the edge of a hole in the floor and look down into it.

A staircase going down shows no tread to a level camera, only rays that pass through the
floor (`FloorLayers.drops`). The agent walks to the hole's near edge, faces it, looks down
30°, sweeps one turn either side and looks up; the stair detector then sees the treads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from aerrnav.agent.aerr_config import InspectConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import Handoff
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.stair_search import StairSearch
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.planning.frontiers import explored_window
from numpy.typing import NDArray

SWEEP = (Action.TURN_LEFT, Action.TURN_RIGHT, Action.TURN_RIGHT, Action.TURN_LEFT)  # one turn either side and back


def tilted_look(ctx: StepContext, toward_xy: tuple[float, float], turn_deg: float) -> list[Action]:
    """Turn to face `toward_xy`, LOOK_DOWN, sweep one turn either side, LOOK_UP."""
    bearing = ctx.bearing_rad(toward_xy)
    turns = round(abs(bearing) / math.radians(turn_deg))
    turn = Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT
    return [turn] * turns + [Action.LOOK_DOWN, *SWEEP, Action.LOOK_UP]


class HoleFinder:
    """Holes in the floor not looked into yet (stairwells seen from above)."""

    def __init__(self, config: InspectConfig, ledger: FloorLedger, stairs: StairSearch) -> None:
        self.config, self.ledger, self.stairs = config, ledger, stairs

    def hole_to_inspect(self, ctx: StepContext) -> tuple[float, float] | None:
        """The nearest hole (centroid, world xy m) of at least `min_drop_area_m2` not inspected and
        with no known staircase down near it; None if none (or INSPECT is off)."""
        layers, floor = ctx.layers, ctx.floor_id
        if not self.config.enabled or layers is None or floor is None:
            return None
        drops = layers.drops
        if floor in self.ledger.inspected_cells:
            drops = drops & ~self.ledger.inspected_cells[floor]
        window = explored_window(drops, margin=1)  # the holes' bounding box: labelling it is cheap
        if window is None:
            return None
        i0, i1, j0, j1 = window
        n, _, stats, centroids = cv2.connectedComponentsWithStats(drops[i0:i1, j0:j1].astype(np.uint8), connectivity=8)
        big = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] * layers.frame.cell_m**2 >= self.config.min_drop_area_m2]
        xy = [layers.frame.xy_from_ij(i0 + float(centroids[k, 1]), j0 + float(centroids[k, 0])) for k in big]  # (col, row)
        xy = [p for p in xy if not self.stairs.down_stairs_near(floor, (float(p[0]), float(p[1])))]
        if not xy:
            return None
        best = min(xy, key=lambda p: math.dist(p, ctx.xy))
        return float(best[0]), float(best[1])

    def mark_inspected(self, layers: FloorLayers, floor_id: int, hole_xy: tuple[float, float]) -> None:
        """The hole's drop cells (within 2 × `inspected_radius_m` of it), grown by `inspected_radius_m`,
        are not inspected again."""
        r = max(1, round(self.config.inspected_radius_m / layers.frame.cell_m))
        ci, cj, _ = layers.frame.ij_from_xy(np.array([hole_xy]))
        hole = np.zeros(layers.frame.shape, np.uint8)
        cv2.circle(hole, (int(cj[0]), int(ci[0])), 2 * r, 1, -1)  # cv2 points are (col, row)
        hole &= layers.drops.astype(np.uint8)
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        self.ledger.mark_inspected(floor_id, cv2.dilate(hole, kernel).astype(bool))


@dataclass
class InspectState:
    hole_xy: tuple[float, float] | None = None
    queued: list[Action] = field(default_factory=list)
    steps: int = 0
    spots: list[tuple[float, float]] = field(default_factory=list)  # where it looked from, or could not reach
    looked: bool = False  # a look was just taken
    unreachable: int = 0
    given_up: bool = False


class InspectMode:
    """Look into the hole `Handoff.hole_xy` from up to `looks` spots, until a staircase down is known."""

    def __init__(self, config: InspectConfig, targets: TargetMemory, motion: Motion, stairs: StairSearch,
                 holes: HoleFinder, handoff: Handoff, turn_deg: float) -> None:
        self.config, self.targets, self.motion, self.stairs = config, targets, motion, stairs
        self.holes, self.handoff, self.turn_deg = holes, handoff, turn_deg
        self.state = InspectState()

    def enter(self, ctx: StepContext) -> None:
        self.state = InspectState(hole_xy=self.handoff.hole_xy)

    def give_up(self, ctx: StepContext) -> None:
        self.state.given_up = True

    def step(self, ctx: StepContext) -> Act:
        s, c = self.state, self.config
        if self.targets.confirmed(ctx.floor_id):
            return emit(Event.TARGET_CONFIRMED)
        assert s.hole_xy is not None
        s.steps += 1
        if s.queued:
            return act(s.queued.pop(0))
        if ctx.observation.pose.pitch_rad < -1e-3:  # the sweep is over
            return act(Action.LOOK_UP)
        if s.looked:
            s.looked = False
            if self.stairs.down_stairs_near(ctx.floor_id, s.hole_xy) or len(s.spots) >= c.looks:
                return self._done(ctx)
        if s.steps >= c.max_steps or s.given_up or ctx.layers is None:
            return self._done(ctx)
        goal = self._edge_goal(ctx.layers, ctx.xy)
        if goal is None:
            return self._done(ctx)
        return self._approach_and_look(ctx, goal)

    def _edge_goal(self, layers: FloorLayers, xy: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The hole's cell nearest the agent, away from the spots already looked from."""
        s, c = self.state, self.config
        drop_ij = np.argwhere(layers.drops)
        drop_xy = layers.frame.xy_from_ij(drop_ij[:, 0], drop_ij[:, 1]).reshape(-1, 2)
        keep = np.linalg.norm(drop_xy - np.array(s.hole_xy), axis=1) <= 2 * c.inspected_radius_m
        for spot in s.spots:
            keep &= np.linalg.norm(drop_xy - np.array(spot), axis=1) > c.inspected_radius_m
        if not keep.any():
            return None
        near_hole = drop_xy[keep]
        return near_hole[int(np.argmin(np.linalg.norm(near_hole - xy, axis=1)))]

    def _approach_and_look(self, ctx: StepContext, goal: NDArray[np.float64]) -> Act:
        """Walk to within `distance_m` of the edge (closer ground may be a flight's top treads, which
        the map cannot tell from the floor), face it and look down; an edge with no way there is
        skipped, and a second such edge ends the inspection."""
        s, c = self.state, self.config
        if math.dist(ctx.xy, goal) > c.distance_m:
            move = self.motion.move_to(ctx, goal, allow_unknown=False)
            if move.gave_up:
                self.give_up(ctx)
            if move.action is not None:
                return act(move.action)
            if math.dist(ctx.xy, goal) > c.distance_m + 0.5:
                s.spots.append((float(goal[0]), float(goal[1])))
                s.unreachable += 1
                if s.unreachable >= 2:
                    return self._done(ctx)
                return act(Action.TURN_LEFT)
        bearing = ctx.bearing_rad(goal)
        if abs(bearing) > 0.5 * math.radians(self.turn_deg):
            return act(Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT)
        s.queued = list(SWEEP)
        s.spots.append((float(ctx.xy[0]), float(ctx.xy[1])))
        s.looked = True
        return act(Action.LOOK_DOWN)

    def _done(self, ctx: StepContext) -> Act:
        s = self.state
        if ctx.layers is not None and ctx.floor_id is not None and s.hole_xy is not None:
            self.holes.mark_inspected(ctx.layers, ctx.floor_id, s.hole_xy)
        s.hole_xy = self.handoff.hole_xy = None
        return emit(Event.INSPECTED)
