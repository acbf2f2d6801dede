"""CLIMB's kept heading (`ClimbConfig.keep_heading_deg`): fewer turns on a flight between two headings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from aerrnav.agent.mode_climb import aim_point, keeps_heading

LINE = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]])  # a tread line along +x (world xy, m)


@pytest.mark.parametrize(("xy", "yaw_deg", "offset_m", "kept"), [
    ((1.0, 0.05), 10.0, 0.0, True),
    ((1.0, 0.05), -20.0, 0.0, True),
    ((1.0, 0.05), 25.0, 0.0, False),  # too far off the line's direction
    ((1.0, 0.20), 0.0, 0.0, False),  # drifted too far sideways
    ((1.0, 0.20), 0.0, 0.15, True),  # ... but on the line shifted 0.15 m to the left
    ((3.2, 0.0), 0.0, 0.0, False),  # past the line's end: the aim takes over
])
def test_kept_heading_needs_the_direction_and_the_line_near(xy, yaw_deg, offset_m, kept) -> None:
    assert keeps_heading(LINE, np.array(xy), math.radians(yaw_deg), offset_m, 20.0, 0.15) is kept


def _walk(keep: bool, start_yaw_deg: float) -> tuple[int, int, float]:
    """Walk the line on 30° turns and 0.25 m steps as CLIMB decides: (turns, steps forward, largest
    sideways distance from the line, m)."""
    xy, yaw = np.array([0.0, 0.0]), math.radians(start_yaw_deg)
    turns = forward = 0
    worst = 0.0
    while xy[0] < 2.9 and turns + forward < 100:
        if keep and keeps_heading(LINE, xy, yaw, 0.0, 20.0, 0.15):
            bearing = 0.0
        else:
            aim = aim_point(LINE, xy, False, 0.0)
            off = math.atan2(aim[1] - xy[1], aim[0] - xy[0]) - yaw
            bearing = math.atan2(math.sin(off), math.cos(off))
        if abs(bearing) > math.radians(15):
            yaw += math.copysign(math.radians(30), bearing)
            turns += 1
        else:
            xy = xy + 0.25 * np.array([math.cos(yaw), math.sin(yaw)])
            forward += 1
            worst = max(worst, abs(float(xy[1])))
    assert xy[0] >= 2.9, "the walk did not reach the line's end"
    return turns, forward, worst


@pytest.mark.parametrize("start_yaw_deg", [10.0, 12.0, -8.0])
def test_a_line_between_two_headings_is_climbed_with_fewer_turns(start_yaw_deg) -> None:
    turns_kept, forward_kept, worst_kept = _walk(True, start_yaw_deg)
    turns_plain, _, _ = _walk(False, start_yaw_deg)
    assert turns_kept < turns_plain
    assert worst_kept <= 0.15 + 0.25 * math.sin(math.radians(20))  # one step past the allowed drift at most
    assert forward_kept <= 14  # 2.9 m at 0.25 m a step, a few degrees off the line
