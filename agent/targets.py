"""Target detections → 3D object points on the map → confirmed targets.

A detection's mask pixels are back-projected with the depth image into world points; points
within `merge_radius_m` of a candidate join it (its points and the frames that saw it), else
they start a new candidate. Every frame, `observe` counts the candidates it looks at: enough
of their points project into the image, within range, not behind a nearer surface. A
candidate is confirmed once `confirm_views` frames detected it and it was detected in at
least `min_detection_share` of the frames that looked at it: a real object is reported in
most frames that see it, a hallucinated box or a confusion (a chair called a sofa) in few,
however long the agent looks. A candidate can lose its confirmation that way while the agent
approaches it (the re-check at approach). One that a visit failed to confirm (`reject`) is
kept as rejected so it is not chased again; one with no way to it yet is set aside a while
(`set_aside`). With `tag_check`, the object tagger is shown each detection's mask as well, and a
candidate is confirmed only once it named the target in `tag_check_min_share` of them.
"""

from __future__ import annotations

import math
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
    min_detection_share: float = Field(
        default=0.5, ge=0, le=1,
        description="Detected frames / frames that looked at a candidate needed to confirm it. 0.5 leaves room for "
                    "misses and for views where the object is too small to detect, and stops repeated confusions.",
    )
    visible_points_share: float = Field(
        default=0.3, gt=0, le=1, description="Share of a candidate's points in view for a frame to count as a look."
    )
    occlusion_tolerance_m: float = Field(
        default=0.3, ge=0, description="A point is hidden when the depth at its pixel is nearer by more than this (m)."
    )
    look_sample_points: int = Field(default=64, ge=1, description="Points of a candidate projected per frame.")
    tag_check: bool = Field(
        default=True,
        description="A second model's word on each detection: the object tagger (RAM's role) is shown the "
                    "detection's mask, and a candidate is confirmed only once the tagger named the target in "
                    "`tag_check_min_share` of its detections (paper Sec. 3.6's fine-grained confirmation of a "
                    "target from its image). It addresses detector false positives that persist over frames (the "
                    "same wrong object taken for the target again and again), which the detection share cannot "
                    "reject. It helps as far as the tagger's errors are not the detector's.",
    )
    tag_check_min_share: float = Field(
        default=0.3, ge=0, le=1,
        description="Share of a candidate's checked detections the tagger must name the target in. 0.3 is where "
                    "k of n tags are as likely from a tagger that names a true object 80 % of the time (RAM's "
                    "recall, TaggerNoise) as from one that adds it 1.5–2 % of the time (a spurious tag).")


@dataclass
class TargetCandidate:
    """An object seen as the target: its points (world m), the frames that saw it, its state."""

    candidate_id: int
    category: str
    points_world: NDArray[np.float64]
    floor_id: int | None
    views: set[int] = field(default_factory=set)
    score: float = 0.0
    looks: set[int] = field(default_factory=set)  # frames whose view held the candidate (detected or not)
    rejected: bool = False
    set_aside_until: int = -1  # step before which it is not chased (no way to it was found)
    set_asides: int = 0
    seen_from_xy: list[tuple[float, float]] = field(default_factory=list)  # camera xy (m) of the detections
    tag_checks: int = 0  # detections shown to the tagger (`tag_check`)
    tagged: int = 0  # of those, the ones the tagger named the target in

    def faces(self, xy: NDArray[np.float64], max_angle_deg: float) -> NDArray[np.bool_]:
        """Whether each (N, 2) world point (m) lies on a side of the object it was detected from:
        the direction from the object's centre to the point is within `max_angle_deg` of that to
        one of the detecting cameras. The seen surface faces them; a point behind the object (past
        a wall it stands against, unmapped behind it) does not see it. All True with no cameras."""
        q = np.asarray(xy, float).reshape(-1, 2)
        if not self.seen_from_xy:
            return np.ones(len(q), bool)
        c = self.center_xyz[:2]
        to_q = (q - c) / np.maximum(np.linalg.norm(q - c, axis=1, keepdims=True), 1e-9)
        cams = np.array(self.seen_from_xy) - c
        to_cams = cams / np.maximum(np.linalg.norm(cams, axis=1, keepdims=True), 1e-9)
        return (to_q @ to_cams.T >= math.cos(math.radians(max_angle_deg))).any(axis=1)

    @property
    def center_xyz(self) -> NDArray[np.float64]:
        return self.points_world.mean(axis=0)

    def distance_xy_m(self, xy: NDArray[np.float64]) -> float:
        """Horizontal distance from a point to the nearest of the object's points."""
        return float(np.min(np.linalg.norm(self.points_world[:, :2] - np.asarray(xy)[None, :2], axis=1)))


def _count_tag(candidate: TargetCandidate, tagged: bool | None) -> None:
    if tagged is not None:
        candidate.tag_checks += 1
        candidate.tagged += int(tagged)


class TargetMemory:
    """Candidates of one episode."""

    def __init__(self, config: TargetConfig | None = None) -> None:
        self.config = config or TargetConfig()
        self.candidates: list[TargetCandidate] = []
        self.step = 0  # the step of the last `observe`

    def add_detection(self, mask: NDArray[np.bool_], depth_m: NDArray[np.float32], K: NDArray[np.float64],
                      T_world_cam: NDArray[np.float64], category: str, score: float, step: int,
                      floor_id: int | None, tagged: bool | None = None) -> TargetCandidate | None:
        """Back-project a detection mask and merge it into the candidates; the candidate, or None.
        `tagged`: whether the tagger named the category in the mask (None: not checked)."""
        points, valid = backproject_depth(depth_m, K, T_world_cam, 1, self.config.max_depth_m)
        keep = mask & valid
        if keep.sum() < self.config.min_points:
            return None
        pts = points[keep]
        stride = max(1, pts.shape[0] // self.config.max_points)
        pts = pts[::stride]
        centre = pts.mean(axis=0)
        camera_xy = (float(T_world_cam[0, 3]), float(T_world_cam[1, 3]))
        for candidate in self.candidates:
            if candidate.category == category and np.linalg.norm(candidate.center_xyz - centre) <= self.config.merge_radius_m:
                merged = np.vstack([candidate.points_world, pts])
                candidate.points_world = merged[:: max(1, merged.shape[0] // self.config.max_points)]
                candidate.views.add(step)
                candidate.score = max(candidate.score, score)
                candidate.seen_from_xy.append(camera_xy)
                _count_tag(candidate, tagged)
                return candidate
        candidate = TargetCandidate(len(self.candidates), category, pts, floor_id, {step}, score, seen_from_xy=[camera_xy])
        _count_tag(candidate, tagged)
        self.candidates.append(candidate)
        return candidate

    def observe(self, depth_m: NDArray[np.float32], K: NDArray[np.float64], T_world_cam: NDArray[np.float64],
                step: int) -> None:
        """Count this frame as a look at every live candidate it sees (detected in it or not)."""
        c = self.config
        self.step = step
        h, w = depth_m.shape
        R, t = T_world_cam[:3, :3], T_world_cam[:3, 3]
        for candidate in self.candidates:
            if candidate.rejected:
                continue
            pts = candidate.points_world[:: max(1, len(candidate.points_world) // c.look_sample_points)]
            cam = (pts - t) @ R  # world → camera (x right, y down, z forward)
            z = cam[:, 2]
            ahead = (z > 1e-6) & (z <= c.max_depth_m)
            u = np.full(len(pts), -1, np.int64)
            v = np.full(len(pts), -1, np.int64)
            u[ahead] = np.rint(K[0, 0] * cam[ahead, 0] / z[ahead] + K[0, 2]).astype(np.int64)
            v[ahead] = np.rint(K[1, 1] * cam[ahead, 1] / z[ahead] + K[1, 2]).astype(np.int64)
            inside = ahead & (u >= 0) & (u < w) & (v >= 0) & (v < h)
            seen = np.zeros(len(pts), bool)
            d = depth_m[v[inside], u[inside]]
            seen[inside] = np.isfinite(d) & (d > 0) & (d >= z[inside] - c.occlusion_tolerance_m)
            if seen.mean() >= c.visible_points_share:
                candidate.looks.add(step)

    def is_confirmed(self, candidate: TargetCandidate) -> bool:
        """Detected in `confirm_views` frames and in `min_detection_share` of the frames that looked at
        it, and (`tag_check`) named by the tagger in `tag_check_min_share` of its checked detections."""
        n = len(candidate.views)
        return (n >= self.config.confirm_views and n >= self.config.min_detection_share * len(candidate.looks | candidate.views)
                and self._tags_agree(candidate))

    def _tags_agree(self, candidate: TargetCandidate) -> bool:
        """No detection checked, or the tagger named the target in `tag_check_min_share` of them."""
        return candidate.tagged >= self.config.tag_check_min_share * candidate.tag_checks

    def refuted_by_tags(self, candidate: TargetCandidate) -> bool:
        """Checked in `confirm_views` detections or more, and the tags do not agree: no more looks."""
        return candidate.tag_checks >= self.config.confirm_views and not self._tags_agree(candidate)

    def confirmed(self, floor_id: int | None) -> list[TargetCandidate]:
        """Confirmed candidates on a floor, neither rejected nor set aside, most seen first."""
        out = [c for c in self.candidates if not c.rejected and c.set_aside_until <= self.step and self.is_confirmed(c)
               and (floor_id is None or c.floor_id == floor_id)]
        return sorted(out, key=lambda c: (-len(c.views), c.candidate_id))

    def unconfirmed(self, floor_id: int | None) -> list[TargetCandidate]:
        """Sightings worth another look: too few detections so far, but no looks that missed them
        more often than `min_detection_share` allows, and not refuted by the tagger."""
        share = self.config.min_detection_share
        return [c for c in self.candidates if not c.rejected and not self.is_confirmed(c) and not self.refuted_by_tags(c)
                and len(c.views) >= share * len(c.looks | c.views) and (floor_id is None or c.floor_id == floor_id)]

    def reject(self, candidate: TargetCandidate) -> None:
        candidate.rejected = True

    def set_aside(self, candidate: TargetCandidate, until_step: int) -> None:
        """Not chased before `until_step` (no way to it now); `confirmed` lists it again from then on."""
        candidate.set_aside_until = until_step
        candidate.set_asides += 1
