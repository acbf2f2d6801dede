"""agent/lattice_escape.py and the motion component's confinement test: a way out of a band barely
wider than the body, in the agent's own moves."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.lattice_escape import LatticeSpec, clear_cells, escape_actions, pose_key
from aerrnav.datasets.env import Action
from aerrnav.mapping3d.grid import GridFrame

FRAME = GridFrame((0.0, 0.0), 0.05, (120, 120))  # 6 m square, origin at the corner
SPEC = LatticeSpec()


def _corridor(width_m: float, angle_deg: float) -> np.ndarray:
    """Blocked everywhere but a straight band `width_m` wide through (1, 1) at `angle_deg`, 4.5 m long."""
    ij = np.argwhere(np.ones(FRAME.shape, bool))
    xy = FRAME.xy_from_ij(ij[:, 0], ij[:, 1])
    u = np.array([math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))])
    rel = xy - np.array([1.0, 1.0])
    along, across = rel @ u, rel @ np.array([-u[1], u[0]])
    free = (np.abs(across) <= width_m / 2) & (along >= -0.3) & (along <= 4.5)
    blocked = np.ones(FRAME.shape, bool)
    blocked[ij[free, 0], ij[free, 1]] = False
    return blocked


def _walk(blocked: np.ndarray, xy: np.ndarray, yaw: float, actions: list[Action]) -> np.ndarray:
    """Play the actions on the same clearance rule the search uses; every forward step must be free."""
    clear = clear_cells(blocked, FRAME, SPEC.clearance_m)
    p = np.asarray(xy, float)
    for action in actions:
        if action == Action.TURN_LEFT:
            yaw += SPEC.turn_rad
        elif action == Action.TURN_RIGHT:
            yaw -= SPEC.turn_rad
        else:
            q = p + SPEC.step_m * np.array([math.cos(yaw), math.sin(yaw)])
            pts = p + np.outer(np.linspace(0.1, 1.0, 10), q - p)
            i, j, _ = FRAME.ij_from_xy(pts)
            assert clear[i, j].all(), "a forward step of the plan leaves the band"
            p = q
    return p


@pytest.mark.parametrize("angle_deg", [0.0, 15.0, 40.0])
def test_a_band_between_two_headings_is_left_in_exact_moves(angle_deg: float) -> None:
    blocked = _corridor(0.50, angle_deg)  # 7 cm either side of the body
    start, goal = np.array([1.0, 1.0]), 1.0 + 4.0 * np.array([math.cos(math.radians(angle_deg)),
                                                             math.sin(math.radians(angle_deg))])
    yaw = math.radians(angle_deg + 12.0)  # no heading of the turn grid lies along the band
    plan = escape_actions(blocked, FRAME, start, yaw, goal, set(), SPEC)
    assert plan is not None and Action.MOVE_FORWARD in plan
    end = _walk(blocked, start, yaw, plan)
    assert math.dist(end, goal) <= math.dist(start, goal) - SPEC.progress_m + 0.3


def test_a_move_that_bumped_is_not_planned_again() -> None:
    blocked = _corridor(0.50, 0.0)
    start = np.array([1.0, 1.0])
    plan = escape_actions(blocked, FRAME, start, 0.0, np.array([5.0, 1.0]), set(), SPEC)
    assert plan is not None and plan[0] == Action.MOVE_FORWARD
    failed = {pose_key(start, 0.0, SPEC)}  # the first forward step bumped here
    again = escape_actions(blocked, FRAME, start, 0.0, np.array([5.0, 1.0]), failed, SPEC)
    assert again is None or again[0] != Action.MOVE_FORWARD


def test_no_way_out_of_a_closed_pocket() -> None:
    blocked = np.ones(FRAME.shape, bool)
    blocked[18:23, 18:23] = False  # 25 cm square: no room for a step
    assert escape_actions(blocked, FRAME, np.array([1.0, 1.0]), 0.0, np.array([5.0, 5.0]), set(), SPEC) is None


def test_pose_keys_merge_nearby_poses_and_the_same_heading() -> None:
    a = pose_key(np.array([1.0, 1.0]), 0.1, SPEC)
    assert a == pose_key(np.array([1.002, 1.0]), 0.1 + 2 * math.pi, SPEC)
    assert a != pose_key(np.array([1.0, 1.0]), 0.1 + SPEC.turn_rad, SPEC)


def test_confinement_needs_a_small_area_and_bumps() -> None:
    from aerrnav.agent.aerr_config import MotionConfig
    from aerrnav.agent.motion import Motion
    from aerrnav.datasets.env import AgentBody
    from aerrnav.planning.follower import WaypointFollower

    motion = Motion(MotionConfig(), WaypointFollower(), AgentBody())
    window = motion.config.confine_window_steps
    for k in range(window):
        motion.note_position(np.array([1.0 + 0.25 * (k % 2), 1.0]))  # back and forth between two poses
    assert not motion.confined(window)  # no bump yet, no pose back three times
    motion.state.bump_steps += [window - 5, window - 2]
    assert not motion.confined(window)  # two bumps: a side-step's worth
    motion.state.bump_steps += [window - 9, window - 7]
    assert motion.confined(window)
    motion.state.bump_steps.clear()
    motion.state.pose_keys = [(1, 1, 0), (2, 1, 0), (1, 1, 0), (2, 1, 6), (1, 1, 0)]  # a loop between two poses
    assert motion.confined(window)
    motion.note_position(np.array([2.5, 1.0]))  # out
    assert not motion.confined(window + 1)
