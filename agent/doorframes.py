"""Image regions split at the door frames in view (paper Sec. 3.5, slow thinking).

`split_by_doorframes` implements "the current RGB image is divided based on the regions
of doorframes" from the door-frame (lintel) pixels of the semantic image;
`split_by_map_doors` does it from the doors the map's geometric detector found
(mapping3d/doors.py), projected into the image, with no semantic image. Each `ImageRegion`
is then described (room type, objects) for the reasoner (the MLLM's role).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Collection, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from aerrnav.agent.embedded_perception import _instance_counts, _semantic
from aerrnav.agent.perception import canonical_category
from aerrnav.datasets.env import Observation
from aerrnav.mapping3d.doors import DoorDetection
from aerrnav.mapping3d.frames import pixels_from_points_world
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

RegionKind = Literal["door", "side", "view"]


@dataclass(frozen=True)
class ImageRegion:
    """A vertical band of the image, columns [col_start, col_end).

    kind: "door" (the columns under a door frame: what is seen through that door), "side"
    (between or beside door frames: this side of the doors), "view" (no door in view: the
    whole image). bearing_rad: direction of the band's centre column relative to the
    camera heading (left positive, like yaw); span_rad: its angular width.
    """

    col_start: int
    col_end: int
    kind: RegionKind
    bearing_rad: float
    span_rad: float
    door_instance_id: int | None = None

    def mask(self, shape: tuple[int, int]) -> NDArray[np.bool_]:
        """(H, W) bool mask of the band."""
        out = np.zeros(shape, bool)
        out[:, self.col_start : self.col_end] = True
        return out


def _bearing(col: float, K: NDArray[np.float64]) -> float:
    return -math.atan2(col - float(K[0, 2]), float(K[0, 0]))


def _merged_door_spans(
    semantic: NDArray[np.int32], door_ids: set[int], min_door_pixels: int
) -> list[list[int]]:
    """Column spans [start, end, instance id, pixels] of the door frames in view, left to right.

    Frames with fewer than `min_door_pixels` pixels are skipped; overlapping spans merge,
    keeping the instance id of the frame with the most pixels.
    """
    spans: list[list[int]] = []  # [start, end, instance id, pixels]
    for instance_id, n in _instance_counts(semantic, None).items():
        if instance_id not in door_ids or n < min_door_pixels:
            continue
        cols = np.flatnonzero((semantic == instance_id).any(axis=0))
        spans.append([int(cols.min()), int(cols.max()) + 1, instance_id, n])
    return _merge_spans(spans)


def _merge_spans(spans: list[list[Any]]) -> list[list[Any]]:
    """Door spans [start, end, door id, weight] sorted left to right, overlapping ones merged (the id of
    the heaviest kept)."""
    spans = sorted(spans, key=lambda span: (span[0], span[1], -1 if span[2] is None else span[2], span[3]))
    merged: list[list[Any]] = []
    for span in spans:
        if merged and span[0] < merged[-1][1]:
            last = merged[-1]
            last[1] = max(last[1], span[1])
            if span[3] > last[3]:
                last[2], last[3] = span[2], span[3]
        else:
            merged.append(list(span))
    return merged


def split_by_doorframes(
    observation: Observation,
    instance_categories: Mapping[int, str],
    door_frame_categories: Sequence[str] = ("door_frame",),
    min_door_pixels: int = 4,
    min_region_frac: float = 0.05,
) -> list[ImageRegion]:
    """Cut the image into column bands at the door frames in view, left to right.

    Each door-frame instance with at least `min_door_pixels` pixels gives a "door" band from
    its leftmost to its rightmost column (the lintel spans the opening, so the band is what
    is seen through the door); overlapping bands merge. A door band narrower than
    `min_region_frac` of the image width (a frame seen edge-on in a side wall, or far away:
    too little shows through it) only cuts the image at its centre column. The columns
    left between and beside the doors, split at those cuts, are "side" bands; a side band
    narrower than `min_region_frac` is absorbed by its left neighbour (the right one at the
    image's left edge), so the bands always tile the image. With no door frame in view,
    one "view" band covers everything.
    """
    semantic = _semantic(observation)
    w = semantic.shape[1]
    door_labels = {canonical_category(c) for c in door_frame_categories}
    door_ids = {i for i, c in instance_categories.items() if canonical_category(c) in door_labels}
    return _tile(_merged_door_spans(semantic, door_ids, min_door_pixels), w, observation.K, min_region_frac)


class MapDoorView(BaseModel):
    """When a door of the map (`DoorDetection`) is in view, for `split_by_map_doors`."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    range_m: float = Field(
        default=5.0, gt=0,
        description="Doors whose centre is farther than this along the optical axis are not in view (m; the depth "
                    "sensor's 5 m).",
    )
    probe_height_m: float = Field(
        default=1.0, ge=0,
        description="Height above the floor's walking surface at which the jambs are projected and the opening is "
                    "probed in the depth image (m): body height, inside the detector's empty wall band.",
    )
    occlusion_margin_m: float = Field(
        default=0.3, ge=0,
        description="A probed column sees the opening when its depth is at least the door's own depth there less "
                    "this (m), or invalid (beyond the sensor's range); nearer, something in front hides the door.",
    )
    min_visible_share: float = Field(
        default=0.5, ge=0, le=1,
        description="Least share of the probed columns (the middle half between the jambs) that see the opening "
                    "(fraction).",
    )


def map_door_spans(
    observation: Observation, doors: Sequence[DoorDetection], floor_z_m: float, view: MapDoorView | None = None
) -> list[list[Any]]:
    """Column spans [start, end, None, confidence] of the map's doors in view (unmerged, unsorted).

    A door's jambs, centre ± width/2 along its wall at `probe_height_m` above the floor, are projected
    with the camera's K and pose; the door is in view when both jambs are in front of the camera, its
    centre within `range_m`, its probe row inside the image, the span overlaps the image, and the depth
    image sees through the opening (`occlusion_margin_m`, `min_visible_share`)."""
    view = view or MapDoorView()
    depth_m = observation.depth_m
    h, w = depth_m.shape
    spans: list[list[Any]] = []
    for door in doors:
        along = np.array([-math.sin(door.normal_yaw_rad), math.cos(door.normal_yaw_rad), 0.0])
        centre = np.array([door.center_xy_m[0], door.center_xy_m[1], floor_z_m + view.probe_height_m])
        points = np.stack([centre - 0.5 * door.width_m * along, centre + 0.5 * door.width_m * along, centre])
        uv, z = pixels_from_points_world(points, observation.K, observation.T_world_cam)
        if z.min() <= 1e-3 or z[2] > view.range_m or not 0 <= uv[2, 1] < h:
            continue
        (u_a, u_b), (z_a, z_b) = uv[:2, 0], z[:2]
        if u_b < u_a:
            (u_a, u_b), (z_a, z_b) = (u_b, u_a), (z_b, z_a)
        start, end = max(0, math.floor(u_a + 0.5)), min(w, math.floor(u_b + 0.5) + 1)
        if end <= start:
            continue
        cols = np.arange(math.floor(0.75 * u_a + 0.25 * u_b + 0.5), math.floor(0.25 * u_a + 0.75 * u_b + 0.5) + 1)
        cols = cols[(cols >= 0) & (cols < w)]
        if cols.size == 0:
            continue
        t = (cols - u_a) / max(u_b - u_a, 1e-9)
        door_z = 1.0 / ((1.0 - t) / z_a + t / z_b)  # 1/z is linear in u along a straight line
        seen = depth_m[int(uv[2, 1]), cols]
        through = (seen <= 0) | (seen >= door_z - view.occlusion_margin_m)
        if through.mean() >= view.min_visible_share:
            spans.append([start, end, None, door.confidence])
    return spans


def split_by_map_doors(
    observation: Observation,
    doors: Sequence[DoorDetection],
    floor_z_m: float,
    view: MapDoorView | None = None,
    min_region_frac: float = 0.05,
) -> list[ImageRegion]:
    """Cut the image into column bands at the map's doors in view (`map_door_spans`), left to right,
    by `split_by_doorframes`'s rules (overlapping doors merge, narrow ones only cut, side bands
    between); the door bands carry no instance id. No semantic image is read."""
    spans = _merge_spans(map_door_spans(observation, doors, floor_z_m, view))
    return _tile(spans, observation.depth_m.shape[1], observation.K, min_region_frac)


def _tile(merged: list[list[Any]], w: int, K: NDArray[np.float64], min_region_frac: float) -> list[ImageRegion]:
    """The bands of an image `w` columns wide from its merged door spans (`split_by_doorframes`'s rules)."""
    if not merged:
        return [ImageRegion(0, w, "view", _bearing((w - 1) / 2, K), _span(0, w, K))]
    min_cols = max(1, math.ceil(min_region_frac * w))
    doors: list[tuple[int, int, int | None]] = [(s, e, i) for s, e, i, _ in merged if e - s >= min_cols]
    cuts = sorted({(s + e) // 2 for s, e, _, _ in merged if e - s < min_cols})
    bands: list[list[Any]] = []  # [start, end, kind, door id], left to right
    cursor = 0
    for start, end, door_id in [*doors, (w, w, None)]:
        edges = [cursor, *(c for c in cuts if cursor < c < start), start]
        bands.extend([a, b, "side", None] for a, b in itertools.pairwise(edges) if b > a)
        if end > start:
            bands.append([start, end, "door", door_id])
        cursor = end
    tiled: list[list[Any]] = []
    for k, band in enumerate(bands):
        if band[2] == "side" and band[1] - band[0] < min_cols and (tiled or k + 1 < len(bands)):
            if tiled:  # the band on the left takes it
                tiled[-1][1] = band[1]
            else:  # the first band: the band on the right takes it
                bands[k + 1][0] = band[0]
            continue
        tiled.append(band)
    return [ImageRegion(s, e, kind, _bearing((s + e - 1) / 2, K), _span(s, e, K), door) for s, e, kind, door in tiled]


def _span(col_start: int, col_end: int, K: NDArray[np.float64]) -> float:
    return _bearing(col_start - 0.5, K) - _bearing(col_end - 0.5, K)


def perturb_regions(
    regions: Sequence[ImageRegion],
    K: NDArray[np.float64],
    missed: Collection[int] = (),
    false_door: tuple[int, int] | None = None,
) -> list[ImageRegion]:
    """The bands a doorframe detector that misses and hallucinates doors would give (pure).

    missed: indices of the "door" bands that are not found (they become this side of the
    image); false_door: columns [start, end) of a hallucinated doorframe, kept only where it
    lies inside one non-door band (clipped to it). Neighbouring non-door bands merge; with no
    door left, one "view" band covers the image. The bands still tile the image.
    """
    if not regions:
        return []
    bands: list[list[Any]] = [
        [r.col_start, r.col_end, "side" if r.kind == "view" or k in missed else r.kind,
         None if k in missed else r.door_instance_id]
        for k, r in enumerate(regions)
    ]
    if false_door is not None:
        centre = (false_door[0] + false_door[1]) // 2
        for k, (s, e, kind, _) in enumerate(bands):
            if s <= centre < e and kind != "door":
                fs, fe = max(s, false_door[0]), min(e, false_door[1])
                pieces: list[list[Any]] = [[s, fs, "side", None], [fs, fe, "door", None], [fe, e, "side", None]]
                bands[k : k + 1] = [p for p in pieces if p[1] > p[0]]
                break
    merged: list[list[Any]] = []
    for band in bands:
        if merged and band[2] == "side" and merged[-1][2] == "side":
            merged[-1][1] = band[1]
        else:
            merged.append(list(band))
    if not any(b[2] == "door" for b in merged):
        merged = [[merged[0][0], merged[-1][1], "view", None]]
    return [ImageRegion(s, e, kind, _bearing((s + e - 1) / 2, K), _span(s, e, K), door) for s, e, kind, door in merged]
