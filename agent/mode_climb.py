"""CLIMB (paper Sec. 3.6, floor change): follow a staircase's tread line to the next floor.

The line runs from the entry on this floor through the tread centres seen (lowest first when
going up) to the far entry, or past the last tread where that is not mapped. Going down, the
camera looks down first. The climb ends on the new floor's level at the line's end.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.agent.climb_config import ClimbConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import Handoff
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.mapper import Mapper
from aerrnav.mapping3d.stairs import StairDetection
from numpy.typing import NDArray

AIM_OFFSETS_M = (0.0, 0.15, -0.15, 0.3, -0.3, 0.45, -0.45)  # sideways aim shifts, one more per blocked step


@dataclass
class ClimbState:
    stair: StairDetection | None = None
    from_floor: int | None = None
    steps: int = 0
    pitch: int = 0  # camera tilt in LOOK steps (< 0 down)
    bumps: int = 0  # blocked steps on the flight
    level_steps: int = 0  # steps in a row on the new floor's level
    scan_turns_left: int = 0  # turns left of a landing scan
    best_z_m: float | None = None  # the foot height furthest along the climb so far (m)
    progress_step: int = 0  # the climb step it was reached at
    scanned_z_m: list[float] = field(default_factory=list)  # foot heights (m) a landing scan was made at
    at_foot: bool = False  # the line's entry reached, or no path there (`ClimbConfig.walk_to_foot`)


def last_run_axis(treads_xy: NDArray[np.float64], run_treads: int,
                  landing_move_m: float = 0.6) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The line's last straight run, from up to `run_treads` treads back (not across a landing) to the
    last: (the last tread projected onto the principal axis of the run's other treads, the axis' unit
    direction). The last tread mapped is the likeliest seen in part, its centre off the flight's axis:
    the direction between the last two centres can point into a side wall."""
    first = len(treads_xy) - 1
    while (first > 0 and len(treads_xy) - 1 - first < max(1, run_treads)
           and math.dist(treads_xy[first - 1], treads_xy[first]) <= landing_move_m):
        first -= 1
    run = treads_xy[min(first, len(treads_xy) - 2):]
    basis = run[:-1] if len(run) >= 3 else run  # the last tread, the likeliest seen in part, left out
    centre = basis.mean(axis=0)
    direction = np.linalg.svd(basis - centre)[2][0]
    if float(np.dot(direction, run[-1] - run[0])) < 0:
        direction = -direction
    return centre + direction * float(np.dot(run[-1] - centre, direction)), direction


def climb_line(stair: StairDetection, going_up: bool, overshoot_m: float, run_treads: int = 1) -> NDArray[np.float64]:
    """World xy points to walk through: entry, tread centres, the far entry or past the far end (in the
    axis of the last `run_treads` treads, `ClimbConfig.run_direction_treads`)."""
    treads = stair.treads_xyz_m[:, :2] if stair.treads_xyz_m is not None else stair.footprint_xy_m.mean(axis=0)[None]
    start = stair.bottom_entry_xyz_m if going_up else stair.top_entry_xyz_m
    end = stair.top_entry_xyz_m if going_up else stair.bottom_entry_xyz_m
    pts = treads if going_up else treads[::-1]
    line = [np.array(start[:2])] if start is not None else []
    line += list(pts)
    if end is not None:
        line.append(np.array(end[:2]))
    else:
        if len(pts) >= 2:
            last, direction = last_run_axis(pts, run_treads)
        else:
            last, direction = pts[-1], np.array([math.cos(stair.top_yaw_rad), math.sin(stair.top_yaw_rad)])
        line.append(last + direction * (overshoot_m + stair.run_m))
    return np.array(line)


def aim_point(line: NDArray[np.float64], xy: NDArray[np.float64], arrived: bool, offset_m: float) -> NDArray[np.float64]:
    """Where to head on the line: the first point ahead of the agent (never a passed one); past the
    line's end but not on the new floor (treads mapped part way up), on in the flight's direction;
    on the new floor, its end. Shifted `offset_m` sideways (left positive): seen from one side,
    treads give a line off the flight's centre."""
    d = np.linalg.norm(line - xy, axis=1)
    k = int(np.argmin(d))
    passed = k + 1 < len(line) and float(np.dot(xy - line[k], line[k + 1] - line[k])) > 0
    aim = line[min(k + 1, len(line) - 1)] if d[k] < 0.35 or passed else line[k]
    if arrived and math.dist(xy, line[-1]) > 0.4:
        aim = line[-1]
    elif (not arrived and k == len(line) - 1 and len(line) >= 2
          and (d[k] < 0.35 or float(np.dot(xy - line[-1], line[-1] - line[-2])) > 0)):
        ahead = line[-1] - line[-2]
        aim = xy + ahead / max(float(np.linalg.norm(ahead)), 1e-9)
    along = line[min(k + 1, len(line) - 1)] - line[max(k - 1, 0)]
    along = along / max(float(np.linalg.norm(along)), 1e-9)
    return aim + offset_m * np.array([-along[1], along[0]])


class ClimbMode:
    """Climbs `Handoff.climb`; NEW_FLOOR on arrival, CLIMB_FAILED after `max_steps` without progress."""

    def __init__(self, config: ClimbConfig, mapper: Mapper, ledger: FloorLedger, motion: Motion, handoff: Handoff,
                 turn_deg: float) -> None:
        self.config, self.mapper, self.ledger, self.motion = config, mapper, ledger, motion
        self.handoff, self.turn_deg = handoff, turn_deg
        self.state = ClimbState()

    def enter(self, ctx: StepContext) -> None:
        order = self.handoff.climb
        assert order is not None, "CLIMB entered without a staircase"
        self.state = ClimbState(order.stair, order.from_floor)

    def give_up(self, ctx: StepContext) -> None:
        """Nothing to give up: CLIMB handles contact itself and ends on its step count."""

    def _arrived(self, ctx: StepContext) -> bool:
        floor = ctx.floor_id
        return (floor is not None and floor != self.state.from_floor
                and abs(ctx.foot_z_m - self.mapper.floor_registry.get(floor).z_m) < 0.1)

    def _out_of_steps(self, ctx: StepContext, going_up: bool) -> bool:
        """`max_steps` without a new height reached (by 0.05 m), or `max_total_steps` in all."""
        s, c = self.state, self.config
        z = ctx.foot_z_m if going_up else -ctx.foot_z_m
        if s.best_z_m is None or z > s.best_z_m + 0.05:
            s.best_z_m, s.progress_step = z, s.steps
        return s.steps - s.progress_step > c.max_steps or s.steps > c.max_total_steps

    def _tread_beyond(self, ctx: StepContext, going_up: bool) -> bool:
        """Whether a mapped tread lies over half a rise beyond the agent's feet, in the climb's direction."""
        stair = self.state.stair
        assert stair is not None
        z = stair.treads_xyz_m[:, 2] if stair.treads_xyz_m is not None else np.array(stair.z_range_m)
        margin = 0.5 * stair.rise_m
        return bool((z > ctx.foot_z_m + margin).any() if going_up else (z < ctx.foot_z_m - margin).any())

    def _start_landing_scan(self, ctx: StepContext, going_up: bool) -> None:
        """`ClimbConfig.landing_scan`: blocked with no tread mapped beyond the agent, once per height."""
        s, c = self.state, self.config
        if (c.landing_scan and not self._tread_beyond(ctx, going_up)
                and all(abs(z - ctx.foot_z_m) > 0.05 for z in s.scanned_z_m)):
            s.scanned_z_m.append(ctx.foot_z_m)
            s.scan_turns_left = c.landing_scan_turns

    def _refined_flight(self, ctx: StepContext, stair: StairDetection) -> StairDetection:
        """The mapped staircase standing for `stair` now: with `follow_refined_flight`, the one of the
        floor left with a tread nearest the agent's feet (within `refined_flight_reach_m`); else, or with
        none, the first whose centre is within 1.5 m of `stair`'s (`stair` itself when none is)."""
        c, feet = self.config, np.array([ctx.xy[0], ctx.xy[1], ctx.foot_z_m])
        if c.follow_refined_flight:
            gaps = [(float(np.linalg.norm(st.treads_xyz_m - feet, axis=1).min()), k)
                    for k, st in enumerate(self.mapper.stairs)
                    if st.treads_xyz_m is not None and len(st.treads_xyz_m)
                    and self.state.from_floor in (st.lower_floor_id, st.upper_floor_id)]
            if gaps and (best := min(gaps))[0] <= c.refined_flight_reach_m:
                return self.mapper.stairs[best[1]]
        fresh = [st for st in self.mapper.stairs if math.dist(st.center_xy_m, stair.center_xy_m) < 1.5]
        return fresh[0] if fresh else stair

    def _walk_to_foot(self, ctx: StepContext, line: NDArray[np.float64]) -> Action | None:
        """`ClimbConfig.walk_to_foot`: one step of a path (off the flight) to the line's entry while the
        agent is on the floor it leaves and not there yet; None once there (or with no path)."""
        s, c = self.state, self.config
        if not c.walk_to_foot or s.at_foot or s.from_floor is None or ctx.floor_id != s.from_floor:
            return None
        level_m = self.mapper.floor_registry.get(s.from_floor).z_m
        if abs(ctx.foot_z_m - level_m) > 0.1 or math.dist(ctx.xy, line[0]) <= c.foot_reach_m:
            s.at_foot = True
            return None
        move = self.motion.move_to(ctx, line[0], stairs=False)
        if move.action is None:
            s.at_foot = True
        return move.action

    def step(self, ctx: StepContext) -> Act:
        s, c = self.state, self.config
        assert s.stair is not None
        s.steps += 1
        arrived = self._arrived(ctx)
        s.stair = self._refined_flight(ctx, s.stair)  # the map refines the flight while the agent climbs
        going_up = s.from_floor == s.stair.lower_floor_id
        line = climb_line(s.stair, going_up, c.overshoot_m, c.run_direction_treads)
        s.level_steps = s.level_steps + 1 if arrived else 0
        if arrived and (math.dist(ctx.xy, line[-1]) <= 0.4 or s.level_steps > c.level_max_steps):
            if s.pitch != 0:
                s.pitch += 1
                return act(Action.LOOK_UP)
            if going_up and ctx.floor_id is not None:  # the hole it came up through is no new stairwell
                self.ledger.came_up_at[ctx.floor_id] = (float(ctx.xy[0]), float(ctx.xy[1]))
            return emit(Event.NEW_FLOOR)
        if not going_up and s.pitch == 0 and s.steps == 1:
            s.pitch = -1
            return act(Action.LOOK_DOWN)
        if self._out_of_steps(ctx, going_up):
            if s.pitch < 0:
                s.pitch += 1
                return act(Action.LOOK_UP)
            self.ledger.failed_stairs.append((float(s.stair.center_xy_m[0]), float(s.stair.center_xy_m[1])))
            return emit(Event.CLIMB_FAILED)
        if s.steps == 1:
            s.bumps = 0
        elif ctx.observation.collided and self.motion.last_action() == Action.MOVE_FORWARD:
            s.bumps += 1
            self._start_landing_scan(ctx, going_up)
        if s.scan_turns_left > 0:
            if not self._tread_beyond(ctx, going_up):
                s.scan_turns_left -= 1
                return act(Action.TURN_LEFT)
            s.scan_turns_left = 0
        if (foot := self._walk_to_foot(ctx, line)) is not None:
            return act(foot)
        aim = aim_point(line, ctx.xy, arrived, AIM_OFFSETS_M[s.bumps % len(AIM_OFFSETS_M)])
        bearing = ctx.bearing_rad(aim)
        if abs(bearing) > 0.5 * math.radians(self.turn_deg):
            return act(Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT)
        return act(Action.MOVE_FORWARD)
