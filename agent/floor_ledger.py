"""Per-floor bookkeeping of one episode: what each floor's exploration spent, dropped, finished.

Every mode reads and writes its floors' records here and nowhere else. Floors are the
mapper's floor ids; positions are world xy (m).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

FrontierKey = tuple[int, int]  # a frontier's position on a 0.5 m lattice: its failures add up there


def frontier_key(xy_m: tuple[float, float]) -> FrontierKey:
    """The lattice cell (0.5 m) of a frontier goal, the key its failures are counted under."""
    return round(xy_m[0] * 2), round(xy_m[1] * 2)


@dataclass
class FloorLedger:
    """What the agent knows of its progress on each floor."""

    explore_steps: dict[int, int] = field(default_factory=dict)  # floor -> steps spent in EXPLORE
    first_explore_step: dict[int, int] = field(default_factory=dict)  # floor -> episode step of its first EXPLORE step
    explored: set[int] = field(default_factory=set)  # floors with nothing left to explore
    left_early: set[int] = field(default_factory=set)  # floors left on the floor budget, to finish later
    reopened: set[int] = field(default_factory=set)  # floors whose dropped frontiers were reopened (once)
    dropped_xy: dict[int, list[tuple[float, float]]] = field(default_factory=dict)  # floor -> dropped frontiers
    goal_failures: dict[FrontierKey, int] = field(default_factory=dict)  # failures per frontier lattice cell
    failed_stairs: list[tuple[float, float]] = field(default_factory=list)  # centres of stairs that failed
    came_up_at: dict[int, tuple[float, float]] = field(default_factory=dict)  # floor -> where a climb up ended
    inspected_cells: dict[int, NDArray[np.bool_]] = field(default_factory=dict)  # floor -> holes looked into
    railing_focus_choices: dict[int, int] = field(default_factory=dict)  # floor -> choices beside a railing

    def count_explore_step(self, floor_id: int, step: int) -> int:
        """One more exploration step on `floor_id`, at episode step `step`; the floor's total."""
        self.first_explore_step.setdefault(floor_id, step)
        self.explore_steps[floor_id] = self.explore_steps.get(floor_id, 0) + 1
        return self.explore_steps[floor_id]

    def finished_or_left(self, floor_id: int) -> bool:
        """Whether the floor is explored or was left on its budget."""
        return floor_id in self.explored or floor_id in self.left_early

    def drop(self, floor_id: int, xy_m: tuple[float, float]) -> None:
        self.dropped_xy.setdefault(floor_id, []).append(xy_m)

    def is_dropped(self, floor_id: int, xy_m: NDArray[np.float64] | tuple[float, float], radius_m: float) -> bool:
        return any(math.dist(xy_m, d) <= radius_m for d in self.dropped_xy.get(floor_id, []))

    def add_failure(self, xy_m: tuple[float, float], weight: int = 1) -> int:
        """Count a failure of the frontier goal at `xy_m`; its total."""
        key = frontier_key(xy_m)
        self.goal_failures[key] = self.goal_failures.get(key, 0) + weight
        return self.goal_failures[key]

    def stairs_failed_near(self, xy_m: NDArray[np.float64] | tuple[float, float], radius_m: float = 1.0) -> bool:
        return any(math.dist(xy_m, f) < radius_m for f in self.failed_stairs)

    def mark_inspected(self, floor_id: int, cells: NDArray[np.bool_]) -> None:
        previous = self.inspected_cells.get(floor_id)
        self.inspected_cells[floor_id] = cells if previous is None else previous | cells

    def count_railing_choice(self, floor_id: int) -> None:
        self.railing_focus_choices[floor_id] = self.railing_focus_choices.get(floor_id, 0) + 1

    def reopen(self, floor_id: int) -> None:
        """Forget the floor's dropped frontiers and every failed goal and staircase (once a floor)."""
        self.reopened.add(floor_id)
        self.dropped_xy.pop(floor_id, None)
        self.goal_failures.clear()
        self.failed_stairs.clear()
        self.explored.discard(floor_id)
