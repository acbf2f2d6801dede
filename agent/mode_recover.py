"""RECOVER (paper Sec. 3.7, S_rec): the agent is stuck on its way to a frontier.

Far goal (beyond D_far): an OMPL collision-free path on the floor's layers, cut into
waypoints `waypoint_interval_m` apart, walked one by one. Near goal: fine-grained actions,
from the reasoner when it is on, else from the geometric near recovery.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import Handoff
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.reasoner import Reasoner, Situation
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.planning.recovery import interval_waypoints, near_recovery_actions, ompl_grid_path, recovery_kind
from numpy.typing import NDArray


@dataclass
class RecoverState:
    steps: int = 0
    queued: list[Action] = field(default_factory=list)  # near recovery's fine-grained actions
    waypoints: list[tuple[float, float]] = field(default_factory=list)  # far recovery's waypoints (world xy, m)


class RecoverMode:
    """Plans once on entry (far or near), then acts the plan out and returns to EXPLORE."""

    def __init__(self, config: AerrConfig, targets: TargetMemory, ledger: FloorLedger, motion: Motion,
                 reasoner: Reasoner, handoff: Handoff, body: AgentBody) -> None:
        self.config, self.targets, self.ledger, self.motion = config, targets, ledger, motion
        self.reasoner, self.handoff, self.body = reasoner, handoff, body
        self.state = RecoverState()

    def enter(self, ctx: StepContext) -> None:
        """A new recovery plans afresh (a previous one's unfinished waypoints or actions are stale)."""
        self.state = RecoverState()

    def give_up(self, ctx: StepContext) -> None:
        """Nothing to give up: RECOVER ends on its own step count."""

    def step(self, ctx: StepContext) -> Act:
        s, c = self.state, self.config
        if self.targets.confirmed(ctx.floor_id):
            return emit(Event.TARGET_CONFIRMED)
        s.steps += 1
        goal = self.handoff.frontier_goal
        if s.steps == 1 and goal is not None and ctx.layers is not None:
            if self.ledger.add_failure(goal.xy_m) >= c.explore.max_frontier_failures:
                self.ledger.drop(ctx.floor_id or 0, goal.xy_m)
            self._plan(ctx, np.array(goal.xy_m))
        if s.queued:
            return act(s.queued.pop(0))
        while s.waypoints and math.dist(ctx.xy, s.waypoints[0]) <= c.explore.frontier_reached_m:
            s.waypoints.pop(0)
        if s.waypoints and s.steps <= c.recover.waypoint_walk_max_steps:
            move = self.motion.move_to(ctx, np.array(s.waypoints[0]), allow_unknown=True, keep_side_steps=False)
            if move.action is not None:
                return act(move.action)
            s.waypoints.pop(0)
            return act(Action.TURN_LEFT)
        return emit(Event.RECOVERED)

    def _plan(self, ctx: StepContext, goal: NDArray[np.float64]) -> None:
        s, c, layers = self.state, self.config, ctx.layers
        assert layers is not None
        if recovery_kind(ctx.xy, goal, c.recovery) == "far":
            path = ompl_grid_path(layers, ctx.xy, goal, c.recovery, self.body)
            s.waypoints = [] if path is None else [(float(p[0]), float(p[1]))
                                                   for p in interval_waypoints(path, c.recovery.waypoint_interval_m)]
            ctx.reasoner = f"recover far: {len(s.waypoints)} waypoints"
        else:
            s.queued = self._fine_grained(ctx, goal)
            ctx.reasoner = f"recover near: {[a.name for a in s.queued]}"

    def _fine_grained(self, ctx: StepContext, goal: NDArray[np.float64]) -> list[Action]:
        layers = ctx.layers
        assert layers is not None
        if self.config.use_reasoner:
            situation = Situation(self.motion.free_directions(ctx), ctx.bearing_rad(goal), float(math.dist(ctx.xy, goal)),
                                  rgb=ctx.observation.rgb)
            actions = self.reasoner.fine_grained_actions(situation)
            if actions:
                return actions
        return near_recovery_actions(layers, ctx.xy, ctx.yaw, goal, self.config.recovery, self.body)
