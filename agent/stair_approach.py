"""Walking to a staircase's entry until CLIMB can take over (REMINISCE stage 2, EXPLORE by F_stair)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from aerrnav.agent.aerr_config import StairVisitConfig
from aerrnav.agent.motion import Motion
from aerrnav.agent.stair_search import StairSearch, on_stairs
from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.planning.paths import nearest_reachable, traversable_mask
from numpy.typing import NDArray


@dataclass
class VisitClock:
    """Steps spent on the current visit; a give-up (locomotion's) ends it like a timeout."""

    steps: int = 0
    given_up: bool = False

    def reset(self) -> None:
        self.steps, self.given_up = 0, False

    def over(self, max_steps: int) -> bool:
        return self.given_up or self.steps > max_steps


@dataclass
class KeptEntry:
    """A staircase visit's goal: the queued stairs, the mapped entry it was chosen for, the goal (m)."""

    queued_xy: tuple[float, float]
    entry_xy: NDArray[np.float64]
    goal_xy: NDArray[np.float64]


@dataclass(frozen=True)
class StairStep:
    """One step of a staircase visit: an action, or the stairs reached (CLIMB takes over), or the
    visit over without them (`stair` None: no such staircase mapped any more, or no way there)."""

    action: Action | None = None
    reached: StairDetection | None = None
    failed: StairDetection | None = None


class StairApproach:
    """Walk to the entry of the mapped staircase queued at `queued_xy` (its centre, world xy m)."""

    def __init__(self, config: StairVisitConfig, motion: Motion, stairs: StairSearch) -> None:
        self.config, self.motion, self.stairs = config, motion, stairs
        self.near_steps = 0  # steps near the entry without reaching it
        self.entry: KeptEntry | None = None

    def step(self, ctx: StepContext, queued_xy: tuple[float, float], clock: VisitClock) -> StairStep:
        """At the entry, on the flight, or near it and blocked (an entry mapped against a wall, a
        give-up), the stairs are reached: CLIMB aligns with the tread line from there. A staircase
        without a way there, or not reached in `max_steps`, fails."""
        c = self.config
        stair = self.stairs.stair_at(ctx.floor_id, queued_xy)
        if stair is None:
            return StairStep()
        entry = self.entry_goal(ctx, queued_xy, stair)
        near = math.dist(ctx.xy, entry) <= c.near_m
        self.near_steps = self.near_steps + 1 if near else 0
        if (math.dist(ctx.xy, entry) <= 0.4 or (near and on_stairs(ctx)) or self.near_steps > c.near_max_steps
                or (near and clock.over(c.max_steps))):
            return self._reached(stair, clock)
        move = self.motion.move_to(ctx, entry, stairs=True)
        if move.gave_up:
            clock.given_up = True
        clock.steps += 1
        if move.action is None and math.dist(ctx.xy, entry) <= 0.8:  # as near as the map allows
            return self._reached(stair, clock)
        if move.action is None or clock.over(c.max_steps):
            clock.reset()
            return StairStep(failed=stair)
        return StairStep(action=move.action)

    def _reached(self, stair: StairDetection, clock: VisitClock) -> StairStep:
        self.near_steps = 0
        clock.reset()
        return StairStep(reached=stair)

    def entry_goal(self, ctx: StepContext, queued_xy: tuple[float, float], stair: StairDetection) -> NDArray[np.float64]:
        """The point a staircase visit walks to: the known-map cell off the flight nearest the mapped
        entry that the agent can reach (the entry itself when none lies within 1 m), kept while the
        mapped entry moves less than `entry_keep_m`."""
        layers = ctx.layers
        entry = np.array(stair.entry_from(ctx.floor_id)[:2], float)
        kept = self.entry
        if kept is None or kept.queued_xy != queued_xy or math.dist(kept.entry_xy, entry) > self.config.entry_keep_m:
            near = None if layers is None else nearest_reachable(
                traversable_mask(layers, allow_unknown=False, stairs=False), layers.frame, ctx.xy, entry, 1.0)
            self.entry = kept = KeptEntry(queued_xy, entry, entry if near is None else np.asarray(near, float))
        return kept.goal_xy.copy()
