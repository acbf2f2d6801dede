"""REMINISCE (paper Sec. 3.6, S_rem): visit the planned places, then change floors or finish.

Entered when the floor has no frontier left (or its budget is spent). The pass marks the
floor explored (or left early), plans its visits (`reminisce_plan`) and walks them: sightings
and keypoints are visited and looked around at; a staircase's entry is walked to and CLIMB
takes over; a stair sighting at a flight's head gets a tilted look. With nothing left: a
staircase found meanwhile, the floor left early explored on, the floor's dropped frontiers
reopened once, else EXHAUSTED (STOP).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import ClimbOrder, Handoff
from aerrnav.agent.mode_explore import open_frontiers
from aerrnav.agent.mode_inspect import tilted_look
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.perceive import Backends
from aerrnav.agent.reminisce_plan import LOOK_AFTER, STAIR_SEARCH, Visit, VisitKind, reminisce_plan
from aerrnav.agent.stair_approach import StairApproach, VisitClock
from aerrnav.agent.stair_search import StairSearch
from aerrnav.agent.step_context import StepContext, xy_tuple
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import Action
from aerrnav.planning.keypoints import KeypointGraph
from aerrnav.planning.paths import nearest_reachable, traversable_mask
from numpy.typing import NDArray

log = logging.getLogger(__name__)


@dataclass
class ReminisceState:
    started: bool = False
    queue: list[Visit] = field(default_factory=list)
    clock: VisitClock = field(default_factory=VisitClock)
    look_turns_left: int = 0
    tilted: list[Action] = field(default_factory=list)  # a tilted look at a flight's head, finished first
    sighting_frontiers: dict[int, list[tuple[float, float]]] = field(default_factory=dict)  # floor -> visited


class ReminisceMode:
    def __init__(self, config: AerrConfig, targets: TargetMemory, keypoints: KeypointGraph, ledger: FloorLedger,
                 motion: Motion, stairs: StairSearch, backends: Backends, handoff: Handoff, turn_deg: float) -> None:
        self.config, self.targets, self.keypoints, self.ledger = config, targets, keypoints, ledger
        self.motion, self.stairs, self.backends, self.handoff, self.turn_deg = motion, stairs, backends, handoff, turn_deg
        self.approach = StairApproach(config.stair_visit, motion, stairs)
        self.state = ReminisceState()

    def enter(self, ctx: StepContext) -> None:
        self.state.started = False

    def give_up(self, ctx: StepContext) -> None:
        self.state.clock.given_up = True

    def _finish_left(self) -> bool:
        """Floors left on their budget count as unexplored once this floor is exhausted."""
        return not self.handoff.floor_budget_spent

    def step(self, ctx: StepContext) -> Act:
        s = self.state
        if s.tilted:
            return act(s.tilted.pop(0))
        if self.targets.confirmed(ctx.floor_id):
            return emit(Event.TARGET_CONFIRMED)
        if not self.handoff.floor_budget_spent and open_frontiers(ctx, self.config, self.ledger):
            return emit(Event.NEW_FRONTIERS)
        if not s.started:
            self._start(ctx)
        self._prefer_found_stairs(ctx)
        self._add_sighting_frontier(ctx)
        while s.queue:
            ctx.visit, ctx.frontier_xy = s.queue[0].kind.value, s.queue[0].xy
            answer = self._visit(ctx, s.queue[0])
            if answer is not None:
                return answer
        ctx.visit, ctx.frontier_xy = "", None
        return self._nothing_left(ctx)

    def _start(self, ctx: StepContext) -> None:
        s, floor = self.state, ctx.floor_id
        s.started = True
        if floor is not None and self.handoff.floor_budget_spent:
            self.ledger.left_early.add(floor)  # to come back to once a floor is exhausted
        elif floor is not None:
            self.ledger.explored.add(floor)
            self.keypoints.mark_floor_explored(floor)
        s.queue = reminisce_plan(ctx, self.config, self.targets, self.keypoints, self.backends.reasoner, self.stairs,
                                 self.handoff.floor_budget_spent)

    def _prefer_found_stairs(self, ctx: StepContext) -> None:
        """Stage 2 found a staircase on the way: go there instead of searching on."""
        s = self.state
        if (any(v.kind in STAIR_SEARCH for v in s.queue) and not any(v.kind is VisitKind.STAIRS for v in s.queue)
                and (found := self.stairs.stairs_to_try(ctx, self._finish_left()))):
            s.queue[:] = [Visit(VisitKind.STAIRS, xy_tuple(found[0].center_xy_m))]
            s.clock.reset()
            s.look_turns_left = 0

    def _add_sighting_frontier(self, ctx: StepContext) -> None:
        """Stage 2 with no flight to climb: before the stair keypoints (or when nothing is left), the
        nearest frontier beside a stair sighting (`ReminisceConfig.sighting_frontiers`)."""
        s, c, floor = self.state, self.config.reminisce, ctx.floor_id
        head = s.queue[0].kind if s.queue else None
        if floor is None or head not in (None, VisitKind.STAIR_KEYPOINT):
            return
        visited = s.sighting_frontiers.setdefault(floor, [])
        if len(visited) >= c.sighting_frontier_visits or self.stairs.stairs_to_try(ctx, self._finish_left()):
            return

        def frontiers() -> NDArray[np.float64]:
            return np.array([f.xy_m for f in open_frontiers(ctx, self.config, self.ledger)], float).reshape(-1, 2)

        if (xy := self.stairs.sighting_frontier(ctx, frontiers, visited)) is not None:
            visited.append(xy)
            s.queue.insert(0, Visit(VisitKind.STAIR_FRONTIER, xy))
            s.clock.reset()

    def _visit(self, ctx: StepContext, visit: Visit) -> Act | None:
        """One step of the queue's first visit; None when it ended (popped) and the next is due."""
        s = self.state
        if visit.kind is VisitKind.STAIRS:
            return self._visit_stairs(ctx, visit)
        if visit.kind is VisitKind.LOOK:
            if s.look_turns_left > 0:
                s.look_turns_left -= 1
                return act(Action.TURN_LEFT)
            s.queue.pop(0)
            return None
        s.clock.steps += 1
        action = self._walk_to_place(ctx, visit)
        c = self.config.reminisce
        max_steps = self.config.stair_visit.max_steps if visit.kind is VisitKind.STAIR_SIGHTING else c.keypoint_visit_max_steps
        if action is not None and not s.clock.over(max_steps):
            return act(action)
        self._end_place_visit(ctx, visit)
        return None

    def _walk_to_place(self, ctx: StepContext, visit: Visit) -> Action | None:
        """One step toward a sighting or keypoint (None: there, or no way there)."""
        if visit.kind is VisitKind.STAIR_SIGHTING:
            if (latest := self.stairs.stair_sighting(ctx.floor_id)) is not None:  # the flight seen better on the way
                visit.xy, visit.going_down = latest.xy_m, latest.going_down
            if math.dist(ctx.xy, visit.xy) <= self.config.reminisce.sighting_look_distance_m:
                return None
            goal = self._reachable_near(ctx, visit.xy)
        elif visit.kind is VisitKind.STAIR_FRONTIER:
            if math.dist(ctx.xy, visit.xy) <= self.config.explore.frontier_reached_m:
                return None
            goal = np.array(visit.xy)
        elif visit.kind is VisitKind.SIGHTING:  # its centre lies inside the object: unseen pockets there
            goal = self._reachable_near(ctx, visit.xy)
        else:
            goal = np.array(visit.xy)
        move = self.motion.move_to(ctx, goal, stairs=True)
        if move.gave_up:
            self.give_up(ctx)
        return move.action

    def _end_place_visit(self, ctx: StepContext, visit: Visit) -> None:
        """Done with a place: sightings near it that were not confirmed are rejected; a flight's head
        gets a tilted look, other stair-search places and keypoints a look around."""
        s, c = self.state, self.config.reminisce
        s.queue.pop(0)
        s.clock.reset()
        for candidate in self.targets.unconfirmed(ctx.floor_id):
            if candidate.distance_xy_m(ctx.xy) < c.reject_radius_m:
                self.targets.reject(candidate)
        if visit.kind is VisitKind.STAIR_SIGHTING and ctx.floor_id is not None:
            self.stairs.sightings.mark_visited(ctx.floor_id, visit.xy)
        if visit.kind is VisitKind.STAIR_SIGHTING and visit.going_down:
            s.tilted = tilted_look(ctx, visit.xy, self.turn_deg)
        elif visit.kind in LOOK_AFTER:
            s.queue.insert(0, Visit(VisitKind.LOOK, visit.xy))
            s.look_turns_left = c.look_turns

    def _visit_stairs(self, ctx: StepContext, visit: Visit) -> Act | None:
        """Walk to a staircase's entry (`StairApproach`); CLIMB takes over there. A staircase without
        a way there is failed."""
        s = self.state
        outcome = self.approach.step(ctx, visit.xy, s.clock)
        if outcome.action is not None:
            return act(outcome.action)
        s.queue.pop(0)
        if outcome.reached is not None:
            self.handoff.climb = ClimbOrder(outcome.reached, ctx.floor_id)
            return emit(Event.STAIRS_REACHED)
        if outcome.failed is not None:
            self.ledger.failed_stairs.append(xy_tuple(outcome.failed.center_xy_m))
        return None

    def _reachable_near(self, ctx: StepContext, xy: tuple[float, float]) -> NDArray[np.float64]:
        """The reachable cell nearest `xy` within 1.5 m (xy itself when none): stairs are no place to stand."""
        layers = ctx.layers
        if layers is None:
            return np.array(xy)
        near = nearest_reachable(traversable_mask(layers, allow_unknown=True), layers.frame, ctx.xy, np.array(xy), 1.5)
        return np.array(xy) if near is None else near

    def _nothing_left(self, ctx: StepContext) -> Act:
        s = self.state
        if stairs := self.stairs.stairs_to_try(ctx, self._finish_left()):
            s.queue = [Visit(VisitKind.STAIRS, xy_tuple(stairs[0].center_xy_m))]
            return act(Action.TURN_LEFT)
        if self.handoff.floor_budget_spent:  # the floor was left early and no staircase worked: explore it on
            self.handoff.floor_budget_spent = False
            if self.config.reminisce.rearm_floor_budget and ctx.floor_id is not None:
                self.ledger.left_early.discard(ctx.floor_id)
            if open_frontiers(ctx, self.config, self.ledger):
                return emit(Event.NEW_FRONTIERS)
        if self._reopen(ctx):
            return emit(Event.NEW_FRONTIERS)
        return emit(Event.EXHAUSTED)

    def _reopen(self, ctx: StepContext) -> bool:
        """`ReminisceConfig.reopen_exhausted_floor`: once a floor, while `reopen_min_steps_left` steps
        remain, forget its dropped frontiers, failed goals and failed stairs (most were dropped for a
        blocked path or a timeout, and the map has grown since) and explore again."""
        c, floor = self.config, ctx.floor_id
        if (not (c.use_reminiscing and c.reminisce.reopen_exhausted_floor) or floor is None
                or floor in self.ledger.reopened or c.K_max - ctx.step < c.reminisce.reopen_min_steps_left):
            return False
        self.ledger.reopen(floor)
        self.state.started = False
        if open_frontiers(ctx, c, self.ledger) or self.stairs.stairs_to_try(ctx, self._finish_left()):
            log.info("step %d: floor %d exhausted; dropped frontiers and failed stairs reopened", ctx.step, floor)
            return True
        self.ledger.explored.add(floor)
        return False
