"""Expected information gain I(f | F) of a floor frontier (paper Sec. 3.5, Fast-Thinking Mode).

Standing at f and looking from the explored side into the unknown, the agent would see
S1(f): the horizontal field of view projected on the floor's layers by 2D ray casting,
each ray stopping at the first obstacle cell (unknown cells are assumed see-through, the
optimistic guess). The yaw at f points from f to the centroid of the UNKNOWN cells within
`yaw_radius_m` of it: for a straight frontier that is the normal into the unknown side.

The semantic scores C on the boundary ∂S1 (cells of S1 with a 4-neighbour outside it,
restricted to cells M_val has observed) are spread by a Gaussian kernel G of width σ into
a density: d(p) = Σ_b G(p − b)·v(b) / Σ_b G(p − b), a Gaussian-weighted average of the
boundary scores around p (so d stays on the value scale, whatever the boundary's length).
G is cut at 3σ (cv2.GaussianBlur, zero outside the window); d is computed on tiles of
`density_cell_m` (0.2 m) and is constant over a tile, which keeps a frontier near 1.3 ms
on an 800 × 800 grid (everything is done in a window of ± range around f).

    I(f | F) = max(0, Σ_{p ∈ S1(f) ∩ U} ρ(p)·a − λ · Σ_{j ≠ f} Σ_{p ∈ S1(f) ∩ S1(f_j) ∩ U} ρ(p)·a)

with U the UNKNOWN cells (what f would reveal), a the cell area (m²), ρ = d + `density_floor`
(so a blank value map still ranks frontiers by revealable area) and λ = `overlap_weight`.
The paper adds Σ_j Area(S1(f) ∩ S1(f_j)) with a plus sign, yet introduces it "to account for
the redundancy and overlap between multiple frontiers" through their mutual information:
what f reveals that another frontier would reveal too is not new information given F, so
the overlap is subtracted here (the first-order inclusion–exclusion correction). It is
weighted by ρ rather than counted as bare area so both terms share one unit, and with
λ = 0.5 two frontiers seeing the same cells split them evenly. Only floor frontiers take
part; stair frontiers get I = 0 (J ranks F_floor).

Normalisation: I / max_F I over the candidate set, so the best frontier has 1, a frontier
that reveals nothing keeps 0, and ratios between frontiers are kept (all 0 when none
reveals anything).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers
from aerrnav.planning.frontiers import Frontier
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field


class InformationConfig(BaseModel):
    """Virtual view at a frontier and the density / overlap terms of I(f | F)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    hfov_rad: float = Field(default=math.radians(79.0), gt=0, lt=2 * math.pi,
                            description="Horizontal field of view of the virtual view (rad); the benchmark camera's 79°.")
    range_m: float = Field(default=5.0, gt=0, description="Reach of the virtual view (m), the depth sensor's 5 m.")
    n_rays: int = Field(default=90, ge=3, description="Rays cast across the field of view; the cone between them is filled.")
    yaw_radius_m: float = Field(default=1.0, gt=0, description="Radius (m) of the unknown-cell centroid that sets the yaw at f.")
    sigma_m: float = Field(default=1.0, gt=0, description="σ of the Gaussian kernel G that spreads the boundary scores (m).")
    density_cell_m: float = Field(default=0.2, gt=0, description="Cell of the density grid (m), a multiple of the layer cell.")
    density_floor: float = Field(default=0.05, ge=0,
                                 description="Added to d(p) (value units): the weight of bare revealable area.")
    overlap_weight: float = Field(default=0.5, ge=0,
                                  description="λ: weight of the shared coverage Σ_j S1(f) ∩ S1(f_j) subtracted from I.")


@dataclass(frozen=True, eq=False)
class InformationGains:
    """I(f | F) of a candidate set, in the frontiers' order.

    `raw` in value·m², `normalised` in [0, 1], `yaw_rad` the virtual view's direction,
    `revealable_cells` |S1(f) ∩ U| per frontier and `union_revealable_cells` |∪_f S1(f) ∩ U|
    (the |U(k)| of ER(k)).
    """

    raw: NDArray[np.float64]
    normalised: NDArray[np.float64]
    yaw_rad: NDArray[np.float64]
    revealable_cells: NDArray[np.int64]
    union_revealable_cells: int


# ---------------------------------------------------------------- S1(f)


def fov_window(obstacle: NDArray[np.bool_], frame: GridFrame, xy_m: NDArray[np.float64] | tuple[float, float],
               yaw_rad: float, hfov_rad: float, range_m: float,
               n_rays: int = 90) -> tuple[NDArray[np.bool_], tuple[int, int]]:
    """S1 in a window of the grid: (mask, (i0, j0)), the mask covering cells [i0:i0+h, j0:j0+w].

    Rays from `xy_m` across `yaw_rad ± hfov_rad/2`, sampled every half cell, stop at the first
    obstacle cell (included) or the grid's edge; the polygon of their ends is filled.
    """
    xy = np.asarray(xy_m, float).reshape(2)
    cell = frame.cell_m
    lo = np.floor((xy - range_m - np.asarray(frame.origin_xy_m)) / cell).astype(int) - 1
    hi = np.floor((xy + range_m - np.asarray(frame.origin_xy_m)) / cell).astype(int) + 2
    i0, j0 = max(0, int(lo[0])), max(0, int(lo[1]))
    i1, j1 = min(frame.shape[0], int(hi[0])), min(frame.shape[1], int(hi[1]))
    if i1 <= i0 or j1 <= j0:
        return np.zeros((0, 0), bool), (i0, j0)
    angles = yaw_rad + np.linspace(-0.5 * hfov_rad, 0.5 * hfov_rad, n_rays)
    steps = np.arange(0.0, range_m / cell + 1e-9, 0.5)  # along each ray, in cells
    start = (xy - np.asarray(frame.origin_xy_m)) / cell  # continuous cell coordinates
    su = start[0] + steps[None, :] * np.cos(angles)[:, None]
    sv = start[1] + steps[None, :] * np.sin(angles)[:, None]
    si, sj = np.floor(su).astype(np.int64), np.floor(sv).astype(np.int64)
    n_i, n_j = frame.shape
    inside = (si >= 0) & (sj >= 0) & (si < n_i) & (sj < n_j)
    flat = np.where(inside, si * n_j + sj, 0)
    blocked = ~inside | obstacle.reshape(-1)[flat]
    first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), steps.size - 1)
    rows = np.arange(n_rays)
    pi = np.concatenate([[math.floor(start[0])], si[rows, first]])
    pj = np.concatenate([[math.floor(start[1])], sj[rows, first]])
    mask = np.zeros((i1 - i0, j1 - j0), np.uint8)
    cv2.fillPoly(mask, [np.stack([pj - j0, pi - i0], axis=1).astype(np.int32)], 1)  # cv2 points are (col, row)
    return mask.astype(bool), (i0, j0)


def fov_cells(layers: FloorLayers, xy_m: NDArray[np.float64] | tuple[float, float], yaw_rad: float,
              hfov_rad: float = math.radians(79.0), range_m: float = 5.0, n_rays: int = 90) -> NDArray[np.bool_]:
    """S1(f) on the whole grid: the cells a view from `xy_m` along `yaw_rad` would cover (obstacles block)."""
    window, (i0, j0) = fov_window(layers.obstacle, layers.frame, xy_m, yaw_rad, hfov_rad, range_m, n_rays)
    mask = np.zeros(layers.frame.shape, bool)
    mask[i0: i0 + window.shape[0], j0: j0 + window.shape[1]] = window
    return mask


def unknown_cells(explored: NDArray[np.bool_], obstacle: NDArray[np.bool_], xy_m: NDArray[np.float64] | tuple[float, float],
                  radius_m: float, frame: GridFrame) -> tuple[NDArray[np.bool_], tuple[int, int]]:
    """UNKNOWN cells (not explored, not obstacle) in the square window of half-side `radius_m` around a point."""
    ci, cj, _ = frame.ij_from_xy(np.asarray(xy_m, float))
    r = math.ceil(radius_m / frame.cell_m)
    i0, j0 = max(0, int(ci[0]) - r), max(0, int(cj[0]) - r)
    i1, j1 = min(frame.shape[0], int(ci[0]) + r + 1), min(frame.shape[1], int(cj[0]) + r + 1)
    return ~explored[i0:i1, j0:j1] & ~obstacle[i0:i1, j0:j1], (i0, j0)


def frontier_yaw(unknown: NDArray[np.bool_] | tuple[NDArray[np.bool_], tuple[int, int]], frame: GridFrame,
                 xy_m: NDArray[np.float64] | tuple[float, float], radius_m: float = 1.0) -> float:
    """Yaw (rad) from `xy_m` to the centroid of the unknown cells within `radius_m`; 0 when there are none.

    `unknown` is a whole-grid mask or a (window mask, (i0, j0)) pair from `unknown_cells`.
    """
    xy = np.asarray(xy_m, float).reshape(2)
    if isinstance(unknown, tuple):
        mask, (i0, j0) = unknown
    else:
        ci, cj, _ = frame.ij_from_xy(xy)
        r = math.ceil(radius_m / frame.cell_m)
        i0, j0 = max(0, int(ci[0]) - r), max(0, int(cj[0]) - r)
        mask = unknown[i0: int(ci[0]) + r + 1, j0: int(cj[0]) + r + 1]
    ui, uj = np.nonzero(mask)
    if ui.size == 0:
        return 0.0
    d = frame.xy_from_ij(ui + i0, uj + j0).reshape(-1, 2) - xy
    d = d[np.hypot(d[:, 0], d[:, 1]) <= radius_m]
    if d.shape[0] == 0:
        return 0.0
    mean = d.mean(axis=0)
    if float(np.hypot(mean[0], mean[1])) < 1e-9:
        return 0.0
    return float(math.atan2(mean[1], mean[0]))


# ---------------------------------------------------------------- d(p)


def mask_boundary(mask: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """Cells of `mask` with a 4-neighbour outside it (the array's edge counts as outside)."""
    inner = mask.copy()
    inner[1:, :] &= mask[:-1, :]
    inner[:-1, :] &= mask[1:, :]
    inner[:, 1:] &= mask[:, :-1]
    inner[:, :-1] &= mask[:, 1:]
    inner[0, :] = inner[-1, :] = False
    inner[:, 0] = inner[:, -1] = False
    return mask & ~inner


def _block_sum(a: NDArray, block: int) -> NDArray[np.float64]:
    """Sums over block × block tiles (the array is zero-padded to a multiple of `block`)."""
    if block == 1:
        return a.astype(np.float64)
    h, w = a.shape
    H, W = -(-h // block) * block, -(-w // block) * block
    padded = np.zeros((H, W), np.float32)
    padded[:h, :w] = a
    # INTER_AREA on an exact integer ratio is the tile mean: a fast, exact block reduction.
    mean = cv2.resize(padded, (W // block, H // block), interpolation=cv2.INTER_AREA)
    return mean.astype(np.float64) * (block * block)


def _gaussian(a: NDArray[np.float64], sigma_cells: float) -> NDArray[np.float64]:
    """G * a: a Gaussian of σ = `sigma_cells`, cut at 3σ, zero outside the array (cv2's blur, fast on small tiles)."""
    radius = max(1, math.ceil(3.0 * sigma_cells))
    size = 2 * radius + 1
    blurred = cv2.GaussianBlur(a, (size, size), sigmaX=sigma_cells, sigmaY=sigma_cells, borderType=cv2.BORDER_CONSTANT)
    return np.asarray(blurred, np.float64)


def _coarse_density(value: NDArray, s1_mask: NDArray[np.bool_], observed: NDArray[np.bool_] | None,
                    sigma_m: float, cell_m: float, block: int) -> NDArray[np.float64]:
    """d(p) on block × block tiles of the window (see `boundary_density`)."""
    boundary = mask_boundary(s1_mask)
    if observed is not None:
        boundary &= observed
    num = _block_sum(np.where(boundary, value, 0.0), block)
    den = _block_sum(boundary, block)
    if not boundary.any():
        return np.zeros_like(num)
    g_num, g_den = _gaussian(num, sigma_m / (block * cell_m)), _gaussian(den, sigma_m / (block * cell_m))
    fallback = float(num.sum() / den.sum())  # far from every boundary cell: their mean
    reliable = g_den > 1e-6 * float(g_den.max())
    return np.where(reliable, g_num / np.where(reliable, g_den, 1.0), fallback)


def boundary_density(value: NDArray, s1_mask: NDArray[np.bool_], sigma_m: float, cell_m: float = 0.05,
                     observed: NDArray[np.bool_] | None = None, block: int = 1) -> NDArray[np.float64]:
    """d(p) = G(C): the Gaussian-weighted average (σ = `sigma_m`) of the values on the boundary of S1.

    `value`, `s1_mask` and `observed` (cells whose value was observed; None: all) share one
    shape. With `block` > 1 the density is computed on block × block tiles and repeated back
    to the cells. 0 everywhere when no boundary cell is observed.
    """
    d = _coarse_density(np.asarray(value, float), s1_mask, observed, sigma_m, cell_m, block)
    if block > 1:
        d = np.repeat(np.repeat(d, block, axis=0), block, axis=1)[: s1_mask.shape[0], : s1_mask.shape[1]]
    return d


# ---------------------------------------------------------------- I(f | F)


def normalise_information(raw: NDArray[np.float64]) -> NDArray[np.float64]:
    """I / max I over the candidates (all 0 when the maximum is not positive)."""
    raw = np.asarray(raw, float)
    top = float(raw.max()) if raw.size else 0.0
    return raw / top if top > 0 else np.zeros_like(raw)


def information_gains(frontiers: list[Frontier], layers: FloorLayers,
                      config: InformationConfig | None = None) -> InformationGains:
    """I(f | F) of every frontier given the others (module docstring); layers' value/confidence are M_val."""
    config = config or InformationConfig()
    frame = layers.frame
    n = len(frontiers)
    block = max(1, round(config.density_cell_m / frame.cell_m))
    obstacle = layers.obstacle
    explored, value, confidence = layers.explored, layers.value, layers.confidence
    yaws = np.zeros(n)
    windows: list[tuple[NDArray[np.bool_], NDArray[np.bool_], int, int] | None] = []
    coverage = np.zeros(frame.shape, np.int16)  # number of frontiers whose S1 reveals each cell
    for k, f in enumerate(frontiers):
        if f.kind != "floor":
            windows.append(None)
            continue
        yaws[k] = frontier_yaw(unknown_cells(explored, obstacle, f.xy_m, config.yaw_radius_m, frame), frame,
                               f.xy_m, config.yaw_radius_m)
        s1, (i0, j0) = fov_window(obstacle, frame, f.xy_m, yaws[k], config.hfov_rad, config.range_m, config.n_rays)
        h, w = s1.shape
        sl = (slice(i0, i0 + h), slice(j0, j0 + w))
        reveal = s1 & ~explored[sl] & ~obstacle[sl]  # S1 ∩ U
        windows.append((s1, reveal, i0, j0))
        coverage[sl] += reveal
    raw = np.zeros(n)
    revealable = np.zeros(n, np.int64)
    cell_area = frame.cell_m**2
    for k, entry in enumerate(windows):
        if entry is None:
            continue
        s1, reveal, i0, j0 = entry
        h, w = s1.shape
        sl = (slice(i0, i0 + h), slice(j0, j0 + w))
        revealable[k] = int(np.count_nonzero(reveal))
        if revealable[k] == 0:
            continue
        density = _coarse_density(value[sl], s1, confidence[sl] > 0, config.sigma_m, frame.cell_m, block)
        density += config.density_floor
        shared = np.where(reveal, coverage[sl] - 1, 0)  # other frontiers revealing the same cell
        weight = _block_sum(reveal, block) - config.overlap_weight * _block_sum(shared, block)
        raw[k] = max(0.0, float((density * weight).sum()) * cell_area)
    return InformationGains(raw, normalise_information(raw), yaws, revealable, int(np.count_nonzero(coverage)))


def information_gain(frontier: Frontier, frontiers: list[Frontier], layers: FloorLayers,
                     config: InformationConfig | None = None) -> float:
    """Raw I(f | F) (value·m²) of one frontier given the candidate set (which may or may not contain it).

    Only frontiers within two view ranges of f can overlap it and are considered.
    """
    config = config or InformationConfig()
    reach = 2.0 * config.range_m
    others = [g for g in frontiers if g is not frontier and float(np.hypot(*(g.xy - frontier.xy))) <= reach]
    return float(information_gains([frontier, *others], layers, config).raw[0])
