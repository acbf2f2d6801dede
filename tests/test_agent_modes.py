"""The AERR modes through their public interfaces: one test per transition, and each mode's rules."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from aerrnav.agent import mode_explore, mode_reminisce
from aerrnav.agent.handoff import ClimbOrder
from aerrnav.agent.mode_climb import climb_line
from aerrnav.agent.mode_explore import open_frontiers
from aerrnav.agent.modes import TRANSITIONS, Event, Mode, act, emit
from aerrnav.agent.reminisce_plan import Visit, VisitKind
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.stairs import StairDetection
from aerrnav.planning.frontiers import floor_frontiers
from aerrnav.planning.objective import FrontierChoice

from tests.agent_support import (
    confirmed_target,
    context,
    empty_layers,
    put_sighting,
    small_world,
    stair_at,
    synthetic_context,
    warmed_agent,
)

TESTED: set[tuple[Mode, Event]] = set()


def _covers(mode: Mode, event: Event) -> None:
    assert (mode, event) in TRANSITIONS
    TESTED.add((mode, event))


@pytest.fixture(scope="module")
def world():
    return small_world()


def _no_frontiers(monkeypatch) -> None:
    for module in (mode_explore, mode_reminisce):
        monkeypatch.setattr(module, "open_frontiers", lambda ctx, config, ledger: [])


def test_spin_then_explore(world) -> None:
    agent, obs = warmed_agent(world)
    for _ in range(13 - agent.step):
        obs = world[1].step(agent.act(obs))
    assert agent.records[11].mode == "spin" and "spin_done" in agent.records[12].events
    assert "spin -> explore (spin_done)" in agent.records[12].transitions
    assert agent.mode in (Mode.EXPLORE, Mode.RECOVER, Mode.NAVIGATE)
    _covers(Mode.SPIN, Event.SPIN_DONE)


@pytest.mark.parametrize("mode", [Mode.SPIN, Mode.EXPLORE, Mode.RECOVER, Mode.REMINISCE, Mode.INSPECT])
def test_confirmed_target_switches_to_navigate(world, mode: Mode) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    confirmed_target(agent, ctx.xy, 2.0, ctx.floor_id)
    agent.parts.handoff.hole_xy = (float(ctx.xy[0]), float(ctx.xy[1]))
    agent.parts.modes[mode].enter(ctx)
    assert agent.parts.modes[mode].step(ctx) == emit(Event.TARGET_CONFIRMED)
    assert TRANSITIONS[(mode, Event.TARGET_CONFIRMED)] is Mode.NAVIGATE
    _covers(mode, Event.TARGET_CONFIRMED)


def test_explore_stuck_and_no_frontiers(world, monkeypatch) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    explore, motion = agent.parts.modes[Mode.EXPLORE], agent.parts.motion
    frontiers = open_frontiers(ctx, agent.config, agent.parts.ledger)
    assert frontiers, "after the first look around there are frontiers"
    explore.state.goal = FrontierChoice(0, frontiers[0].xy_m, 1.0, False)
    n = agent.config.recovery.n_rec
    motion.state.trail_xy = [(float(ctx.xy[0]), float(ctx.xy[1]))] * n
    motion.state.actions = [Action.MOVE_FORWARD] * n
    assert explore.step(ctx) == emit(Event.STUCK)
    assert agent.parts.handoff.frontier_goal == explore.state.goal, "RECOVER is handed the frontier"
    _covers(Mode.EXPLORE, Event.STUCK)
    _no_frontiers(monkeypatch)
    explore.state.goal = None  # a fresh choice is due
    assert explore.step(ctx) == emit(Event.NO_FRONTIERS)
    _covers(Mode.EXPLORE, Event.NO_FRONTIERS)


def test_floor_budget_sends_the_agent_to_known_stairs(world) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    explore = p.modes[Mode.EXPLORE]
    explore.enter(ctx)
    assert open_frontiers(ctx, agent.config, p.ledger), "frontiers remain on this floor"
    p.ledger.explore_steps[ctx.floor_id] = agent.config.explore.floor_budget_steps
    p.sightings.cells.clear()
    assert explore.step(ctx).event is not Event.FLOOR_BUDGET_SPENT, "no staircase known or seen: explored on"
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)]
    assert explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT) and p.handoff.floor_budget_spent
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    assert reminisce.step(ctx).event is not Event.NEW_FRONTIERS, "frontiers on a floor left early do not hold it"
    assert reminisce.state.queue and reminisce.state.queue[-1].kind is VisitKind.STAIRS
    assert ctx.floor_id in p.ledger.left_early
    _covers(Mode.EXPLORE, Event.FLOOR_BUDGET_SPENT)


@pytest.mark.parametrize("share", [0.5, None])
def test_a_floor_reached_late_gets_a_shorter_budget(world, share: float | None) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    explore = p.modes[Mode.EXPLORE]
    section = explore.config.explore.model_copy(update={"floor_budget_share_of_steps_left": share})
    explore.config = explore.config.model_copy(update={"explore": section})
    explore.enter(ctx)
    p.sightings.cells.clear()
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)]
    c = explore.config
    p.ledger.first_explore_step[ctx.floor_id] = c.K_max - c.explore.floor_change_min_steps_left - 100
    p.ledger.explore_steps[ctx.floor_id] = 48  # this step is the 49th: one short of 0.5 × 100
    assert explore.step(ctx).event is not Event.FLOOR_BUDGET_SPENT
    fired = explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT)  # the 50th
    assert fired is (share is not None), "half the 100 steps left after the floor change's own"


@pytest.mark.parametrize("rearm", [True, False])
def test_a_failed_floor_budget_errand_rearms_the_budget(world, rearm: bool) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    explore, reminisce = p.modes[Mode.EXPLORE], p.modes[Mode.REMINISCE]
    if not rearm:
        section = reminisce.config.reminisce.model_copy(update={"rearm_floor_budget": False})
        reminisce.config = reminisce.config.model_copy(update={"reminisce": section})
    explore.enter(ctx)
    p.ledger.explore_steps[ctx.floor_id] = agent.config.explore.floor_budget_steps
    p.sightings.cells.clear()
    first = stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)
    p.mapper.stairs = [first]
    assert explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT)
    reminisce.enter(ctx)
    reminisce.step(ctx)
    assert ctx.floor_id in p.ledger.left_early, "the errand leaves the floor early"
    p.ledger.failed_stairs.append((float(first.center_xy_m[0]), float(first.center_xy_m[1])))
    reminisce.state.queue = []  # the errand's visits are done: none worked
    assert reminisce.step(ctx) == emit(Event.NEW_FRONTIERS), "frontiers remain: the floor is explored on"
    assert (ctx.floor_id in p.ledger.left_early) is not rearm
    explore.enter(ctx)
    p.mapper.stairs = [first, stair_at(ctx.xy + np.array([-2.0, 0.0]), ctx.floor_id, None)]  # mapped later
    fired = explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT)
    assert fired is rearm, "the budget fires again for the staircase found after the errand"


def test_the_floor_budget_keeps_the_agent_on_its_floor_near_the_end(world) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    c, p = agent.config, agent.parts
    explore = p.modes[Mode.EXPLORE]
    explore.enter(ctx)
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)]
    p.ledger.explore_steps[ctx.floor_id] = c.explore.floor_budget_steps
    ctx.step = c.K_max - c.explore.floor_change_min_steps_left + 1  # too few steps left for a floor change
    assert explore.step(ctx).event is not Event.FLOOR_BUDGET_SPENT
    explore.state.goal, ctx.step = None, c.K_max - c.explore.floor_change_min_steps_left - 1
    assert explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT)


def test_stairs_seen_but_not_mapped_are_looked_for_then_climbed(world) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    p.mapper.stairs = []
    p.sightings.cells.clear()
    explore = p.modes[Mode.EXPLORE]
    explore.enter(ctx)
    p.ledger.explore_steps[ctx.floor_id] = agent.config.explore.floor_budget_steps
    assert explore.step(ctx).event is not Event.FLOOR_BUDGET_SPENT
    seen = (float(ctx.xy[0]) + 3.0, float(ctx.xy[1]))
    cell = put_sighting(agent, ctx.floor_id, seen, 1, 0.3)
    assert explore.step(ctx) == emit(Event.FLOOR_BUDGET_SPENT)  # detected stairs are worth a look
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    reminisce.step(ctx)
    assert reminisce.state.queue[0].kind is VisitKind.STAIR_SIGHTING
    assert math.dist(reminisce.state.queue[0].xy, seen) < cell
    assert ctx.visit == VisitKind.STAIR_SIGHTING.value and ctx.frontier_xy == reminisce.state.queue[0].xy  # recorded
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)]  # mapped on the way
    answer = reminisce.step(ctx)
    assert answer.event is None and answer.action is not None
    assert [v.kind for v in reminisce.state.queue] == [VisitKind.STAIRS]  # the search is over: go and climb


def test_the_head_of_a_flight_going_down_is_looked_at_tilted(world) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    p.mapper.stairs = []
    head = (float(ctx.xy[0]) + 0.5, float(ctx.xy[1]))  # within reach: the visit ends here
    put_sighting(agent, ctx.floor_id, head, -1, -0.15)
    p.handoff.floor_budget_spent = True
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    reminisce.step(ctx)
    tilted = reminisce.state.tilted
    assert all(v.kind is not VisitKind.STAIR_SIGHTING for v in reminisce.state.queue)  # visited
    assert Action.LOOK_DOWN in tilted and tilted[-1] is Action.LOOK_UP
    assert tilted.index(Action.LOOK_UP) - tilted.index(Action.LOOK_DOWN) == 5  # a sweep either side
    queued = list(tilted)
    assert [reminisce.step(ctx) for _ in queued] == [act(a) for a in queued]  # before anything else
    assert reminisce.state.tilted == []


def test_a_floor_left_on_its_budget_is_finished_once_another_is_exhausted(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    p = agent.parts
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, 7)]
    p.ledger.left_early = {7}
    assert p.stairs.stairs_to_try(ctx) == []  # the budget never sends the agent back
    assert p.stairs.stairs_to_try(ctx, finish_left_floors=True) == p.mapper.stairs  # exhausted: go back, finish 7
    p.ledger.explored.add(7)
    assert p.stairs.stairs_to_try(ctx, finish_left_floors=True) == []


def test_recover_plans_once_then_returns(world) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    frontiers = open_frontiers(ctx, agent.config, p.ledger)
    far = max(frontiers, key=lambda f: math.dist(f.xy_m, ctx.xy))
    p.handoff.frontier_goal = FrontierChoice(0, far.xy_m, 1.0, False)
    recover = p.modes[Mode.RECOVER]
    recover.enter(ctx)
    answer = recover.step(ctx)
    assert (answer.event is None and answer.action is not None) or answer.event is Event.RECOVERED
    kind = "recover far" if math.dist(far.xy_m, ctx.xy) > agent.config.recovery.far_threshold_m else "recover near"
    assert ctx.reasoner.startswith(kind)
    recover.state.waypoints, recover.state.queued = [], []
    assert recover.step(ctx) == emit(Event.RECOVERED)
    _covers(Mode.RECOVER, Event.RECOVERED)


def test_reminisce_events(world, monkeypatch) -> None:
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    assert reminisce.step(ctx) == emit(Event.NEW_FRONTIERS)
    _covers(Mode.REMINISCE, Event.NEW_FRONTIERS)

    _no_frontiers(monkeypatch)
    reminisce.enter(ctx)
    p.mapper.stairs = [stair_at(ctx.xy, ctx.floor_id, None)]
    assert reminisce.step(ctx) == emit(Event.STAIRS_REACHED)
    assert p.handoff.climb is not None and p.handoff.climb.from_floor == ctx.floor_id
    _covers(Mode.REMINISCE, Event.STAIRS_REACHED)

    p.mapper.stairs = []
    p.sightings.cells.clear()
    p.keypoints.graph.clear()  # no keypoints to revisit
    reminisce.enter(ctx)
    assert reminisce.step(ctx) == emit(Event.EXHAUSTED)
    _covers(Mode.REMINISCE, Event.EXHAUSTED)


def _floor_with_every_frontier_dropped(world):
    """A warmed agent with no stairs, no keypoints and every frontier of its floor dropped."""
    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    p.mapper.stairs = []
    p.sightings.cells.clear()
    p.keypoints.graph.clear()
    _drop_every_frontier(agent, ctx)
    return agent, ctx


def _drop_every_frontier(agent, ctx) -> None:
    for f in floor_frontiers(ctx.layers, agent.config.frontiers):
        agent.parts.ledger.drop(ctx.floor_id, f.xy_m)


def test_an_exhausted_floor_reopens_its_dropped_frontiers_once(world) -> None:
    agent, ctx = _floor_with_every_frontier_dropped(world)
    p = agent.parts
    reminisce = p.modes[Mode.REMINISCE]
    assert open_frontiers(ctx, agent.config, p.ledger) == []
    reminisce.enter(ctx)
    assert reminisce.step(ctx) == emit(Event.NEW_FRONTIERS)  # reopened, not STOP
    assert open_frontiers(ctx, agent.config, p.ledger) and ctx.floor_id not in p.ledger.explored
    _drop_every_frontier(agent, ctx)
    reminisce.enter(ctx)
    assert reminisce.step(ctx) == emit(Event.EXHAUSTED)  # once per floor


def test_no_reopening_without_the_steps_to_use_it(world) -> None:
    agent, ctx = _floor_with_every_frontier_dropped(world)
    ctx.step = agent.config.K_max - agent.config.reminisce.reopen_min_steps_left + 1
    reminisce = agent.parts.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    assert reminisce.step(ctx) == emit(Event.EXHAUSTED)


def test_a_sighting_inside_an_unmapped_pocket_of_its_object_is_still_visited(world) -> None:
    """A sofa seen once from a doorway: its outline is mapped, the cells under it are not, and its
    centre lies in that unknown pocket, which no path enters. The visit goes to the reachable
    cell nearest it instead of being dropped at once."""
    from aerrnav.agent.targets import TargetCandidate

    agent, obs = warmed_agent(world)
    layers = empty_layers((160, 160))
    layers.explored[:] = True
    layers.obstacle_counts[100:141, 60:101] = 5  # the sofa, 2.0 x 2.0 m at x 5.0–7.0, y 3.0–5.0 ...
    layers.obstacle_counts[104:137, 64:97] = 0  # ... its outline mapped, the cells under it ...
    layers.explored[104:137, 64:97] = False  # ... never seen
    sofa = TargetCandidate(0, "sofa", np.array([[6.0, 4.0, 0.4]]), 0, {10}, 0.8, looks={10}, seen_from_xy=[(2.0, 4.0)])
    p = agent.parts
    p.targets.candidates = [sofa]
    p.mapper.stairs = []
    p.handoff.floor_budget_spent = True
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.state.started = True
    reminisce.state.queue = [Visit(VisitKind.SIGHTING, (6.0, 4.0))]
    answer = reminisce.step(synthetic_context(obs, layers, (2.0, 4.0)))
    assert answer.event is None and answer.action is not None
    assert reminisce.state.queue == [Visit(VisitKind.SIGHTING, (6.0, 4.0))] and not sofa.rejected


def test_a_stair_visit_keeps_its_goal_while_the_mapped_entry_jitters(world) -> None:
    from aerrnav.planning.paths import traversable_mask

    agent, obs = warmed_agent(world, steps=14)
    ctx = context(agent, obs)
    layers = ctx.layers
    assert layers is not None
    reminisce = agent.parts.modes[Mode.REMINISCE]
    stair = stair_at(ctx.xy + np.array([1.0, 0.0]), ctx.floor_id, None)
    x, y, z = stair.bottom_entry_xyz_m  # type: ignore[misc]
    queued = (x + 0.5, y + 0.5)
    goal = reminisce.approach.entry_goal(ctx, queued, stair)
    i, j, _ = layers.frame.ij_from_xy(goal[None])
    assert traversable_mask(layers, allow_unknown=False, stairs=False)[i[0], j[0]], "a known cell off the flight"
    assert math.dist(goal, (x, y)) <= 1.0 + layers.frame.cell_m
    jittered = dataclasses.replace(stair, bottom_entry_xyz_m=(x, y + 0.3, z))
    assert np.allclose(reminisce.approach.entry_goal(ctx, queued, jittered), goal)
    moved = dataclasses.replace(stair, bottom_entry_xyz_m=(x - 2.0, y, z))
    assert not np.allclose(reminisce.approach.entry_goal(ctx, queued, moved), goal)


def test_slow_thinking_offers_only_frontiers_near_enough(world, monkeypatch) -> None:
    from aerrnav.agent import slow_thinking
    from aerrnav.agent.doorframes import ImageRegion
    from aerrnav.agent.slow_thinking import SlowThinking

    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    frontiers = open_frontiers(ctx, agent.config, agent.parts.ledger)
    assert frontiers
    whole = ImageRegion(0, 160, "door", 0.0, 2 * math.pi)  # every bearing is inside
    monkeypatch.setattr(slow_thinking, "split_by_doorframes", lambda obs, cats: [whole, whole])
    asked: list[int] = []
    monkeypatch.setattr(agent.backends.reasoner, "choose_waypoint", lambda target, cands: (asked.append(len(cands)) or 0, ""))
    slow = SlowThinking(agent.config.slow_thinking, agent.backends)
    far = np.full(len(frontiers), agent.config.slow_thinking.max_distance_m + 1.0)
    assert slow.choose(ctx, frontiers, far) is None and asked == []
    near = np.full(len(frontiers), 1.0)
    assert slow.choose(ctx, frontiers, near) is not None and asked == [2]
    assert slow.holding() and not slow.due(ctx.step)


def _climb_from(agent, ctx, stair: StairDetection, from_floor: int | None, steps: int = 0):
    agent.parts.mapper.stairs = [stair]
    agent.parts.handoff.climb = ClimbOrder(stair, from_floor)
    climb = agent.parts.modes[Mode.CLIMB]
    climb.enter(ctx)
    climb.state.steps = steps
    if steps:  # that many steps without progress
        climb.state.best_z_m = math.inf
    return climb


def test_climb_arrives_or_fails(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    floor = ctx.floor_id
    # Climbing from floor 7 up to this floor: the stair's top entry is where the agent stands.
    box = stair_at(ctx.xy - np.array([1.0, 0.0]), 7, floor)
    up = StairDetection(7, floor, box.footprint_xy_m, box.cells_ij, (ctx.xy[0] - 1.0, ctx.xy[1], 0.0),
                        (ctx.xy[0], ctx.xy[1], 0.0), 0.0, 0.0, 0.17, 0.28, 10, (0.17, 2.8), 0.9,
                        np.array([[ctx.xy[0] - 0.5, ctx.xy[1], 0.1]]))
    assert _climb_from(agent, ctx, up, 7).step(ctx) == emit(Event.NEW_FLOOR)
    _covers(Mode.CLIMB, Event.NEW_FLOOR)
    stuck = StairDetection(floor, None, up.footprint_xy_m, up.cells_ij, (ctx.xy[0] + 3, ctx.xy[1], 0.0), None,
                           0.0, 0.0, 0.17, 0.28, 3, (0.17, 0.6), 0.5, np.array([[ctx.xy[0] + 3.5, ctx.xy[1], 0.2]]))
    climb = _climb_from(agent, ctx, stuck, floor, steps=agent.config.climb.max_steps + 1)
    assert climb.step(ctx) == emit(Event.CLIMB_FAILED)
    assert agent.parts.ledger.stairs_failed_near(stuck.center_xy_m)
    _covers(Mode.CLIMB, Event.CLIMB_FAILED)


@pytest.mark.parametrize("walk_to_foot", [False, True])
def test_a_climb_begun_beside_the_flight_walks_to_its_foot_first(world, walk_to_foot) -> None:
    """`ClimbConfig.walk_to_foot`: the entry 1 m behind the agent, the first tread ahead of it. On,
    the agent plans a path to the entry (kept as the motion's path) and is not at the foot yet; once
    it stands at the entry, it follows the line. Off, it heads for the tread at once."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    box = stair_at(ctx.xy + np.array([0.3, 0.0]), ctx.floor_id, None)
    entry = (x0 - math.cos(ctx.yaw), y0 - math.sin(ctx.yaw), 0.0)
    tread = np.array([[x0 + 0.5 * math.cos(ctx.yaw), y0 + 0.5 * math.sin(ctx.yaw), 0.17]])
    stair = StairDetection(ctx.floor_id, None, box.footprint_xy_m, box.cells_ij, entry, None,
                           0.0, 0.0, 0.17, 0.28, 1, (0.17, 0.17), 0.9, tread)
    agent.parts.modes[Mode.CLIMB].config = agent.config.climb.model_copy(update={"walk_to_foot": walk_to_foot})
    agent.parts.motion.state.path = None
    climb = _climb_from(agent, ctx, stair, ctx.floor_id, steps=1)
    action = climb.step(ctx).action
    path = agent.parts.motion.state.path
    if not walk_to_foot:
        assert path is None and action == Action.MOVE_FORWARD, "straight on toward the tread ahead"
        return
    assert not climb.state.at_foot and action is not None
    assert path is not None and math.dist(path.goal_xy, entry[:2]) < 1e-6
    climb.step(dataclasses.replace(ctx, xy=np.array(entry[:2])))
    assert climb.state.at_foot


@pytest.mark.parametrize("follow", [False, True])
def test_a_climb_follows_the_flight_as_the_map_refines_it(world, follow) -> None:
    """`ClimbConfig.follow_refined_flight`: the flight first mapped as its upper run only (centre 2 m
    off); later as a whole, its first tread at the agent's feet. On, the climb takes the whole flight;
    off, it keeps the partial one (no centre within 1.5 m)."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0, z0, floor = float(ctx.xy[0]), float(ctx.xy[1]), ctx.foot_z_m, ctx.floor_id
    box = stair_at(ctx.xy, floor, None)
    upper_run = np.array([[x0 + 2.0 + 0.3 * k, y0 + 2.0, z0 + 1.02 + 0.17 * k] for k in range(3)])
    partial = StairDetection(floor, None, box.footprint_xy_m + 2.0, box.cells_ij, (x0 + 1.7, y0 + 2.0, 0.0), None,
                             0.0, 0.0, 0.17, 0.3, 3, (0.17, 0.51), 0.9, upper_run)
    whole_treads = np.vstack([[[x0, y0 + 0.3 * k, z0 + 0.17 * k] for k in range(6)], upper_run])
    whole = StairDetection(floor, None, box.footprint_xy_m, box.cells_ij, (x0, y0 - 0.3, 0.0), None,
                           0.0, 0.0, 0.17, 0.3, 9, (0.17, 1.53), 0.9, whole_treads)
    assert math.dist(partial.center_xy_m, whole.center_xy_m) > 1.5
    agent.parts.modes[Mode.CLIMB].config = agent.config.climb.model_copy(update={"follow_refined_flight": follow})
    climb = _climb_from(agent, ctx, partial, floor, steps=1)
    agent.parts.mapper.stairs = [whole]
    climb.step(ctx)  # the feet on the whole flight's first tread
    assert climb.state.stair is (whole if follow else partial)


def test_a_climb_never_aims_back_at_a_tread_it_has_passed(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    # Treads 0.4 m to the side: the passed one (0.41 m away) is nearer than the next (0.64 m).
    treads = np.array([[x0 - 0.1, y0 + 0.4, 0.2], [x0 + 0.5, y0 + 0.4, 0.4]])
    box = stair_at(ctx.xy, ctx.floor_id, None)
    stair = StairDetection(ctx.floor_id, None, box.footprint_xy_m, box.cells_ij, (x0 - 0.6, y0 + 0.4, 0.0), None,
                           0.0, 0.0, 0.2, 0.6, 2, (0.2, 0.4), 0.9, treads)
    climb = _climb_from(agent, ctx, stair, ctx.floor_id, steps=5)
    climb.state.at_foot = True  # on the flight already (`walk_to_foot` is done)
    assert climb.step(dataclasses.replace(ctx, yaw=math.atan2(0.4, 0.5))) == act(Action.MOVE_FORWARD)


def test_a_climb_past_the_mapped_end_walks_on(world) -> None:
    """Treads mapped part way up: 0.5 m past the line's end and not on the new floor, the agent
    walks on up the flight instead of turning back to the end point."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    box = stair_at(ctx.xy, ctx.floor_id, None)
    # +x is up the flight; the line ends 1.0 m (overshoot) + 0.5 m (run) past the last tread, at x0 − 0.5.
    treads = np.array([[x0 - 2.3, y0, 0.2], [x0 - 2.0, y0, 0.4]])
    stair = StairDetection(ctx.floor_id, None, box.footprint_xy_m, box.cells_ij, (x0 - 2.7, y0, 0.0), None,
                           0.0, 0.0, 0.2, 0.5, 2, (0.2, 0.4), 0.9, treads)
    assert climb_line(stair, True, agent.config.climb.overshoot_m)[-1][0] < x0 - 0.35
    climb = _climb_from(agent, ctx, stair, ctx.floor_id, steps=5)
    climb.state.at_foot = True  # on the flight already (`walk_to_foot` is done)
    assert climb.step(dataclasses.replace(ctx, yaw=0.0)) == act(Action.MOVE_FORWARD)


def test_a_climb_on_the_new_floor_ends_even_short_of_its_line(world) -> None:
    """On the new floor's level, the line's end (extrapolated past the last tread) may lie in a
    wall: after `level_max_steps` steps the climb is done anyway, not failed."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    box = stair_at(ctx.xy, ctx.floor_id, None)
    treads = np.array([[x0 + 2.0, y0, 0.2], [x0 + 2.3, y0, 0.4]])  # the line ends 3 m ahead
    stair = StairDetection(7, ctx.floor_id, box.footprint_xy_m, box.cells_ij, None, (x0 + 1.6, y0, 0.0),
                           0.0, 0.0, 0.2, 0.5, 2, (0.2, 0.4), 0.9, treads)
    climb = _climb_from(agent, ctx, stair, 7, steps=5)  # came from floor 7, below
    n = agent.config.climb.level_max_steps
    events = [climb.step(ctx).event for _ in range(n + 1)]
    assert events[:-1] == [None] * n and events[-1] is Event.NEW_FLOOR


def test_a_hole_in_the_floor_is_inspected_and_the_stairs_down_found() -> None:
    """On the upper floor 1.5 m behind the head of the stairs: a level camera sees no tread, only
    rays with no return where the floor should be; the agent walks to the hole's edge, looks
    down, and the mapper finds the staircase going down."""
    from aerrnav.agent.factory import make_aerr_agent
    from aerrnav.datasets.episode import Episode
    from aerrnav.datasets.simulator import EmbeddedSim, SimConfig

    from tests.synthetic import staircase_scene

    scene = staircase_scene("straight", riser_m=0.175)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    top, bottom = np.array(truth.top_entry_xyz), np.array(truth.bottom_entry_xyz)
    down = (bottom[:2] - top[:2]) / np.linalg.norm(bottom[:2] - top[:2])  # the flight is straight
    start = top[:2] - 1.5 * down
    episode = Episode("hole", scene.name, (float(start[0]), float(start[1]), float(top[2])),
                      math.atan2(down[1], down[0]), "piano", (), 10.0, 10.0)
    agent = make_aerr_agent(scene, "aerr", strict=True)
    agent.reset(episode)
    observation = sim.reset(episode)
    events: list[str] = []
    floor_down: list[StairDetection] = []
    mapper = agent.parts.mapper
    while not ("inspected" in events and floor_down) and agent.step < 200:
        observation = sim.step(agent.act(observation))
        events += agent.records[-1].events
        floor = mapper.floor_id
        floor_down = [st for st in mapper.stairs_from(floor) if st.direction_from(floor) == "down"]
    assert "drop_seen" in events and "inspected" in events
    inspect_steps = [r for r in agent.records if r.mode == "inspect"]
    assert Action.LOOK_DOWN.name in [r.action for r in inspect_steps]
    downs = sum(r.action == Action.LOOK_DOWN.name for r in inspect_steps)
    assert downs == sum(r.action == Action.LOOK_UP.name for r in inspect_steps), "each look down is undone"
    assert floor_down, "the staircase going down is found from above"
    assert np.linalg.norm(np.subtract(floor_down[0].top_entry_xyz_m[:2], truth.top_entry_xyz[:2])) < 0.5
    _covers(Mode.EXPLORE, Event.DROP_SEEN)
    _covers(Mode.INSPECT, Event.INSPECTED)


def test_inspection_can_be_switched_off(world) -> None:
    from aerrnav.agent.aerr_config import InspectConfig
    from aerrnav.agent.floor_ledger import FloorLedger
    from aerrnav.agent.mode_inspect import HoleFinder

    agent, obs = warmed_agent(world)
    layers = empty_layers()
    layers.explored[:] = True
    layers.drop_counts[90:110, 90:110] = 50  # a 1 m hole
    ctx = synthetic_context(obs, layers, (2.0, 2.0))
    assert agent.parts.modes[Mode.EXPLORE].holes.hole_to_inspect(ctx) is not None
    off = HoleFinder(InspectConfig(enabled=False), FloorLedger(), agent.parts.stairs)
    assert off.hole_to_inspect(ctx) is None


def test_navigate_reached_or_rejected(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    navigate = agent.parts.modes[Mode.NAVIGATE]
    assert navigate.step(ctx) == emit(Event.TARGET_REJECTED)
    _covers(Mode.NAVIGATE, Event.TARGET_REJECTED)
    confirmed_target(agent, ctx.xy, 0.5, ctx.floor_id)
    assert navigate.step(ctx) == emit(Event.REACHED)
    assert agent.parts.modes[Mode.DONE].step(ctx) == act(Action.STOP)
    _covers(Mode.NAVIGATE, Event.REACHED)


def test_a_target_is_stopped_at_only_from_the_side_it_was_seen_from(world) -> None:
    """A TV against a wall, seen from the east: the wall behind it is unmapped (hidden by the TV),
    so the map alone would let the agent STOP behind the wall."""
    from aerrnav.agent.targets import TargetCandidate

    agent, obs = warmed_agent(world)
    layers = empty_layers()
    layers.explored[:] = True
    layers.obstacle_counts[99, :170] = 5  # a wall across x = 4.95 m, a door at y > 8.5 m ...
    layers.obstacle_counts[99, 46:56] = 0  # ... not seen behind the TV (y 2.3–2.8)
    layers.obstacle_counts[101, 48:54] = 5  # the TV
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.05, 2.4, 1.0], [5.05, 2.7, 1.0]]), 0, seen_from_xy=[(7.5, 2.0)])
    agent.parts.targets.candidates.append(tv)
    navigate = agent.parts.modes[Mode.NAVIGATE]
    navigate.state.target = tv
    ctx = synthetic_context(obs, layers, (4.5, 2.5))
    assert navigate.step(ctx).event is not Event.REACHED, "0.55 m from it, but behind the wall"
    tv.views = {1, 2, 3}
    tv.seen_from_xy.clear()  # no camera to tell the sides: distance alone
    assert navigate.step(ctx) == emit(Event.REACHED)


@pytest.mark.parametrize("clear_line", [True, False])
def test_no_stop_beside_the_target_through_a_mapped_wall(world, clear_line: bool) -> None:
    """A sofa seen through a doorway: 0.63 m from it, on the side it was seen from, but a mapped wall
    stands between; with `stop_needs_clear_line` the agent walks on instead of stopping."""
    from aerrnav.agent.targets import TargetCandidate

    agent, obs = warmed_agent(world)
    layers = empty_layers()
    layers.explored[:] = True
    layers.obstacle_counts[:, 100] = 5  # a wall across y = 5.0 m ...
    layers.obstacle_counts[100:106, 100] = 0  # ... with a doorway at x 5.0–5.3 m
    layers.obstacle_counts[98:112, 106] = 5  # the sofa
    sofa = TargetCandidate(0, "sofa", np.array([[4.9, 5.3, 0.4], [5.5, 5.3, 0.4]]), 0, seen_from_xy=[(4.8, 4.0)])
    sofa.views = {1, 2, 3}
    agent.parts.targets.candidates.append(sofa)
    navigate = agent.parts.modes[Mode.NAVIGATE]
    if not clear_line:
        section = navigate.config.navigate.model_copy(update={"stop_needs_clear_line": False})
        navigate.config = navigate.config.model_copy(update={"navigate": section})
    navigate.state.target = sofa
    ctx = synthetic_context(obs, layers, (4.6, 4.75))
    assert agent.parts.targets.is_confirmed(sofa) and sofa.distance_xy_m(ctx.xy) < navigate.config.navigate.stop_radius_m
    answer = navigate.step(ctx)
    if clear_line:
        assert answer.event is None and answer.action is not None, "behind the wall: walk on to the doorway"
    else:
        assert answer == emit(Event.REACHED)


def test_without_reminiscing_exploration_changes_floors_by_a_stair_frontier(world, monkeypatch) -> None:
    agent, obs = warmed_agent(world, "exp", steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    explore = p.modes[Mode.EXPLORE]
    explore.enter(ctx)
    _no_frontiers(monkeypatch)
    p.mapper.stairs = [stair_at(ctx.xy, ctx.floor_id, None)]
    assert explore.step(ctx) == emit(Event.STAIRS_REACHED)
    assert ctx.floor_id in p.ledger.explored and p.handoff.climb is not None
    assert TRANSITIONS[(Mode.EXPLORE, Event.STAIRS_REACHED)] is Mode.CLIMB
    _covers(Mode.EXPLORE, Event.STAIRS_REACHED)
    p.mapper.stairs = []
    assert explore.step(ctx) == emit(Event.EXHAUSTED)
    _covers(Mode.EXPLORE, Event.EXHAUSTED)


def test_without_reminiscing_the_floor_budget_heads_for_the_stairs(world) -> None:
    agent, obs = warmed_agent(world, "exp", steps=14)
    ctx = context(agent, obs)
    p = agent.parts
    explore = p.modes[Mode.EXPLORE]
    explore.enter(ctx)
    p.mapper.stairs = [stair_at(ctx.xy + np.array([2.0, 0.0]), ctx.floor_id, None)]
    p.ledger.explore_steps[ctx.floor_id] = agent.config.explore.floor_budget_steps
    answer = explore.step(ctx)
    assert answer.event is None and answer.action is not None and explore.state.stair_xy is not None
    assert ctx.floor_id in p.ledger.left_early and not p.handoff.floor_budget_spent


@pytest.mark.parametrize(("preset", "absent"), [
    ("aerr", set()), ("exp", {Mode.RECOVER, Mode.REMINISCE}), ("exp_rec", {Mode.REMINISCE}),
    ("exp_rem", {Mode.RECOVER}), ("fixed_no_mllm", set()), ("nearest_frontier", {Mode.RECOVER, Mode.REMINISCE}),
    ("greedy_value", {Mode.RECOVER, Mode.REMINISCE}),
])
def test_each_preset_can_enter_only_its_modes(world, preset: str, absent: set[Mode]) -> None:
    from aerrnav.agent.aerr_config import PRESETS
    from aerrnav.agent.modes import reachable_modes, transitions_for

    c = PRESETS[preset]
    table = transitions_for(c.use_recovery, c.use_reminiscing, c.inspect.enabled)
    assert reachable_modes(table) == set(Mode) - absent
    agent, _obs = warmed_agent(world, preset, steps=60)
    assert {Mode(r.mode) for r in agent.records} <= set(Mode) - absent


def test_every_transition_has_a_test() -> None:
    assert set(TRANSITIONS) == TESTED, set(TRANSITIONS) ^ TESTED


def test_a_climb_blocked_with_no_tread_mapped_beyond_it_scans_once(world) -> None:
    """Blocked on a landing whose next flight is not mapped: a turn in place (one per height) until the map
    shows a tread beyond the agent's height, then the climb goes on."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    x0, y0, z0 = float(ctx.xy[0]), float(ctx.xy[1]), ctx.foot_z_m
    box = stair_at(ctx.xy, ctx.floor_id, None)
    below = np.array([[x0 - 0.6, y0, z0 - 0.34], [x0 - 0.3, y0, z0 - 0.17]])
    stair = StairDetection(ctx.floor_id, None, box.footprint_xy_m, box.cells_ij, (x0 - 1.0, y0, 0.0), None,
                           0.0, 0.0, 0.17, 0.3, 2, (z0 - 0.34, z0 - 0.17), 0.9, below)
    agent.parts.mapper.stairs = [stair]
    climb = _climb_from(agent, ctx, stair, ctx.floor_id, steps=5)
    blocked = dataclasses.replace(ctx, observation=dataclasses.replace(obs, collided=True))
    agent.parts.motion.note_action(Action.MOVE_FORWARD)
    turns = agent.config.climb.landing_scan_turns
    assert climb.step(blocked) == act(Action.TURN_LEFT) and climb.state.scan_turns_left == turns - 1
    climb.state.scan_turns_left = 0
    climb.step(blocked)
    assert climb.state.scan_turns_left == 0  # scanned at this height already
    ahead = np.vstack([below, [[x0 + 0.3, y0, z0 + 0.17]]])
    agent.parts.mapper.stairs = [dataclasses.replace(stair, treads_xyz_m=ahead, z_range_m=(z0 - 0.34, z0 + 0.17))]
    climb.state.scanned_z_m, climb.state.scan_turns_left = [], 5
    climb.step(ctx)
    assert climb.state.scan_turns_left == 0  # the next flight is mapped: no more turning in place


def test_a_stair_sighting_seen_side_on_sends_the_agent_to_its_stairwell_edge(world) -> None:
    """The sighting visited and no flight mapped: stage 2 walks to the frontier on the edge of the unknown
    block the stair pixels lie beside, before anything farther."""
    agent, obs = warmed_agent(world)
    p = agent.parts
    layers = empty_layers((200, 200))
    layers.explored[:, :] = True
    layers.explored[60:100, 60:120] = False  # the stairwell: x 3-5 m, y 3-6 m
    ctx = synthetic_context(obs, layers, (1.0, 1.0))
    p.mapper.stairs = []
    put_sighting(agent, 0, (2.9, 4.5), 1, 2.5)
    p.sightings.mark_visited(0, (2.9, 4.5))
    p.handoff.floor_budget_spent = True
    reminisce = p.modes[Mode.REMINISCE]
    reminisce.enter(ctx)
    reminisce.step(ctx)
    head = reminisce.state.queue[0]
    assert head.kind is VisitKind.STAIR_FRONTIER
    assert 2.6 <= head.xy[0] <= 5.4 and 2.6 <= head.xy[1] <= 6.4  # on the block's edge
    assert reminisce.state.sighting_frontiers[0] == [head.xy]


def test_a_target_with_no_way_to_it_is_set_aside_then_rejected(world) -> None:
    """Locomotion gives up on a confirmed target: it is set aside `retry_after_steps` steps, and chased again
    after, `unreachable_retries` times; then it is rejected."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    navigate, targets, c = agent.parts.modes[Mode.NAVIGATE], agent.parts.targets, agent.config.navigate
    target = confirmed_target(agent, ctx.xy, 3.0, ctx.floor_id)
    step = ctx.step
    for _ in range(c.unreachable_retries + 1):
        targets.step = step
        at = dataclasses.replace(ctx, step=step)
        navigate.step(at)  # on its way, or no path there
        navigate.give_up(at)
        assert navigate.step(at) == emit(Event.TARGET_REJECTED)
        assert targets.confirmed(ctx.floor_id) == []
        step += c.retry_after_steps
        targets.step = step
        if not target.rejected:
            assert targets.confirmed(ctx.floor_id) == [target]
    assert target.rejected and target.set_asides == c.unreachable_retries


def test_past_the_last_tread_the_line_follows_the_flight_not_its_last_two_centres() -> None:
    """The top tread seen in part has its centre 0.25 m off the flight's axis: the line's end lies on
    the axis of the last treads (`run_direction_treads`), where the last two centres would put it
    beside the flight."""
    treads = np.array([[0.0, -0.3 * k, 0.17 * (k + 1)] for k in range(6)])
    treads[-1, 0] = 0.25  # seen in part: off the axis x = 0
    footprint = np.array([[-0.5, 0.5], [0.5, 0.5], [0.5, -2.0], [-0.5, -2.0]])
    stair = StairDetection(0, None, footprint, np.zeros((0, 2), np.int64), (0.0, 0.5, 0.0), None,
                           -math.pi / 2, -math.pi / 2, 0.17, 0.3, 6, (0.17, 1.02), 0.9, treads)
    along_axis = climb_line(stair, True, 1.0, run_treads=4)[-1]
    last_two = climb_line(stair, True, 1.0, run_treads=1)[-1]
    assert abs(along_axis[0]) < 0.2 and along_axis[1] < -2.5
    assert abs(last_two[0]) > 0.5
