"""Locomotion shared by the modes: path planning and following, bumps, side-steps, refused passages.

A mode asks `Motion.move_to` for one action toward a point on the current floor. Motion
keeps what locomotion learns in an episode (the path in use, contact points, passages the
follower refused, bumps around one spot, the actions taken and positions visited) and says
when the goal should be given up (`Move.gave_up`): the map cannot see what blocks it.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import cv2
import numpy as np
from aerrnav.agent.aerr_config import MotionConfig
from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.planning.follower import WaypointFollower
from aerrnav.planning.paths import free_run_m, path_length_m, shortest_path, traversable_mask
from aerrnav.planning.recovery import is_stuck
from numpy.typing import NDArray

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Move:
    """One step of locomotion: the action (None: reached, or no path) and whether the goal is given up."""

    action: Action | None
    gave_up: bool = False


@dataclass
class PathInUse:
    """A planned path (world xy, m), its goal, its mask kind and the step it was planned at."""

    path_xy: NDArray[np.float64]
    goal_xy: tuple[float, float]
    allow_unknown: bool
    step: int


@dataclass
class MotionState:
    """What locomotion remembers within an episode."""

    actions: list[Action] = field(default_factory=list)  # every action taken, in order
    trail_xy: list[tuple[float, float]] = field(default_factory=list)  # positions since the trail restarted (m)
    path: PathInUse | None = None
    side_steps: list[Action] = field(default_factory=list)  # queued after a bump
    bumps: int = 0
    bump_xy: tuple[float, float] | None = None  # where the current count of bumps began (m)
    bumped_headings: set[int] = field(default_factory=set)  # heading indices (turn steps) that bumped here
    contacts_cleared: int = 0  # times the bump contacts were forgotten for want of any path
    pinches: dict[int, list[tuple[float, float]]] = field(default_factory=dict)  # floor -> refused passages (m)
    pinch_masks: dict[int, tuple[int, NDArray[np.bool_]]] = field(default_factory=dict)  # floor -> (drawn, cells)


class Motion:
    """Path following with the body's radius, bump handling and side-steps (one per episode)."""

    def __init__(self, config: MotionConfig, follower: WaypointFollower, body: AgentBody) -> None:
        self.config, self.follower, self.body = config, follower, body
        self.state = MotionState()

    # -- what happened -----------------------------------------------------------------------
    def note_position(self, xy: NDArray[np.float64]) -> None:
        self.state.trail_xy.append((float(xy[0]), float(xy[1])))

    def note_action(self, action: Action) -> None:
        self.state.actions.append(action)

    def restart_trail(self) -> None:
        """The stuck test starts over from here (a new goal)."""
        self.state.trail_xy = self.state.trail_xy[-1:]

    def last_action(self) -> Action | None:
        return self.state.actions[-1] if self.state.actions else None

    def stuck(self, n_rec: int, d_rec_m: float) -> bool:
        """The paper's test (mean of the last N_rec positions vs the latest closer than D_rec), counted
        only while the agent mostly tried to move: turning in place to re-aim is not being stuck."""
        trying = sum(a == Action.MOVE_FORWARD for a in self.state.actions[-n_rec:]) >= n_rec // 2
        trail = self.state.trail_xy
        return len(trail) >= n_rec and trying and is_stuck(np.array(trail), n_rec, d_rec_m)

    def turning_in_place(self) -> bool:
        """The last `turning_window_steps` actions are turns that cancel out (left and right), no move."""
        window = self.config.turning_window_steps
        recent = self.state.actions[-window:]
        if len(recent) < window or any(a not in (Action.TURN_LEFT, Action.TURN_RIGHT) for a in recent):
            return False
        return abs(sum(1 if a == Action.TURN_LEFT else -1 for a in recent)) <= 2

    # -- before a mode acts --------------------------------------------------------------------
    def after_step(self, ctx: StepContext, side_steps: bool) -> bool:
        """Read the last step's outcome: a blocked forward step marks the contact point (one cell at
        the body's front: paths keep a radius from it, a doorway stays open) and, in a mode that
        side-steps (`side_steps`), queues a side-step toward the freest heading; so do turns that
        cancel out. Returns whether the current goal is to be given up."""
        s, obs, layers = self.state, ctx.observation, ctx.layers
        forward = self.last_action() == Action.MOVE_FORWARD
        if forward and not obs.collided:
            s.bumped_headings.clear()
            if s.bump_xy is None or math.dist(s.bump_xy, ctx.xy) > self.config.bump_area_m:
                s.bumps, s.bump_xy = 0, None  # away from where the bumps began: a new count
        gave_up = False
        if forward and obs.collided and layers is not None and side_steps:
            ahead = self.body.radius_m + 0.5 * layers.frame.cell_m
            layers.add_contact(ctx.xy + ahead * np.array([math.cos(ctx.yaw), math.sin(ctx.yaw)]))
            gave_up = self.begin_side_step(ctx)
        if side_steps and not s.side_steps and self.turning_in_place():
            # Turns that cancel out with no step forward: the goal cannot be approached from here.
            self.begin_side_step(ctx)
            gave_up = True
        return gave_up

    def next_side_step(self) -> Action | None:
        return self.state.side_steps.pop(0) if self.state.side_steps else None

    # -- moving --------------------------------------------------------------------------------
    def move_to(self, ctx: StepContext, goal_xy: NDArray[np.float64], allow_unknown: bool = True,
                stairs: bool = False, keep_side_steps: bool = True) -> Move:
        """One action toward a point on the current floor (action None when reached or no path).

        stairs: paths may cross a flight's cells (on the way to a staircase or up it);
        keep_side_steps: a side-step after a refused path stays queued (False: one turn at a
        time, for a mode that watches its own progress)."""
        layers = ctx.layers
        if layers is None:
            return Move(None)
        path = self._plan(ctx, layers, goal_xy, allow_unknown, stairs)
        if path is None:
            return Move(None)
        # The follower sweeps the agent's radius itself: give it the raw obstacles (not the inflated ones).
        blocked = self.follower_obstacles(layers, ctx.xy, stairs)
        decision = self.follower.step(blocked, layers.frame, ctx.xy, ctx.yaw, path)
        if decision.status == "reached":
            return Move(None)
        if decision.action is None:
            # Blocked: the path hugs an obstacle closer than the follower's clearance (often along an
            # unknown side of a seen obstacle). Remember the passage refused, plan again with that
            # clearance; failing that, side-step toward the freest heading (counted as a bump).
            wide = self._refused(ctx, layers, path, goal_xy, allow_unknown, stairs)
            if wide is not None:
                decision = self.follower.step(blocked, layers.frame, ctx.xy, ctx.yaw, wide)
                if decision.status == "reached":
                    return Move(None)
        if decision.action is None:
            gave_up = self.begin_side_step(ctx)
            first = self.state.side_steps.pop(0)
            if not keep_side_steps:
                self.state.side_steps.clear()
            return Move(first, gave_up)
        return Move(decision.action)

    def _plan(self, ctx: StepContext, layers: FloorLayers, goal_xy: NDArray[np.float64], allow_unknown: bool,
              stairs: bool) -> NDArray[np.float64] | None:
        """The path in use while fresh, else a new one: around refused passages if another way exists;
        with no path at all, once more without the bump contacts (they can seal the doorway the
        agent stands in; a real obstacle is bumped, and marked, again)."""
        snap = self.config.snap_m
        traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=stairs)
        unpinched = self._without_pinches(ctx, layers, traversable)
        path = self._path_in_use(ctx, unpinched, goal_xy, allow_unknown)
        if path is not None:
            return path
        path = shortest_path(unpinched, layers.frame, ctx.xy, goal_xy, snap_m=snap)
        if path is None and unpinched is not traversable:  # a refused passage is the only way: try it
            path = shortest_path(traversable, layers.frame, ctx.xy, goal_xy, snap_m=snap)
        if path is None and layers.contact_counts:
            log.info("step %d: no path; %d contact cells cleared", ctx.step, layers.clear_contacts())
            self.state.contacts_cleared += 1
            traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=stairs)
            path = shortest_path(traversable, layers.frame, ctx.xy, goal_xy, snap_m=snap)
        if path is not None and layers.contact_counts and self.config.contact_max_detour_m is not None:
            path = self._unless_contact_detour(ctx, layers, path, goal_xy, allow_unknown, stairs)
        self._keep(ctx, path, goal_xy, allow_unknown)
        return path

    def _unless_contact_detour(self, ctx: StepContext, layers: FloorLayers, path: NDArray[np.float64],
                               goal_xy: NDArray[np.float64], allow_unknown: bool, stairs: bool) -> NDArray[np.float64]:
        """`path`, or the path with the bump contacts cleared when `path` is longer by more than
        `contact_max_detour_m` (the contacts then stay cleared)."""
        limit = self.config.contact_max_detour_m
        assert limit is not None
        length = path_length_m(path)
        if length <= math.dist(ctx.xy, goal_xy) + limit:  # no detour that long is possible
            return path
        kept = dict(layers.contact_counts)
        layers.clear_contacts()
        free = self._without_pinches(ctx, layers, traversable_mask(layers, allow_unknown=allow_unknown, stairs=stairs))
        bare = shortest_path(free, layers.frame, ctx.xy, goal_xy, snap_m=self.config.snap_m)
        saved_m = length - path_length_m(bare) if bare is not None else 0.0
        if bare is not None and saved_m > limit:
            log.info("step %d: a %.1f m detour around %d contact cells; contacts cleared", ctx.step, saved_m, len(kept))
            self.state.contacts_cleared += 1
            return bare
        layers.restore_contacts(kept)
        return path

    def _keep(self, ctx: StepContext, path: NDArray[np.float64] | None, goal_xy: NDArray[np.float64],
              allow_unknown: bool) -> None:
        self.state.path = None if path is None else PathInUse(path, (float(goal_xy[0]), float(goal_xy[1])),
                                                              allow_unknown, ctx.step)

    def _refused(self, ctx: StepContext, layers: FloorLayers, path: NDArray[np.float64], goal_xy: NDArray[np.float64],
                 allow_unknown: bool, stairs: bool) -> NDArray[np.float64] | None:
        """The follower refused `path`: note the passage and plan with the follower's clearance."""
        margin = self.follower.config.clearance_margin_m + layers.frame.cell_m
        wide_mask = traversable_mask(layers, allow_unknown, margin_m=margin, stairs=stairs)
        if self.config.avoid_refused_passages:
            self._remember_pinch(ctx, layers, path, wide_mask)
        wide = shortest_path(wide_mask, layers.frame, ctx.xy, goal_xy, snap_m=self.config.snap_m)
        if wide is not None:
            self._keep(ctx, wide, goal_xy, allow_unknown)
        return wide

    def _path_in_use(self, ctx: StepContext, traversable: NDArray[np.bool_], goal_xy: NDArray[np.float64],
                     allow_unknown: bool) -> NDArray[np.float64] | None:
        """The last path to the same goal while it is fresh (`replan_every_steps`), the agent is still
        on it and its cells ahead are still traversable; else None (plan again)."""
        kept = self.state.path
        if (kept is None or kept.allow_unknown != allow_unknown or ctx.step - kept.step >= self.config.replan_every_steps
                or math.dist(kept.goal_xy, goal_xy) > 0.1):
            return None
        d = np.linalg.norm(kept.path_xy - ctx.xy, axis=1)
        k = int(np.argmin(d))
        if d[k] > 0.3:
            return None
        ahead = kept.path_xy[k:]
        i, j, inside = ctx.layers.frame.ij_from_xy(ahead)
        if not inside.all() or not traversable[i, j][1:].all():  # the cell under the agent may be inflated
            return None
        return ahead

    def follower_obstacles(self, layers: FloorLayers, xy: NDArray[np.float64], stairs: bool) -> NDArray[np.bool_]:
        """The cells the follower's swept disc must miss. Off the stairs a flight's cells count too, as
        in `traversable_mask` (pure pursuit cuts corners into a flight's first tread), but those
        within the body's reach of `xy`, so that an agent on the flight's edge can step off."""
        if stairs or not layers.stairs.any():
            return layers.blocked
        reach_cells = (self.body.radius_m + self.follower.config.clearance_margin_m) / layers.frame.cell_m + 1.0
        i, j, _ = layers.frame.ij_from_xy(np.asarray(xy, float).reshape(1, 2))
        flight = layers.stairs.copy()
        cv2.circle(flight.view(np.uint8), (int(j[0]), int(i[0])), math.ceil(reach_cells), 0, -1)
        return layers.blocked | flight

    def _remember_pinch(self, ctx: StepContext, layers: FloorLayers, path: NDArray[np.float64],
                        wide_mask: NDArray[np.bool_]) -> None:
        """Note where a refused path first leaves the follower's clearance (`wide_mask`), within
        `pinch_lookahead_m` ahead of the agent and past its own cell."""
        d = np.linalg.norm(path - ctx.xy, axis=1)
        ahead = path[(d > layers.frame.cell_m * 1.5) & (d <= self.config.pinch_lookahead_m)]
        if len(ahead) == 0:
            return
        i, j, inside = layers.frame.ij_from_xy(ahead)
        narrow = inside & ~wide_mask[np.clip(i, 0, layers.frame.shape[0] - 1), np.clip(j, 0, layers.frame.shape[1] - 1)]
        if narrow.any():
            xy = ahead[int(np.argmax(narrow))]
            pinches = self.state.pinches.setdefault(ctx.floor_id or 0, [])
            if not any(math.dist(xy, p) < layers.frame.cell_m for p in pinches):  # the same passage again
                pinches.append((float(xy[0]), float(xy[1])))

    def _without_pinches(self, ctx: StepContext, layers: FloorLayers, traversable: NDArray[np.bool_]) -> NDArray[np.bool_]:
        """`traversable` with a disc of `pinch_radius_m` cleared at each refused passage of the floor
        (the same array when there is none). The discs are drawn once, as passages are added."""
        floor = ctx.floor_id or 0
        pinches = self.state.pinches.get(floor)
        if not pinches:
            return traversable
        drawn, refused = self.state.pinch_masks.get(floor, (0, np.zeros(layers.frame.shape, bool)))
        if drawn < len(pinches):
            canvas = refused.astype(np.uint8)
            r = max(1, round(self.config.pinch_radius_m / layers.frame.cell_m))
            i, j, inside = layers.frame.ij_from_xy(np.array(pinches[drawn:]))
            for ii, jj in zip(i[inside], j[inside], strict=True):
                cv2.circle(canvas, (int(jj), int(ii)), r, 1, -1)  # cv2 points are (col, row)
            refused = canvas.astype(bool)
            self.state.pinch_masks[floor] = (len(pinches), refused)
        return traversable & ~refused

    # -- bumps ---------------------------------------------------------------------------------
    def begin_side_step(self, ctx: StepContext) -> bool:
        """Count a bump, queue the side-step for it and forget the path that led into it. Returns
        True when the bumps around one spot (`bump_area_m`; the side-steps' own moves do not end
        the count) exceed `max_bumps_per_goal`: the goal is to be given up."""
        s = self.state
        s.bumps += 1
        if s.bump_xy is None:
            s.bump_xy = (float(ctx.xy[0]), float(ctx.xy[1]))
        s.side_steps = self.side_step(ctx, s.bumps)
        s.path = None
        if s.bumps > self.config.max_bumps_per_goal:
            s.bumps, s.bump_xy = 0, None
            return True
        return False

    def side_step(self, ctx: StepContext, bumps: int) -> list[Action]:
        """Turn toward the freest heading not yet bumped at this spot and step.

        Headings are the turn grid (12 for 30° turns); the one that bumped is remembered until a
        step succeeds. Among the rest, the longest free run on the map (capped at 1 m) wins, the
        smaller turn on a tie, so a first bump side-steps by one turn and an agent wedged in a
        corner works through every heading instead of turning back and forth."""
        layers = ctx.layers
        assert layers is not None
        turn = math.radians(self.body.turn_angle_deg)
        n_headings = max(1, round(2 * math.pi / turn))
        bumped = self.state.bumped_headings
        here = round(ctx.yaw / turn)
        bumped.add(here % n_headings)
        if len(bumped) >= n_headings:  # every heading bumped: the map and motion disagree, start over
            bumped.clear()
            bumped.add(here % n_headings)
        candidates = []  # (free run m, -|turns|, side preference, signed turns); max wins
        for k in range(1, n_headings):
            n_turns = k if k <= n_headings // 2 else k - n_headings  # signed, the shortest way round
            if (here + n_turns) % n_headings in bumped:
                continue
            run = free_run_m(layers.blocked, layers.frame, ctx.xy, ctx.yaw + n_turns * turn, self.body.radius_m, 1.0)
            prefer_left = (n_turns > 0) == (bumps % 2 == 1)  # alternate the side on ties bump by bump
            candidates.append((round(4 * run) / 4, -abs(n_turns), prefer_left, n_turns))  # runs in steps of 0.25 m
        n_turns = max(candidates)[3] if candidates else n_headings // 2
        side = Action.TURN_LEFT if n_turns > 0 else Action.TURN_RIGHT
        return [side] * abs(n_turns) + [Action.MOVE_FORWARD]

    def free_directions(self, ctx: StepContext) -> tuple[str, ...]:
        """Which of forward, left, right and back have 0.5 m free for the body on the map."""
        layers = ctx.layers
        assert layers is not None
        out = []
        for name, offset in (("forward", 0.0), ("left", math.pi / 2), ("right", -math.pi / 2), ("back", math.pi)):
            if free_run_m(layers.blocked, layers.frame, ctx.xy, ctx.yaw + offset, self.body.radius_m, 1.0) >= 0.5:
                out.append(name)
        return tuple(out)
