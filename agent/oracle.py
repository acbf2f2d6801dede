"""The oracle: plans the shortest action sequence to the goal view points and executes it.

It proves the world is solvable. It plans over the simulator's own discrete state space
(position, heading index) with MOVE_FORWARD through the walkable graph's motion rule
(datasets/action_search.py), so a plan executes exactly; the ground-truth geodesic distance
to the goal guides the search. It reads privileged state (the graph, the true pose): a
reference, not a baseline. Two strategies:

- "segments" (the default): the coarse plan is the geodesic field's descent, which already
  crosses the staircases; the exact A* then runs over short legs along it. Leg k ends at the
  first state whose geodesic distance to the goal has dropped by k × `segment_m`, the last at
  the goal test. A leg's heuristic is the geodesic distance left in the leg plus the turns
  needed to face the geodesic path `turn_lookahead_m` ahead; its moves are checked with the
  motion rule only when the search takes them up (`lazy_moves`), and each leg has a small
  expansion budget. When a leg runs out of it, the full search plans the rest from where
  the legs got. The goal's distance field is computed only out to the start's distance plus
  `field_slack_m`. On 3-floor houses an episode's planning takes a fourth to a fifth of the
  full search's time at commit 685a2d6, with a higher SPL (docs/BENCHMARKS.md, "Oracle:
  time per 3-floor episode").
- "full": one weighted A* from the pose to the goal test (the first oracle's search).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from aerrnav.datasets.action_search import Point, heading_after, plan_actions
from aerrnav.datasets.env import Action, AgentBody, Observation
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.goal_distance import GoalDistance
from aerrnav.datasets.navgraph import NavGraph

log = logging.getLogger(__name__)

Strategy = Literal["segments", "full"]
Plan = tuple[list[Action], list[Point]]


@dataclass
class OracleStats:
    """One episode's searches: every one run (replans included), legs handed to the full search,
    and bounded goal fields replaced by the whole one (no plan within the bound)."""

    searches: int = 0
    fallbacks: int = 0
    whole_fields: int = 0


class GeodesicGuide:
    """The geodesic field as a heading-aware A* heuristic, in steps.

    `steps_left(p, floor_m)`: geodesic distance from p down to `floor_m`, over the step length;
    `turns(p, yaw)`: the turns that bring heading yaw within half a turn of the direction from
    p to the point `lookahead_m` along its geodesic path. Both look up p's node; the last
    lookup is kept, as the search asks both for the same point in a row.
    """

    def __init__(self, navgraph: NavGraph, goal: GoalDistance, body: AgentBody, lookahead_m: float) -> None:
        self.navgraph = navgraph
        self.goal = goal
        self.step_m = body.forward_step_m
        self.turn_rad = math.radians(body.turn_angle_deg)
        self.lookahead_hops = max(1, round(lookahead_m / navgraph.cell_m))
        self._last: tuple[Point, int] | None = None
        self._direction: dict[int, float | None] = {}

    def node(self, p: Point) -> int:
        if self._last is None or self._last[0] != p:
            self._last = (p, self.navgraph.locate(np.array(p)))
        return self._last[1]

    def distance_m(self, p: Point) -> float:
        node = self.node(p)
        return float(self.goal.field_m[node]) if node >= 0 else math.inf

    def steps_left(self, p: Point, floor_m: float) -> float:
        return max(0.0, self.distance_m(p) - floor_m) / self.step_m

    def turns(self, p: Point, yaw_rad: float) -> float:
        node = self.node(p)
        direction = self._path_direction(node) if node >= 0 else None
        if direction is None:
            return 0.0
        off = abs((direction - yaw_rad + math.pi) % (2 * math.pi) - math.pi)
        return float(max(0, math.ceil((off - 0.5 * self.turn_rad) / self.turn_rad - 1e-9)))

    def _path_direction(self, node: int) -> float | None:
        """Heading (rad) from a node to the node `lookahead_hops` along its geodesic path; None at a source."""
        if node not in self._direction:
            predecessors, xyz = self.goal.predecessors, self.navgraph.node_xyz
            ahead = node
            for _ in range(self.lookahead_hops):
                if predecessors[ahead] < 0:
                    break
                ahead = int(predecessors[ahead])
            self._direction[node] = None if ahead == node else math.atan2(xyz[ahead, 1] - xyz[node, 1],
                                                                         xyz[ahead, 0] - xyz[node, 0])
        return self._direction[node]


class OracleAgent:
    """Executes an exact plan; replans if the observed pose leaves the plan.

    heuristic_weight, max_expansions: the full search's weight and budget; state_cell_m: poses
    in one cell (m) with the same heading are one search state (both strategies). strategy:
    "segments" or "full" (module docstring). segment_m: geodesic progress per leg (m);
    segment_weight: the legs' heuristic weight; segment_max_expansions: a leg's budget before
    the full search takes over; turn_lookahead_m: how far along the geodesic path the legs'
    turn estimate looks (m); field_slack_m: "segments" computes the goal's distance field only
    out to the episode's start distance plus this (m; None: all of it), the region a plan
    from the start stays in (with no plan there, the whole field is computed and the legs
    search again).
    """

    name = "oracle"
    needs_images = False  # it reads the true pose only: the simulator skips rendering

    def __init__(self, navgraph: NavGraph, body: AgentBody, success_distance_m: float,
                 heuristic_weight: float = 1.5, max_expansions: int = 300_000,
                 state_cell_m: float = 0.05, *, strategy: Strategy = "segments", segment_m: float = 1.0,
                 segment_weight: float = 2.0, segment_max_expansions: int = 2000,
                 turn_lookahead_m: float = 0.5, field_slack_m: float | None = 2.0) -> None:
        if strategy not in ("segments", "full"):
            raise ValueError(f"unknown oracle strategy {strategy!r}; known: segments, full")
        if segment_m <= 0:
            raise ValueError(f"segment_m must be positive, got {segment_m}")
        self.navgraph = navgraph
        self.body = body
        self.success_distance_m = success_distance_m
        self.heuristic_weight = heuristic_weight
        self.max_expansions = max_expansions
        self.state_cell_m = state_cell_m
        self.strategy: Strategy = strategy
        self.segment_m = segment_m
        self.segment_weight = segment_weight
        self.segment_max_expansions = segment_max_expansions
        self.turn_lookahead_m = turn_lookahead_m
        self.field_slack_m = field_slack_m
        self.goal: GoalDistance | None = None
        self._episode: Episode | None = None
        self.stats = OracleStats()
        self._plan: list[Action] = []
        self._expected: list[Point] = []

    def reset(self, episode: Episode) -> None:
        self._episode = episode
        self.goal = GoalDistance(self.navgraph, episode, self._field_limit_m(episode))
        self.stats = OracleStats()
        self._plan, self._expected = [], []

    def act(self, observation: Observation) -> Action:
        pose = observation.extras.get("true_pose", observation.pose)
        xyz = np.array(pose.xyz_world)
        if not self._plan or np.linalg.norm(xyz - np.array(self._expected[0])) > 1e-3:
            self._plan, self._expected = self.plan(xyz, pose.yaw_rad)
            if not self._plan:
                return Action.STOP
        self._expected.pop(0)
        return self._plan.pop(0)

    def plan(self, xyz: np.ndarray, yaw_rad: float) -> Plan:
        """Actions from (xyz, yaw) to STOP at the goal and the pose point expected before each;
        empty when no plan was found."""
        assert self.goal is not None, "reset() first"
        self.stats.searches += 1
        start = (float(xyz[0]), float(xyz[1]), float(xyz[2]))
        found = self._full(start, yaw_rad) if self.strategy == "full" else self._segments(start, yaw_rad)
        if found is None and math.isfinite(self.goal.limit_m):
            log.info("oracle: no plan within %.1f m of the goal; the whole distance field", self.goal.limit_m)
            assert self._episode is not None
            self.goal = GoalDistance(self.navgraph, self._episode)
            self.stats.whole_fields += 1
            found = self._segments(start, yaw_rad)
        if found is None:
            return [], []
        actions, points, end = found
        return [*actions, Action.STOP], [*points, end]

    def _field_limit_m(self, episode: Episode) -> float:
        """How far from the goal its distance field is needed: the start's distance plus the slack."""
        if self.strategy == "full" or self.field_slack_m is None or not math.isfinite(episode.geodesic_distance_m):
            return math.inf
        return episode.geodesic_distance_m + self.field_slack_m

    def _reached_goal(self, p: Point) -> bool:
        assert self.goal is not None
        return self.goal.at(np.array(p)) < self.success_distance_m

    def _full(self, start: Point, yaw_rad: float) -> tuple[list[Action], list[Point], Point] | None:
        """One weighted A* from (start, yaw) to the goal test."""
        goal = self.goal
        assert goal is not None
        # Heuristic in steps: geodesic / step length. It overestimates a little on stairs (a step
        # there shortens the 3D geodesic by up to hypot(step, climb)); with the weight this is a
        # mildly greedy A* whose plans stay near-optimal (SPL ≈ 0.96) and which finishes on
        # routes across three floors, where an admissible heuristic expands millions of states.
        # Poses in one state cell with the same heading are one search state: the lattice of
        # reachable positions is nearly continuous, and without merging the search drowns in
        # near-duplicates on long routes. The plan stays exact (see datasets/action_search.py).
        per_step = self.body.forward_step_m
        found = plan_actions(self.navgraph, self.body, start, yaw_rad, lambda p: goal.at(np.array(p)) / per_step,
                             self._reached_goal, self.heuristic_weight, self.max_expansions, self.state_cell_m)
        if found is None:
            log.warning("oracle: no plan found after %d expansions", self.max_expansions)
        return found

    def _segments(self, start: Point, yaw_rad: float) -> tuple[list[Action], list[Point], Point] | None:
        """Legs of `segment_m` geodesic progress, each an exact A* from where the last ended."""
        assert self.goal is not None
        guide = GeodesicGuide(self.navgraph, self.goal, self.body, self.turn_lookahead_m)
        distance = guide.distance_m(start)
        if not math.isfinite(distance):
            if not math.isfinite(self.goal.limit_m):
                log.warning("oracle: the goal is not reachable on the walkable graph from %s", start)
            return None
        # Leg ends: geodesic distance floors every segment_m down from the start; none closer
        # to the goal than half a leg, where the last leg (to the goal test) takes over.
        floors = list(np.arange(distance - self.segment_m, 0.5 * self.segment_m, -self.segment_m))
        actions: list[Action] = []
        points: list[Point] = []
        p, yaw = start, yaw_rad
        for floor_m in [*floors, None]:
            found = self._leg(guide, p, yaw, None if floor_m is None else float(floor_m))
            if found is None:
                self.stats.fallbacks += 1
                log.info("oracle: a leg ran out of %d expansions %.1f m from the goal; the full search plans the rest",
                         self.segment_max_expansions, guide.distance_m(p))
                rest = self._full(p, yaw)
                if rest is None:
                    return None
                return actions + rest[0], points + rest[1], rest[2]
            leg_actions, leg_points, p = found
            actions += leg_actions
            points += leg_points
            yaw = heading_after(yaw, leg_actions, self.body)
        return actions, points, p

    def _leg(self, guide: GeodesicGuide, start: Point, yaw_rad: float,
             floor_m: float | None) -> tuple[list[Action], list[Point], Point] | None:
        """One leg's A*: down to geodesic distance `floor_m`, or to the goal test when None."""
        if floor_m is None:
            return plan_actions(self.navgraph, self.body, start, yaw_rad, lambda q: guide.steps_left(q, 0.0),
                                self._reached_goal, self.segment_weight, self.segment_max_expansions,
                                self.state_cell_m, turn_steps=guide.turns, lazy_moves=True)
        return plan_actions(self.navgraph, self.body, start, yaw_rad, lambda q: guide.steps_left(q, floor_m),
                            lambda q: guide.distance_m(q) <= floor_m, self.segment_weight,
                            self.segment_max_expansions, self.state_cell_m, turn_steps=guide.turns, lazy_moves=True)
