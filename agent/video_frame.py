"""One video frame of an AERR episode, as in the paper's figures: the RGB view beside the
current floor's layers (explored, obstacles, stairs, value map, frontiers with their J,
keypoints, the path in use, the agent) and a caption with the step, target, mode and action.

`frame_image` reads only what the agent exposes after a step (`AerrAgent.last_context`,
`parts`); an agent without a map (the oracle) gets the RGB view and the caption.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from aerrnav.datasets.env import Action, Observation
from aerrnav.mapping3d.grid import GridFrame
from aerrnav.mapping3d.layers import FloorLayers
from numpy.typing import NDArray

FONT = cv2.FONT_HERSHEY_SIMPLEX
UNKNOWN_RGB, FREE_RGB, OBSTACLE_RGB, STAIRS_RGB = (150, 150, 150), (250, 250, 250), (25, 25, 25), (245, 140, 30)
PATH_RGB, AGENT_RGB, KEYPOINT_RGB, CHOSEN_RGB = (30, 170, 60), (220, 30, 30), (40, 90, 230), (230, 0, 200)
CAPTION_PX = 28


@dataclass
class MapView:
    """What the map panel draws for one step; positions are world xy (m) on the current floor."""

    layers: FloorLayers
    agent_xy: tuple[float, float]
    agent_yaw_rad: float
    frontiers: list[tuple[tuple[float, float], float]]  # (xy, J) of the last scoring
    chosen_xy: tuple[float, float] | None
    keypoints_xy: list[tuple[float, float]]
    path_xy: NDArray[np.float64] | None
    stairs_xy: list[NDArray[np.float64]]  # footprint polygons (K, 2)


def frame_image(observation: Observation, caption: str, view: MapView | None, height_px: int = 360) -> NDArray[np.uint8]:
    """The frame (RGB uint8): the view and the map panel side by side, each `height_px` tall."""
    rgb = np.ascontiguousarray(observation.rgb[:, :, :3])
    scale = height_px / rgb.shape[0]
    left = cv2.resize(rgb, (round(rgb.shape[1] * scale), height_px), interpolation=cv2.INTER_AREA)
    panels = [left]
    if view is not None:
        panels.append(map_panel(view, height_px))
    body = np.concatenate(panels, axis=1)
    image = np.full((body.shape[0] + CAPTION_PX, body.shape[1], 3), 255, np.uint8)
    image[CAPTION_PX:] = body
    cv2.putText(image, caption, (8, 19), FONT, 0.5, (20, 20, 20), 1, cv2.LINE_AA)
    return even_sized(image)


def even_sized(image: NDArray[np.uint8]) -> NDArray[np.uint8]:
    """Cropped to even width and height (H.264's 4:2:0 chroma needs them)."""
    return np.ascontiguousarray(image[: image.shape[0] // 2 * 2, : image.shape[1] // 2 * 2])


def caption_of(step: int, target: str, mode: str, action: Action, floor_id: int | None) -> str:
    floor = "?" if floor_id is None else str(floor_id)
    return f"step {step}  target: {target}  floor {floor}  mode: {mode.upper()}  action: {action.name}"


def _crop_box(layers: FloorLayers, agent_ij: tuple[int, int], margin: int = 12) -> tuple[int, int, int, int]:
    """Cells [i0, i1) x [j0, j1) around what is explored (and the agent), square."""
    known = layers.explored | layers.obstacle
    ii, jj = np.nonzero(known)
    ii, jj = np.append(ii, agent_ij[0]), np.append(jj, agent_ij[1])
    n_i, n_j = layers.frame.shape
    side = max(int(ii.max() - ii.min()), int(jj.max() - jj.min()), 40) + 2 * margin
    ci, cj = (int(ii.min()) + int(ii.max())) // 2, (int(jj.min()) + int(jj.max())) // 2
    i0, j0 = max(0, min(ci - side // 2, n_i - side)), max(0, min(cj - side // 2, n_j - side))
    return i0, min(n_i, i0 + side), j0, min(n_j, j0 + side)


def _base_colours(layers: FloorLayers, box: tuple[int, int, int, int]) -> NDArray[np.uint8]:
    """Cells of the box as colours [i, j]: unknown grey; explored tinted by value (turbo); stairs; obstacles."""
    i0, i1, j0, j1 = box
    window = (slice(i0, i1), slice(j0, j1))
    explored, value = layers.explored[window], layers.value[window]
    colours = np.empty((*explored.shape, 3), np.uint8)
    colours[:] = UNKNOWN_RGB
    turbo = cv2.applyColorMap(np.clip(value * 255, 0, 255).astype(np.uint8), cv2.COLORMAP_TURBO)[:, :, ::-1]
    tinted = (0.55 * np.asarray(FREE_RGB, float) + 0.45 * turbo).astype(np.uint8)
    colours[explored] = np.where((value[explored] > 0)[:, None], tinted[explored], FREE_RGB)
    colours[layers.stairs[window]] = STAIRS_RGB
    walls = cv2.dilate(layers.obstacle[window].astype(np.uint8), np.ones((3, 3), np.uint8)) > 0  # a cell is ~2 px
    colours[walls] = OBSTACLE_RGB
    return colours


def map_panel(view: MapView, size_px: int) -> NDArray[np.uint8]:
    """The floor's layers around the explored area, `size_px` square, +y up."""
    layers, frame = view.layers, view.layers.frame
    ai, aj, _ = frame.ij_from_xy(np.array([view.agent_xy]))
    box = _crop_box(layers, (int(ai[0]), int(aj[0])))
    colours = _base_colours(layers, box)
    cells_i, cells_j = box[1] - box[0], box[3] - box[2]
    s = size_px / max(cells_i, cells_j)
    upright = np.ascontiguousarray(np.flipud(np.swapaxes(colours, 0, 1)))
    image = np.asarray(cv2.resize(upright, (round(cells_i * s), round(cells_j * s)), interpolation=cv2.INTER_NEAREST),
                       np.uint8)

    def px(xy: NDArray[np.float64] | tuple[float, float]) -> NDArray[np.int32]:
        p = np.asarray(xy, float).reshape(-1, 2)
        col = ((p[:, 0] - frame.origin_xy_m[0]) / frame.cell_m - box[0]) * s
        row = (box[3] - (p[:, 1] - frame.origin_xy_m[1]) / frame.cell_m) * s
        return np.rint(np.stack([col, row], axis=1)).astype(np.int32)

    _draw_overlays(image, view, px, s, frame)
    panel = np.full((size_px, size_px, 3), 255, np.uint8)
    panel[: image.shape[0], : image.shape[1]] = image[:size_px, :size_px]
    return panel


def _draw_overlays(image: NDArray[np.uint8], view: MapView, px, s: float, frame: GridFrame) -> None:
    """Stairs, path, keypoints, frontiers (the five best labelled with J), the chosen one, the agent."""
    for poly in view.stairs_xy:
        cv2.polylines(image, [px(poly).reshape(-1, 1, 2)], True, STAIRS_RGB, 2, cv2.LINE_AA)
    if view.path_xy is not None and len(view.path_xy) > 1:
        cv2.polylines(image, [px(view.path_xy).reshape(-1, 1, 2)], False, PATH_RGB, 2, cv2.LINE_AA)
    for xy in view.keypoints_xy:
        x, y = px(xy)[0]
        cv2.drawMarker(image, (int(x), int(y)), KEYPOINT_RGB, cv2.MARKER_DIAMOND, 9, 2)
    ranked = sorted(view.frontiers, key=lambda f: -f[1])
    for rank, (xy, J) in enumerate(ranked):
        x, y = px(xy)[0]
        cv2.circle(image, (int(x), int(y)), 4, (0, 150, 220), -1, cv2.LINE_AA)
        if rank < 5:
            cv2.putText(image, f"{J:.2f}", (int(x) + 5, int(y) - 4), FONT, 0.38, (0, 60, 140), 1, cv2.LINE_AA)
    if view.chosen_xy is not None:
        x, y = px(view.chosen_xy)[0]
        cv2.circle(image, (int(x), int(y)), 8, CHOSEN_RGB, 2, cv2.LINE_AA)
    (x, y), = px(view.agent_xy)
    tip = (int(x + 10 * math.cos(view.agent_yaw_rad)), int(y - 10 * math.sin(view.agent_yaw_rad)))
    cv2.circle(image, (int(x), int(y)), max(3, round(0.18 / frame.cell_m * s)), AGENT_RGB, -1, cv2.LINE_AA)
    cv2.arrowedLine(image, (int(x), int(y)), tip, AGENT_RGB, 2, cv2.LINE_AA, tipLength=0.4)
