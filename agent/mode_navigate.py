"""NAVIGATE (paper Sec. 3.4): approach the nearest confirmed target and STOP; verify on the way.

A target looked at again and not detected (a hallucination, a confusion) is rejected, as is
one not reached in `max_steps` steps; the agent then explores on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.approach import approach_goal, clear_lines, nearest_point
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetCandidate, TargetMemory
from aerrnav.datasets.env import Action
from aerrnav.planning.follower import FollowerConfig
from numpy.typing import NDArray


@dataclass
class NavigateState:
    target: TargetCandidate | None = None
    steps: int = 0  # steps toward the current target
    approach: tuple[int, tuple[float, float]] | None = None  # (step chosen, xy m) of the approach cell
    given_up: bool = False  # locomotion gave the approach up: reject unless already in reach


class NavigateMode:
    def __init__(self, config: AerrConfig, targets: TargetMemory, motion: Motion, follower: FollowerConfig) -> None:
        self.config, self.targets, self.motion, self.follower = config, targets, motion, follower
        self.state = NavigateState()

    def enter(self, ctx: StepContext) -> None:
        """The target being approached, if any, is kept: NAVIGATE is left only once it is rejected."""

    def give_up(self, ctx: StepContext) -> None:
        if self.state.target is not None:
            self.state.given_up = True

    def step(self, ctx: StepContext) -> Act:
        s, c = self.state, self.config.navigate
        if s.target is None or s.target.rejected:
            confirmed = self.targets.confirmed(ctx.floor_id)
            if not confirmed:
                return emit(Event.TARGET_REJECTED)
            s.target = min(confirmed, key=lambda t: t.distance_xy_m(ctx.xy))
            s.steps, s.approach, s.given_up = 0, None, False
        target = s.target
        if not self.targets.is_confirmed(target):  # looked at again and not detected
            s.target = None
            return emit(Event.TARGET_REJECTED)
        s.steps += 1
        ctx.frontier_xy = (float(target.center_xyz[0]), float(target.center_xyz[1]))
        if self._within_reach(ctx, target):
            return emit(Event.REACHED)
        if s.steps > c.max_steps:
            return self._reject(target)
        if s.given_up:
            return self._no_way(ctx, target)
        n_rec = self.config.recovery.n_rec
        if self.config.use_recovery and s.steps > n_rec and self.motion.stuck(n_rec, self.config.recovery.d_rec_m):
            self.motion.restart_trail()
            return act(Action.TURN_LEFT)
        move = self.motion.move_to(ctx, self._goal(ctx, target))
        if move.gave_up:
            self.give_up(ctx)
        if move.action is not None:
            return act(move.action)
        if target.distance_xy_m(ctx.xy) <= c.reach_m:  # as close as the map lets it get
            return emit(Event.REACHED)
        return self._no_way(ctx, target)

    def _within_reach(self, ctx: StepContext, target: TargetCandidate) -> bool:
        """Within STOP reach, on a side it was seen from, and (`stop_needs_clear_line`) in sight on the map."""
        c = self.config.navigate
        if target.distance_xy_m(ctx.xy) > c.stop_radius_m or not target.faces(ctx.xy, c.approach_side_max_deg)[0]:
            return False
        return not c.stop_needs_clear_line or ctx.layers is None or bool(clear_lines(ctx.layers, target, ctx.xy)[0])

    def _no_way(self, ctx: StepContext, target: TargetCandidate) -> Act:
        """No way to the target now: set aside (`NavigateConfig.unreachable_retries`), else rejected."""
        c = self.config.navigate
        if target.set_asides >= c.unreachable_retries:
            return self._reject(target)
        self.targets.set_aside(target, ctx.step + c.retry_after_steps)
        self.state.target = None
        return emit(Event.TARGET_REJECTED)

    def _reject(self, target: TargetCandidate) -> Act:
        self.targets.reject(target)
        self.state.target = None
        return emit(Event.TARGET_REJECTED)

    def _goal(self, ctx: StepContext, target: TargetCandidate) -> NDArray[np.float64]:
        """The approach cell, kept `keep_approach_steps` steps (`approach.approach_goal`)."""
        s, c, layers = self.state, self.config.navigate, ctx.layers
        if layers is None:
            return nearest_point(target, ctx.xy)
        if s.approach is not None and ctx.step - s.approach[0] < c.keep_approach_steps:
            return np.array(s.approach[1])
        near_m = c.stop_radius_m - self.follower.goal_tolerance_m - layers.frame.cell_m
        far_m = c.stop_radius_m - layers.frame.cell_m
        goal, is_cell = approach_goal(layers, target, ctx.xy, near_m, far_m, c.approach_side_max_deg,
                                      self.config.search_radius_m)
        if is_cell:
            s.approach = (ctx.step, (float(goal[0]), float(goal[1])))
        return goal
