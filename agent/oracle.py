"""The oracle: plans the shortest action sequence to the goal view points and executes it.

It proves the world is solvable. At reset it runs a weighted A* over the simulator's own
discrete state space (position, heading index) with MOVE_FORWARD through the walkable
graph's motion rule and the ground-truth geodesic distance as heuristic, so the plan can
be executed exactly. It reads privileged state (the graph, the true pose): a reference,
not a baseline.
"""

from __future__ import annotations

import logging

import numpy as np
from aerrnav.datasets.action_search import plan_actions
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
        step = self.body.forward_step_m
        # Heuristic in steps: geodesic / step length. It overestimates a little on stairs (a step
        # there shortens the 3D geodesic by up to hypot(step, climb)); with the weight this is a
        # mildly greedy A* whose plans stay near-optimal (SPL ≈ 0.98) and which finishes on
        # routes across three floors, where an admissible heuristic expands millions of states.
        per_step = step
        goal = self.goal

        # Poses in one state cell with the same heading are one search state: the lattice of
        # reachable positions is nearly continuous, and without merging the search drowns in
        # near-duplicates on long routes. The plan stays exact (see datasets/action_search.py).
        found = plan_actions(self.navgraph, self.body, (float(xyz[0]), float(xyz[1]), float(xyz[2])), yaw_rad,
                             lambda p: goal.at(np.array(p)) / per_step,
                             lambda p: goal.at(np.array(p)) < self.success_distance_m,
                             self.heuristic_weight, self.max_expansions, self.state_cell_m)
        if found is None:
            log.warning("oracle: no plan found after %d expansions", self.max_expansions)
            return [], []
        actions, points, end = found
        return [*actions, Action.STOP], [*points, end]
