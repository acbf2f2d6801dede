"""Waypoint following: a path on the floor map → one discrete action per step (the PointNav role).

    WaypointFollower.step   pose + path (+ obstacle layer) → FollowerDecision
        reached?            within `goal_tolerance_m` of the path's end
        look-ahead          the point `lookahead_m` of arc length past the pose's projection
                            onto the path (pure pursuit)
        policy hook         a `PointNavPolicy` (learned, map-free) gets that point in the
                            agent frame and the depth image, and chooses the action; or
        geometric default   among the headings reachable by turning (yaw + k·turn) the one
                            nearest the look-ahead bearing whose forward step is free (the
                            body's disc swept 0.25 m ahead hits no obstacle cell), up to
                            `max_detour_deg` off; turn toward it (while it is more than half
                            a turn step off the current yaw), else MOVE_FORWARD. None free →
                            retry with a short look-ahead (the local path direction) → ask the
                            `replanner` for a new path → report "blocked".

"blocked" also comes from passages the planner allows but a body on 30°-spaced headings
cannot pass (≈ 0.45 m wide, 15–20° off the available headings: every 0.25 m step would
drift into a side); callers plan with a margin (`traversable_mask(margin_m=0.05)`,
`RecoveryConfig.clearance_margin_m`), re-plan, or use the near recovery. Stress run (120
random clutter maps, 8 m rooms, random start yaw): grid paths with a 0.05 m margin 103 of
106 goals reached, OMPL paths with the default margin 97 of 97; never a collision, never a
turn undone by the next action. When the path runs between two available headings the
follower zig-zags (turn, step, turn back, step), up to 2 actions per step: budgets of
2.5 × the path's forward steps + 20 were enough.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
from aerrnav.datasets.env import Action, AgentBody
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.planning.paths import free_run_m
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

FollowStatus = Literal["turning", "moving", "reached", "blocked"]
Replanner = Callable[[NDArray[np.float64], NDArray[np.float64]], NDArray[np.float64] | None]


class FollowerConfig(BaseModel):
    """Pure-pursuit path follower on the discrete action space."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    lookahead_m: float = Field(default=0.6, gt=0, description="Arc length past the pose's projection onto the path that is aimed at (m).")
    short_lookahead_m: float = Field(
        default=0.15, gt=0, description="Fallback look-ahead when no heading toward the far one is free (m)."
    )
    goal_tolerance_m: float = Field(
        default=0.25, gt=0,
        description="Reached when the agent is this close to the path's end (m); with the 0.25 m step every "
        "aligned forward step shortens a longer distance, so this never circles.",
    )
    clearance_margin_m: float = Field(
        default=0.04, ge=0,
        description="Extra clearance (m) over the body radius a forward step keeps from obstacle cells. Distances "
        "run to a cell's nearest edge, up to a cell short of the surface inside it; the embedded simulator "
        "(like Habitat's navmesh) also keeps the radius plus a few cm from the mesh, so steps the map "
        "allowed at the bare radius bumped at door jambs.",
    )
    keep_heading_deg: float = Field(
        default=20.0, ge=0, le=90,
        description="A free forward step is taken while the heading is at most this far off the path's direction "
        "and the agent within `keep_offset_m` of the path (deg; 0: always the heading nearest the look-ahead "
        "bearing). With 30° turns a path between two headings made the nearest one alternate, a turn every "
        "step or two forward; kept, the heading changes once the agent has drifted `keep_offset_m` off.",
    )
    keep_offset_m: float = Field(default=0.2, ge=0, description="Sideways distance from the path a kept heading may drift (m).")
    max_detour_deg: float = Field(
        default=45.0, ge=0, le=180,
        description="Headings more than this off the look-ahead bearing are never taken (deg). A sideways "
        "'escape' allowance (90°) was tried: it turned blocked reports into livelocks, no reached goals.",
    )


@dataclass(frozen=True)
class FollowerDecision:
    """One step of the follower: the action (None when reached or blocked), why, the point
    aimed at (world xy, m) and the path in use (a new one after re-planning)."""

    action: Action | None
    status: FollowStatus
    target_xy: NDArray[np.float64] | None
    path_xy: NDArray[np.float64]


class PointNavPolicy(Protocol):
    """A point-goal controller: goal in the agent frame (x forward, y left, m) → action.

    `depth` is the current depth image (H, W) in metres (0 = invalid), or None. STOP means
    "goal reached"; the follower turns it into status "reached" (it never emits STOP).
    """

    def act(self, goal_in_agent_frame_xy: NDArray[np.float64], depth: NDArray[np.float32] | None) -> Action: ...


class GeometricPointNav:
    """Map-free default `PointNavPolicy`: STOP within tolerance, turn until the goal is within
    half a turn step of straight ahead, then MOVE_FORWARD. Depth is not used (no obstacle
    avoidance: `WaypointFollower` without a policy checks the map instead)."""

    def __init__(self, body: AgentBody = AgentBody(), goal_tolerance_m: float = 0.25) -> None:  # noqa: B008
        self.body = body
        self.goal_tolerance_m = goal_tolerance_m

    def act(self, goal_in_agent_frame_xy: NDArray[np.float64], depth: NDArray[np.float32] | None) -> Action:
        g = np.asarray(goal_in_agent_frame_xy, float).reshape(2)
        if float(np.hypot(g[0], g[1])) <= self.goal_tolerance_m:
            return Action.STOP
        bearing = math.atan2(g[1], g[0])
        if abs(bearing) > 0.5 * math.radians(self.body.turn_angle_deg):
            return Action.TURN_LEFT if bearing > 0 else Action.TURN_RIGHT
        return Action.MOVE_FORWARD


def _wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def project_on_path(path_xy: NDArray[np.float64], point_xy: NDArray[np.float64]) -> float:
    """Arc length (m) along the polyline of the point on it nearest to `point_xy` (first on ties)."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    q = np.asarray(point_xy, float).reshape(2)
    if len(p) < 2:
        return 0.0
    a, d = p[:-1], np.diff(p, axis=0)
    seg_len2 = (d**2).sum(axis=1)
    t = np.clip(((q - a) * d).sum(axis=1) / np.where(seg_len2 > 0, seg_len2, 1.0), 0.0, 1.0)
    foot = a + t[:, None] * d
    k = int(np.argmin(((foot - q) ** 2).sum(axis=1)))
    cum = np.concatenate([[0.0], np.cumsum(np.sqrt(seg_len2))])
    return float(cum[k] + t[k] * math.sqrt(seg_len2[k]))


def point_at_arclength(path_xy: NDArray[np.float64], s_m: float) -> NDArray[np.float64]:
    """The point of the polyline `s_m` along it (clamped to its ends)."""
    p = np.asarray(path_xy, float).reshape(-1, 2)
    if len(p) == 1:
        return p[0].copy()
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    s = float(np.clip(s_m, 0.0, cum[-1]))
    return np.array([np.interp(s, cum, p[:, 0]), np.interp(s, cum, p[:, 1])])


def to_agent_frame(pose_xy: NDArray[np.float64], yaw: float, xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """World xy → agent frame (x forward, y left) of a pose with heading `yaw` (ccw from +x)."""
    d = np.asarray(xy, float).reshape(2) - np.asarray(pose_xy, float).reshape(2)
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])


class WaypointFollower:
    """Turns a path (or a list of waypoints, read as a polyline) into discrete actions.

    Holds only its configuration, the body, an optional learned `policy` and an optional
    `replanner(start_xy, goal_xy) -> path | None` (e.g. `paths.shortest_path` or
    `recovery.ompl_grid_path` bound to the current map).
    """

    def __init__(
        self,
        config: FollowerConfig = FollowerConfig(),  # noqa: B008 - frozen, immutable default
        body: AgentBody = AgentBody(),  # noqa: B008
        policy: PointNavPolicy | None = None,
        replanner: Replanner | None = None,
    ) -> None:
        self.config = config
        self.body = body
        self.policy = policy
        self.replanner = replanner

    def step(
        self,
        obstacle: NDArray[np.bool_],
        frame: GridFrame,
        pose_xy: NDArray[np.float64],
        yaw: float,
        path_xy: NDArray[np.float64],
        depth: NDArray[np.float32] | None = None,
    ) -> FollowerDecision:
        """The next action toward the end of `path_xy` from the pose (world xy m, yaw rad)."""
        decision = self._decide(obstacle, frame, pose_xy, yaw, path_xy, depth)
        if decision.status == "blocked" and self.replanner is not None:
            new_path = self.replanner(np.asarray(pose_xy, float), np.asarray(path_xy, float).reshape(-1, 2)[-1])
            if new_path is not None and len(new_path) > 0:
                return self._decide(obstacle, frame, pose_xy, yaw, new_path, depth)
        return decision

    def _decide(
        self,
        obstacle: NDArray[np.bool_],
        frame: GridFrame,
        pose_xy: NDArray[np.float64],
        yaw: float,
        path_xy: NDArray[np.float64],
        depth: NDArray[np.float32] | None,
    ) -> FollowerDecision:
        c = self.config
        path = np.asarray(path_xy, float).reshape(-1, 2)
        pose = np.asarray(pose_xy, float).reshape(2)
        if len(path) == 0:
            return FollowerDecision(None, "blocked", None, path)
        goal = path[-1]
        if float(np.linalg.norm(goal - pose)) <= c.goal_tolerance_m:
            return FollowerDecision(None, "reached", goal, path)
        s_pose = project_on_path(path, pose)
        target = point_at_arclength(path, s_pose + c.lookahead_m)
        if self.policy is not None:
            action = self.policy.act(to_agent_frame(pose, yaw, target), depth)
            if action == Action.STOP:
                return FollowerDecision(None, "reached", target, path)
            status: FollowStatus = "moving" if action == Action.MOVE_FORWARD else "turning"
            return FollowerDecision(action, status, target, path)
        if self._keeps_heading(obstacle, frame, pose, yaw, path, s_pose):
            return FollowerDecision(Action.MOVE_FORWARD, "moving", point_at_arclength(path, s_pose + c.lookahead_m), path)
        for lookahead in (c.lookahead_m, c.short_lookahead_m):
            target = point_at_arclength(path, s_pose + lookahead)
            action = self._toward(obstacle, frame, pose, yaw, target)
            if action is not None:
                return FollowerDecision(action, "moving" if action == Action.MOVE_FORWARD else "turning", target, path)
        return FollowerDecision(None, "blocked", target, path)

    def _keeps_heading(self, obstacle: NDArray[np.bool_], frame: GridFrame, pose: NDArray[np.float64], yaw: float,
                       path: NDArray[np.float64], s_pose: float) -> bool:
        """Whether the current heading is kept (`keep_heading_deg`, `keep_offset_m`) for a free step forward."""
        c, b = self.config, self.body
        if c.keep_heading_deg <= 0:
            return False
        here, ahead = point_at_arclength(path, s_pose), point_at_arclength(path, s_pose + b.forward_step_m)
        if float(np.linalg.norm(ahead - here)) < 1e-6 or float(np.linalg.norm(pose - here)) > c.keep_offset_m:
            return False
        direction = math.atan2(ahead[1] - here[1], ahead[0] - here[0])
        if abs(_wrap(yaw - direction)) > math.radians(c.keep_heading_deg) + 1e-9:
            return False
        return self._free_step(obstacle, frame, pose, yaw)

    def _free_step(self, obstacle: NDArray[np.bool_], frame: GridFrame, pose: NDArray[np.float64], heading: float) -> bool:
        """Whether one forward step along `heading` keeps the body's radius plus the margin from obstacles."""
        step = self.body.forward_step_m
        clearance = self.body.radius_m + self.config.clearance_margin_m
        return free_run_m(obstacle, frame, pose, heading, clearance, step) >= step - 1e-9

    def _toward(
        self, obstacle: NDArray[np.bool_], frame: GridFrame, pose: NDArray[np.float64], yaw: float,
        target: NDArray[np.float64],
    ) -> Action | None:
        """Turn or step toward the free heading nearest the bearing to `target`; None if none."""
        b = self.body
        n = max(1, round(360.0 / b.turn_angle_deg))
        turn = 2 * math.pi / n
        if float(np.linalg.norm(target - pose)) < 1e-9:
            return None
        bearing = math.atan2(target[1] - pose[1], target[0] - pose[0])
        # Candidate offsets k (heading yaw + k·turn), nearest the bearing first; ties → the smaller turn.
        offsets = sorted(range(-(n // 2), n - n // 2),
                         key=lambda k: (round(abs(_wrap(yaw + k * turn - bearing)), 9), abs(k), k))
        for k in offsets:
            if abs(_wrap(yaw + k * turn - bearing)) > math.radians(self.config.max_detour_deg) + 1e-9 and k != offsets[0]:
                break
            heading = yaw + k * turn
            if self._free_step(obstacle, frame, pose, heading):
                if k == 0:
                    return Action.MOVE_FORWARD
                return Action.TURN_LEFT if k > 0 else Action.TURN_RIGHT
        return None
