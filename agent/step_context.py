"""What one step of the agent knows and notes: the frame, the pose, the floor's layers, and the record."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from aerrnav.datasets.env import Observation
from aerrnav.mapping3d.layers import FloorLayers
from numpy.typing import NDArray


@dataclass
class StepContext:
    """The per-step context the modes read, and what they note for the step record.

    xy: the agent's position (world xy, m); yaw: its heading (rad, counter-clockwise from +x);
    layers: the current floor's layers (None before a floor is seen); hfov: horizontal field
    of view (rad).
    """

    observation: Observation
    step: int
    target: str
    floor_id: int | None
    xy: NDArray[np.float64]
    yaw: float
    layers: FloorLayers | None
    hfov: float
    events: list[str] = field(default_factory=list)
    transitions: list[str] = field(default_factory=list)
    frontier_xy: tuple[float, float] | None = None
    J_terms: dict[str, float] = field(default_factory=dict)
    reasoner: str = ""
    visit: str = ""  # REMINISCE: the kind of place walked to (its position is `frontier_xy`)
    scored_frontiers: list[tuple[tuple[float, float], float]] = field(default_factory=list)  # (xy m, J) when scored

    @property
    def foot_z_m(self) -> float:
        """Height of the point under the agent (world z, m)."""
        return float(self.observation.pose.xyz_world[2])

    def bearing_rad(self, xy: NDArray[np.float64] | tuple[float, float]) -> float:
        """Bearing of a world point from the agent's heading, in [−π, π) (rad; > 0 to the left)."""
        bearing = math.atan2(xy[1] - self.xy[1], xy[0] - self.xy[0]) - self.yaw
        return (bearing + math.pi) % (2 * math.pi) - math.pi


def xy_tuple(point: NDArray[np.float64] | tuple[float, ...]) -> tuple[float, float]:
    """(x, y) of a point (its first two coordinates) as plain floats, m."""
    return float(point[0]), float(point[1])
