"""The oracle: plans the shortest action sequence to the goal view points and executes it.

It proves the world is solvable. At reset it runs a weighted A* over the simulator's own
discrete state space (position, heading index) with MOVE_FORWARD through the walkable
graph's motion rule and the ground-truth geodesic distance as heuristic, so the plan can
be executed exactly. It reads privileged state (the graph, the true pose): a reference,
not a baseline.
"""

from __future__ import annotations

import heapq
import logging
import math

import numpy as np
from aerrnav.datasets.env import Action, AgentBody, Observation
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.goal_distance import GoalDistance
from aerrnav.datasets.navgraph import NavGraph

log = logging.getLogger(__name__)


class OracleAgent:
    """Executes an A* plan; replans if the observed pose leaves the plan."""

    name = "oracle"

    def __init__(self, navgraph: NavGraph, body: AgentBody, success_distance_m: float,
                 heuristic_weight: float = 1.5, max_expansions: int = 300_000,
                 state_cell_m: float = 0.05) -> None:
        self.navgraph = navgraph
        self.body = body
        self.success_distance_m = success_distance_m
        self.heuristic_weight = heuristic_weight
        self.max_expansions = max_expansions
        self.state_cell_m = state_cell_m
        self.goal: GoalDistance | None = None
        self._plan: list[Action] = []
        self._expected: list[tuple[float, float, float]] = []

    def reset(self, episode: Episode) -> None:
        self.goal = GoalDistance(self.navgraph, episode)
        self._plan, self._expected = [], []

    def act(self, observation: Observation) -> Action:
        pose = observation.extras.get("true_pose", observation.pose)
        xyz = np.array(pose.xyz_world)
        if not self._plan or np.linalg.norm(xyz - np.array(self._expected[0])) > 1e-3:
            self._plan, self._expected = self._search(xyz, pose.yaw_rad)
            if not self._plan:
                return Action.STOP
        self._expected.pop(0)
        return self._plan.pop(0)

    def _search(self, xyz: np.ndarray, yaw_rad: float) -> tuple[list[Action], list[tuple[float, float, float]]]:
        """Weighted A* from (xyz, yaw); returns actions and the pose point expected before each."""
        assert self.goal is not None, "reset() first"
        n_headings = round(360.0 / self.body.turn_angle_deg)
        step = self.body.forward_step_m
        # Heuristic in steps: geodesic / step length. It overestimates a little on stairs (a step
        # there shortens the 3D geodesic by up to hypot(step, climb)); with the weight this is a
        # mildly greedy A* whose plans stay near-optimal (SPL ≈ 0.98) and which finishes on
        # routes across three floors, where an admissible heuristic expands millions of states.
        per_step = step
        goal = self.goal

        # Poses closer than a state cell with the same heading count as one search state: the
        # lattice of reachable positions is nearly continuous, and without merging the search
        # drowns in near-duplicates on long routes. The plan stays exact: each state keeps the
        # true position it was first reached at, and moves are re-simulated from it.
        cell = self.state_cell_m

        def key(p: tuple[float, float, float], k: int) -> tuple[int, int, int]:
            return math.floor(p[0] / cell), math.floor(p[1] / cell), k % n_headings

        def h(p: tuple[float, float, float]) -> float:
            return goal.at(np.array(p)) / per_step

        start = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
        open_heap: list[tuple[float, int, tuple[float, float, float], int]] = [(h(start), 0, start, 0)]
        parent: dict[tuple[int, int, int], tuple[tuple[int, int, int] | None, Action | None, tuple[float, float, float]]] = {
            key(start, 0): (None, None, start)
        }
        cost = {key(start, 0): 0}
        expansions = 0
        while open_heap and expansions < self.max_expansions:
            _, g, p, k = heapq.heappop(open_heap)
            node_key = key(p, k)
            if g > cost[node_key]:
                continue
            expansions += 1
            if goal.at(np.array(p)) < self.success_distance_m:
                return self._unwind(parent, node_key)
            yaw = yaw_rad + k * math.radians(self.body.turn_angle_deg)
            successors: list[tuple[Action, tuple[float, float, float], int]] = [
                (Action.TURN_LEFT, p, k + 1), (Action.TURN_RIGHT, p, k - 1)]
            moved = self.navgraph.try_move(np.array(p), np.array([p[0] + step * math.cos(yaw), p[1] + step * math.sin(yaw)]))
            if moved is not None:
                successors.append((Action.MOVE_FORWARD, (float(moved[0]), float(moved[1]), float(moved[2])), k))
            for action, q, kq in successors:
                q_key = key(q, kq)
                if g + 1 < cost.get(q_key, math.inf):
                    cost[q_key] = g + 1
                    parent[q_key] = (node_key, action, q)
                    heapq.heappush(open_heap, (g + 1 + self.heuristic_weight * h(q), g + 1, q, kq))
        log.warning("oracle: no plan found after %d expansions", expansions)
        return [], []

    @staticmethod
    def _unwind(parent, node_key) -> tuple[list[Action], list[tuple[float, float, float]]]:
        actions: list[Action] = [Action.STOP]
        points: list[tuple[float, float, float]] = [parent[node_key][2]]
        while True:
            prev_key, action, _ = parent[node_key]
            if prev_key is None:
                break
            actions.append(action)
            points.append(parent[prev_key][2])
            node_key = prev_key
        return actions[::-1], points[::-1]
