"""SPIN: turn in place at the start and on arrival on a floor, then explore (VLFM's 12 × 30° start)."""

from __future__ import annotations

from dataclasses import dataclass

from aerrnav.agent.aerr_config import SpinConfig
from aerrnav.agent.handoff import Handoff
from aerrnav.agent.keypoint_views import KeypointViews
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.step_context import StepContext
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import Action


@dataclass
class SpinState:
    turns_left: int = 0


class SpinMode:
    """Turns left `SpinConfig.turns` times; a confirmed target ends it early."""

    def __init__(self, config: SpinConfig, targets: TargetMemory, views: KeypointViews, handoff: Handoff) -> None:
        self.config, self.targets, self.views, self.handoff = config, targets, views, handoff
        self.state = SpinState(config.turns)

    def enter(self, ctx: StepContext) -> None:
        """A new floor: a full look around, and the floor budget's errand is over."""
        self.state = SpinState(self.config.turns)
        self.handoff.floor_budget_spent = False

    def step(self, ctx: StepContext) -> Act:
        if self.targets.confirmed(ctx.floor_id):
            return emit(Event.TARGET_CONFIRMED)
        if self.state.turns_left <= 0:
            self.views.add_open_view(ctx)
            return emit(Event.SPIN_DONE)
        self.state.turns_left -= 1
        return act(Action.TURN_LEFT)

    def give_up(self, ctx: StepContext) -> None:
        """Nothing to give up: SPIN has no movement goal."""
