"""EXPLORE (paper Sec. 3.5): fast thinking, argmax J(f) = α(k)·V(f) + β(k)·I(f|F), and slow thinking.

Per step: a confirmed target → NAVIGATE; a hole in the floor → INSPECT; stuck → RECOVER;
the floor budget spent with a way off the floor known → REMINISCE; no frontier left →
REMINISCE; else one step toward the chosen frontier. With reminiscing off, the floor budget
and an exhausted floor send the agent to a stair frontier (F_stair) instead, and on to CLIMB. The choice is kept `keep_choice_steps`
steps while it stays a frontier. The baselines' rules (nearest frontier, highest value V)
are the `selection` setting.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.agent.aerr_config import AerrConfig
from aerrnav.agent.floor_ledger import FloorLedger
from aerrnav.agent.handoff import ClimbOrder, Handoff
from aerrnav.agent.keypoint_views import KeypointViews
from aerrnav.agent.mode_inspect import HoleFinder
from aerrnav.agent.modes import Act, Event, act, emit
from aerrnav.agent.motion import Motion
from aerrnav.agent.slow_thinking import SlowThinking
from aerrnav.agent.stair_approach import StairApproach, VisitClock
from aerrnav.agent.stair_search import StairSearch
from aerrnav.agent.step_context import StepContext, xy_tuple
from aerrnav.agent.targets import TargetMemory
from aerrnav.datasets.env import Action
from aerrnav.planning.frontiers import Frontier, floor_frontiers
from aerrnav.planning.information import information_gains
from aerrnav.planning.objective import (
    FrontierChoice,
    alpha_beta,
    choose_frontier,
    exploration_reward_from,
    frontier_values,
    score_frontiers,
    travel_discounted_information,
)
from aerrnav.planning.paths import distance_field, nearest_traversable, traversable_mask
from aerrnav.planning.value_map import frontier_semantic_scores
from numpy.typing import NDArray


def open_frontiers(ctx: StepContext, config: AerrConfig, ledger: FloorLedger) -> list[Frontier]:
    """The floor's frontiers F_floor, less those near a dropped one."""
    if ctx.layers is None:
        return []
    floor, radius = ctx.floor_id or 0, config.explore.dropped_radius_m
    return [f for f in floor_frontiers(ctx.layers, config.frontiers)
            if not ledger.is_dropped(floor, np.array(f.xy_m), radius)]


def geodesic_distances(ctx: StepContext, xy: NDArray[np.float64], allow_unknown: bool,
                       search_radius_m: float) -> NDArray[np.float64]:
    """Geodesic distances (m) from the agent to (N, 2) points on this floor, off the stairs, within
    `search_radius_m` (a window the size of the explored area, not the whole grid); inf where no
    path. allow_unknown: unknown cells count as free (else only the known map)."""
    layers = ctx.layers
    assert layers is not None
    traversable = traversable_mask(layers, allow_unknown=allow_unknown, stairs=False)
    start = nearest_traversable(traversable, layers.frame, ctx.xy, 0.6)
    field_ = distance_field(traversable, layers.frame, start if start is not None else ctx.xy, search_radius_m)
    i, j, inside = layers.frame.ij_from_xy(xy)
    shape = layers.frame.shape
    return np.where(inside, field_.dist_m[np.clip(i, 0, shape[0] - 1), np.clip(j, 0, shape[1] - 1)], np.inf)


def still_frontier(ctx: StepContext, xy: tuple[float, float]) -> bool:
    """Whether a goal is still on the edge of the unknown: explored, with an unknown cell (not
    explored, not an obstacle) within 0.3 m."""
    layers = ctx.layers
    if layers is None:
        return False
    i, j, inside = layers.frame.ij_from_xy(np.array([xy]))
    if not inside[0] or not layers.explored[i[0], j[0]]:
        return False
    r = max(1, round(0.3 / layers.frame.cell_m))
    sl = (slice(max(0, i[0] - r), i[0] + r + 1), slice(max(0, j[0] - r), j[0] + r + 1))
    return bool((~layers.explored[sl] & (layers.obstacle_counts[sl] < layers.config.min_obstacle_points)).any())


@dataclass
class ExploreState:
    goal: FrontierChoice | None = None
    goal_steps: int = 0  # steps toward the current goal
    goal_chosen_step: int | None = None  # when J(f) was last evaluated
    frontiers_seen: int = 0  # N_total of ER(k): the most frontiers seen at once
    stair_xy: tuple[float, float] | None = None  # the stair frontier walked to (its staircase's centre, m)
    stair_clock: VisitClock = field(default_factory=VisitClock)


@dataclass
class _Candidates:
    frontiers: list[Frontier]
    xy: NDArray[np.float64]
    distance_m: NDArray[np.float64]


class ExploreMode:
    """Frontier exploration with fast and slow thinking."""

    def __init__(self, config: AerrConfig, targets: TargetMemory, ledger: FloorLedger, motion: Motion,
                 stairs: StairSearch, holes: HoleFinder, slow: SlowThinking, views: KeypointViews,
                 handoff: Handoff) -> None:
        self.config, self.targets, self.ledger, self.motion = config, targets, ledger, motion
        self.stairs, self.holes, self.slow, self.views, self.handoff = stairs, holes, slow, views, handoff
        self.approach = StairApproach(config.stair_visit, motion, stairs)
        self.by_stairs = not config.use_reminiscing and config.explore.stair_frontiers
        self.state = ExploreState()

    def enter(self, ctx: StepContext) -> None:
        self.state.goal, self.state.goal_steps, self.state.stair_xy = None, 0, None
        self.motion.restart_trail()

    def give_up(self, ctx: StepContext) -> None:
        if self.state.goal is not None:
            self.ledger.drop(ctx.floor_id or 0, self.state.goal.xy_m)
            self.state.goal = None

    def step(self, ctx: StepContext) -> Act:
        s, c = self.state, self.config
        if self.targets.confirmed(ctx.floor_id):
            return emit(Event.TARGET_CONFIRMED)
        if (hole := self.holes.hole_to_inspect(ctx)) is not None:
            self.handoff.hole_xy = hole
            return emit(Event.DROP_SEEN)
        if c.use_recovery and s.goal is not None and self.motion.stuck(c.recovery.n_rec, c.recovery.d_rec_m):
            self.handoff.frontier_goal = s.goal
            return emit(Event.STUCK)
        if self.by_stairs and s.stair_xy is not None:
            return self._walk_to_stairs(ctx)
        if self._floor_budget_spent(ctx):
            if c.use_reminiscing:
                self.handoff.floor_budget_spent = True
                return emit(Event.FLOOR_BUDGET_SPENT)
            if self.by_stairs and ctx.floor_id is not None:
                self.ledger.left_early.add(ctx.floor_id)  # to come back to once a floor is exhausted
                return self._head_for_stairs(ctx, finish_left_floors=False)
        choice = self._current_choice(ctx)
        if choice is not None:
            return act(self._walk(ctx, choice))
        if c.use_reminiscing:
            return emit(Event.NO_FRONTIERS)
        if ctx.floor_id is not None:
            self.ledger.explored.add(ctx.floor_id)
        return self._head_for_stairs(ctx, finish_left_floors=True) if self.by_stairs else emit(Event.EXHAUSTED)

    def _head_for_stairs(self, ctx: StepContext, finish_left_floors: bool) -> Act:
        """Walk to the nearest stair frontier to a floor not explored (F_stair); none: EXHAUSTED."""
        to_try = self.stairs.stairs_to_try(ctx, finish_left_floors)
        if not to_try:
            return emit(Event.EXHAUSTED)
        self.state.goal, self.state.stair_xy = None, xy_tuple(to_try[0].center_xy_m)
        self.state.stair_clock.reset()
        return self._walk_to_stairs(ctx)

    def _walk_to_stairs(self, ctx: StepContext) -> Act:
        s = self.state
        assert s.stair_xy is not None
        outcome = self.approach.step(ctx, s.stair_xy, s.stair_clock)
        if outcome.action is not None:
            ctx.frontier_xy = s.stair_xy
            return act(outcome.action)
        s.stair_xy = None
        if outcome.reached is not None:
            self.handoff.climb = ClimbOrder(outcome.reached, ctx.floor_id)
            return emit(Event.STAIRS_REACHED)
        if outcome.failed is not None:
            self.ledger.failed_stairs.append(xy_tuple(outcome.failed.center_xy_m))
        return act(Action.TURN_LEFT)

    def _floor_budget_spent(self, ctx: StepContext) -> bool:
        """Count the step on this floor; whether its budget is spent while a way off it is known and
        enough steps remain to use the next floor."""
        c, floor = self.config, ctx.floor_id
        if floor is None:
            return False
        spent = self.ledger.count_explore_step(floor, ctx.step)
        budget = self._floor_budget(floor)
        return (0 < budget <= spent and not self.ledger.finished_or_left(floor)
                and c.K_max - ctx.step >= c.explore.floor_change_min_steps_left
                and bool(self.stairs.stairs_to_try(ctx) or self.stairs.stair_sighting(floor) is not None))

    def _floor_budget(self, floor: int) -> int:
        """`floor_budget_steps`, or with `floor_budget_share_of_steps_left` at most that share of the
        steps left after the floor's first exploration step, less the floor change's own."""
        c = self.config
        budget, share = c.explore.floor_budget_steps, c.explore.floor_budget_share_of_steps_left
        if share is None or budget <= 0:
            return budget
        left = c.K_max - self.ledger.first_explore_step[floor] - c.explore.floor_change_min_steps_left
        return max(1, min(budget, int(share * left)))

    def _current_choice(self, ctx: StepContext) -> FrontierChoice | None:
        """The kept choice while fresh and still a frontier, else a new one (None: no frontier)."""
        s = self.state
        fresh = s.goal_chosen_step is not None and ctx.step - s.goal_chosen_step < self.config.explore.keep_choice_steps
        if s.goal is not None and fresh and still_frontier(ctx, s.goal.xy_m):
            return s.goal
        frontiers = open_frontiers(ctx, self.config, self.ledger)
        if not frontiers:
            return None
        choice = self._choose(ctx, frontiers)
        if choice is not None:
            s.goal_chosen_step = ctx.step
        return choice

    def _walk(self, ctx: StepContext, choice: FrontierChoice) -> Action:
        """One step toward the chosen frontier; a frontier reached twice, or without a path three times,
        or pursued `max_steps_per_goal` steps, is dropped (a drop hides frontiers close to it too)."""
        s, c = self.state, self.config.explore
        if s.goal is None or math.dist(choice.xy_m, s.goal.xy_m) > c.frontier_reached_m:
            s.goal_steps = 0
            self.motion.restart_trail()
        s.goal = choice
        s.goal_steps += 1
        ctx.frontier_xy = choice.xy_m
        floor = ctx.floor_id or 0
        if s.goal_steps > c.max_steps_per_goal:
            self.ledger.drop(floor, choice.xy_m)
            s.goal = None
            return Action.TURN_LEFT
        move = self.motion.move_to(ctx, np.array(choice.xy_m))
        if move.gave_up:
            self.give_up(ctx)
        if move.action is not None:
            return move.action
        reached = math.dist(ctx.xy, choice.xy_m) <= c.frontier_reached_m
        if reached:  # the view from here usually clears it
            self.views.add_open_view(ctx)
        if self.ledger.add_failure(choice.xy_m, 2 if reached else 1) >= 3:
            self.ledger.drop(floor, choice.xy_m)
        s.goal = None
        return Action.TURN_LEFT

    def _candidates(self, ctx: StepContext, frontiers: list[Frontier]) -> _Candidates:
        """Frontiers reachable on the known map (all when none is: a gap the agent cannot pass, a window,
        would cost max_steps_per_goal steps each); beside a railing only, under the railing focus,
        with unknown cells free when none of those is reachable (its gap is seen only edge-on)."""
        xy = np.array([f.xy_m for f in frontiers])
        d = geodesic_distances(ctx, xy, False, self.config.search_radius_m)
        reachable = np.isfinite(d)
        keep = reachable if reachable.any() else np.ones(len(frontiers), bool)
        if (rails := self.stairs.railing_cells(ctx)) is not None:
            beside = np.hypot(xy[:, None, 0] - rails[None, :, 0], xy[:, None, 1] - rails[None, :, 1]).min(axis=1)
            if (near := beside <= self.config.explore.railing_focus_radius_m).any():
                keep = near & reachable
                if not keep.any():
                    keep = near
                    d = geodesic_distances(ctx, xy, True, self.config.search_radius_m)
                self.ledger.count_railing_choice(ctx.floor_id or 0)
                ctx.events.append("railing_focus")
        if not keep.all():
            frontiers = [f for f, ok in zip(frontiers, keep, strict=True) if ok]
            xy, d = xy[keep], d[keep]
        return _Candidates(frontiers, xy, np.where(np.isfinite(d), d, 2 * self.config.search_radius_m))

    def _choose(self, ctx: StepContext, all_frontiers: list[Frontier]) -> FrontierChoice | None:
        """Fast thinking (argmax J), the baselines' rules, or slow thinking at a doorframe."""
        s, c, layers = self.state, self.config, ctx.layers
        assert layers is not None
        cand = self._candidates(ctx, all_frontiers)
        frontiers, xy, d = cand.frontiers, cand.xy, cand.distance_m
        s.frontiers_seen = max(s.frontiers_seen, len(frontiers))
        if c.selection == "nearest_frontier":
            k = int(np.argmin(d))
            return FrontierChoice(k, frontiers[k].xy_m, -float(d[k]), False)
        V = frontier_values(frontier_semantic_scores(layers.value, layers.confidence, layers.frame, xy, c.value_map), d,
                            c.objective)
        if c.selection == "greedy_value":
            k = int(np.argmax(V))
            ctx.J_terms = {"V": float(V[k])}
            return FrontierChoice(k, frontiers[k].xy_m, float(V[k]), False)
        gains = information_gains(frontiers, layers, c.information)
        n_union, n_explored = int(gains.union_revealable_cells), int(layers.explored.sum())
        er = exploration_reward_from(c.objective, n_union, n_explored, len(frontiers), s.frontiers_seen, ctx.step)
        info = travel_discounted_information(gains.raw, d, c.objective)
        J = score_frontiers(V, info, c.objective, er)
        ctx.scored_frontiers = [(f.xy_m, float(j)) for f, j in zip(frontiers, J, strict=True)]
        alpha, beta = alpha_beta(er, c.objective)
        terms = {"alpha": alpha, "beta": beta, "ER": er, "U_share": n_union / max(1, n_union + n_explored)}
        if c.use_reasoner and s.goal is not None and self.slow.holding():
            near = [k for k, f in enumerate(frontiers) if math.dist(f.xy_m, s.goal.xy_m) <= 1.0]
            if near:
                return FrontierChoice(near[0], frontiers[near[0]].xy_m, float(J[near[0]]), True)
        choice = None
        if c.use_reasoner and self.slow.due(ctx.step) and (k := self.slow.choose(ctx, frontiers, d)) is not None:
            choice = FrontierChoice(k, frontiers[k].xy_m, float(J[k]), False)
        else:
            choice = choose_frontier(J, xy, c.objective, s.goal)
        if choice is not None:
            k = choice.index
            ctx.J_terms = {"V": float(V[k]), "I": float(info[k]), "J": float(J[k]), **terms}
        return choice
