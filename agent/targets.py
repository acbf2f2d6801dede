"""Target detections → 3D object points on the map → confirmed targets.

A detection's mask pixels are back-projected with the depth image into world points; points
within `merge_radius_m` of a candidate join it (its points and the frames that saw it), else
they start a new candidate. A candidate is confirmed once `confirm_views` frames saw it; one
that a visit failed to confirm (`reject`) is kept as rejected so it is not chased again.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from aerrnav.mapping3d.points import backproject_depth
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class TargetConfig(BaseModel):
    """How detections become targets."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    merge_radius_m: float = Field(default=0.6, gt=0, description="Detections closer than this are one object (m).")
    confirm_views: int = Field(default=2, ge=1, description="Frames that must see a candidate before the agent commits.")
    max_points: int = Field(default=400, ge=10, description="Points kept per candidate (a random-free stride).")
    max_depth_m: float = Field(default=4.5, gt=0, description="Detections farther than this are ignored (m).")
    min_points: int = Field(default=5, ge=1, description="Valid depth points a detection needs.")


@dataclass
class TargetCandidate:
    """An object seen as the target: its points (world m), the frames that saw it, its state."""

    candidate_id: int
    category: str
    points_world: NDArray[np.float64]
    floor_id: int | None
    views: set[int] = field(default_factory=set)
    score: float = 0.0
    rejected: bool = False

    @property
    def center_xyz(self) -> NDArray[np.float64]:
        return self.points_world.mean(axis=0)

    def distance_xy_m(self, xy: NDArray[np.float64]) -> float:
        """Horizontal distance from a point to the nearest of the object's points."""
        return float(np.min(np.linalg.norm(self.points_world[:, :2] - np.asarray(xy)[None, :2], axis=1)))


class TargetMemory:
    """Candidates of one episode."""

    def __init__(self, config: TargetConfig | None = None) -> None:
        self.config = config or TargetConfig()
        self.candidates: list[TargetCandidate] = []

    def add_detection(self, mask: NDArray[np.bool_], depth_m: NDArray[np.float32], K: NDArray[np.float64],
                      T_world_cam: NDArray[np.float64], category: str, score: float, step: int,
                      floor_id: int | None) -> TargetCandidate | None:
        """Back-project a detection mask and merge it into the candidates; the candidate, or None."""
        points, valid = backproject_depth(depth_m, K, T_world_cam, 1, self.config.max_depth_m)
        keep = mask & valid
        if keep.sum() < self.config.min_points:
            return None
        pts = points[keep]
        stride = max(1, pts.shape[0] // self.config.max_points)
        pts = pts[::stride]
        centre = pts.mean(axis=0)
        for candidate in self.candidates:
            if candidate.category == category and np.linalg.norm(candidate.center_xyz - centre) <= self.config.merge_radius_m:
                merged = np.vstack([candidate.points_world, pts])
                candidate.points_world = merged[:: max(1, merged.shape[0] // self.config.max_points)]
                candidate.views.add(step)
                candidate.score = max(candidate.score, score)
                return candidate
        candidate = TargetCandidate(len(self.candidates), category, pts, floor_id, {step}, score)
        self.candidates.append(candidate)
        return candidate

    def confirmed(self, floor_id: int | None) -> list[TargetCandidate]:
        """Confirmed, not rejected candidates on a floor, most seen first."""
        out = [c for c in self.candidates if not c.rejected and len(c.views) >= self.config.confirm_views
               and (floor_id is None or c.floor_id == floor_id)]
        return sorted(out, key=lambda c: (-len(c.views), c.candidate_id))

    def unconfirmed(self, floor_id: int | None) -> list[TargetCandidate]:
        return [c for c in self.candidates if not c.rejected and len(c.views) < self.config.confirm_views
                and (floor_id is None or c.floor_id == floor_id)]

    def reject(self, candidate: TargetCandidate) -> None:
        candidate.rejected = True
