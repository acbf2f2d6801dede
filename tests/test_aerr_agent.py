"""The AERR state machine: one test per transition, error handling, budget, determinism."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.aerr import TRANSITIONS, AerrAgent, Mode
from aerrnav.agent.factory import make_aerr_agent
from aerrnav.agent.targets import TargetCandidate
from aerrnav.datasets.env import Action
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.houses import HouseConfig, generate_house
from aerrnav.datasets.simulator import EmbeddedSim, SimConfig
from aerrnav.mapping3d.stairs import StairDetection

TESTED: set[tuple[Mode, str]] = set()


def _covers(mode: Mode, event: str) -> None:
    TESTED.add((mode, event))


@pytest.fixture(scope="module")
def world():
    scene = generate_house(1, HouseConfig(n_floors=(2, 2)))
    sim = EmbeddedSim(scene, SimConfig(width_px=160, height_px=120))
    room = max((r for r in scene.rooms if r.floor == 0), key=lambda r: len(r.polygon_xy))
    centre = np.mean(np.array(room.polygon_xy), axis=0)
    graph = sim.navgraph
    on_floor = np.flatnonzero(np.abs(graph.node_xyz[:, 2] - scene.floors[0].z_m) < 0.05)
    start = graph.node_xyz[on_floor[np.argmin(np.linalg.norm(graph.node_xyz[on_floor, :2] - centre, axis=1))]]
    episode = Episode("t0", scene.name, tuple(float(v) for v in start), 0.0, "piano", (), 10.0, 10.0)
    return scene, sim, episode


def _agent(world, preset: str = "aerr") -> tuple[AerrAgent, object]:
    scene, sim, episode = world
    agent = make_aerr_agent(scene, preset)
    agent.reset(episode)
    observation = sim.reset(episode)
    while agent.mapper.floor_id is None and agent.state.step < 12:  # look around until the floor is seen
        observation = sim.step(agent.act(observation))
    return agent, observation


def _warm(agent: AerrAgent, sim, observation, steps: int):
    for _ in range(steps):
        observation = sim.step(agent.act(observation))
    return observation


def _ctx(agent: AerrAgent, observation):
    """The per-step context after mapping one more frame (what a handler sees)."""
    from aerrnav.agent.aerr import _Step
    from aerrnav.mapping3d.layers import hfov_rad_from_K

    update = agent.mapper.step(observation.depth_m, observation.K, observation.T_world_cam, observation.rgb)
    agent.state.floor_id = update.floor_id
    layers = agent.mapper.map[update.floor_id] if update.floor_id is not None else None
    xy = np.array(observation.pose.xyz_world[:2])
    return _Step(observation, xy, observation.pose.yaw_rad, layers, hfov_rad_from_K(observation.K, 160))


def _confirmed_target(agent: AerrAgent, xy, distance_m: float) -> TargetCandidate:
    point = np.array([[xy[0] + distance_m, xy[1], 0.5]])
    candidate = TargetCandidate(0, "piano", point, agent.state.floor_id, {1, 2}, 0.9)
    agent.targets.candidates.append(candidate)
    return candidate


def test_spin_then_explore(world) -> None:
    agent, obs = _agent(world)
    _warm(agent, world[1], obs, 13 - agent.state.step)
    assert agent.state.records[11].mode == "spin" and "spin_done" in agent.state.records[12].events
    assert agent.state.mode in (Mode.EXPLORE, Mode.RECOVER, Mode.NAVIGATE)
    _covers(Mode.SPIN, "spin_done")


@pytest.mark.parametrize("mode", [Mode.SPIN, Mode.EXPLORE, Mode.RECOVER, Mode.REMINISCE, Mode.INSPECT])
def test_confirmed_target_switches_to_navigate(world, mode: Mode) -> None:
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    _confirmed_target(agent, ctx.xy, 2.0)
    agent.state.mode = mode
    assert agent._handlers[mode](ctx) == (None, "target_confirmed")
    assert TRANSITIONS[(mode, "target_confirmed")] is Mode.NAVIGATE
    _covers(mode, "target_confirmed")


def test_explore_stuck_and_no_frontiers(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    agent.state.mode = Mode.EXPLORE
    frontiers = agent._frontiers(ctx)
    assert frontiers, "after the first look around there are frontiers"
    from aerrnav.planning.objective import FrontierChoice

    agent.state.goal = FrontierChoice(0, frontiers[0].xy_m, 1.0, False)
    n = agent.config.recovery.n_rec
    agent.state.positions_xy = [tuple(ctx.xy)] * n
    for record in agent.state.records[-n:]:
        record.action = Action.MOVE_FORWARD.name
    agent.state.records += agent.state.records[-1:] * max(0, n - len(agent.state.records))
    assert agent._explore(ctx) == (None, "stuck")
    _covers(Mode.EXPLORE, "stuck")
    agent._frontiers = lambda ctx: []  # type: ignore[method-assign]
    agent.state.goal = None  # a fresh choice is due
    assert agent._explore(ctx) == (None, "no_frontiers")
    _covers(Mode.EXPLORE, "no_frontiers")


def test_floor_budget_sends_the_agent_to_known_stairs(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    s = agent.state
    s.mode, s.goal = Mode.EXPLORE, None
    assert agent._frontiers(ctx), "frontiers remain on this floor"
    s.floor_explore_steps[s.floor_id] = agent.config.floor_budget_steps
    agent.stair_sightings.cells.clear()
    assert agent._explore(ctx)[1] != "floor_budget_spent", "no staircase known or seen: the floor is explored on"
    agent.mapper.stairs = [_stair_at(ctx.xy + np.array([2.0, 0.0]), s.floor_id, None)]
    assert agent._explore(ctx) == (None, "floor_budget_spent")
    assert TRANSITIONS[(Mode.EXPLORE, "floor_budget_spent")] is Mode.REMINISCE
    agent._enter(Mode.REMINISCE, ctx)
    s.mode = Mode.REMINISCE
    assert agent._reminisce(ctx)[1] != "new_frontiers", "frontiers left on a floor left early do not hold the agent"
    assert s.reminisce_queue and s.reminisce_queue[-1][0] == "stairs"
    _covers(Mode.EXPLORE, "floor_budget_spent")


def _put_sighting(agent: AerrAgent, xy: tuple[float, float], direction: int, top_m: float) -> float:
    """This floor's only stair sighting: a cell at `xy` (10 points, highest `top_m`); returns the cell size."""
    cell = agent.stair_sightings.config.cell_m
    agent.stair_sightings.cells[agent.state.floor_id] = {(int(xy[0] // cell), int(xy[1] // cell), direction): [10, top_m]}
    return cell


def test_stairs_seen_but_not_mapped_are_looked_for_then_climbed(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    s = agent.state
    agent.mapper.stairs = []
    agent.stair_sightings.cells.clear()
    s.mode, s.goal = Mode.EXPLORE, None
    s.floor_explore_steps[s.floor_id] = agent.config.floor_budget_steps
    assert agent._explore(ctx)[1] != "floor_budget_spent"
    seen = (float(ctx.xy[0]) + 3.0, float(ctx.xy[1]))
    cell = _put_sighting(agent, seen, 1, 0.3)
    assert agent._explore(ctx) == (None, "floor_budget_spent")  # detected stairs are worth a look
    agent._enter(Mode.REMINISCE, ctx)
    s.mode = Mode.REMINISCE
    agent._reminisce(ctx)
    assert s.reminisce_queue[0][0] == "stair_sighting"
    assert math.dist(s.reminisce_queue[0][1], seen) < cell
    agent.mapper.stairs = [_stair_at(ctx.xy + np.array([2.0, 0.0]), s.floor_id, None)]  # mapped on the way
    action, event = agent._reminisce(ctx)
    assert event is None and action is not None
    assert [kind for kind, _ in s.reminisce_queue] == ["stairs"]  # the search is over: go and climb


def test_the_head_of_a_flight_going_down_is_looked_at_tilted(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    s = agent.state
    agent.mapper.stairs = []
    head = (float(ctx.xy[0]) + 0.5, float(ctx.xy[1]))  # within reach: the visit ends here
    _put_sighting(agent, head, -1, -0.15)
    s.mode, s.budget_reminisce = Mode.REMINISCE, True
    s.reminisce_started = False
    agent._reminisce(ctx)
    assert s.sighting_down and all(kind != "stair_sighting" for kind, _ in s.reminisce_queue)  # visited
    assert Action.LOOK_DOWN in s.look_queue and s.look_queue[-1] is Action.LOOK_UP
    assert s.look_queue.index(Action.LOOK_UP) - s.look_queue.index(Action.LOOK_DOWN) == 5  # a sweep either side
    queued = list(s.look_queue)
    assert [agent._reminisce(ctx) for _ in queued] == [(a, None) for a in queued]  # before anything else
    assert s.look_queue == []


def test_a_floor_left_on_its_budget_is_finished_once_another_is_exhausted(world) -> None:
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    s = agent.state
    agent.mapper.stairs = [_stair_at(ctx.xy + np.array([2.0, 0.0]), s.floor_id, 7)]
    s.left_early = {7}
    s.mode, s.budget_reminisce = Mode.EXPLORE, False
    assert agent._stairs_to_try(ctx) == []  # the budget never sends the agent back
    s.mode, s.budget_reminisce = Mode.REMINISCE, True
    assert agent._stairs_to_try(ctx) == []
    s.budget_reminisce = False  # this floor is exhausted: go back and finish floor 7
    assert agent._stairs_to_try(ctx) == agent.mapper.stairs
    s.explored_floors.add(7)
    assert agent._stairs_to_try(ctx) == []


def test_recover_far_uses_waypoints_then_returns(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    from aerrnav.planning.objective import FrontierChoice

    frontiers = agent._frontiers(ctx)
    far = max(frontiers, key=lambda f: math.dist(f.xy_m, ctx.xy))
    agent.state.goal = FrontierChoice(0, far.xy_m, 1.0, False)
    agent.state.mode = Mode.RECOVER
    agent._enter(Mode.RECOVER, ctx)
    action, event = agent._recover(ctx)
    assert (event is None and action is not None) or event == "recovered"
    assert ctx.record["reasoner"].startswith("recover far" if math.dist(far.xy_m, ctx.xy) > 2.0 else "recover near")
    agent.state.recover_waypoints, agent.state.recover_queue = [], []
    assert agent._recover(ctx) == (None, "recovered")
    _covers(Mode.RECOVER, "recovered")


def _stair_at(xy, lower: int | None, upper: int | None) -> StairDetection:
    x, y = float(xy[0]), float(xy[1])
    return StairDetection(lower, upper, np.array([[x, y], [x + 1, y], [x + 1, y + 1], [x, y + 1]]), np.zeros((0, 2), int),
                          (x, y, 0.0), (x + 0.1, y, 3.0), 0.0, 0.0, 0.17, 0.28, 10, (0.17, 2.8), 0.9,
                          np.array([[x + 0.05, y, 0.17]]))


def test_reminisce_events(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    agent.state.mode = Mode.REMINISCE
    agent._enter(Mode.REMINISCE, ctx)
    assert agent._reminisce(ctx) == (None, "new_frontiers")
    _covers(Mode.REMINISCE, "new_frontiers")

    agent._frontiers = lambda ctx: []  # type: ignore[method-assign]
    agent._enter(Mode.REMINISCE, ctx)
    floor = agent.state.floor_id
    agent.mapper.stairs = [_stair_at(ctx.xy, floor, None)]
    assert agent._reminisce(ctx) == (None, "stairs_reached")
    assert agent.state.climb is not None
    _covers(Mode.REMINISCE, "stairs_reached")

    agent.mapper.stairs = []
    agent.stair_sightings.cells.clear()
    agent._enter(Mode.REMINISCE, ctx)
    agent.keypoints = type(agent.keypoints)()  # no keypoints to revisit
    assert agent._reminisce(ctx) == (None, "exhausted")
    assert TRANSITIONS[(Mode.REMINISCE, "exhausted")] is Mode.DONE
    _covers(Mode.REMINISCE, "exhausted")


def _drop_every_frontier(agent: AerrAgent, ctx) -> None:
    from aerrnav.planning.frontiers import floor_frontiers

    for f in floor_frontiers(ctx.layers, agent.config.frontiers):
        agent._drop(f.xy_m)


def _floor_with_every_frontier_dropped(world):
    """A warmed agent in REMINISCE with no stairs, no keypoints and every frontier dropped."""
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    agent.mapper.stairs = []
    agent.stair_sightings.cells.clear()
    agent.keypoints = type(agent.keypoints)()
    _drop_every_frontier(agent, ctx)
    agent.state.mode = Mode.REMINISCE
    return agent, ctx


def test_an_exhausted_floor_reopens_its_dropped_frontiers_once(world) -> None:
    agent, ctx = _floor_with_every_frontier_dropped(world)
    assert agent._frontiers(ctx) == []
    agent._enter(Mode.REMINISCE, ctx)
    assert agent._reminisce(ctx) == (None, "new_frontiers")  # reopened, not STOP
    assert agent._frontiers(ctx) and agent.state.floor_id not in agent.state.explored_floors

    _drop_every_frontier(agent, ctx)
    agent._enter(Mode.REMINISCE, ctx)
    assert agent._reminisce(ctx) == (None, "exhausted")  # once per floor


def test_no_reopening_without_the_steps_to_use_it(world) -> None:
    agent, ctx = _floor_with_every_frontier_dropped(world)
    agent.state.step = agent.config.K_max - agent.config.reopen_min_steps_left + 1
    agent._enter(Mode.REMINISCE, ctx)
    assert agent._reminisce(ctx) == (None, "exhausted")


def test_slow_thinking_offers_only_frontiers_near_enough(world, monkeypatch) -> None:
    import aerrnav.agent.aerr as aerr_module
    from aerrnav.agent.perception import ImageRegion

    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    frontiers = agent._frontiers(ctx)
    assert frontiers
    whole = ImageRegion(0, 160, "door", 0.0, 2 * math.pi)  # every bearing is inside
    monkeypatch.setattr(aerr_module, "split_by_doorframes", lambda obs, cats: [whole, whole])
    asked: list[int] = []
    monkeypatch.setattr(agent.reasoner, "choose_waypoint", lambda target, cands: (asked.append(len(cands)) or 0, ""))
    far = np.full(len(frontiers), agent.config.slow_thinking_max_distance_m + 1.0)
    assert agent._slow_thinking(ctx, frontiers, far) is None and asked == []
    near = np.full(len(frontiers), 1.0)
    assert agent._slow_thinking(ctx, frontiers, near) is not None and asked == [2]


def test_climb_arrives_or_fails(world) -> None:
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    s = agent.state
    # Climbing from floor 7 up to this floor: the stair's top entry is where the agent stands.
    box = _stair_at(ctx.xy - np.array([1.0, 0.0]), 7, s.floor_id)
    s.climb = StairDetection(7, s.floor_id, box.footprint_xy_m, box.cells_ij, (ctx.xy[0] - 1.0, ctx.xy[1], 0.0),
                             (ctx.xy[0], ctx.xy[1], 0.0), 0.0, 0.0, 0.17, 0.28, 10, (0.17, 2.8), 0.9,
                             np.array([[ctx.xy[0] - 0.5, ctx.xy[1], 0.1]]))
    s.climb_from_floor, s.climb_steps, s.climb_pitch = 7, 0, 0
    agent.mapper.stairs = [s.climb]
    assert agent._climb(ctx) == (None, "new_floor")
    assert TRANSITIONS[(Mode.CLIMB, "new_floor")] is Mode.SPIN
    _covers(Mode.CLIMB, "new_floor")
    s.climb_from_floor, s.climb_steps = s.floor_id, agent.config.climb_max_steps + 1
    s.climb = StairDetection(s.floor_id, None, s.climb.footprint_xy_m, s.climb.cells_ij, (ctx.xy[0] + 3, ctx.xy[1], 0.0),
                             None, 0.0, 0.0, 0.17, 0.28, 3, (0.17, 0.6), 0.5, np.array([[ctx.xy[0] + 3.5, ctx.xy[1], 0.2]]))
    agent.mapper.stairs = [s.climb]
    assert agent._climb(ctx) == (None, "climb_failed")
    _covers(Mode.CLIMB, "climb_failed")


def test_a_climb_never_aims_back_at_a_tread_it_has_passed(world) -> None:
    import dataclasses

    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    s = agent.state
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    # Treads 0.4 m to the side: the passed one (0.41 m away) is nearer than the next (0.64 m).
    treads = np.array([[x0 - 0.1, y0 + 0.4, 0.2], [x0 + 0.5, y0 + 0.4, 0.4]])
    box = _stair_at(ctx.xy, s.floor_id, None)
    s.climb = StairDetection(s.floor_id, None, box.footprint_xy_m, box.cells_ij, (x0 - 0.6, y0 + 0.4, 0.0), None,
                             0.0, 0.0, 0.2, 0.6, 2, (0.2, 0.4), 0.9, treads)
    s.climb_from_floor, s.climb_steps, s.climb_pitch = s.floor_id, 5, 0
    agent.mapper.stairs = [s.climb]
    facing_next = dataclasses.replace(ctx, yaw=math.atan2(0.4, 0.5))
    assert agent._climb(facing_next) == (Action.MOVE_FORWARD, None)


def test_a_climb_past_the_mapped_end_walks_on(world) -> None:
    """Treads mapped part way up: 0.5 m past the line's end and not on the new floor, the agent
    walks on up the flight; it used to turn back to the end point and shuttle."""
    import dataclasses

    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    s = agent.state
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    box = _stair_at(ctx.xy, s.floor_id, None)
    # +x is up the flight; the line ends 1.0 m (climb_overshoot_m) + 0.5 m (run) past the last tread, at x0 − 0.5.
    treads = np.array([[x0 - 2.3, y0, 0.2], [x0 - 2.0, y0, 0.4]])
    s.climb = StairDetection(s.floor_id, None, box.footprint_xy_m, box.cells_ij, (x0 - 2.7, y0, 0.0), None,
                             0.0, 0.0, 0.2, 0.5, 2, (0.2, 0.4), 0.9, treads)
    s.climb_from_floor, s.climb_steps, s.climb_pitch = s.floor_id, 5, 0
    agent.mapper.stairs = [s.climb]
    line = agent._climb_line(s.climb, going_up=True)
    assert line[-1][0] < x0 - 0.35
    facing_up = dataclasses.replace(ctx, yaw=0.0)
    assert agent._climb(facing_up) == (Action.MOVE_FORWARD, None)


def test_a_hole_in_the_floor_is_inspected_and_the_stairs_down_found() -> None:
    """On the upper floor 1.5 m behind the head of the stairs: a level camera sees no tread, only
    rays with no return where the floor should be; the agent walks to the hole's edge, looks
    down, and the mapper finds the staircase going down."""
    from tests.synthetic import staircase_scene

    scene = staircase_scene("straight", riser_m=0.175)
    truth = scene.stairs[0]
    sim = EmbeddedSim(scene, SimConfig(width_px=320, height_px=240))
    top, bottom = np.array(truth.top_entry_xyz), np.array(truth.bottom_entry_xyz)
    down = (bottom[:2] - top[:2]) / np.linalg.norm(bottom[:2] - top[:2])  # the flight is straight
    start = top[:2] - 1.5 * down
    episode = Episode("hole", scene.name, (float(start[0]), float(start[1]), float(top[2])),
                      math.atan2(down[1], down[0]), "piano", (), 10.0, 10.0)
    agent = make_aerr_agent(scene, "aerr")
    agent.reset(episode)
    observation = sim.reset(episode)
    events: list[str] = []
    floor_down: list[StairDetection] = []
    while not ("inspected" in events and floor_down) and agent.state.step < 200:
        observation = sim.step(agent.act(observation))
        events += agent.state.records[-1].events
        floor = agent.mapper.floor_id
        floor_down = [st for st in agent.mapper.stairs_from(floor) if st.direction_from(floor) == "down"]
    assert "drop_seen" in events and "inspected" in events
    assert Action.LOOK_DOWN.name in [r.action for r in agent.state.records if r.mode == "inspect"]
    inspect_steps = [r for r in agent.state.records if r.mode == "inspect"]
    downs = sum(r.action == Action.LOOK_DOWN.name for r in inspect_steps)
    assert downs == sum(r.action == Action.LOOK_UP.name for r in inspect_steps), "each look down is undone"
    assert TRANSITIONS[(Mode.EXPLORE, "drop_seen")] is Mode.INSPECT
    assert TRANSITIONS[(Mode.INSPECT, "inspected")] is Mode.EXPLORE
    assert floor_down, "the staircase going down is found from above"
    assert np.linalg.norm(np.subtract(floor_down[0].top_entry_xyz_m[:2], truth.top_entry_xyz[:2])) < 0.5
    _covers(Mode.EXPLORE, "drop_seen")
    _covers(Mode.INSPECT, "inspected")


def test_navigate_reached_or_rejected(world) -> None:
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    agent.state.mode = Mode.NAVIGATE
    assert agent._navigate(ctx) == (None, "target_rejected")
    _covers(Mode.NAVIGATE, "target_rejected")
    _confirmed_target(agent, ctx.xy, 0.5)
    assert agent._navigate(ctx) == (None, "reached")
    assert TRANSITIONS[(Mode.NAVIGATE, "reached")] is Mode.DONE
    assert agent._done(ctx) == (Action.STOP, None)
    _covers(Mode.NAVIGATE, "reached")


def test_a_wedged_agent_tries_every_heading(world) -> None:
    """Bumps at one spot: each side-step turns to a heading not bumped there yet (12 for 30°
    turns), never back and forth between two."""
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    turn = math.radians(agent.body.turn_angle_deg)
    headings = {round(ctx.yaw / turn) % 12}
    for bump in range(1, 12):
        actions = agent._side_step(ctx, bump)
        assert actions[-1] == Action.MOVE_FORWARD and all(a in (Action.TURN_LEFT, Action.TURN_RIGHT) for a in actions[:-1])
        sign = 1 if actions[0] == Action.TURN_LEFT else -1
        ctx.yaw += sign * (len(actions) - 1) * turn  # the turns done, the step bumped again
        headings.add(round(ctx.yaw / turn) % 12)
    assert len(headings) == 12
    agent.state.bumped_headings.clear()  # a step that succeeds clears the memory
    assert len(agent._side_step(ctx, 1)) == 2, "a fresh bump side-steps by one turn where the map is open"


def test_a_bump_marks_the_contact_point(world) -> None:
    """A blocked MOVE_FORWARD puts an obstacle cell at the body's front: paths keep clear of it."""
    import dataclasses

    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    agent.state.mode = Mode.EXPLORE
    agent.state.records[-1].action = Action.MOVE_FORWARD.name
    layers = agent.mapper.map[agent.state.floor_id]
    xy, yaw = np.array(obs.pose.xyz_world[:2]), obs.pose.yaw_rad
    front = xy + (agent.body.radius_m + 0.5 * layers.frame.cell_m) * np.array([math.cos(yaw), math.sin(yaw)])
    i, j, _ = layers.frame.ij_from_xy(front[None])
    assert not layers.obstacle[i[0], j[0]]
    action = agent.act(dataclasses.replace(obs, collided=True))
    assert layers.obstacle[i[0], j[0]] and layers.inflated[i[0], j[0]]
    assert "bump" in agent.state.records[-1].events and action in (Action.TURN_LEFT, Action.TURN_RIGHT)


def test_a_blocked_follower_side_steps_instead_of_spinning(world) -> None:
    from aerrnav.planning.follower import FollowerDecision

    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    agent.state.mode = Mode.EXPLORE
    agent.follower.step = lambda *a, **k: FollowerDecision(None, "blocked", None, np.zeros((0, 2)))  # type: ignore[method-assign]
    goal = ctx.xy + np.array([1.0, 0.0])
    first = agent._move_to(ctx, goal)
    assert first in (Action.TURN_LEFT, Action.TURN_RIGHT)  # the side-step's first turn, the rest queued
    assert agent.state.bumps == 1 and agent.state.bump_queue[-1] == Action.MOVE_FORWARD
    agent.state.bump_queue.clear()
    agent.state.mode = Mode.RECOVER  # RECOVER watches its own progress: nothing stays queued
    agent._move_to(ctx, goal)
    assert agent.state.bumps == 2 and not agent.state.bump_queue


def test_every_transition_has_a_test() -> None:
    assert set(TRANSITIONS) == TESTED, set(TRANSITIONS) ^ TESTED


def test_a_failing_step_is_logged_counted_and_safe(world) -> None:
    agent, obs = _agent(world)

    def boom(ctx):
        raise ValueError("reasoner answered garbage")

    agent._handlers[Mode.SPIN] = boom
    assert agent.act(obs) is Action.TURN_LEFT
    assert agent.state.errors == 1 and "garbage" in agent.state.records[-1].error


def test_budget_is_respected(world) -> None:
    scene, sim, episode = world
    agent = make_aerr_agent(scene, "aerr")
    agent.config = agent.config.model_copy(update={"K_max": 5})
    agent.reset(episode)
    obs = sim.reset(episode)
    actions = []
    for _ in range(5):
        actions.append(agent.act(obs))
        obs = sim.step(actions[-1]) if actions[-1] is not Action.STOP else obs
    assert actions[-1] is Action.STOP and Action.STOP not in actions[:-1]


def test_the_noise_seed_of_an_episode_is_the_same_in_every_process() -> None:
    from aerrnav.agent.aerr import detector_seed

    assert detector_seed("house_00200_000") == 0x627FAEB4  # crc32: no per-process hash salt


def test_same_seed_same_trajectory(world) -> None:
    runs = []
    for _ in range(2):
        agent, obs = _agent(world)
        actions = []
        for _ in range(30):
            action = agent.act(obs)
            actions.append(action)
            obs = world[1].step(action)
        runs.append(actions)
    assert runs[0] == runs[1]
    assert all(r.compute_ms > 0 for r in agent.state.records)


def test_paths_cross_a_flight_only_on_the_way_to_or_up_a_staircase(world) -> None:
    agent, _ = _agent(world)
    for mode in Mode:
        agent.state.mode = mode
        assert agent._may_take_stairs() == (mode in (Mode.REMINISCE, Mode.CLIMB)), mode


def test_a_target_behind_a_wall_is_approached_from_its_own_side(world) -> None:
    from aerrnav.agent.aerr import _Step
    from aerrnav.agent.targets import TargetCandidate
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig

    agent, obs = _agent(world)
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), 0.05, (200, 200)), config=LayerConfig(),
                         door_config=DoorConfig())
    layers.explored[:] = True
    layers.obstacle_counts[100, :170] = 5  # a wall across x = 5.0 m, a door at y > 8.5 m
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.1, 2.5, 1.0], [5.15, 2.6, 1.0]]), 0)
    ctx = _Step(obs, np.array([4.5, 2.5]), 0.0, layers, 1.4)
    agent.state.step, agent.state.approach = 50, None
    goal = agent._approach_goal(ctx, tv)
    assert goal[0] > 5.0 + agent.body.radius_m  # the tv's side of the wall, through the door
    # within STOP reach once the follower arrives (within its goal tolerance of the cell)
    assert tv.distance_xy_m(goal) + agent.follower.config.goal_tolerance_m <= agent.config.stop_radius_m
    ctx.xy = np.array([4.5, 3.5])
    assert np.allclose(agent._approach_goal(ctx, tv), goal)  # kept while the choice is fresh


def test_the_stairwell_a_climb_came_up_by_is_not_inspected_as_a_new_hole(world) -> None:
    agent, obs = _agent(world)
    s = agent.state
    here = (float(obs.pose.xyz_world[0]), float(obs.pose.xyz_world[1]))
    agent.mapper.stairs = []
    assert not agent._down_stairs_near(here)
    s.came_up_at[s.floor_id] = (here[0] + 1.0, here[1])
    assert agent._down_stairs_near(here)
    assert not agent._down_stairs_near((here[0] + 5.0, here[1]))


def test_a_climb_on_the_new_floor_ends_even_short_of_its_line(world) -> None:
    """On the new floor's level, the line's end (extrapolated past the last tread) may lie in a
    wall: after climb_level_max_steps steps the climb is done anyway, not failed."""
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    s = agent.state
    x0, y0 = float(ctx.xy[0]), float(ctx.xy[1])
    box = _stair_at(ctx.xy, s.floor_id, None)
    treads = np.array([[x0 + 2.0, y0, 0.2], [x0 + 2.3, y0, 0.4]])  # the line ends 3 m ahead
    s.climb = StairDetection(7, s.floor_id, box.footprint_xy_m, box.cells_ij, None, (x0 + 1.6, y0, 0.0),
                             0.0, 0.0, 0.2, 0.5, 2, (0.2, 0.4), 0.9, treads)
    s.climb_from_floor, s.climb_steps, s.climb_pitch, s.climb_level_steps = 7, 5, 0, 0  # came from floor 7, below
    agent.mapper.stairs = [s.climb]
    events = [agent._climb(ctx)[1] for _ in range(agent.config.climb_level_max_steps + 1)]
    assert events[:-1] == [None] * agent.config.climb_level_max_steps and events[-1] == "new_floor"


def test_a_passage_the_follower_refused_is_avoided_while_another_way_exists(world) -> None:
    """A gap the planner allows but the follower's clearance refuses: the wide path is taken and
    the gap remembered, so the next plan does not lead back into it (which had turned the agent
    round and round between two cells); with no other way the gap is still tried."""
    from aerrnav.agent.aerr import _Step
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig
    from aerrnav.planning.follower import FollowerDecision
    from aerrnav.planning.paths import traversable_mask

    agent, obs = _agent(world)
    agent.state.mode, agent.state.floor_id = Mode.EXPLORE, 0
    frame = GridFrame.centred(np.array([2.0, 0.0]), 8.0, 0.05)
    layers = FloorLayers(0, 0.0, frame, LayerConfig(), DoorConfig())
    layers.explored[:] = True

    def wall(x0, x1, y0, y1) -> None:
        xs, ys = np.meshgrid(np.arange(x0, x1, 0.025), np.arange(y0, y1, 0.025))
        i, j, _ = frame.ij_from_xy(np.stack([xs.ravel(), ys.ravel()], 1))
        layers.obstacle_counts[i, j] = 100
        layers._changed()

    wall(1.95, 2.05, -4.0, -0.25)  # a wall at x = 2 with a 0.5 m gap at y = 0 ...
    wall(1.95, 2.05, 0.25, 1.2)  # ... and a 1 m opening at y = 1.2–2.2
    wall(1.95, 2.05, 2.2, 4.0)
    gap = np.array([2.0, 0.0])
    i, j, _ = frame.ij_from_xy(gap[None])
    assert traversable_mask(layers, True)[i[0], j[0]], "the planner passes the gap"
    assert not traversable_mask(layers, True, margin_m=0.09)[i[0], j[0]], "the follower's clearance does not"

    real_step = agent.follower.step

    def refuse_the_gap(blocked, frame_, pose, yaw, path, depth=None):
        if np.linalg.norm(np.asarray(path) - gap, axis=1).min() < 0.3:
            return FollowerDecision(None, "blocked", None, np.asarray(path))
        return real_step(blocked, frame_, pose, yaw, path)

    agent.follower.step = refuse_the_gap  # type: ignore[method-assign]
    ctx = _Step(obs, np.array([1.0, 0.0]), 0.0, layers, math.radians(79))
    goal = np.array([3.0, 0.0])
    assert agent._move_to(ctx, goal) in (Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD)
    assert agent.state.bumps == 0, "the wide path was followed, no side-step"
    assert min(math.dist(p, gap) for p in agent.state.pinches[0]) < 0.3

    agent.state.path_cache = None  # a fresh plan (after replan_every_steps)
    agent._move_to(ctx, goal)
    assert np.linalg.norm(agent.state.path_cache.path_xy - gap, axis=1).min() > 0.3, "it keeps to the wide way"

    wall(1.95, 2.05, 1.2, 2.2)  # the opening closes: the refused gap is the only way
    agent.state.path_cache = None
    agent.follower.step = real_step  # type: ignore[method-assign]
    agent._move_to(ctx, goal)
    assert np.linalg.norm(agent.state.path_cache.path_xy - gap, axis=1).min() < 0.1


def test_bumps_around_one_spot_add_up_and_give_the_goal_up(world) -> None:
    """Side-steps' own moves do not end the count; a step away from the spot does; too many
    bumps around one spot drop the frontier."""
    import dataclasses

    from aerrnav.datasets.env import Pose
    from aerrnav.planning.objective import FrontierChoice

    agent, obs = _agent(world)
    s, c = agent.state, agent.config
    ctx = _ctx(agent, obs)
    s.mode, s.goal = Mode.EXPLORE, FrontierChoice(0, (float(ctx.xy[0]) + 3.0, float(ctx.xy[1])), 0.0, False)
    for _ in range(3):
        agent._begin_side_step(ctx)
    assert s.bumps == 3 and s.bump_xy == (float(ctx.xy[0]), float(ctx.xy[1]))

    def stepped_to(dx_m: float):
        s.bump_queue.clear()
        s.records[-1].action = Action.MOVE_FORWARD.name
        x, y, z = obs.pose.xyz_world
        agent.act(dataclasses.replace(obs, pose=Pose((x + dx_m, y, z), obs.pose.yaw_rad), collided=False))

    stepped_to(0.25)  # a side-step's move: still the same spot
    assert s.bumps >= 3
    stepped_to(c.bump_area_m + 0.2)
    assert s.bumps <= 1 and (s.bumps == 0) == (s.bump_xy is None)

    s.bumps, s.bump_xy = 0, None
    s.goal = FrontierChoice(0, (float(ctx.xy[0]) + 3.0, float(ctx.xy[1])), 0.0, False)
    goal = s.goal.xy_m
    for _ in range(c.max_bumps_per_goal + 1):
        agent._begin_side_step(ctx)
    assert s.goal is None and goal in s.dropped_xy[s.floor_id] and s.bumps == 0


def test_a_target_is_approached_and_stopped_at_from_the_side_it_was_seen_from(world) -> None:
    """A TV against a wall, seen from the east: the wall behind it is unmapped (hidden by the TV),
    so the map alone would let the agent approach, and STOP, behind the wall."""
    from aerrnav.agent.aerr import _Step
    from aerrnav.agent.targets import TargetCandidate
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig

    agent, obs = _agent(world)
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), 0.05, (200, 200)), config=LayerConfig(),
                         door_config=DoorConfig())
    layers.explored[:] = True
    layers.obstacle_counts[99, :170] = 5  # a wall across x = 4.95 m, a door at y > 8.5 m ...
    layers.obstacle_counts[99, 46:56] = 0  # ... not seen behind the TV (y 2.3–2.8)
    layers.obstacle_counts[101, 48:54] = 5  # the TV
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.05, 2.4, 1.0], [5.05, 2.7, 1.0]]), 0, seen_from_xy=[(7.5, 2.0)])
    ctx = _Step(obs, np.array([4.5, 2.5]), 0.0, layers, 1.4)
    agent.state.step, agent.state.approach = 50, None
    goal = agent._approach_goal(ctx, tv)
    assert goal[0] > 5.0 + agent.body.radius_m, goal  # the seen side, through the door
    assert tv.distance_xy_m(goal) + agent.follower.config.goal_tolerance_m <= agent.config.stop_radius_m
    agent.targets.candidates.append(tv)
    agent.state.navigate, agent.state.floor_id = tv, 0
    assert agent._navigate(ctx)[1] != "reached", "0.55 m from it, but behind the wall"
    tv.views = {1, 2, 3}
    tv.seen_from_xy.clear()  # no camera to tell the sides: distance alone
    assert agent._navigate(ctx)[1] == "reached"


def test_contacts_that_seal_the_agent_in_are_forgotten_when_no_path_is_left(world) -> None:
    from aerrnav.agent.aerr import _Step
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig

    agent, obs = _agent(world)
    agent.state.mode, agent.state.floor_id = Mode.EXPLORE, 0
    layers = FloorLayers(0, 0.0, GridFrame((0.0, 0.0), 0.05, (120, 120)), LayerConfig(), DoorConfig())
    layers.explored[:] = True
    layers.obstacle_counts[60, :] = 5  # a wall across x = 3.0 m ...
    layers.obstacle_counts[60, 52:68] = 0  # ... with a 0.8 m doorway at y = 2.6–3.4
    layers.add_contact(np.array([3.025, 3.025]))  # a bump marked in the doorway
    layers.obstacle_counts[59, 40] += 3  # a depth point binned on a contact cell later stays
    layers.add_contact(np.array([2.975, 2.025]))
    assert len(layers.contact_counts) == 2 and layers.obstacle[60, 60]
    ctx = _Step(obs, np.array([2.0, 3.0]), 0.0, layers, 1.4)
    action = agent._move_to(ctx, np.array([4.5, 3.0]))
    assert action is not None and agent.state.contacts_cleared == 1 and not layers.contact_counts
    assert not layers.obstacle[60, 60] and layers.obstacle[59, 40] and layers.obstacle[60, 10]


def test_a_target_whose_seen_side_is_unmapped_is_approached_through_the_unknown(world) -> None:
    """Seen across a room not mapped yet, from a corridor behind the wall beside it: the known
    cells within reach lie behind the wall, so the approach goes to the seen side through the
    unknown instead of stopping across the wall."""
    from aerrnav.agent.aerr import _Step
    from aerrnav.agent.targets import TargetCandidate
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig

    agent, obs = _agent(world)
    layers = FloorLayers(floor_id=0, z_m=0.0, frame=GridFrame((0.0, 0.0), 0.05, (200, 200)), config=LayerConfig(),
                         door_config=DoorConfig())
    layers.obstacle_counts[120, 20:160] = 5  # a wall along x = 6.0 m, y 1–8 m; the corridor east of it is known
    layers.explored[121:140, :] = True
    layers.explored[100:121, 20:30] = True  # and the room's south end, where the TV was seen from
    tv = TargetCandidate(0, "tv_monitor", np.array([[5.5, 7.0, 0.8], [5.9, 7.0, 0.8]]), 0, seen_from_xy=[(5.5, 1.2)])
    ctx = _Step(obs, np.array([6.5, 5.0]), math.pi / 2, layers, 1.4)
    agent.state.step, agent.state.approach = 50, None
    goal = agent._approach_goal(ctx, tv)
    assert goal[0] < 6.0 and goal[1] < 7.0, goal  # in front of it, on the room's side of the wall
    assert tv.distance_xy_m(goal) + agent.follower.config.goal_tolerance_m <= agent.config.stop_radius_m


def test_a_sighting_inside_an_unmapped_pocket_of_its_object_is_still_visited(world) -> None:
    """A sofa seen once from a doorway: its outline is mapped, the cells under it are not, and its
    centre lies in that unknown pocket, which no path enters. The reminisced visit goes to the
    reachable cell nearest it instead of being dropped at once."""
    from aerrnav.agent.aerr import _Step
    from aerrnav.agent.targets import TargetCandidate
    from aerrnav.mapping3d.doors import DoorConfig
    from aerrnav.mapping3d.grid import GridFrame
    from aerrnav.mapping3d.layers import FloorLayers, LayerConfig

    agent, obs = _agent(world)
    layers = FloorLayers(0, 0.0, GridFrame((0.0, 0.0), 0.05, (160, 160)), LayerConfig(), DoorConfig())
    layers.explored[:] = True
    layers.obstacle_counts[100:141, 60:101] = 5  # the sofa, 2.0 x 2.0 m at x 5.0–7.0, y 3.0–5.0 ...
    layers.obstacle_counts[104:137, 64:97] = 0  # ... its outline mapped, the cells under it ...
    layers.explored[104:137, 64:97] = False  # ... never seen
    sofa = TargetCandidate(0, "sofa", np.array([[6.0, 4.0, 0.4]]), 0, {10}, 0.8, looks={10}, seen_from_xy=[(2.0, 4.0)])
    agent.targets.candidates = [sofa]
    agent.mapper.stairs, agent.keypoints = [], type(agent.keypoints)()
    agent.stair_sightings.cells.clear()
    s = agent.state
    s.mode, s.floor_id, s.step, s.budget_reminisce, s.reminisce_started = Mode.REMINISCE, 0, 50, True, True
    s.reminisce_queue = [("sighting", (6.0, 4.0))]
    ctx = _Step(obs, np.array([2.0, 4.0]), 0.0, layers, 1.4)
    action, event = agent._reminisce(ctx)
    assert event is None and action is not None
    assert s.reminisce_queue == [("sighting", (6.0, 4.0))] and not sofa.rejected


def test_off_the_stairs_the_follower_keeps_clear_of_a_flight_but_may_step_off_it(world) -> None:
    agent, obs = _agent(world)
    ctx = _ctx(agent, obs)
    layers = ctx.layers
    saved = layers.stairs.copy()
    try:
        i, j, _ = layers.frame.ij_from_xy(ctx.xy.reshape(1, 2))
        i0, j0 = int(i[0]), int(j[0])
        layers.stairs[:] = False
        layers.stairs[i0 - 2:i0 + 20, j0 - 10:j0 + 10] = True  # a flight under the agent, running +x
        on_floor = agent._follower_obstacles(layers, ctx.xy, stairs=False)
        assert not on_floor[i0, j0] and not on_floor[i0 + 3, j0]  # the cells within the body's reach: free to step off
        assert on_floor[i0 + 15, j0] and on_floor[i0 + 15, j0 + 9]  # the rest of the flight: an obstacle
        added = on_floor & ~layers.blocked
        assert added.sum() > 300 and not (added & ~layers.stairs).any()
        assert not agent._follower_obstacles(layers, ctx.xy, stairs=True)[i0 + 15, j0]  # climbing: a way through
    finally:
        layers.stairs[:] = saved


def test_a_railing_keeps_exploration_beside_it_once_the_floor_budget_is_spent(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    s, c = agent.state, agent.config
    agent.mapper.stairs = []
    agent.stair_sightings.cells.clear()
    agent.stair_sightings.railings.clear()
    s.mode, s.goal, s.slow_hold = Mode.EXPLORE, None, 0
    s.last_slow_step = s.step  # fast thinking only
    frontiers = agent._frontiers(ctx)
    free = agent._choose(ctx, frontiers)
    assert free is not None and "railing_focus" not in ctx.events
    far = max(frontiers, key=lambda f: math.dist(f.xy_m, free.xy_m))
    assert math.dist(far.xy_m, free.xy_m) > 2 * c.railing_focus_radius_m, "the test needs frontiers apart"
    rail = (far.xy_m[0] + 0.3, far.xy_m[1])
    cell = agent.stair_sightings.config.cell_m
    agent.stair_sightings.railings[s.floor_id] = {(int(rail[0] // cell), int(rail[1] // cell)): 50}

    s.floor_explore_steps[s.floor_id] = c.floor_budget_steps - 1
    assert agent._railing_cells(ctx) is None, "budget not spent yet"
    s.floor_explore_steps[s.floor_id] = c.floor_budget_steps
    focused = agent._choose(ctx, frontiers)
    assert "railing_focus" in ctx.events
    assert focused is not None and math.dist(focused.xy_m, rail) <= c.railing_focus_radius_m + cell

    agent.mapper.stairs = [_stair_at(ctx.xy + np.array([2.0, 0.0]), s.floor_id, None)]
    assert agent._railing_cells(ctx) is None, "a flight to another floor is known: the budget sends the agent there"
    agent.mapper.stairs = []
    s.railing_focus_choices[s.floor_id] = c.railing_focus_max_choices
    assert agent._railing_cells(ctx) is None, "choices beside a railing are capped"


def test_a_stair_visit_keeps_its_goal_while_the_mapped_entry_jitters(world) -> None:
    from dataclasses import replace

    from aerrnav.planning.paths import traversable_mask

    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    layers = ctx.layers
    assert layers is not None
    stair = _stair_at(ctx.xy + np.array([1.0, 0.0]), agent.state.floor_id, None)
    x, y, z = stair.bottom_entry_xyz_m  # type: ignore[misc]
    queued = (x + 0.5, y + 0.5)
    goal = agent._visit_entry(ctx, queued, stair)
    i, j, _ = layers.frame.ij_from_xy(goal[None])
    assert traversable_mask(layers, allow_unknown=False, stairs=False)[i[0], j[0]], "a known cell off the flight"
    assert math.dist(goal, (x, y)) <= 1.0 + layers.frame.cell_m
    jittered = replace(stair, bottom_entry_xyz_m=(x, y + 0.3, z))
    assert np.allclose(agent._visit_entry(ctx, queued, jittered), goal)
    moved = replace(stair, bottom_entry_xyz_m=(x - 2.0, y, z))
    assert not np.allclose(agent._visit_entry(ctx, queued, moved), goal)
    assert agent.state.visit_entry is not None and agent.state.visit_entry[0] == queued


def test_the_floor_budget_keeps_the_agent_on_its_floor_near_the_end(world) -> None:
    agent, obs = _agent(world)
    obs = _warm(agent, world[1], obs, 14)
    ctx = _ctx(agent, obs)
    s, c = agent.state, agent.config
    s.mode, s.goal = Mode.EXPLORE, None
    agent.mapper.stairs = [_stair_at(ctx.xy + np.array([2.0, 0.0]), s.floor_id, None)]
    s.floor_explore_steps[s.floor_id] = c.floor_budget_steps
    s.step = c.K_max - c.floor_change_min_steps_left + 1  # too few steps left for a floor change
    assert agent._explore(ctx)[1] != "floor_budget_spent"
    s.goal, s.step = None, c.K_max - c.floor_change_min_steps_left - 1
    assert agent._explore(ctx) == (None, "floor_budget_spent")
