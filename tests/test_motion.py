"""Locomotion shared by the modes (agent/motion.py): paths, refused passages, bumps, side-steps."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from aerrnav.agent.modes import Mode
from aerrnav.datasets.env import Action, Pose
from aerrnav.planning.follower import FollowerDecision
from aerrnav.planning.objective import FrontierChoice
from aerrnav.planning.paths import traversable_mask

from tests.agent_support import context, empty_layers, small_world, synthetic_context, warmed_agent


@pytest.fixture(scope="module")
def world():
    return small_world()


def test_a_wedged_agent_tries_every_heading(world) -> None:
    """Bumps at one spot: each side-step turns to a heading not bumped there yet (12 for 30°
    turns), never back and forth between two."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    motion = agent.parts.motion
    turn = math.radians(agent.body.turn_angle_deg)
    headings = {round(ctx.yaw / turn) % 12}
    for bump in range(1, 12):
        actions = motion.side_step(ctx, bump)
        assert actions[-1] == Action.MOVE_FORWARD and all(a in (Action.TURN_LEFT, Action.TURN_RIGHT) for a in actions[:-1])
        sign = 1 if actions[0] == Action.TURN_LEFT else -1
        ctx.yaw += sign * (len(actions) - 1) * turn  # the turns done, the step bumped again
        headings.add(round(ctx.yaw / turn) % 12)
    assert len(headings) == 12
    motion.state.bumped_headings.clear()  # a step that succeeds clears the memory
    assert len(motion.side_step(ctx, 1)) == 2, "a fresh bump side-steps by one turn where the map is open"


def test_a_bump_marks_the_contact_point(world) -> None:
    """A blocked MOVE_FORWARD puts an obstacle cell at the body's front: paths keep clear of it."""
    agent, obs = warmed_agent(world, steps=14)
    agent.mode = Mode.EXPLORE
    agent.parts.motion.state.actions[-1] = Action.MOVE_FORWARD
    layers = agent.parts.mapper.map[agent.floor_id]
    xy, yaw = np.array(obs.pose.xyz_world[:2]), obs.pose.yaw_rad
    front = xy + (agent.body.radius_m + 0.5 * layers.frame.cell_m) * np.array([math.cos(yaw), math.sin(yaw)])
    i, j, _ = layers.frame.ij_from_xy(front[None])
    assert not layers.obstacle[i[0], j[0]]
    action = agent.act(dataclasses.replace(obs, collided=True))
    assert layers.obstacle[i[0], j[0]] and layers.inflated[i[0], j[0]]
    assert "bump" in agent.records[-1].events and action in (Action.TURN_LEFT, Action.TURN_RIGHT)


def test_a_blocked_follower_side_steps_instead_of_spinning(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    motion = agent.parts.motion
    motion.follower.step = lambda *a, **k: FollowerDecision(None, "blocked", None, np.zeros((0, 2)))  # type: ignore[method-assign]
    goal = ctx.xy + np.array([1.0, 0.0])
    move = motion.move_to(ctx, goal)
    assert move.action in (Action.TURN_LEFT, Action.TURN_RIGHT)  # the side-step's first turn, the rest queued
    assert motion.state.bumps == 1 and motion.state.side_steps[-1] == Action.MOVE_FORWARD
    motion.state.side_steps.clear()
    motion.move_to(ctx, goal, keep_side_steps=False)  # a mode watching its own progress: nothing stays queued
    assert motion.state.bumps == 2 and not motion.state.side_steps


def test_a_passage_the_follower_refused_is_avoided_while_another_way_exists(world) -> None:
    """A gap the planner allows but the follower's clearance refuses: the wide path is taken and
    the gap remembered, so the next plan does not lead back into it; with no other way the gap
    is still tried."""
    from aerrnav.mapping3d.grid import GridFrame

    agent, obs = warmed_agent(world)
    motion = agent.parts.motion
    frame = GridFrame.centred(np.array([2.0, 0.0]), 8.0, 0.05)
    layers = empty_layers(frame.shape, frame.origin_xy_m)
    layers.explored[:] = True

    def wall(x0, x1, y0, y1) -> None:
        xs, ys = np.meshgrid(np.arange(x0, x1, 0.025), np.arange(y0, y1, 0.025))
        i, j, _ = layers.frame.ij_from_xy(np.stack([xs.ravel(), ys.ravel()], 1))
        layers.obstacle_counts[i, j] = 100
        layers._changed()

    wall(1.95, 2.05, -4.0, -0.25)  # a wall at x = 2 with a 0.5 m gap at y = 0 ...
    wall(1.95, 2.05, 0.25, 1.2)  # ... and a 1 m opening at y = 1.2–2.2
    wall(1.95, 2.05, 2.2, 4.0)
    gap = np.array([2.0, 0.0])
    i, j, _ = layers.frame.ij_from_xy(gap[None])
    assert traversable_mask(layers, True)[i[0], j[0]], "the planner passes the gap"
    assert not traversable_mask(layers, True, margin_m=0.09)[i[0], j[0]], "the follower's clearance does not"
    real_step = motion.follower.step

    def refuse_the_gap(blocked, frame_, pose, yaw, path, depth=None):
        if np.linalg.norm(np.asarray(path) - gap, axis=1).min() < 0.3:
            return FollowerDecision(None, "blocked", None, np.asarray(path))
        return real_step(blocked, frame_, pose, yaw, path)

    motion.follower.step = refuse_the_gap  # type: ignore[method-assign]
    ctx = synthetic_context(obs, layers, (1.0, 0.0), yaw=0.0)
    goal = np.array([3.0, 0.0])
    assert motion.move_to(ctx, goal).action in (Action.TURN_LEFT, Action.TURN_RIGHT, Action.MOVE_FORWARD)
    assert motion.state.bumps == 0, "the wide path was followed, no side-step"
    assert min(math.dist(p, gap) for p in motion.state.pinches[0]) < 0.3
    motion.state.path = None  # a fresh plan (after replan_every_steps)
    motion.move_to(ctx, goal)
    assert np.linalg.norm(motion.state.path.path_xy - gap, axis=1).min() > 0.3, "it keeps to the wide way"
    wall(1.95, 2.05, 1.2, 2.2)  # the opening closes: the refused gap is the only way
    motion.state.path = None
    motion.follower.step = real_step  # type: ignore[method-assign]
    motion.move_to(ctx, goal)
    assert np.linalg.norm(motion.state.path.path_xy - gap, axis=1).min() < 0.1


def test_bumps_around_one_spot_add_up_and_give_the_goal_up(world) -> None:
    """Side-steps' own moves do not end the count; a step away from the spot does; too many bumps
    around one spot give the goal up, and EXPLORE drops its frontier."""
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    motion, c = agent.parts.motion, agent.config.motion
    for _ in range(3):
        assert not motion.begin_side_step(ctx)
    assert motion.state.bumps == 3 and motion.state.bump_xy == (float(ctx.xy[0]), float(ctx.xy[1]))
    agent.mode = Mode.EXPLORE

    def stepped_to(dx_m: float) -> None:
        motion.state.side_steps.clear()
        motion.state.actions[-1] = Action.MOVE_FORWARD
        x, y, z = obs.pose.xyz_world
        agent.act(dataclasses.replace(obs, pose=Pose((x + dx_m, y, z), obs.pose.yaw_rad), collided=False))

    stepped_to(0.25)  # a side-step's move: still the same spot
    assert motion.state.bumps >= 3
    stepped_to(c.bump_area_m + 0.2)
    assert motion.state.bumps <= 1 and (motion.state.bumps == 0) == (motion.state.bump_xy is None)

    motion.state.bumps, motion.state.bump_xy = 0, None
    explore = agent.parts.modes[Mode.EXPLORE]
    explore.state.goal = FrontierChoice(0, (float(ctx.xy[0]) + 3.0, float(ctx.xy[1])), 0.0, False)
    goal = explore.state.goal.xy_m
    gave_up = [motion.begin_side_step(ctx) for _ in range(c.max_bumps_per_goal + 1)]
    assert gave_up == [False] * c.max_bumps_per_goal + [True] and motion.state.bumps == 0
    explore.give_up(ctx)
    assert explore.state.goal is None and goal in agent.parts.ledger.dropped_xy[ctx.floor_id]


def test_contacts_that_seal_the_agent_in_are_forgotten_when_no_path_is_left(world) -> None:
    agent, obs = warmed_agent(world)
    motion = agent.parts.motion
    layers = empty_layers((120, 120))
    layers.explored[:] = True
    layers.obstacle_counts[60, :] = 5  # a wall across x = 3.0 m ...
    layers.obstacle_counts[60, 52:68] = 0  # ... with a 0.8 m doorway at y = 2.6–3.4
    layers.add_contact(np.array([3.025, 3.025]))  # a bump marked in the doorway
    layers.obstacle_counts[59, 40] += 3  # a depth point binned on a contact cell later stays
    layers.add_contact(np.array([2.975, 2.025]))
    assert len(layers.contact_counts) == 2 and layers.obstacle[60, 60]
    move = motion.move_to(synthetic_context(obs, layers, (2.0, 3.0)), np.array([4.5, 3.0]))
    assert move.action is not None and motion.state.contacts_cleared == 1 and not layers.contact_counts
    assert not layers.obstacle[60, 60] and layers.obstacle[59, 40] and layers.obstacle[60, 10]


@pytest.mark.parametrize("limit_m", [None, 4.0])
def test_a_contact_in_a_doorway_is_forgotten_when_the_way_around_is_long(world, limit_m) -> None:
    """`contact_max_detour_m`: a wall at x = 3 m with a 0.8 m doorway and, 5 m off, a 1.2 m gap.
    A contact sealing the doorway leaves a 10 m way round through the gap: with the switch the
    contact is cleared and the path goes through the doorway; without it, the path goes round."""
    agent, obs = warmed_agent(world)
    motion = agent.parts.motion
    motion.config = motion.config.model_copy(update={"contact_max_detour_m": limit_m})
    motion.state.path = None
    layers = empty_layers((120, 200))
    layers.explored[:] = True
    layers.obstacle_counts[60, :] = 5  # a wall across x = 3.0 m ...
    layers.obstacle_counts[60, 52:68] = 0  # ... with a 0.8 m doorway at y = 2.6–3.4 ...
    layers.obstacle_counts[60, 150:174] = 0  # ... and a 1.2 m gap at y = 7.5–8.7
    layers.add_contact(np.array([3.025, 3.025]))  # a bump marked in the doorway
    move = motion.move_to(synthetic_context(obs, layers, (2.0, 3.0)), np.array([4.0, 3.0]))
    path = motion.state.path
    assert move.action is not None and path is not None
    through_doorway = bool((np.abs(path.path_xy[:, 1] - 3.0) < 0.5).all())
    assert through_doorway == (limit_m is not None)
    assert (motion.state.contacts_cleared == 1) == (limit_m is not None)
    assert bool(layers.contact_counts) == (limit_m is None) and layers.obstacle[60, 60] == (limit_m is None)


def test_contacts_taken_back_can_be_restored(world) -> None:
    layers = empty_layers((40, 40))
    layers.add_contact(np.array([1.025, 1.025]))
    layers.obstacle_counts[20, 20] += 1  # a depth point binned there later
    before, kept = layers.obstacle_counts.copy(), dict(layers.contact_counts)
    assert layers.clear_contacts() == 1 and not layers.obstacle[20, 20]
    layers.restore_contacts(kept)
    assert np.array_equal(layers.obstacle_counts, before) and layers.contact_counts == kept and layers.inflated[20, 20]


def test_off_the_stairs_the_follower_keeps_clear_of_a_flight_but_may_step_off_it(world) -> None:
    agent, obs = warmed_agent(world)
    ctx = context(agent, obs)
    layers, motion = ctx.layers, agent.parts.motion
    saved = layers.stairs.copy()
    try:
        i, j, _ = layers.frame.ij_from_xy(ctx.xy.reshape(1, 2))
        i0, j0 = int(i[0]), int(j[0])
        layers.stairs[:] = False
        layers.stairs[i0 - 2:i0 + 20, j0 - 10:j0 + 10] = True  # a flight under the agent, running +x
        on_floor = motion.follower_obstacles(layers, ctx.xy, stairs=False)
        assert not on_floor[i0, j0] and not on_floor[i0 + 3, j0]  # the cells within the body's reach: free to step off
        assert on_floor[i0 + 15, j0] and on_floor[i0 + 15, j0 + 9]  # the rest of the flight: an obstacle
        added = on_floor & ~layers.blocked
        assert added.sum() > 300 and not (added & ~layers.stairs).any()
        assert not motion.follower_obstacles(layers, ctx.xy, stairs=True)[i0 + 15, j0]  # climbing: a way through
    finally:
        layers.stairs[:] = saved


def test_the_stuck_test_counts_only_while_the_agent_tries_to_move(world) -> None:
    agent, _ = warmed_agent(world)
    motion, n = agent.parts.motion, agent.config.recovery.n_rec
    motion.state.trail_xy = [(1.0, 1.0)] * n
    motion.state.actions = [Action.TURN_LEFT] * n
    assert not motion.stuck(n, agent.config.recovery.d_rec_m), "re-aiming in place is not being stuck"
    motion.state.actions = [Action.MOVE_FORWARD] * n
    assert motion.stuck(n, agent.config.recovery.d_rec_m)
    motion.restart_trail()
    assert not motion.stuck(n, agent.config.recovery.d_rec_m)
    motion.state.actions = [Action.TURN_LEFT, Action.TURN_RIGHT] * 6
    assert motion.turning_in_place()
