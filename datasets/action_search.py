"""Weighted A* over the simulator's discrete state space: (position, heading index).

Successors are TURN_LEFT / TURN_RIGHT (heading ± one turn) and MOVE_FORWARD through the
walkable graph's motion rule (`NavGraph.try_move`), so a plan found here executes exactly.
Shared by the oracle (to a goal's view points) and the survey walker (recovery toward a
target).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from typing import Literal

import numpy as np
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.datasets.navgraph import NavGraph

Point = tuple[float, float, float]


def plan_actions(navgraph: NavGraph, body: AgentBody, start_xyz: Point, yaw_rad: float,
                 heuristic_steps: Callable[[Point], float], reached: Callable[[Point], bool],
                 weight: float, max_expansions: int, state_cell_m: float, reached_at_start: bool = True,
                 tie_break: Literal["position", "insertion"] = "position",
                 round_to_nearest: bool = False) -> tuple[list[Action], list[Point], Point] | None:
    """Actions from (start, yaw) to the first state where `reached(point)`, the pose point
    expected before each, and the end point; None when `max_expansions` ran out.

    Poses in the same `state_cell_m` square (cells floored, or rounded to the nearest with
    `round_to_nearest`) with the same heading are one search state; each keeps the true
    position it was first reached at. `heuristic_steps` estimates the steps left; `weight`
    inflates it. Equal scores are ordered by position or by insertion.
    """
    n_headings = round(360.0 / body.turn_angle_deg)
    turn = math.radians(body.turn_angle_deg)
    step = body.forward_step_m

    def key(p: Point, k: int) -> tuple[int, int, int]:
        if round_to_nearest:
            return round(p[0] / state_cell_m), round(p[1] / state_cell_m), k % n_headings
        return math.floor(p[0] / state_cell_m), math.floor(p[1] / state_cell_m), k % n_headings

    start = (float(start_xyz[0]), float(start_xyz[1]), float(start_xyz[2]))
    heap: list[tuple[float, int, object, Point, int]] = [(heuristic_steps(start), 0, 0 if tie_break == "insertion" else start, start, 0)]
    parent: dict[tuple[int, int, int], tuple[tuple[int, int, int] | None, Action | None, Point]] = {
        key(start, 0): (None, None, start)}
    cost = {key(start, 0): 0}
    expansions = inserted = 0
    while heap and expansions < max_expansions:
        _, g, _, p, k = heapq.heappop(heap)
        node_key = key(p, k)
        if g > cost[node_key]:
            continue
        expansions += 1
        if (g > 0 or reached_at_start) and reached(p):
            return _unwind(parent, node_key)
        yaw = yaw_rad + k * turn
        successors: list[tuple[Action, Point, int]] = [(Action.TURN_LEFT, p, k + 1), (Action.TURN_RIGHT, p, k - 1)]
        moved = navgraph.try_move(np.array(p), np.array([p[0] + step * math.cos(yaw), p[1] + step * math.sin(yaw)]))
        if moved is not None:
            successors.append((Action.MOVE_FORWARD, (float(moved[0]), float(moved[1]), float(moved[2])), k))
        for action, q, kq in successors:
            q_key = key(q, kq)
            if g + 1 < cost.get(q_key, math.inf):
                cost[q_key] = g + 1
                parent[q_key] = (node_key, action, q)
                inserted += 1
                order = inserted if tie_break == "insertion" else q
                heapq.heappush(heap, (g + 1 + weight * heuristic_steps(q), g + 1, order, q, kq))
    return None


def _unwind(parent, node_key) -> tuple[list[Action], list[Point], Point]:
    end = parent[node_key][2]
    actions: list[Action] = []
    points: list[Point] = []
    while True:
        prev_key, action, _ = parent[node_key]
        if prev_key is None:
            break
        actions.append(action)
        points.append(parent[prev_key][2])
        node_key = prev_key
    return actions[::-1], points[::-1], end
