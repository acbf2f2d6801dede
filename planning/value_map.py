"""The exploration value map M_val and the frontier value V(f) (paper Sec. 3.2, Eqs. 1–2).

Fusion follows VLFM (REFERENCE.md, "VLFM value map"): each frame gives one score s (the
image–text similarity of the current RGB image with the target prompt), spread over the
cells seen in that frame. A cell at angle θ from the optical axis gets the confidence

    c_new(θ) = c_min + (1 − c_min) · cos²(θ / (fov/2) · π/2),   c_min = 0.25,

1 on the axis and c_min at the edge of the view. Value and confidence are then fused per
cell as VLFM does:

    v ← (c_old · v_old + c_new · s) / (c_old + c_new)
    c ← (c_old² + c_new²) / (c_old + c_new)            (confidence_fusion="vlfm")

The value is the confidence-weighted average. The confidence update is the confidence-
weighted average of the confidences, not their sum, so it stays in [c_min, 1]: a cell
seen many times does not freeze: a new on-axis view (c_new = 1 ≥ c_old) always gets at
least half the weight.
`confidence_fusion="sum"` (c ← c_old + c_new) gives the plain running weighted mean of
all observations instead. The paper gives no fusion rule of its own.

A frontier's semantic score S_sem(f) is the median value within 0.5 m of it (VLFM).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class ValueMapConfig(BaseModel):
    """View-cone confidence and fusion of M_val."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    min_confidence: float = Field(
        default=0.25, gt=0, le=1,
        description="c_min: confidence at the edge of the view (0–1); the on-axis confidence is 1 (VLFM: 0.25).",
    )
    confidence_fusion: Literal["vlfm", "sum"] = Field(
        default="vlfm",
        description="'vlfm': c ← (c_old² + c_new²)/(c_old + c_new), stays in [c_min, 1]; "
                    "'sum': c ← c_old + c_new, a running weighted mean of every observation.",
    )
    semantic_radius_m: float = Field(default=0.5, ge=0, description="Radius of the S_sem(f) median (m), VLFM's 0.5 m.")


def cone_confidence(theta_rad: NDArray[np.float64] | float, hfov_rad: float,
                    min_confidence: float = 0.25) -> NDArray[np.float64]:
    """c_new(θ) = c_min + (1 − c_min)·cos²(θ/(fov/2)·π/2) for |θ| ≤ fov/2, 0 outside the view."""
    theta = np.abs(np.asarray(theta_rad, float))
    half = 0.5 * hfov_rad
    c = min_confidence + (1.0 - min_confidence) * np.cos(np.minimum(theta / half, 1.0) * 0.5 * math.pi) ** 2
    return np.where(theta <= half + 1e-9, c, 0.0)


def bearing_offsets(frame: GridFrame, i: NDArray[np.int64], j: NDArray[np.int64],
                    camera_xy_m: NDArray[np.float64], yaw_rad: float) -> NDArray[np.float64]:
    """θ (rad, in (−π, π]): angle of each cell centre from the optical axis seen from the camera (0 at the camera)."""
    xy = frame.xy_from_ij(i, j).reshape(-1, 2)
    d = xy - np.asarray(camera_xy_m, float).reshape(1, 2)
    bearing = np.arctan2(d[:, 1], d[:, 0])
    theta = np.angle(np.exp(1j * (bearing - yaw_rad)))
    return np.where(np.hypot(d[:, 0], d[:, 1]) < 1e-9, 0.0, theta)


def fuse_values(value_old: NDArray, confidence_old: NDArray, score: float | NDArray,
                confidence_new: NDArray, confidence_fusion: Literal["vlfm", "sum"] = "vlfm") -> tuple[NDArray, NDArray]:
    """(v, c) after one observation (score, c_new) per cell; cells with c_old + c_new = 0 keep (v_old, 0)."""
    v0, c0 = np.asarray(value_old, float), np.asarray(confidence_old, float)
    c1 = np.asarray(confidence_new, float)
    total = c0 + c1
    safe = np.where(total > 0, total, 1.0)
    value = np.where(total > 0, (c0 * v0 + c1 * np.asarray(score, float)) / safe, v0)
    if confidence_fusion == "vlfm":
        confidence = np.where(total > 0, (c0**2 + c1**2) / safe, 0.0)
    else:
        confidence = total
    return value, confidence


def fuse_frame_in_place(value: NDArray[np.float32], confidence: NDArray[np.float32], frame: GridFrame,
                        camera_xy_m: NDArray[np.float64], yaw_rad: float, hfov_rad: float, score: float,
                        visible_window: NDArray[np.bool_], origin_ij: tuple[int, int] = (0, 0),
                        config: ValueMapConfig | None = None) -> int:
    """Fuse one frame's `score` into the (value, confidence) layers in place; returns the cells updated.

    `visible_window` holds the cells seen this frame in the grid window starting at cell
    `origin_ij` (a `fov_window`, or a whole-grid mask with origin (0, 0)); cells in it but
    outside the horizontal field of view get confidence 0 and keep their value. Only the
    window is scanned: a 40 m grid is 640 000 cells, a 5 m view a few thousand.
    """
    config = config or ValueMapConfig()
    i, j = np.nonzero(visible_window)
    if i.size == 0:
        return 0
    i, j = i + int(origin_ij[0]), j + int(origin_ij[1])
    theta = bearing_offsets(frame, i, j, camera_xy_m, yaw_rad)
    c_new = cone_confidence(theta, hfov_rad, config.min_confidence)
    v, c = fuse_values(value[i, j], confidence[i, j], score, c_new, config.confidence_fusion)
    value[i, j] = v
    confidence[i, j] = c
    return int(i.size)


def update_value_map(value: NDArray[np.float32], confidence: NDArray[np.float32], frame: GridFrame,
                     camera_xy_m: NDArray[np.float64], yaw_rad: float, hfov_rad: float, score: float,
                     visible_mask: NDArray[np.bool_],
                     config: ValueMapConfig | None = None) -> tuple[NDArray[np.float32], NDArray[np.float32]]:
    """New (value, confidence) layers after fusing one frame's `score` over the cells in the
    whole-grid `visible_mask` (`fuse_frame_in_place` on copies; the inputs are not modified)."""
    value_out = np.array(value, np.float32, copy=True)
    conf_out = np.array(confidence, np.float32, copy=True)
    fuse_frame_in_place(value_out, conf_out, frame, camera_xy_m, yaw_rad, hfov_rad, score, visible_mask, (0, 0), config)
    return value_out, conf_out


def disk_cells(frame: GridFrame, xy_m: NDArray[np.float64], radius_m: float) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """On-grid cells whose centres lie within `radius_m` of a point (at least the point's own cell)."""
    i0, j0, _ = frame.ij_from_xy(np.asarray(xy_m, float))
    r = math.ceil(radius_m / frame.cell_m)
    di, dj = np.mgrid[-r: r + 1, -r: r + 1]
    i, j = di.ravel() + int(i0[0]), dj.ravel() + int(j0[0])
    centres = frame.xy_from_ij(i, j)
    near = np.hypot(centres[:, 0] - float(np.ravel(xy_m)[0]), centres[:, 1] - float(np.ravel(xy_m)[1])) <= radius_m
    near |= (di.ravel() == 0) & (dj.ravel() == 0)
    on_grid = (i >= 0) & (j >= 0) & (i < frame.shape[0]) & (j < frame.shape[1])
    keep = near & on_grid
    return i[keep], j[keep]


def frontier_semantic_score(value: NDArray[np.float32], frame: GridFrame, xy_m: NDArray[np.float64] | tuple[float, float],
                            radius_m: float = 0.5, confidence: NDArray[np.float32] | None = None) -> float:
    """S_sem(f): median of M_val over the cells within `radius_m` of the frontier point.

    With `confidence` given only observed cells (confidence > 0) count, so the unknown half
    of a frontier's disk does not pull the median to 0; 0 when none is observed.
    """
    i, j = disk_cells(frame, np.asarray(xy_m, float), radius_m)
    if confidence is not None:
        seen = confidence[i, j] > 0
        i, j = i[seen], j[seen]
    if i.size == 0:
        return 0.0
    return float(np.median(value[i, j]))


def distance_score(distance_m: NDArray[np.float64] | float, d_max_m: float) -> NDArray[np.float64]:
    """S_dist(f) = max(0, 1 − d(r, f)/d_max); an unreachable frontier (d = inf) scores 0."""
    d = np.asarray(distance_m, float)
    return np.where(np.isfinite(d), np.maximum(0.0, 1.0 - d / d_max_m), 0.0)


def frontier_value(s_sem: NDArray[np.float64] | float, distance_m: NDArray[np.float64] | float, d_max_m: float,
                   value_sem_weight: float, value_dist_weight: float) -> NDArray[np.float64]:
    """V(f) = value_sem_weight · S_sem(f) + value_dist_weight · S_dist(f) (paper Eq. 1).

    The paper calls these weights α and β; they are constants, not the α(k), β(k) of J(f).
    """
    return value_sem_weight * np.asarray(s_sem, float) + value_dist_weight * distance_score(distance_m, d_max_m)


def frontier_semantic_scores(value: NDArray[np.float32], confidence: NDArray[np.float32] | None, frame: GridFrame,
                             xys_m: NDArray[np.float64], config: ValueMapConfig | None = None) -> NDArray[np.float64]:
    """S_sem of several frontier points (N, 2), with the configured radius."""
    config = config or ValueMapConfig()
    xys = np.asarray(xys_m, float).reshape(-1, 2)
    return np.array([frontier_semantic_score(value, frame, xy, config.semantic_radius_m, confidence) for xy in xys])
