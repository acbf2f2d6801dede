"""Room-conditioned furniture placement that keeps every door of a room reachable."""

from __future__ import annotations

import logging
from typing import Protocol

import numpy as np
from aerrnav.datasets.furniture import BUILDERS, FurnitureModel
from aerrnav.datasets.meshes import Part, transform_parts
from aerrnav.datasets.scene import Door, Room
from scipy import ndimage

log = logging.getLogger(__name__)

GRID_M = 0.05  # placement grid cell
WALL_CLEARANCE_M = 0.07  # half an interior wall plus a gap
DOOR_ZONE_DEPTH_M = 1.1  # kept free in front of a door, inside the room
ACCESS_DEPTH_M = 0.6  # free floor in front of an object so it can be approached and seen
KEEP_OUT_RADIUS_M = 0.25  # agent radius plus margin used for the reachability check
WALL_MOUNTED = {"picture", "towel"}

# Room type -> (model, probability, max count). Covers the HM3D goals and MP3D distractors.
ROOM_PRIORS: dict[str, list[tuple[str, float, int]]] = {
    "bedroom": [("bed", 1.0, 1), ("chest_of_drawers", 0.6, 1), ("cabinet", 0.4, 1), ("tv_monitor", 0.3, 1),
                ("desk_set", 0.3, 1), ("plant", 0.4, 1), ("picture", 0.6, 2), ("clothes", 0.3, 1), ("seating", 0.2, 1)],
    "bathroom": [("toilet", 1.0, 1), ("sink", 1.0, 1), ("bathtub", 0.55, 1), ("shower", 0.4, 1), ("towel", 0.8, 2),
                 ("plant", 0.15, 1), ("cabinet", 0.2, 1)],
    "kitchen": [("counter", 1.0, 2), ("sink", 0.7, 1), ("cabinet", 0.7, 2), ("stool", 0.5, 2), ("dining_set", 0.35, 1),
                ("plant", 0.25, 1), ("picture", 0.2, 1)],
    "living_room": [("sofa", 1.0, 1), ("tv_monitor", 0.9, 1), ("coffee_table", 0.7, 1), ("seating", 0.6, 2),
                    ("plant", 0.7, 2), ("picture", 0.7, 2), ("fireplace", 0.25, 1), ("cabinet", 0.3, 1), ("chair", 0.2, 1)],
    "dining_room": [("dining_set", 1.0, 1), ("cabinet", 0.5, 1), ("plant", 0.5, 1), ("picture", 0.6, 2),
                    ("chest_of_drawers", 0.2, 1)],
    "office": [("desk_set", 1.0, 1), ("cabinet", 0.7, 2), ("tv_monitor", 0.4, 1), ("plant", 0.5, 1), ("picture", 0.4, 1),
               ("seating", 0.3, 1)],
    "laundry": [("cabinet", 0.8, 2), ("counter", 0.5, 1), ("towel", 0.6, 2), ("clothes", 0.6, 1), ("sink", 0.4, 1)],
    "gym": [("gym_equipment", 1.0, 2), ("plant", 0.3, 1), ("tv_monitor", 0.4, 1), ("towel", 0.4, 1)],
    "hallway": [("picture", 0.5, 2)],
}  # fmt: skip


class InstanceSink(Protocol):
    def add(self, parts: list[Part], category: str, floor: int | None, room_id: int | None = None) -> int: ...


class _RoomGrid:
    """Occupancy of one rectangular room on a GRID_M grid; row = y, col = x."""

    def __init__(self, room: Room, doors: list[Door]) -> None:
        xs = [p[0] for p in room.polygon_xy]
        ys = [p[1] for p in room.polygon_xy]
        self.x0, self.y0 = min(xs) + WALL_CLEARANCE_M, min(ys) + WALL_CLEARANCE_M
        self.x1, self.y1 = max(xs) - WALL_CLEARANCE_M, max(ys) - WALL_CLEARANCE_M
        shape = (max(1, int((self.y1 - self.y0) / GRID_M)), max(1, int((self.x1 - self.x0) / GRID_M)))
        self.occupied = np.zeros(shape, bool)
        self.reserved = np.zeros(shape, bool)
        self.door_zones: list[np.ndarray] = []
        for door in doors:
            zone = np.zeros(shape, bool)
            cx, cy = door.center_xy
            half = door.width_m / 2 + 0.2
            rect = (cx - half, cy - DOOR_ZONE_DEPTH_M, cx + half, cy + DOOR_ZONE_DEPTH_M)
            if abs(np.sin(door.normal_yaw_rad)) < 0.5:  # wall along y: the door faces +-x
                rect = (cx - DOOR_ZONE_DEPTH_M, cy - half, cx + DOOR_ZONE_DEPTH_M, cy + half)
            zone[self.cells(rect)] = True
            if zone.any():
                self.door_zones.append(zone)
                self.reserved |= zone

    def cells(self, rect: tuple[float, float, float, float]) -> tuple[slice, slice]:
        c0 = int(np.floor((rect[0] - self.x0) / GRID_M))
        c1 = int(np.ceil((rect[2] - self.x0) / GRID_M))
        r0 = int(np.floor((rect[1] - self.y0) / GRID_M))
        r1 = int(np.ceil((rect[3] - self.y0) / GRID_M))
        h, w = self.occupied.shape
        return slice(max(r0, 0), min(r1, h)), slice(max(c0, 0), min(c1, w))

    def inside(self, rect: tuple[float, float, float, float]) -> bool:
        return rect[0] >= self.x0 - 1e-9 and rect[1] >= self.y0 - 1e-9 and rect[2] <= self.x1 + 1e-9 and rect[3] <= self.y1 + 1e-9

    def is_free(self, rect: tuple[float, float, float, float], avoid_doors: bool = True) -> bool:
        if not self.inside(rect):
            return False
        sl = self.cells(rect)
        blocked = self.occupied[sl] | self.reserved[sl] if avoid_doors else self.occupied[sl]
        return not blocked.any()

    def keeps_reachable(self, footprints: list[tuple[float, float, float, float]],
                        access: list[tuple[float, float, float, float]]) -> bool:
        """Whether the room's doors and the objects' access zones stay in one walkable component."""
        occupied = self.occupied.copy()
        for rect in footprints:
            occupied[self.cells(rect)] = True
        k = int(np.ceil(KEEP_OUT_RADIUS_M / GRID_M))
        walkable = ndimage.binary_erosion(~occupied, structure=np.ones((2 * k + 1, 2 * k + 1)), border_value=0)
        labels, _ = ndimage.label(walkable)
        targets = list(self.door_zones)
        for rect in access:
            zone = np.zeros_like(occupied)
            zone[self.cells(rect)] = True
            targets.append(zone)
        components = None
        for zone in targets:
            ids = set(np.unique(labels[zone & walkable])) - {0}
            if not ids:
                return False
            components = ids if components is None else components & ids
            if not components:
                return False
        return True

    def commit(self, footprints: list[tuple[float, float, float, float]]) -> None:
        for rect in footprints:
            self.occupied[self.cells(rect)] = True


def _footprint(center: tuple[float, float], model: FurnitureModel, quarter_turns: int) -> tuple[float, float, float, float]:
    w, d = (model.depth_m, model.width_m) if quarter_turns % 2 else (model.width_m, model.depth_m)
    return center[0] - w / 2, center[1] - d / 2, center[0] + w / 2, center[1] + d / 2


def _front_rect(rect: tuple[float, float, float, float], quarter_turns: int, depth: float) -> tuple[float, float, float, float]:
    x0, y0, x1, y1 = rect
    return [(x0, y1, x1, y1 + depth), (x0 - depth, y0, x0, y1), (x0, y0 - depth, x1, y0), (x1, y0, x1 + depth, y1)][quarter_turns % 4]


def _wall_pose(rng: np.random.Generator, grid: _RoomGrid, model: FurnitureModel) -> tuple[tuple[float, float], int]:
    """A centre and quarter turns for a model standing with its back to a random wall."""
    side = int(rng.integers(4))  # 0: south wall, faces +y; 1: east wall, faces -x; 2: north; 3: west
    turns = {0: 0, 1: 1, 2: 2, 3: 3}[side]
    half_d = model.depth_m / 2 + 0.01
    if side in (0, 2):
        x = float(rng.uniform(grid.x0 + model.width_m / 2, max(grid.x0 + model.width_m / 2, grid.x1 - model.width_m / 2)))
        y = grid.y0 + half_d if side == 0 else grid.y1 - half_d
    else:
        y = float(rng.uniform(grid.y0 + model.width_m / 2, max(grid.y0 + model.width_m / 2, grid.y1 - model.width_m / 2)))
        x = grid.x1 - half_d if side == 1 else grid.x0 + half_d
    return (x, y), turns


def _group(rng: np.random.Generator, name: str, grid: _RoomGrid) -> list[tuple[FurnitureModel, tuple[float, float], int]]:
    """One attempt at a group of models: [(model, centre, quarter turns)]."""
    if name == "dining_set":
        table = BUILDERS["table"](rng)
        cx = float(rng.uniform(grid.x0 + table.width_m / 2 + 0.7, max(grid.x0 + table.width_m / 2 + 0.7, grid.x1 - table.width_m / 2 - 0.7)))
        cy = float(rng.uniform(grid.y0 + table.depth_m / 2 + 0.7, max(grid.y0 + table.depth_m / 2 + 0.7, grid.y1 - table.depth_m / 2 - 0.7)))
        out = [(table, (cx, cy), 0)]
        n_side = 2 if table.width_m > 1.3 else 1
        for k in range(n_side):
            x = cx - table.width_m / 2 + (k + 0.5) * table.width_m / n_side
            out.append((BUILDERS["chair"](rng), (x, cy - table.depth_m / 2 - 0.2), 0))
            out.append((BUILDERS["chair"](rng), (x, cy + table.depth_m / 2 + 0.2), 2))
        return out
    if name == "desk_set":
        desk = BUILDERS["desk"](rng)
        center, turns = _wall_pose(rng, grid, desk)
        front = np.array([[0, 1], [-1, 0], [0, -1], [1, 0]][turns]) * (desk.depth_m / 2 + 0.25)
        return [(desk, center, turns), (BUILDERS["chair"](rng), (center[0] + front[0], center[1] + front[1]), (turns + 2) % 4)]
    model = BUILDERS[name](rng)
    if model.against_wall:
        center, turns = _wall_pose(rng, grid, model)
    else:
        center = (float(rng.uniform(grid.x0 + 0.4, grid.x1 - 0.4)), float(rng.uniform(grid.y0 + 0.4, grid.y1 - 0.4)))
        turns = int(rng.integers(4))
    return [(model, center, turns)]


def furnish_room(sink: InstanceSink, rng: np.random.Generator, room: Room, doors: list[Door], z_floor_m: float,
                 wall_items_only: bool = False, attempts: int = 25) -> int:
    """Place furniture for `room` on the floor at `z_floor_m`; returns the number of objects added."""
    grid = _RoomGrid(room, doors)
    priors = ROOM_PRIORS["hallway"] if wall_items_only else ROOM_PRIORS.get(room.room_type, [])
    added = 0
    for name, probability, max_count in priors:
        if rng.random() >= probability:
            continue
        for _ in range(int(rng.integers(1, max_count + 1))):
            for _attempt in range(attempts):
                group = _group(rng, name, grid)
                rects = [_footprint(c, m, t) for m, c, t in group]
                mounted = name in WALL_MOUNTED
                if not all(grid.is_free(r) for r in rects):
                    continue
                if not mounted:
                    access = [_front_rect(rects[0], group[0][2], ACCESS_DEPTH_M)] if group[0][0].against_wall else []
                    if not grid.keeps_reachable(rects, access):
                        continue
                    grid.commit(rects)
                for model, center, turns in group:
                    for category, parts in model.objects:
                        world_parts = transform_parts(list(parts), turns, (center[0], center[1], z_floor_m))
                        sink.add(world_parts, category, room.floor, room.room_id)
                        added += 1
                break
    return added
