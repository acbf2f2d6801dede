"""The contract between the world and the agent: actions, observations, the Env protocol.

Nothing here knows how observations are made; the embedded simulator, the Habitat
adapter and recorded sequences all produce `Observation`s.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class Action(enum.IntEnum):
    """Habitat ObjectNav action space (REFERENCE.md, "actions")."""

    STOP = 0
    MOVE_FORWARD = 1
    TURN_LEFT = 2
    TURN_RIGHT = 3
    LOOK_UP = 4
    LOOK_DOWN = 5


class AgentBody(BaseModel):
    """The Habitat ObjectNav agent (REFERENCE.md, "agent body" and "actions")."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    height_m: float = Field(0.88, gt=0, description="Body height; the free space it needs above the floor (m).")
    radius_m: float = Field(0.18, gt=0, description="Body cylinder radius (m).")
    max_climb_m: float = Field(0.2, ge=0, description="Largest step up or down the agent can take (m).")
    camera_height_m: float = Field(0.88, gt=0, description="Camera height above the walkable surface (m).")
    forward_step_m: float = Field(0.25, gt=0, description="MOVE_FORWARD distance (m).")
    turn_angle_deg: float = Field(30.0, gt=0, le=180, description="TURN_LEFT/RIGHT angle (deg).")
    tilt_angle_deg: float = Field(30.0, gt=0, le=90, description="LOOK_UP/DOWN angle (deg).")
    max_tilt_deg: float = Field(60.0, ge=0, le=90, description="Largest camera tilt either way (deg).")


@dataclass(frozen=True)
class Pose:
    """Agent pose: point on the walkable surface under the agent, heading and camera tilt."""

    xyz_world: tuple[float, float, float]
    yaw_rad: float
    pitch_rad: float = 0.0

    def xyz_array(self) -> NDArray[np.float64]:
        return np.array(self.xyz_world, dtype=float)

    def gps_compass(self, start: Pose) -> tuple[NDArray[np.float64], float]:
        """Habitat-style GPS+compass: position (m) and heading (rad) relative to `start`.

        The GPS vector is in the start pose's frame: x forward, y left, z up.
        """
        d = self.xyz_array() - start.xyz_array()
        c, s = math.cos(-start.yaw_rad), math.sin(-start.yaw_rad)
        gps = np.array([c * d[0] - s * d[1], s * d[0] + c * d[1], d[2]])
        heading = (self.yaw_rad - start.yaw_rad + math.pi) % (2 * math.pi) - math.pi
        return gps, heading


@dataclass
class Observation:
    """One sensor frame (DESIGN.md "Observation").

    rgb: (H,W,3) uint8; depth_m: (H,W) float32 planar depth in metres, 0 = invalid;
    semantic_ids: (H,W) int32 instance ids (0 = none) or None; K: 3x3 intrinsics;
    T_world_cam: 4x4 camera-to-world; pose: the agent pose the frame was taken at (the
    odometry estimate when a noise model is on); collided: the last MOVE_FORWARD was
    blocked; step: index of the frame in the episode.
    """

    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    K: NDArray[np.float64]
    T_world_cam: NDArray[np.float64]
    pose: Pose
    step: int
    semantic_ids: NDArray[np.int32] | None = None
    collided: bool = False
    extras: dict[str, object] = field(default_factory=dict)


class Env(Protocol):
    """What the evaluation loop and agents need from a world."""

    def reset(self, episode: object) -> Observation: ...

    def step(self, action: Action) -> Observation: ...

    @property
    def episode_over(self) -> bool: ...
