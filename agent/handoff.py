"""What one mode hands to the next, typed: the fields a transition carries."""

from __future__ import annotations

from dataclasses import dataclass

from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.planning.objective import FrontierChoice


@dataclass(frozen=True)
class ClimbOrder:
    """A staircase to climb (up or down) from `from_floor`."""

    stair: StairDetection
    from_floor: int | None


@dataclass
class Handoff:
    """Fields set by one mode for another; each says who writes and who reads it."""

    frontier_goal: FrontierChoice | None = None  # EXPLORE (on STUCK) -> RECOVER: the frontier it could not reach
    hole_xy: tuple[float, float] | None = None  # EXPLORE (on DROP_SEEN) -> INSPECT: the hole to look into (m)
    floor_budget_spent: bool = False  # EXPLORE (on FLOOR_BUDGET_SPENT) -> REMINISCE; SPIN clears it on a new floor
    climb: ClimbOrder | None = None  # REMINISCE (on STAIRS_REACHED) -> CLIMB
