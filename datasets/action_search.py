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
from aerrnav.mapping3d.frames import wrap_angle_rad

Point = tuple[float, float, float]


def heading_after(yaw_rad: float, actions: list[Action], body: AgentBody) -> float:
    """The heading (rad) after `actions`, turned as `EmbeddedSim.step` turns: wrapped at every turn."""
    turn = math.radians(body.turn_angle_deg)
    for action in actions:
        if action == Action.TURN_LEFT:
            yaw_rad = wrap_angle_rad(yaw_rad + turn)
        elif action == Action.TURN_RIGHT:
            yaw_rad = wrap_angle_rad(yaw_rad + -turn)
    return yaw_rad


def plan_actions(navgraph: NavGraph, body: AgentBody, start_xyz: Point, yaw_rad: float,
                 heuristic_steps: Callable[[Point], float], reached: Callable[[Point], bool],
                 weight: float, max_expansions: int, state_cell_m: float, reached_at_start: bool = True,
                 tie_break: Literal["position", "insertion"] = "position",
                 round_to_nearest: bool = False,
                 turn_steps: Callable[[Point, float], float] | None = None,
                 lazy_moves: bool = False) -> tuple[list[Action], list[Point], Point] | None:
    """Actions from (start, yaw) to the first state where `reached(point)`, the pose point
    expected before each, and the end point; None when `max_expansions` ran out.

    Poses in the same `state_cell_m` square (cells floored, or rounded to the nearest with
    `round_to_nearest`) with the same heading are one search state; a plan follows the true
    positions its states were generated at. `heuristic_steps` estimates the steps left;
    `turn_steps`, when given, adds the turns estimated at a point with a heading (yaw, rad);
    `weight` inflates their sum. Equal scores are ordered by position or by insertion.

    lazy_moves: a MOVE_FORWARD successor is queued at its target (the motion rule keeps the
    target's xy and sets the height; the start's height stands in until then) and checked with
    the motion rule only when it comes off the queue, then queued again at its true point. Most
    moves the search generates are never taken, so most checks are saved; a plan still holds
    only checked moves.
    """
    n_headings = round(360.0 / body.turn_angle_deg)
    turn = math.radians(body.turn_angle_deg)
    step = body.forward_step_m

    def key(p: Point, k: int) -> tuple[int, int, int]:
        if round_to_nearest:
            return round(p[0] / state_cell_m), round(p[1] / state_cell_m), k % n_headings
        return math.floor(p[0] / state_cell_m), math.floor(p[1] / state_cell_m), k % n_headings

    def h(p: Point, yaw: float) -> float:
        return heuristic_steps(p) + (turn_steps(p, yaw) if turn_steps is not None else 0.0)

    start = (float(start_xyz[0]), float(start_xyz[1]), float(start_xyz[2]))
    # Every pushed state remembers the state it came from (`came_from[i]`: parent index, action,
    # point, heading), so a plan unwinds along the poses it was generated from: when a cheaper
    # path later reaches a merged state at another true position, the states generated from
    # the first one still unwind through it. Headings turn as the simulator turns them (wrapped
    # at every turn): a move along a cell border must sample the same columns. So every plan
    # executes exactly.
    came_from: list[tuple[int, Action | None, Point, float]] = [(-1, None, start, yaw_rad)]
    heap: list[tuple[float, int, object, Point, int, int]] = [
        (h(start, yaw_rad), 0, 0 if tie_break == "insertion" else start, start, 0, 0)]
    cost = {key(start, 0): 0}
    unchecked: set[int] = set()  # lazy_moves: entries of moves not yet checked by the motion rule

    def push(parent: int, action: Action, q: Point, kq: int, yaw_q: float, g_q: int, h_q: float) -> int:
        came_from.append((parent, action, q, yaw_q))
        entry = len(came_from) - 1
        heapq.heappush(heap, (g_q + weight * h_q, g_q, entry if tie_break == "insertion" else q, q, kq, entry))
        return entry

    expansions = 0
    while heap and expansions < max_expansions:
        _, g, _, p, k, entry = heapq.heappop(heap)
        if entry in unchecked:
            unchecked.discard(entry)
            parent = came_from[entry][0]
            if g < cost.get(key(p, k), math.inf):
                moved = navgraph.try_move(np.array(came_from[parent][2]), np.array(p[:2]))
                if moved is not None:
                    q = (float(moved[0]), float(moved[1]), float(moved[2]))
                    cost[key(q, k)] = g
                    came_from[entry] = (parent, Action.MOVE_FORWARD, q, came_from[entry][3])
                    heapq.heappush(heap, (g + weight * h(q, came_from[entry][3]), g,
                                          entry if tie_break == "insertion" else q, q, k, entry))
            continue
        if g > cost[key(p, k)]:
            continue
        expansions += 1
        if (g > 0 or reached_at_start) and reached(p):
            return _unwind(came_from, entry)
        yaw = came_from[entry][3]
        successors: list[tuple[Action, Point, int, float]] = [
            (Action.TURN_LEFT, p, k + 1, wrap_angle_rad(yaw + turn)), (Action.TURN_RIGHT, p, k - 1, wrap_angle_rad(yaw + -turn))]
        target = (p[0] + step * math.cos(yaw), p[1] + step * math.sin(yaw))
        check_now = True
        if lazy_moves:
            guess = (target[0], target[1], p[2])
            h_guess = h(guess, yaw)
            if math.isfinite(h_guess):  # else the guessed height is off the graph: check it now
                check_now = False
                if g + 1 < cost.get(key(guess, k), math.inf):
                    unchecked.add(push(entry, Action.MOVE_FORWARD, guess, k, yaw, g + 1, h_guess))
        if check_now:
            moved = navgraph.try_move(np.array(p), np.array(target))
            if moved is not None:
                successors.append((Action.MOVE_FORWARD, (float(moved[0]), float(moved[1]), float(moved[2])), k, yaw))
        for action, q, kq, yaw_q in successors:
            q_key = key(q, kq)
            if g + 1 < cost.get(q_key, math.inf):
                cost[q_key] = g + 1
                push(entry, action, q, kq, yaw_q, g + 1, h(q, yaw_q))
    return None


def _unwind(came_from: list[tuple[int, Action | None, Point, float]], entry: int) -> tuple[list[Action], list[Point], Point]:
    end = came_from[entry][2]
    actions: list[Action] = []
    points: list[Point] = []
    while True:
        prev, action, _, _ = came_from[entry]
        if prev < 0:
            break
        assert action is not None
        actions.append(action)
        points.append(came_from[prev][2])
        entry = prev
    return actions[::-1], points[::-1], end
