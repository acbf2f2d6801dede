"""MP3D portals as the scene's doors: where two regions of a `.house` file meet.

A portal (`P` record, `datasets/mp3d_house.py`) is an axis-aligned box in the wall plane
between two regions: a door opening, or an open-plan boundary between, say, a kitchen and a
living room. Each becomes a `Door` (world frame, z up, metres):

- floor: the first region's room's floor;
- centre: the box's centre in the ground plane; width: its longer horizontal side; height:
  its vertical extent;
- normal: across the wall, horizontal and square to the width, pointing from the first
  region's centre toward the second's (the generator's convention: `rooms[0]` -> `rooms[1]`);
- rooms: (region0, region1), the rooms' ids (`mp3d_house.house_rooms`: room id = region index);
  the centres are the rooms' outline means.

A portal with a side missing (region -1 or junk) or a box that is no opening (narrower than
`MIN_WIDTH_M` or lower than `MIN_HEIGHT_M`) is left out and counted in the log.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from aerrnav.datasets.scene import Door, Room

if TYPE_CHECKING:
    from aerrnav.datasets.mp3d_house import HousePortal

log = logging.getLogger(__name__)

MIN_WIDTH_M = 0.3  # narrower than a body: no passage
MIN_HEIGHT_M = 0.5


def _centre_xy(room: Room) -> tuple[float, float]:
    x, y = np.asarray(room.polygon_xy, dtype=np.float64).mean(axis=0)
    return float(x), float(y)


def portal_door(portal: HousePortal, first: Room, second: Room) -> Door | None:
    """The `Door` of one portal between two rooms, on the first's floor (None: not an opening)."""
    (x0, y0, z0), (x1, y1, z1) = portal.bbox_lo, portal.bbox_hi
    dx, dy, height_m = abs(x1 - x0), abs(y1 - y0), abs(z1 - z0)
    width_m = max(dx, dy)
    if width_m < MIN_WIDTH_M or height_m < MIN_HEIGHT_M:
        return None
    centre = (0.5 * (x0 + x1), 0.5 * (y0 + y1))
    (ax, ay), (bx, by) = _centre_xy(first), _centre_xy(second)
    along_y = math.pi / 2 if by >= ay else -math.pi / 2
    along_x = 0.0 if bx >= ax else math.pi
    normal_yaw_rad = along_y if dx >= dy else along_x  # an opening along x has its normal along y
    return Door(first.floor, centre, width_m, height_m, normal_yaw_rad, (first.room_id, second.room_id))


def house_doors(portals: Iterable[HousePortal], rooms: list[Room], house_path: Path) -> list[Door]:
    """One door per portal between two rooms (module docstring), in portal order; `rooms` are the
    house's (`mp3d_house.house_rooms`, junk regions already left out)."""
    by_id = {room.room_id: room for room in rooms}
    ordered = sorted(portals, key=lambda p: p.index)
    doors = []
    for portal in ordered:
        first, second = by_id.get(portal.region0), by_id.get(portal.region1)
        door = portal_door(portal, first, second) if first is not None and second is not None else None
        if door is not None:
            doors.append(door)
    if len(doors) < len(ordered):
        log.info("%s: %d of %d portals are no door between two rooms (a side missing or junk, or no opening)",
                 house_path, len(ordered) - len(doors), len(ordered))
    return doors
