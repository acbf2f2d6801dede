"""Top-down debug rendering of a scene, its walkable cells, a trajectory and an episode.

`render_topdown` returns one RGB uint8 image: one panel per floor side by side (world x
to the right, world y up), a title strip per panel and a legend strip below. Everything
is read in the world frame (z up, metres); a panel's pixel mapping is `PanelFrame`.
"""

from __future__ import annotations

import logging
import math
import zlib
from collections.abc import Callable, Collection
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from aerrnav.datasets.episode import Episode
from aerrnav.datasets.navgraph import NavGraph
from aerrnav.datasets.scene import Floor, Scene
from numpy.typing import NDArray

log = logging.getLogger(__name__)

GOAL_CATEGORIES = ("chair", "bed", "plant", "toilet", "tv_monitor", "sofa")  # the 6 HM3D ObjectNav goals
RGB = tuple[int, int, int]
BACKGROUND: RGB = (35, 35, 40)
WALKABLE: RGB = (205, 205, 205)
WALL: RGB = (95, 105, 125)
ROOM_LINE: RGB = (150, 150, 165)
ROOM_TEXT: RGB = (45, 45, 70)
ROOM_CHIP: RGB = (228, 228, 215)
STAIRS: RGB = (255, 140, 0)
TRAJECTORY: RGB = (255, 215, 0)
START: RGB = (0, 200, 0)
END: RGB = (225, 0, 0)
VIEW_POINT: RGB = (30, 90, 255)
_GOAL_RGB = ((220, 60, 220), (0, 190, 220), (110, 190, 60), (165, 135, 255), (255, 255, 255), (175, 105, 55))
CATEGORY_COLORS: dict[str, RGB] = dict(zip(GOAL_CATEGORIES, _GOAL_RGB, strict=True))
_LEGEND = dict(walkable=WALKABLE, stairs=STAIRS, trajectory=TRAJECTORY, start=START, end=END)
_LEGEND |= {"wall/furniture": WALL, "goal view point": VIEW_POINT}
_NOT_FOOTPRINT = {"floor", "ceiling", "stairs"}  # drawn otherwise (walkable cells, stair footprints)
_FONT = cv2.FONT_HERSHEY_SIMPLEX
TITLE_PX = 26
MARGIN_M = 0.6
# Geometry seen from above overlaps [z + BAND_LO_M, z + BAND_HI_M] over its floor (door lintels do not).
BAND_LO_M, BAND_HI_M = 0.05, 1.8
WALK_BELOW_M = 0.3  # navgraph level belongs to a floor when z - WALK_BELOW_M <= h < z + storey - WALK_BELOW_M


@dataclass(frozen=True)
class PanelFrame:
    """Pixel mapping of one floor panel: column = (x - x_min) * px_per_m, row grows as y falls."""

    x_min_m: float
    y_max_m: float
    px_per_m: float
    width_px: int
    height_px: int  # including the title strip of TITLE_PX rows


def panel_frame(scene: Scene, px_per_m: float) -> PanelFrame:
    """The frame shared by all panels of `scene`: its xy bounds plus MARGIN_M on each side."""
    lo, hi = scene.bounds_world()
    x0, y0, x1, y1 = lo[0] - MARGIN_M, lo[1] - MARGIN_M, hi[0] + MARGIN_M, hi[1] + MARGIN_M
    w, h = math.ceil((x1 - x0) * px_per_m), math.ceil((y1 - y0) * px_per_m)
    return PanelFrame(float(x0), float(y1), float(px_per_m), int(w), int(h) + TITLE_PX)


def world_to_pixel(xy_world: NDArray[np.float64], frame: PanelFrame) -> NDArray[np.int32]:
    """(N,2) world xy (m) -> (N,2) int32 panel pixels (column, row); x right, y up."""
    xy = np.asarray(xy_world, float).reshape(-1, 2)
    col = (xy[:, 0] - frame.x_min_m) * frame.px_per_m
    row = TITLE_PX + (frame.y_max_m - xy[:, 1]) * frame.px_per_m
    return np.round(np.column_stack([col, row])).astype(np.int32)


def pixel_to_world(colrow: NDArray[np.float64], frame: PanelFrame) -> NDArray[np.float64]:
    """(N,2) panel pixels (column, row; pixel centres at integers) -> (N,2) world xy (m)."""
    cr = np.asarray(colrow, float).reshape(-1, 2)
    x = frame.x_min_m + cr[:, 0] / frame.px_per_m
    y = frame.y_max_m - (cr[:, 1] - TITLE_PX) / frame.px_per_m
    return np.column_stack([x, y])


def _pt(xy_world: NDArray[np.float64] | tuple[float, ...], frame: PanelFrame) -> tuple[int, int]:
    """One world point (its first two coordinates, m) as a cv2 pixel tuple."""
    col, row = world_to_pixel(np.asarray(xy_world, float)[:2], frame)[0]
    return int(col), int(row)


def category_color(category: str) -> RGB:
    """Fixed colour of a goal category; a stable hash colour for any other."""
    if category in CATEGORY_COLORS:
        return CATEGORY_COLORS[category]
    h = zlib.crc32(category.encode())
    return (80 + h % 176, 80 + (h >> 8) % 176, 80 + (h >> 16) % 176)


def _text(img: np.ndarray, text: str, org: tuple[int, int], color: RGB, scale: float = 0.38) -> None:
    """Text with a dark outline; `org` is its bottom-left corner (pixels)."""
    cv2.putText(img, text, org, _FONT, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, text, org, _FONT, scale, color, 1, cv2.LINE_AA)


def _label(img: np.ndarray, text: str, center: NDArray[np.int32], chip: bool, max_w: int = 10**6) -> None:
    """Text centred on `center`, shrunk (down to scale 0.25) to fit `max_w` pixels.

    `chip`: dark text on a light box (room types); otherwise white text with a dark outline.
    """
    scale = 0.36
    scale = max(0.25, scale * min(1.0, max_w / max(cv2.getTextSize(text, _FONT, scale, 1)[0][0], 1)))
    (tw, th), _ = cv2.getTextSize(text, _FONT, scale, 1)
    org = (int(center[0]) - tw // 2, int(center[1]) + th // 2)
    if not chip:
        _text(img, text, org, (255, 255, 255), scale)
        return
    cv2.rectangle(img, (org[0] - 2, org[1] - th - 2), (org[0] + tw + 1, org[1] + 3), ROOM_CHIP, -1)
    cv2.putText(img, text, org, _FONT, scale, ROOM_TEXT, 1, cv2.LINE_AA)


def _walkable_mask(navgraph: NavGraph, floor: Floor, frame: PanelFrame) -> NDArray[np.bool_]:
    """(H - TITLE_PX, W) panel mask of navgraph cells walkable on `floor` (nearest-cell lookup)."""
    h = navgraph.heights
    lo = floor.z_m - WALK_BELOW_M
    on_floor = (navgraph.node_of >= 0) & (h >= lo) & (h < lo + floor.storey_height_m)
    column_walkable = on_floor.any(axis=0)  # (NX, NY)
    rows, cols = np.mgrid[TITLE_PX : frame.height_px, 0 : frame.width_px]
    xy = pixel_to_world(np.column_stack([cols.ravel(), rows.ravel()]), frame)
    i, j, inside = navgraph.column_of(xy)
    return (column_walkable[i, j] & inside).reshape(rows.shape)


def _draw_footprints(
    img: np.ndarray, scene: Scene, floor: Floor, frame: PanelFrame, goals: Collection[str]
) -> list[tuple[str, NDArray[np.int32]]]:
    """Fill walls/furniture triangles overlapping the band above `floor`, goal categories coloured.

    Returns the goal objects' labels and their pixel centres (drawn last, over everything).
    """
    tri = scene.vertices_world[scene.triangles]  # (M,3,3)
    zmin, zmax = tri[:, :, 2].min(axis=1), tri[:, :, 2].max(axis=1)
    top = floor.z_m + min(BAND_HI_M, floor.storey_height_m - 0.2)
    in_band = (zmax >= floor.z_m + BAND_LO_M) & (zmin <= top)
    ids = scene.triangle_instance_ids
    uniq, inverse = np.unique(ids, return_inverse=True)
    category = np.array([scene.instances[i].category if i in scene.instances else "" for i in uniq.tolist()])[
        inverse
    ]
    keep = in_band & ~np.isin(category, list(_NOT_FOOTPRINT))
    is_goal = np.isin(category, list(goals))
    px = world_to_pixel(tri[:, :, :2].reshape(-1, 2), frame).reshape(-1, 3, 2)
    labels = []
    for inst in [-1, *np.unique(ids[keep & is_goal]).tolist()]:  # -1: all plain triangles
        mask = keep & (~is_goal if inst < 0 else ids == inst)
        color = WALL if inst < 0 else category_color(scene.instances[inst].category)
        cv2.fillPoly(img, list(px[mask]), color)
        cv2.polylines(img, list(px[mask]), True, color, 1)  # vertical faces project to lines
        if inst >= 0:
            pts = px[mask].reshape(-1, 2)
            labels.append((scene.instances[inst].category, (pts.min(axis=0) + pts.max(axis=0)) // 2))
    return labels


def _draw_stairs(img: np.ndarray, scene: Scene, floor: Floor, frame: PanelFrame) -> None:
    """Hatched orange stair footprints, entry dots and up/dn marks with an arrow into the flight."""
    for stair in scene.stairs:
        if floor.index not in stair.floors:
            continue
        rects = [
            world_to_pixel(np.array([[x0, y1], [x1, y0]]), frame)
            for x0, y0, x1, y1 in stair.footprint_rects_xy
        ]
        overlay = img.copy()
        for (c0, r0), (c1, r1) in rects:
            cv2.rectangle(overlay, (int(c0), int(r0)), (int(c1), int(r1)), STAIRS, -1)
        cv2.addWeighted(overlay, 0.35, img, 0.65, 0, dst=img)
        for (c0, r0), (c1, r1) in rects:
            for k in range(-(r1 - r0), c1 - c0 + 1, 8):  # 45 degree hatching inside the rectangle
                h = int(r1 - r0)
                cv2.line(img[r0 : r1 + 1, c0 : c1 + 1], (int(k), h), (int(k) + h, 0), STAIRS, 1)
            cv2.rectangle(img, (int(c0), int(r0)), (int(c1), int(r1)), STAIRS, 1)
        bottom = floor.index == stair.floors[0]
        entry = np.array(stair.bottom_entry_xyz if bottom else stair.top_entry_xyz)[:2]
        e_px = _pt(entry, frame)
        if bottom:  # arrow from the entry toward the centre of the nearest rectangle (the first flight)
            centres = np.array([[(r[0] + r[2]) / 2, (r[1] + r[3]) / 2] for r in stair.footprint_rects_xy])
            d = centres[np.argmin(np.linalg.norm(centres - entry, axis=1))] - entry
            tip = _pt(entry + 0.7 * d / max(float(np.linalg.norm(d)), 1e-6), frame)
            cv2.arrowedLine(img, e_px, tip, STAIRS, 2, tipLength=0.4)
        cv2.circle(img, e_px, 5, STAIRS, -1)
        cv2.circle(img, e_px, 5, (0, 0, 0), 1)
        mark = f"up {stair.floors[1]}" if bottom else f"dn {stair.floors[0]}"
        _text(img, mark, (e_px[0] + 8, e_px[1] + 4), STAIRS, 0.45)


def _draw_trajectory(
    panels: list[np.ndarray], panel_of_z: Callable[[float], int], frame: PanelFrame, xyz: NDArray[np.float64]
) -> None:
    """(N,3) world polyline split into same-floor runs (each extended by its next point), start/end markers."""
    xyz = np.asarray(xyz, float).reshape(-1, 3)
    if xyz.shape[0] == 0:
        return
    fl = np.array([panel_of_z(float(z)) for z in xyz[:, 2]])
    breaks = np.flatnonzero(np.diff(fl)) + 1
    for s, e in zip(np.concatenate([[0], breaks]), np.concatenate([breaks, [len(fl)]]), strict=True):
        pts = world_to_pixel(xyz[s : min(e + 1, len(fl)), :2], frame)
        cv2.polylines(panels[fl[s]], [pts], False, TRAJECTORY, 2)
    for k, color in ((0, START), (-1, END)):
        c = _pt(xyz[k], frame)
        cv2.circle(panels[fl[k]], c, 6, color, -1)
        cv2.circle(panels[fl[k]], c, 6, (0, 0, 0), 1)


def _legend(width: int, entries: list[tuple[str, RGB]]) -> np.ndarray:
    """A strip of colour swatches with labels, wrapped to `width` pixels."""
    row_h, x, y, items = 22, 8, 0, []
    for label, color in entries:
        w = 24 + cv2.getTextSize(label, _FONT, 0.42, 1)[0][0] + 16
        if x + w > width and x > 8:
            x, y = 8, y + row_h
        items.append((x, y, label, color))
        x += w
    strip = np.full((y + row_h + 8, width, 3), BACKGROUND, np.uint8)
    for x, y, label, color in items:
        cv2.rectangle(strip, (x, y + 8), (x + 16, y + 20), color, -1)
        cv2.putText(strip, label, (x + 22, y + 19), _FONT, 0.42, (230, 230, 230), 1, cv2.LINE_AA)
    return strip


def render_topdown(
    scene: Scene,
    navgraph: NavGraph | None = None,
    trajectory_xyz: np.ndarray | None = None,
    episode: Episode | None = None,
    px_per_m: float = 25.0,
    categories: Collection[str] | None = None,
) -> np.ndarray:
    """RGB uint8 (H, n_floors * W, 3) top-down view: a panel per floor (sorted by z), legend below.

    `trajectory_xyz` is (N,3) world points (m); each point goes to `scene.floor_of_height(z)`.
    `categories` are drawn coloured and labelled (default: the 6 HM3D goal categories).
    """
    goals = tuple(GOAL_CATEGORIES if categories is None else categories)
    floors = sorted(scene.floors, key=lambda f: f.z_m) or [Floor(0, float(scene.bounds_world()[0][2]), 3.0)]
    frame = panel_frame(scene, px_per_m)
    panels = []
    for floor in floors:
        img = np.full((frame.height_px, frame.width_px, 3), BACKGROUND, np.uint8)
        if navgraph is not None:
            img[TITLE_PX:][_walkable_mask(navgraph, floor, frame)] = WALKABLE
        labels = _draw_footprints(img, scene, floor, frame, goals)
        on_floor = [r for r in scene.rooms if r.floor == floor.index]
        rooms = [(r, world_to_pixel(np.array(r.polygon_xy), frame)) for r in on_floor]
        cv2.polylines(img, [poly for _, poly in rooms], True, ROOM_LINE, 1)
        _draw_stairs(img, scene, floor, frame)
        for room, poly in rooms:
            centre, width = poly.mean(axis=0).astype(np.int32), int(np.ptp(poly[:, 0])) - 8
            _label(img, str(room.room_type), centre, True, width)
        for text, center in labels:
            _label(img, text, center, False)
        panels.append(img)
    floor_pos = {f.index: k for k, f in enumerate(floors)}

    def panel_of_z(z_m: float) -> int:
        return floor_pos.get(scene.floor_of_height(z_m), 0)

    if trajectory_xyz is not None:
        _draw_trajectory(panels, panel_of_z, frame, trajectory_xyz)
    if episode is not None:
        for vp in (vp for goal in episode.goals for vp in goal.view_points):
            cv2.circle(panels[panel_of_z(vp.xyz_world[2])], _pt(vp.xyz_world, frame), 3, VIEW_POINT, -1)
        start = episode.start_xyz_world
        cv2.circle(panels[panel_of_z(start[2])], _pt(start, frame), 9, START, 2)  # ring: episode start
    for floor, img in zip(floors, panels, strict=True):
        cv2.rectangle(img, (0, 0), (frame.width_px - 1, frame.height_px - 1), (90, 90, 90), 1)
        _text(img, f"floor {floor.index} (z = {floor.z_m:.2f} m)", (8, 18), (240, 240, 240), 0.5)
        bar = round(px_per_m)  # 1 m scale bar
        cv2.line(img, (frame.width_px - bar - 40, 14), (frame.width_px - 40, 14), (240, 240, 240), 2)
        cv2.putText(img, "1 m", (frame.width_px - 34, 19), _FONT, 0.4, (240, 240, 240), 1, cv2.LINE_AA)
    entries = [*_LEGEND.items(), *((c, category_color(c)) for c in goals)]
    maps = np.hstack(panels)
    return np.vstack([maps, _legend(maps.shape[1], entries)])


def save_png(path: str | Path, image_rgb: np.ndarray) -> Path:
    """Write an RGB uint8 image as PNG (creating parent folders); returns the path."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        written = cv2.imwrite(str(out), cv2.cvtColor(np.ascontiguousarray(image_rgb), cv2.COLOR_RGB2BGR))
    except cv2.error as err:  # OpenCV has no writer for the name's extension (or it has none)
        raise OSError(f"{out}: could not be written: no image format for this name (expected a .png path)") from err
    if not written:
        raise OSError(f"{out}: could not be written")
    log.info("wrote %s (%dx%d)", out, image_rgb.shape[1], image_rgb.shape[0])
    return out
