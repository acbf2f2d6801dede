"""The AERR state machine's vocabulary: modes, events, the transition table, a mode's answer.

Paper Sec. 3.4 (Fig. 1): EXPLORE (fast/slow thinking), RECOVER (S_rec), REMINISCE (S_rem);
SPIN, CLIMB, NAVIGATE and DONE are the steps between them; INSPECT (looking down into a
hole in the floor) is beyond the paper. A mode's `step` returns an action, or an event;
an event looks `TRANSITIONS` up and the next mode acts in the same step.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

from aerrnav.agent.step_context import StepContext
from aerrnav.datasets.env import Action


class Mode(enum.Enum):
    SPIN = "spin"
    EXPLORE = "explore"
    RECOVER = "recover"
    REMINISCE = "reminisce"
    CLIMB = "climb"
    INSPECT = "inspect"
    NAVIGATE = "navigate"
    DONE = "done"


class Event(enum.Enum):
    SPIN_DONE = "spin_done"
    TARGET_CONFIRMED = "target_confirmed"
    STUCK = "stuck"
    NO_FRONTIERS = "no_frontiers"
    FLOOR_BUDGET_SPENT = "floor_budget_spent"
    DROP_SEEN = "drop_seen"
    INSPECTED = "inspected"
    RECOVERED = "recovered"
    NEW_FRONTIERS = "new_frontiers"
    STAIRS_REACHED = "stairs_reached"
    EXHAUSTED = "exhausted"
    NEW_FLOOR = "new_floor"
    CLIMB_FAILED = "climb_failed"
    TARGET_REJECTED = "target_rejected"
    REACHED = "reached"


# (mode, event) -> next mode. Every transition has a test in tests/test_agent_modes.py.
TRANSITIONS: dict[tuple[Mode, Event], Mode] = {
    (Mode.SPIN, Event.SPIN_DONE): Mode.EXPLORE,
    (Mode.SPIN, Event.TARGET_CONFIRMED): Mode.NAVIGATE,
    (Mode.EXPLORE, Event.TARGET_CONFIRMED): Mode.NAVIGATE,
    (Mode.EXPLORE, Event.STUCK): Mode.RECOVER,
    (Mode.EXPLORE, Event.NO_FRONTIERS): Mode.REMINISCE,
    (Mode.EXPLORE, Event.FLOOR_BUDGET_SPENT): Mode.REMINISCE,
    (Mode.EXPLORE, Event.DROP_SEEN): Mode.INSPECT,
    (Mode.EXPLORE, Event.STAIRS_REACHED): Mode.CLIMB,  # F_stair, reminiscing off
    (Mode.EXPLORE, Event.EXHAUSTED): Mode.DONE,  # no frontier and no stairs left, reminiscing off
    (Mode.INSPECT, Event.INSPECTED): Mode.EXPLORE,
    (Mode.INSPECT, Event.TARGET_CONFIRMED): Mode.NAVIGATE,
    (Mode.RECOVER, Event.RECOVERED): Mode.EXPLORE,
    (Mode.RECOVER, Event.TARGET_CONFIRMED): Mode.NAVIGATE,
    (Mode.REMINISCE, Event.TARGET_CONFIRMED): Mode.NAVIGATE,
    (Mode.REMINISCE, Event.NEW_FRONTIERS): Mode.EXPLORE,
    (Mode.REMINISCE, Event.STAIRS_REACHED): Mode.CLIMB,
    (Mode.REMINISCE, Event.EXHAUSTED): Mode.DONE,
    (Mode.CLIMB, Event.NEW_FLOOR): Mode.SPIN,
    (Mode.CLIMB, Event.CLIMB_FAILED): Mode.REMINISCE,
    (Mode.NAVIGATE, Event.TARGET_REJECTED): Mode.EXPLORE,
    (Mode.NAVIGATE, Event.REACHED): Mode.DONE,
}

# Modes whose blocked steps the motion component side-steps (CLIMB and RECOVER handle contact themselves).
SIDE_STEP_MODES = frozenset({Mode.EXPLORE, Mode.NAVIGATE, Mode.REMINISCE, Mode.INSPECT})


class TransitionError(RuntimeError):
    """A mode answered an event the transition table has no entry for."""


def transitions_for(use_recovery: bool, use_reminiscing: bool, inspect: bool) -> dict[tuple[Mode, Event], Mode]:
    """The table of an ablation: without recovery no way into RECOVER; without reminiscing none into
    REMINISCE (a failed climb goes back to EXPLORE); without inspection none into INSPECT."""
    table = dict(TRANSITIONS)
    off = {Mode.RECOVER} if not use_recovery else set()
    off |= {Mode.REMINISCE} if not use_reminiscing else set()
    off |= {Mode.INSPECT} if not inspect else set()
    table = {key: mode for key, mode in table.items() if mode not in off and key[0] not in off}
    if not use_reminiscing:
        table[(Mode.CLIMB, Event.CLIMB_FAILED)] = Mode.EXPLORE
    return table


def reachable_modes(table: dict[tuple[Mode, Event], Mode], start: Mode = Mode.SPIN) -> set[Mode]:
    """The modes a table can lead to from `start` (start included)."""
    seen, todo = {start}, [start]
    while todo:
        mode = todo.pop()
        for (source, _), target in table.items():
            if source is mode and target not in seen:
                seen.add(target)
                todo.append(target)
    return seen


def next_mode(table: dict[tuple[Mode, Event], Mode], mode: Mode, event: Event) -> Mode:
    """The mode `event` leads to from `mode` (TransitionError when the table has none)."""
    try:
        return table[(mode, event)]
    except KeyError:
        raise TransitionError(f"no transition from {mode.value} on {event.value}") from None


@dataclass(frozen=True)
class Act:
    """A mode's answer: an action this step, or an event that hands the step to another mode."""

    action: Action | None = None
    event: Event | None = None


def act(action: Action) -> Act:
    return Act(action=action)


def emit(event: Event) -> Act:
    return Act(event=event)


class ModeHandler(Protocol):
    """One mode: `enter` when the machine switches to it, `step` every step it is current,
    `give_up` when locomotion gives the current movement goal up (repeated bumps)."""

    def enter(self, ctx: StepContext) -> None: ...

    def step(self, ctx: StepContext) -> Act: ...

    def give_up(self, ctx: StepContext) -> None: ...


class DoneMode:
    """DONE: STOP, every step."""

    def enter(self, ctx: StepContext) -> None:
        """Nothing to set up."""

    def step(self, ctx: StepContext) -> Act:
        return act(Action.STOP)

    def give_up(self, ctx: StepContext) -> None:
        """Nothing to give up."""
