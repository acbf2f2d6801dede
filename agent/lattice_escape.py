"""Ways out of a tight spot in the agent's own actions: a search over forward steps and turns.

Path following plans on cells and steers toward the path; with 30° turns and 0.25 m steps and
no sliding along walls, a band barely wider than the body (a start between a bed and a
wall, a gap beside a cabinet) can be left only by one exact order of moves, which steering
toward a path does not find. The agent then bumps and side-steps on the spot, or in a loop
between two poses, until its budget ends.

`escape_actions` searches the agent's action lattice instead: states are poses reached by
MOVE_FORWARD (`step_m`) and TURN_LEFT/RIGHT (`turn_rad`) from the current one, a forward step
is allowed when every point along it (every `sample_m`) keeps `clearance_m` from the map's
blocked cells, and moves that bumped from a pose (`failed`) are not taken again. It is A* on
the number of actions, with the geodesic distance to the goal (on the same clearance, 8-
connected cells) over the step length as the heuristic, and it stops at the first pose that
is `progress_m` closer to the goal along that field than the start. Poses are merged on a
`merge_m` grid per heading.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import cv2
import numpy as np
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.planning.paths import distance_field, nearest_traversable
from numpy.typing import NDArray

PoseKey = tuple[int, int, int]  # (x, y) on the merge grid, heading on the turn grid


@dataclass(frozen=True)
class LatticeSpec:
    """The action lattice and the search's limits."""

    step_m: float = 0.25
    turn_rad: float = math.radians(30.0)
    clearance_m: float = 0.16  # a little under the body radius: the map's cells are coarser than the simulator's
    sample_m: float = 0.025
    merge_m: float = 0.03
    progress_m: float = 1.0
    max_expansions: int = 40_000
    field_radius_m: float = 12.0


def pose_key(xy: NDArray[np.float64], yaw_rad: float, spec: LatticeSpec) -> PoseKey:
    """A pose's key: (x, y) on the `merge_m` grid and the yaw on the turn grid (turns are exact, so a
    yaw keeps its key however it was reached)."""
    n_headings = max(1, round(2 * math.pi / spec.turn_rad))
    return (round(float(xy[0]) / spec.merge_m), round(float(xy[1]) / spec.merge_m),
            round(yaw_rad / spec.turn_rad) % n_headings)


def clear_cells(blocked: NDArray[np.bool_], frame: GridFrame, clearance_m: float) -> NDArray[np.bool_]:
    """Cells whose centre lies at least `clearance_m` from every blocked cell's centre."""
    if not blocked.any():
        return np.ones(blocked.shape, bool)
    distance = cv2.distanceTransform((~blocked).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE) * frame.cell_m
    return distance >= clearance_m


def escape_actions(blocked: NDArray[np.bool_], frame: GridFrame, xy: NDArray[np.float64], yaw_rad: float,
                   goal_xy: NDArray[np.float64], failed: set[PoseKey], spec: LatticeSpec | None = None) -> list[Action] | None:
    """The shortest sequence of actions from the pose (xy m, yaw rad) to one `progress_m` closer to
    `goal_xy` (module docstring); None when the search finds none within its limits."""
    spec = spec or LatticeSpec()
    clear = clear_cells(blocked, frame, spec.clearance_m)
    goal = nearest_traversable(clear, frame, np.asarray(goal_xy, float), 1.0)
    if goal is None:
        return None
    field = distance_field(clear, frame, goal, spec.field_radius_m).dist_m
    n_headings = max(1, round(2 * math.pi / spec.turn_rad))

    def to_go(p: NDArray[np.float64]) -> float:
        i, j, inside = frame.ij_from_xy(p[None])
        return float(field[i[0], j[0]]) if inside[0] else math.inf

    def free_step(p: NDArray[np.float64], q: NDArray[np.float64]) -> bool:
        n = max(1, math.ceil(spec.step_m / spec.sample_m))
        pts = p + np.outer(np.arange(1, n + 1) / n, q - p)
        i, j, inside = frame.ij_from_xy(pts)
        return bool(inside.all() and clear[i, j].all())

    start_xy = np.asarray(xy, float)
    start_to_go = to_go(start_xy)
    if not math.isfinite(start_to_go):  # the start is off the clear cells: measure from the nearest one
        near = nearest_traversable(clear, frame, start_xy, 0.3)
        start_to_go = to_go(near) if near is not None else math.inf
    if not math.isfinite(start_to_go):
        return None
    target = start_to_go - spec.progress_m
    frontier: list[tuple[float, int, int]] = [(start_to_go / spec.step_m, 0, 0)]
    nodes: list[tuple[NDArray[np.float64], int, int, Action | None]] = [(start_xy, 0, -1, None)]  # pose, heading, parent, action
    best_cost = {pose_key(start_xy, yaw_rad, spec): 0}
    expansions = 0
    while frontier and expansions < spec.max_expansions:
        _, cost, index = heapq.heappop(frontier)
        p, heading, _, _ = nodes[index]
        if index and to_go(p) <= target:
            return _actions(nodes, index)
        expansions += 1
        moves = [(p, (heading + 1) % n_headings, Action.TURN_LEFT), (p, (heading - 1) % n_headings, Action.TURN_RIGHT)]
        yaw = yaw_rad + heading * spec.turn_rad
        if pose_key(p, yaw, spec) not in failed:
            q = p + spec.step_m * np.array([math.cos(yaw), math.sin(yaw)])
            if free_step(p, q):
                moves.append((q, heading, Action.MOVE_FORWARD))
        for q, h, action in moves:
            key = pose_key(q, yaw_rad + h * spec.turn_rad, spec)
            if best_cost.get(key, math.inf) <= cost + 1:
                continue
            remaining = to_go(q)
            if not math.isfinite(remaining):
                continue
            best_cost[key] = cost + 1
            nodes.append((q, h, index, action))
            heapq.heappush(frontier, (cost + 1 + max(0.0, remaining - target) / spec.step_m, cost + 1, len(nodes) - 1))
    return None


def _actions(nodes: list[tuple[NDArray[np.float64], int, int, Action | None]], index: int) -> list[Action]:
    out = []
    while index > 0:
        _, _, parent, action = nodes[index]
        assert action is not None
        out.append(action)
        index = parent
    return out[::-1]
